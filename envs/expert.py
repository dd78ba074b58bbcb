"""A model-based scripted expert (a policy) for ``ViperXPour-v0`` and ``ViperXPourAmount-v0``.

:class:`PourExpert` reads only the ``"state"`` observation. At the first step of an
episode it plans joint-space waypoints with :class:`envs.kinematics.ArmIK` (MuJoCo
Jacobians on a private ``MjData``):

1. *approach*: above and then beside the cup, gripper open, pointing along the
   base->cup ray (a side grasp, pads horizontal);
2. *grasp*: slide in, close the gripper, wait;
3. *lift*: raise the cup 0.15 m;
4. re-plan from the observed cup pose in the hand (the grasp is never exact), then
   *carry*: bring the cup so that its pouring lip is above the glass;
5. *tilt*: roll the wrist to 2.1 rad, keeping the lip over the glass (35 mm back from
   its axis, since the stream leaves the lip moving outward) and lowering it as the cup
   turns so the cup body always clears the rim; quick to 1.4 rad, then slow once the
   liquid reaches the lip, after waiting until the joints have arrived;
6. *hold*: wait for the last drops; 7. *return*: roll back upright.

For the amount task (``task="amount"``) the tilt from 1.2 rad follows the flow instead
(*meter*: rise while nothing runs, hold while a thin stream runs, back off when too much
leaves), and once the target less a lead has left the cup it turns back and returns. With
``estimator="torque"`` what has left the cup is weighed by the arm's momentum observer
(:mod:`envs.liquid_observer`) instead of read from the observation's fractions.

It drives the env through the normal action: joint-target increments toward the
waypoints, interpolated with smoothstep timing, and the gripper command. With the
servos the targets lead by a model feed-forward (gravity / kp and damping / kp x the
reference velocity, from the expert's own arm model); with either controller a small
conditional integral term removes what is left (payload, dry friction). ``predict`` has stable-baselines3's signature
and accepts one observation (42,; 43 for the amount task) or a batch (n, 42); the plan per
environment is carried
in the returned ``state`` (pass it back, with ``episode_start``, as SB3's evaluation
does).

Its runner, video writer and CLI live in :mod:`envs.expert_runner`; ``python -m envs.expert``
runs that CLI::

    python -m envs.expert --episodes 50 --seed 10000 --controller servo --json out/expert.json
    python -m envs.expert --env ViperXPourAmount-v0 --episodes 50 --seed 10000 --json out/amount.json
    python -m envs.expert --env ViperXPourAmount-v0 --estimator torque --episodes 50 --seed 10000 --json out/torque.json
    python -m envs.expert --episodes 1 --video out/pour.mp4 --still out/pour.png
    python -m envs.expert --perception camera --episodes 50 --seed 10000 --json out/camera.json
"""

from __future__ import annotations

import sys
from typing import Any

import mujoco
import numpy as np

from . import scene as sc
from .kinematics import ArmIK, quat_from_yaw_tilt, rotmat
from .pour_env import CONTROL_DT as DT, MAX_DELTA
from .controllers import CONTROLLER_NAMES, CONTROLLERS
from .observation import ObsLayout, obs_field as _obs
from .tasks import TASKS, task_entry
from .expert_plan import _Plan, _Segment
from .expert_metering import DITHER_AMP, DITHER_PERIOD, METER_FROM, MeteringMixin
from .vx300s import RobotModel

GRASP_HEIGHT = sc.GRASP_HEIGHT

__all__ = ["PourExpert", "expert_for"]

SPEED = 0.7  # joint speed of the interpolated reference, rad/s (max |dq| over the joints)
TILT_MAX = 2.1  # final cup tilt, rad
LIP_CLEARANCE = 0.045  # lowest lip height above the glass rim, m (the lower finger hangs below the tilted cup)
LIP_BACK = 0.035  # lip aimed this far back from the glass axis (toward the cup body), m
POUR_START = 1.4  # tilt from which the tilt slows down (liquid near the lip), rad
LEAD_ML = 6.0  # amount task: liquid that still leaves the cup once it is turned back, ml
TORQUE_LEAD_ML = 12.0  # torque estimator: the lead (the weighed liquid lags the pour)
CAMERA_LEAD_ML = 14.0  # camera estimator: the lead (liquid in flight is not in the glass yet; tuned on seeds 1000-1019)
FUSED_LEAD_ML = 12.0  # fused estimator: the lead (tuned on seeds 1000-1019: bias -0.5 ml at 12)
#: How the amount task's expert knows the liquid that has left the cup (see PourExpert).
ESTIMATORS = ("privileged", "torque", "camera", "fused")
#: Estimators that weigh the cup with the arm's liquid observer / that watch the glass with the camera.
WEIGHING, WATCHING = ("torque", "fused"), ("camera", "fused")
KI = 0.1  # integral gain on the joint error, per step
SETTLE_TOL = 0.01  # joint error that counts as arrived, rad
SETTLE_MAX = 20  # longest wait for arrival, env steps
APPROACH = 0.07  # the gripper slides in to the grasp from this far back, m
GRASP_DEPTH = 0.004  # cup axis beyond the pinch site along the approach, m
PERCEPTION_MODES = ("state", "camera")
LOCATE_TRIES = 5  # perception="camera": overview captures before the expert gives up
WRIST_MAX_SHIFT = 0.03  # a wrist estimate further than this from the overview's is not used, m


class PourExpert(MeteringMixin):
    """Scripted grasp-and-pour policy with an SB3-style ``predict``.

    Args:
        controller: the env's controller ("servo" or "ctc").
        task: "pour" (``ViperXPour-v0``: pour everything) or "amount"
            (``ViperXPourAmount-v0``: the target, ml, is the last state element; the
            tilt is cut short once ``target - lead_ml`` has left the cup).
        liquid_ml: the cup's liquid at the start, ml (the env's ``liquid_ml``), which
            turns the observed fractions into millilitres.
        lead_ml: amount task: what still leaves the cup after the expert starts turning
            it back, ml (tuned on seeds below 10 000).
        speed: reference joint speed, rad/s.
        tilt_max: final cup tilt, rad.
        perception: "state": the cup and glass poses come from the state observation;
            "camera": from ``cameras`` (the amount task with ``estimator="torque"``), and of
            the observation only the proprioception (:data:`envs.pour_env.PROPRIO_FIELDS`) and
            the task's extra fields (the target) are read. The
            overview camera locates both objects at the start; the arm stops above the
            cup ("look") and the wrist camera refines it; the held cup's pose is the
            grasp as made (the estimated cup in the gripper frame at the moment the
            gripper closed, centred between the pads) carried by the forward kinematics.
            While the overview camera misses an object the arm holds still and looks
            again; after :data:`LOCATE_TRIES` misses the expert gives up and stands still
            for the rest of the episode (the plan's ``perception_failed`` says why).
        cameras: with ``perception="camera"``: an object whose ``locate(camera,
            objects)`` returns an :class:`envs.perception.SceneEstimate`
            (:class:`envs.perception.EnvCameras` for a made env).
        estimator: amount task: how the liquid that left the cup is known. "privileged":
            from the fractions in the observation (the simulator's count); "torque": from the
            arm's momentum observer (:mod:`envs.liquid_observer`, joint readings only), read
            through ``liquid_source()`` (a :class:`envs.liquid_observer.LiquidReading`), the
            cup weighed during the carry and then watched as it empties (one env at a time);
            "camera": from the overview camera's estimate of the glass's fill
            (:mod:`envs.glass_fill`), read through ``glass_source``; "fused": both, the
            weighed liquid and the camera's in the weights of
            :data:`envs.expert_metering.FUSED_TORQUE_WEIGHT` (inverse variances of their errors).
        glass_source: with ``estimator="camera"`` or ``"fused"``: an object with ``reset()``
            (locate the glass at an episode's start) and ``update()`` (a
            :class:`envs.glass_fill.FillEstimate` now), e.g. :class:`envs.glass_fill.CameraGlassFill`.
        belief: the arm the plan's IK and the servo feed-forward are computed on
            (:class:`envs.vx300s.RobotModel`; default the shipped arm).
    """

    def __init__(
        self,
        controller: str = "servo",
        speed: float = SPEED,
        tilt_max: float = TILT_MAX,
        *,
        task: str = "pour",
        liquid_ml: float = sc.SceneParams.liquid_ml,
        lead_ml: float | None = None,
        perception: str = "state",
        cameras: Any = None,
        estimator: str = "privileged",
        liquid_source: Any = None,
        glass_source: Any = None,
        belief: RobotModel | None = None,
    ) -> None:
        if controller not in CONTROLLER_NAMES:
            raise ValueError(
                f"unknown controller {controller!r}; valid values: {', '.join(map(repr, CONTROLLER_NAMES))}"
            )
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; valid values: {', '.join(map(repr, TASKS))}")
        if perception not in PERCEPTION_MODES:
            raise ValueError(
                f"unknown perception {perception!r}; valid values: {', '.join(map(repr, PERCEPTION_MODES))}"
            )
        #: The task's row of envs.tasks.TASK_TABLE: its observation's extra fields, whether it meters an amount.
        self.task_entry = task_entry(task)
        if perception == "camera" and self.task_entry.meters_amount and estimator == "privileged":
            raise ValueError("perception='camera' meters an amount with estimator='torque', 'camera' or "
                             "'fused' only (the 'privileged' estimator reads the liquid fractions, which no "
                             "camera measures)")
        if perception == "camera" and cameras is None:
            raise ValueError("perception='camera' needs cameras= (e.g. envs.perception.EnvCameras(env))")
        self.perception = perception
        self.cameras = cameras
        self.controller = controller
        self.task = task
        self.liquid_ml = float(liquid_ml)
        default_lead = {"torque": TORQUE_LEAD_ML, "camera": CAMERA_LEAD_ML, "fused": FUSED_LEAD_ML}.get(estimator, LEAD_ML)
        self.lead_ml = float(default_lead if lead_ml is None else lead_ml)
        if estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {estimator!r}; valid values: {', '.join(map(repr, ESTIMATORS))}")
        if estimator in WEIGHING and liquid_source is None:
            raise ValueError(f"estimator={estimator!r} needs liquid_source (e.g. expert_for(env, estimator={estimator!r}))")
        if estimator in WATCHING and glass_source is None:
            raise ValueError(f"estimator={estimator!r} needs glass_source (e.g. expert_for(env, estimator={estimator!r}))")
        self.estimator = estimator
        self.liquid_source = liquid_source
        self.glass_source = glass_source
        self.obs_dim = ObsLayout.for_task(self.task_entry).state_dim
        self.ik = ArmIK(belief=belief)
        self.speed = speed
        self.tilt_max = tilt_max
        self._tilts = np.concatenate(
            [np.linspace(0.0, POUR_START, 8), np.linspace(POUR_START, tilt_max, 8)[1:]]
        )
        m = self.ik.model
        self._kp = m.actuator_gainprm[:6, 0].copy()
        self._damping = m.dof_damping[self.ik.dadr].copy()
        self._ff_data = mujoco.MjData(m)
        self._ff_out = np.zeros(m.nv)

    def _feedforward(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Servo target offset (6,) rad that holds the bare arm against gravity at ``q``.

        A position servo settles where kp (target - q) balances gravity, so the target
        leads by G(q) / kp (MuJoCo's inverse dynamics of the expert's own arm model); and
        it follows a moving target like a first-order lag of time constant
        damping / kp, so the target also leads by that times the reference velocity
        ``qd`` (6,) rad/s. Computed torque already cancels both: no offset.
        """
        if CONTROLLERS[self.controller].compensates_dynamics:
            return np.zeros(6)
        m, d = self.ik.model, self._ff_data
        d.qpos[self.ik.qadr] = q
        d.qvel[:] = 0.0
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_rne(m, d, 0, self._ff_out)
        return (self._ff_out[self.ik.dadr] + self._damping * qd) / self._kp

    # ------------------------------------------------------------- planning
    def _seg(
        self, name: str, q_from: np.ndarray, q_to: np.ndarray, gripper: float,
        min_steps: int = 4, fast: bool = False,
    ) -> _Segment:
        dist = float(np.max(np.abs(q_to - q_from)))
        speed = self.speed * (1.6 if fast else 1.0)
        steps = max(min_steps, int(np.ceil(dist / (speed * DT))))
        return _Segment(q_to, gripper, steps, name)

    def _ik(self, pos: np.ndarray, yaw: float, tilt: float, q0: np.ndarray) -> np.ndarray:
        q, _ = self.ik.solve(pos, quat_from_yaw_tilt(yaw, tilt), q0)
        return q

    @staticmethod
    def approach_points(cup: np.ndarray) -> dict[str, Any]:
        """The grasp's pinch targets for a cup standing at ``cup`` (3,) (bottom centre, m):
        ``yaw`` (rad) and the ``above``, ``beside``, ``grasp`` and ``lifted`` points (3,)."""
        yaw = float(np.arctan2(cup[1], cup[0]))
        u = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        # The cup axis sits 4 mm past the pinch point (toward the finger tips) so the
        # cup wall clears the gripper's rail behind the pads.
        grasp = cup + np.array([0.0, 0.0, GRASP_HEIGHT]) - GRASP_DEPTH * u
        return {
            "yaw": yaw,
            "above": grasp - APPROACH * u + np.array([0, 0, 0.08]),
            "beside": grasp - APPROACH * u,
            "grasp": grasp,
            "lifted": grasp + np.array([0, 0, 0.15]),
        }

    def _grasp_segments(self, q: np.ndarray, cup: np.ndarray, look: bool) -> list[_Segment]:
        """Approach (from ``q``), grasp and lift segments for the cup at ``cup`` (3,).

        ``look``: stop above the cup (a "look" segment) so the wrist camera can refine it.
        """
        pts = self.approach_points(cup)
        yaw = pts["yaw"]
        q_above = self._ik(pts["above"], yaw, 0.0, q)
        q_beside = self._ik(pts["beside"], yaw, 0.0, q_above)
        q_grasp = self._ik(pts["grasp"], yaw, 0.0, q_beside)
        q_lift = self._ik(pts["lifted"], yaw, 0.0, q_grasp)
        segs = [self._seg("approach", q, q_above, 1.0, fast=True)]
        if look:
            segs.append(_Segment(q_above, 1.0, 2, "look", settle=True))
        return segs + [
            self._seg("approach", q_above, q_beside, 1.0),
            _Segment(q_beside, 1.0, 1, "approach", settle=True),
            self._seg("approach", q_beside, q_grasp, 1.0, min_steps=12),
            _Segment(q_grasp, 1.0, 2, "approach", settle=True),
            _Segment(q_grasp, -1.0, 10, "grasp"),
            self._seg("lift", q_grasp, q_lift, -1.0, min_steps=25),
            _Segment(q_lift, -1.0, 5, "lift"),
        ]

    def plan_grasp(self, obs: np.ndarray) -> _Plan:
        """Approach, grasp and lift waypoints for the cup seen in ``obs`` (42,)."""
        q = _obs(obs, "qpos")
        cup = _obs(obs, "cup_pos")
        return _Plan(segments=self._grasp_segments(q, cup, look=False), start_q=q.copy(),
                     glass=_obs(obs, "glass_pos"))

    def plan_pour(self, obs: np.ndarray, plan: _Plan) -> None:
        """Append carry, tilt, hold and return waypoints, from the cup as held now."""
        q = _obs(obs, "qpos")
        if self.perception == "camera":
            # The cup as grasped (see _grasp_made), carried by the gripper.
            cup_g, axis_g = plan.in_hand
            mouth_g = cup_g + axis_g * sc.CUP_HEIGHT
        else:
            pinch, gq = self.ik.fk(q)
            rg = rotmat(gq)
            cup_pos = _obs(obs, "cup_pos")
            rc = rotmat(_obs(obs, "cup_quat"))
            axis_g = rg.T @ rc[:, 2]  # cup axis in the gripper frame
            mouth_g = rg.T @ (cup_pos + rc[:, 2] * sc.CUP_HEIGHT - pinch)
        glass = plan.glass
        rim_z = glass[2] + sc.GLASS_HEIGHT
        best = None
        for sign in (1.0, -1.0):
            # Tilting by +theta about the gripper x axis lowers the -y side of the rim.
            side = np.array([0.0, -sign, 0.0])
            side -= (side @ axis_g) * axis_g
            lip_g = mouth_g + sc.CUP_INNER_RADIUS * side / np.linalg.norm(side)
            qs, ok, q_prev = [], True, q
            yaw = float(np.arctan2(glass[1], glass[0]))
            for th in self._tilts:
                for _ in range(4):  # the gripper points along its own ray: fixed point
                    r0 = rotmat(quat_from_yaw_tilt(yaw, 0.0))
                    # The stream leaves the lip moving outward: aim the lip a little
                    # back from the glass axis so it lands in the middle.
                    lip_xy = glass[:2] + LIP_BACK * (r0 @ np.array([0.0, sign, 0.0]))[:2]
                    lip_target = np.array(
                        [*lip_xy, rim_z + LIP_CLEARANCE + sc.CUP_HEIGHT * max(np.cos(th), 0.0)]
                    )
                    r = rotmat(quat_from_yaw_tilt(yaw, sign * th))
                    pinch_t = lip_target - r @ lip_g
                    yaw = float(np.arctan2(pinch_t[1], pinch_t[0]))
                qn, err = self.ik.solve(pinch_t, quat_from_yaw_tilt(yaw, sign * th), q_prev)
                ok &= err < 2e-3
                qs.append(qn)
                q_prev = qn
            cost = (0 if ok else 10) + abs(float(self.ik.fk(qs[-1])[0][1]))
            if best is None or cost < best[0]:
                best = (cost, qs)
        qs = best[1]
        plan.upright = qs[0].copy()
        plan.tilt_table = np.array(qs)
        segs = [self._seg("carry", q, qs[0], -1.0, min_steps=10)]
        segs.append(_Segment(qs[0], -1.0, 1, "carry", settle=True))
        for a, b, th in zip(qs[:-1], qs[1:], self._tilts[1:]):
            if self.task_entry.meters_amount and th > METER_FROM + 1e-9:
                # From here the tilt follows the flow (see _meter), not a timed plan.
                segs.append(_Segment(a, -1.0, 10**6, "meter"))
                plan.theta = float(self._tilts[list(self._tilts).index(th) - 1])
                break
            # Quick until the liquid reaches the lip, then slow for a thin stream; arrive
            # precisely at the lip pose before the liquid starts to run.
            per = 3 if th <= POUR_START else 6
            steps = max(per, self._seg("", a, b, -1.0, 1).steps)
            segs.append(_Segment(b, -1.0, steps, "tilt", settle=bool(np.isclose(th, POUR_START))))
        if not self.task_entry.meters_amount:
            segs.append(_Segment(qs[-1], -1.0, 25, "hold"))
            segs.append(self._seg("return", qs[-1], qs[0], -1.0, min_steps=15))
            segs.append(_Segment(qs[0].copy(), -1.0, 1000, "done"))
        plan.segments.extend(segs)
        plan.replanned = True

    # ----------------------------------------------------- camera perception
    def _plan_from_camera(self, obs: np.ndarray, plan: _Plan | None) -> _Plan:
        """Locate the cup and glass with the overview camera and plan the grasp (or, if
        the episode starts with the cup in the closed gripper, the pour). While an object
        is missed the arm holds still and looks again, :data:`LOCATE_TRIES` times."""
        q = _obs(obs, "qpos")
        if plan is None:
            plan = _Plan(start_q=q.copy())
        held = self._holding_proprio(obs)
        est = self.cameras.locate("overview", ("glass",) if held else ("cup", "glass"))
        plan.located.update({f"overview/{k}": getattr(est, k).position.copy()
                             for k in ("cup", "glass") if getattr(est, k).found})
        if est.glass.found and (held or est.cup.found):
            plan.locating = False
            plan.glass = est.glass.position.copy()
            plan.start_q = q.copy()
            plan.index = plan.k = 0
            if held:
                # Started with the cup in the hand (start_grasped_prob): the env puts it
                # upright with its grasp point at the pinch.
                up_g = rotmat(self.ik.fk(q)[1]).T @ np.array([0.0, 0.0, 1.0])
                plan.in_hand = (np.array([0.0, 0.0, -GRASP_HEIGHT]), up_g)
                plan.segments = [_Segment(q, -1.0, 3, "grasp")]
            else:
                plan.cup = est.cup.position.copy()
                plan.segments = self._grasp_segments(q, plan.cup, look=True)
            return plan
        plan.locate_tries += 1
        # Hold still where the episode started (not at the measured q, which would let the arm
        # creep as it sags), with the gripper as it is (a held cup stays held).
        hold, grip = plan.start_q.copy(), float(_obs(obs, "gripper_cmd")[0])
        if plan.locate_tries >= LOCATE_TRIES:  # give up: stand still for the episode
            missed = [f"{k} ({getattr(est, k).reason or 'not found'})"
                      for k in (("glass",) if held else ("cup", "glass")) if not getattr(est, k).found]
            plan.perception_failed = (f"overview camera missed the {' and the '.join(missed)} "
                                      f"in {plan.locate_tries} captures")
            plan.locating = False
            plan.segments, plan.replanned = [_Segment(hold, grip, 10**6, "done")], True
        else:
            plan.locating = True
            plan.segments = [_Segment(hold, grip, 1, "locate")]
        plan.index = plan.k = 0
        return plan

    def _look(self, obs: np.ndarray, plan: _Plan) -> None:
        """At the "look" stop above the cup: refine the cup from the wrist camera and
        re-plan the rest of the grasp from it."""
        est = self.cameras.locate("wrist_cam", ("cup",))
        if not est.cup.found or np.linalg.norm(est.cup.position - plan.cup) > WRIST_MAX_SHIFT:
            return  # keep the overview's estimate
        plan.located["wrist/cup"] = est.cup.position.copy()
        plan.cup = est.cup.position.copy()
        q = _obs(obs, "qpos")
        plan.segments = plan.segments[: plan.index] + self._grasp_segments(q, plan.cup, look=False)

    def _grasp_made(self, obs: np.ndarray, plan: _Plan) -> None:
        """The gripper has closed: the cup in the gripper frame, from the estimated cup and
        the forward kinematics of the measured joints. The pads centre the cup between
        them (the gripper's y axis is the finger axis); along the approach and vertically
        it is where it was estimated; it stood upright."""
        pinch, gq = self.ik.fk(_obs(obs, "qpos"))
        rg = rotmat(gq)
        cup_g = rg.T @ (plan.cup - pinch)
        cup_g[1] = 0.0
        plan.in_hand = (cup_g, rg.T @ np.array([0.0, 0.0, 1.0]))

    @staticmethod
    def _holding_proprio(obs: np.ndarray) -> bool:
        """From proprioception alone: the gripper is commanded closed and its pads stand
        about a cup's width apart (closed on the cup)."""
        gap = float(_obs(obs, "gripper_gap")[0])
        return bool(_obs(obs, "gripper_cmd")[0] < 0 and abs(gap - 2 * sc.CUP_RADIUS) < 0.01)

    @staticmethod
    def _holding(obs: np.ndarray) -> bool:
        """The gripper is closed on the cup (pads around its grasp point) and it is lifted."""
        return bool(
            np.linalg.norm(_obs(obs, "pinch_to_grasp")) < 0.03
            and _obs(obs, "gripper_gap")[0] < 2 * sc.CUP_RADIUS + 0.01
            and _obs(obs, "cup_pos")[2] > 0.02
        )

    # --------------------------------------------------------------- acting
    def act(self, obs: np.ndarray, plan: _Plan | None) -> tuple[np.ndarray, _Plan]:
        """One action (7,) float32 for one observation (42,) or (43,), and the updated plan."""
        obs = np.asarray(obs, dtype=np.float64)
        if plan is None and self.estimator in WATCHING:
            self.glass_source.reset()  # the glass located on the episode's first frame
        # After a missed capture the one-step "locate" segment has ended (the plan reads
        # "done"): look again while the plan says so.
        if self.perception == "camera" and (plan is None or plan.locating):
            plan = self._plan_from_camera(obs, plan)
        if plan is None:
            if self._holding(obs):
                # Started with the cup in the hand (start_grasped_prob): keep the grip a
                # moment, then plan the pour from the cup as it is held.
                q = _obs(obs, "qpos")
                plan = _Plan(segments=[_Segment(q, -1.0, 3, "grasp")], start_q=q.copy(),
                             glass=_obs(obs, "glass_pos"))
            else:
                plan = self.plan_grasp(obs)
        if plan.index >= len(plan.segments) and not plan.replanned:
            self.plan_pour(obs, plan)
        q = _obs(obs, "qpos")
        target = q + _obs(obs, "target_offset")
        idx = min(plan.index, len(plan.segments) - 1)
        seg = plan.segments[idx]
        if self.estimator in WEIGHING and seg.name == "carry":
            self._weigh(plan)
        if seg.name == "meter":
            q_des, qd_des = self._meter(obs, plan)
            seg = plan.segments[min(plan.index, len(plan.segments) - 1)]
            if self.estimator in WEIGHING:
                # A small shoulder dither keeps the shoulder sliding, so its dry friction is
                # the model's and not stuck somewhere in its band (worth ±15 ml).
                w = 2 * np.pi / DITHER_PERIOD
                q_des = q_des.copy()
                qd_des = qd_des.copy()
                q_des[1] += DITHER_AMP * np.sin(w * plan.k)
                qd_des[1] += DITHER_AMP * w / DT * np.cos(w * plan.k)
        else:
            q_from = plan.segments[idx - 1].q if idx > 0 else plan.start_q
            # Smoothstep timing: zero velocity at both ends keeps accelerations (and the
            # grip's inertial load) small.
            s = min(1.0, (plan.k + 1) / seg.steps)
            q_des = q_from + (3 * s**2 - 2 * s**3) * (seg.q - q_from)
            qd_des = (6 * s - 6 * s**2) / (seg.steps * DT) * (seg.q - q_from)
        # Integral action on the joint error removes the steady sag of the servos (and the
        # payload error of computed torque) without knowing which controller runs.
        # Conditional integration (anti-windup): only near the reference, so large moves
        # (where the error is lag, not sag) do not wind it up into an overshoot.
        e = q_des - q
        plan.integral = np.clip(plan.integral + KI * np.where(np.abs(e) < 0.03, e, 0.0), -0.1, 0.1)
        action = np.zeros(7)
        cmd = q_des + self._feedforward(q_des, qd_des) + plan.integral
        action[:6] = np.clip((cmd - target) / MAX_DELTA, -1.0, 1.0)
        action[6] = seg.gripper
        plan.k += 1
        arrived = float(np.max(np.abs(seg.q - q))) < SETTLE_TOL
        if (
            plan.k >= seg.steps
            and plan.index < len(plan.segments)
            and (not seg.settle or arrived or plan.k >= seg.steps + SETTLE_MAX)
        ):
            plan.index += 1
            plan.k = 0
            if self.perception == "camera":
                if seg.name == "look":
                    self._look(obs, plan)
                elif seg.name == "grasp" and plan.in_hand is None:
                    self._grasp_made(obs, plan)
        return action.astype(np.float32), plan

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """SB3-style: ``(action, state)`` for one observation (D,) or a batch (n, D).

        D is 42 for the pour task and 43 (the target last) for the amount task.
        """
        if isinstance(observation, dict):
            raise ValueError(
                "PourExpert needs the 'state' observation (a (42,) array); got a dict "
                f"with keys {sorted(observation)} (use obs_mode='state')"
            )
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        dim = self.obs_dim
        if batch.ndim != 2 or batch.shape[1] != dim:
            raise ValueError(
                f"observation must have shape ({dim},) or (n, {dim}) for task {self.task!r}, got {obs.shape}"
            )
        n = len(batch)
        if self.estimator != "privileged" and n != 1:
            raise ValueError(f"the {self.estimator} estimator reads one env's sensors: pass one observation at a time")
        plans = list(state) if state is not None else [None] * n
        if len(plans) != n:
            raise ValueError(f"state holds {len(plans)} plans for {n} observations")
        if episode_start is not None:
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool), (n,))
            plans = [None if s else p for p, s in zip(plans, starts)]
        actions = np.zeros((n, 7), dtype=np.float32)
        for i in range(n):
            actions[i], plans[i] = self.act(batch[i], plans[i])
        out_state = np.empty(n, dtype=object)
        out_state[:] = plans
        return (actions[0] if single else actions), out_state


def expert_for(env: Any = None, perception: str = "state", cameras: Any = None,
               estimator: str = "privileged", *, env_id: str | None = None,
               env_kwargs: dict[str, Any] | None = None) -> PourExpert:
    """The expert for a pour env: a made one (``env``: its task, controller, liquid volume and the
    arm it believes) or, for an env made elsewhere (a vector env's workers), one described by its
    id and ``gymnasium.make`` arguments (``env_id``, ``env_kwargs``; the state expert only).

    ``perception="camera"``: the expert sees the env through ``cameras`` (made here,
    :class:`envs.perception.EnvCameras`, when not given). ``estimator="torque"``: the amount
    task's expert weighs the liquid with this env's liquid observer."""
    if env is None:
        from .tasks import task_of

        if env_id is None:
            raise TypeError("expert_for needs a made env or the env_id of one")
        if perception != "state" or estimator != "privileged":
            raise ValueError(f"perception={perception!r}, estimator={estimator!r} read a made env; give env")
        # The expert's arguments that are the env's too, by the same names (the expert's defaults are the env's).
        shared = {k: v for k, v in (env_kwargs or {}).items() if k in ("controller", "liquid_ml")}
        belief = (env_kwargs or {}).get("belief")  # the arm the env's workers believe, as a made env would
        if belief is not None:
            from .vx300s import RobotModel

            shared["belief"] = RobotModel.from_file(belief)
        return PourExpert(task=task_of(env_id), **shared)
    u = env.unwrapped
    if perception == "camera" and cameras is None:
        from .perception import EnvCameras

        cameras = EnvCameras(env)
    if estimator in WEIGHING and getattr(u, "liquid_observer", None) is None:
        raise ValueError(f"estimator={estimator!r} weighs the liquid with the env's liquid observer, which this "
                         "env was made without (liquid_observer=False)")
    source = (lambda: u.liquid_observer.update()) if estimator in WEIGHING else None
    glass = None
    if estimator in WATCHING:
        from .glass_fill import CameraGlassFill

        glass = CameraGlassFill(env)
    return PourExpert(u.controller_name, task=u.task, liquid_ml=u.liquid_ml, perception=perception, cameras=cameras,
                      estimator=estimator, liquid_source=source, glass_source=glass,
                      belief=getattr(u, "belief", None))


if __name__ == "__main__":  # ``python -m envs.expert``: the runner's CLI at its published name
    from .expert_runner import main

    sys.exit(main())
