"""The amount task's metered pour, a part of :class:`envs.expert.PourExpert`.

From :data:`METER_FROM` of tilt the tilt reference follows the flow instead of a timed plan:
it rises while nothing leaves the cup, holds while a thin stream runs, backs off when too
much leaves, and turns back once the target less a lead has left. What has left is read
from the observation's fractions (``estimator="privileged"``) or weighed by the arm's momentum
observer (``estimator="torque"``: the cup weighed during the carry, then watched as it empties).
"""

from __future__ import annotations

import numpy as np

from .pour_env import CONTROL_DT as DT
from .expert_plan import _Plan, _Segment
from .observation import obs_field as _obs

__all__ = ["MeteringMixin", "METER_FROM"]

METER_FROM = 1.2  # amount task: tilt from which the flow is metered, rad
METER_UP = 0.12  # amount task: tilt rate while nothing flows, rad/s
METER_BACK = 0.4  # amount task: tilt back-off rate while the flow is too strong, rad/s
METER_FLOW = 2.5  # amount task: most liquid to leave the cup in one step, ml
METER_STOP = 1.0  # amount task: tilt rate when turning back at the target, rad/s
WEIGH_WINDOW = 10  # torque estimator: the mean of this many env steps' readings (a dither period) ...
FLOW_SPAN = 5  # ... and the flow per step from its change over this many steps
FLOW_STILL = 0.6  # torque estimator: less flow than this (ml per step) counts as none
DITHER_AMP = 0.008  # torque estimator: shoulder dither while metering, rad ...
DITHER_PERIOD = 10  # ... over this many env steps (0.4 s)
CAMERA_EVERY = 2  # camera estimator: an overview capture every this many metering steps ...
CAMERA_WINDOW = 3  # ... and the median of the last this many estimates (one capture is noisy)
#: Fused estimator: the weighed liquid's weight (the camera's is 1 - this): the inverse variances
#: of the two estimators' errors, torque observer about 5 ml (the observer's p90 while moving,
#: over 1.65 sigma) and camera 10 ml (bench.bench_glass_fill's p90 over 1.65), normalised.
FUSED_TORQUE_WEIGHT = 0.8


class MeteringMixin:
    """The metered pour's steps. The expert supplies ``estimator``, ``liquid_ml``, ``lead_ml``,
    ``liquid_source``, ``obs_dim``, ``tilt_max``, ``_tilts`` (the tilt table's angles, rad) and
    ``_seg`` (a plan segment)."""

    def _q_at(self, plan: _Plan, theta: float) -> np.ndarray:
        """Joint waypoint (6,) of the planned tilt at cup tilt ``theta``, rad (interpolated)."""
        tab = plan.tilt_table
        return np.array([np.interp(theta, self._tilts, tab[:, j]) for j in range(tab.shape[1])])

    def _meter(self, obs: np.ndarray, plan: _Plan) -> tuple[np.ndarray, np.ndarray]:
        """Amount task: the tilt follows the flow; ``(q_des, qd_des)`` for this step.

        Liquid that has left the cup (in the glass, in flight or spilled) is
        ``(1 - fraction in cup) * liquid_ml``. The tilt reference rises while nothing
        flows, holds while a thin stream runs and backs off when more than
        :data:`METER_FLOW` ml left in the last step, so the liquid leaves in small
        portions. Once ``target - lead_ml`` has left, the cup turns back upright (what
        leaves while it turns is the lead) and the plan continues with "return".
        """
        if self.estimator != "privileged":
            # The weighed liquid is a median over a few steps, and the flow its change over
            # FLOW_SPAN steps: a per-step difference of the estimate would make the tilt chatter
            # (and the chatter the estimate).
            left = self._left_estimated(plan)
            plan.left_hist.append(left)
            past = plan.left_hist[-FLOW_SPAN - 1] if len(plan.left_hist) > FLOW_SPAN else plan.left_hist[0]
            flow = (left - past) / FLOW_SPAN
        else:
            left = (1.0 - float(_obs(obs, "fractions")[1])) * self.liquid_ml
            flow = left - plan.prev_left
        plan.prev_left = left
        target = float(obs[self.obs_dim - 1])
        if left >= target - self.lead_ml:
            plan.stopped = True
        if plan.stopped:
            # Turn back at full speed (a smoothstep start would pour on), then return.
            rate = -METER_STOP
            if plan.theta + rate * DT <= METER_FROM - 0.3:
                here = self._q_at(plan, plan.theta)
                back = self._seg("return", here, plan.upright, -1.0, min_steps=8)
                plan.segments = plan.segments[: plan.index] + [
                    _Segment(here, -1.0, 1, "return"), back, _Segment(plan.upright, -1.0, 1000, "done"),
                ]
                plan.k = 0
                return here, np.zeros(6)
        elif flow <= (FLOW_STILL if self.estimator != "privileged" else 1e-6):
            rate = METER_UP
        elif self.estimator == "privileged" and flow > min(METER_FLOW, 0.2 * (target - left)):
            # A thinner stream as the target comes near. (The weighed flow is too coarse and
            # too late for this: the torque estimator holds the tilt while liquid runs.)
            rate = -METER_BACK
        else:
            rate = 0.0
        theta = float(np.clip(plan.theta + rate * DT, 0.0, self.tilt_max))
        q_des = self._q_at(plan, theta)
        qd_des = (q_des - self._q_at(plan, plan.theta)) / DT
        plan.theta = theta
        return q_des, qd_des

    def _left_estimated(self, plan: _Plan) -> float:
        """Liquid out of the cup, ml, as the estimator knows it: weighed (torque), seen in the
        glass (camera), or both in :data:`FUSED_TORQUE_WEIGHT` (fused; the weighed alone while the
        camera has no estimate)."""
        if self.estimator == "torque":
            return self._left_weighed(plan)
        if self.estimator == "camera":
            seen = self._left_seen(plan)
            return seen if np.isfinite(seen) else plan.prev_left  # no capture yet: as at the last step
        weighed, seen = self._left_weighed(plan), self._left_seen(plan)
        return FUSED_TORQUE_WEIGHT * weighed + (1.0 - FUSED_TORQUE_WEIGHT) * seen if np.isfinite(seen) else weighed

    def _left_seen(self, plan: _Plan) -> float:
        """Camera estimator: the glass's liquid, ml: the median of the last :data:`CAMERA_WINDOW`
        estimates, one capture every :data:`CAMERA_EVERY` metering steps (NaN before the first)."""
        if len(plan.left_hist) % CAMERA_EVERY == 0:
            est = self.glass_source.update()
            if np.isfinite(est.ml):
                plan.seen.append(float(est.ml))
        return float(np.median(plan.seen[-CAMERA_WINDOW:])) if plan.seen else float("nan")

    def _weigh(self, plan: _Plan) -> None:
        """Torque estimator: keep the observer's valid reading of this step, ml."""
        r = self.liquid_source()
        if r is not None and r.valid:
            plan.weighed.append(float(r.liquid_ml))

    def _left_weighed(self, plan: _Plan) -> float:
        """Torque estimator: liquid out of the cup, ml: the carry's weight less the mean of
        the last :data:`WEIGH_WINDOW` readings (one dither period: the per-step estimate
        swings with the dither and jumps as the stream starts and stops)."""
        if plan.full_ml is None:
            plan.full_ml = float(np.median(plan.weighed)) if plan.weighed else self.liquid_ml
            plan.weighed = []
        self._weigh(plan)
        if not plan.weighed:
            return 0.0
        return plan.full_ml - float(np.mean(plan.weighed[-WEIGH_WINDOW:]))
