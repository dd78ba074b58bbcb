"""``ViperXPourAmount-v0``: pour a given amount of the cup's liquid into the glass."""

from __future__ import annotations

from typing import Any

import numpy as np

from .liquid import Fractions
from .pour_env import ViperXPourEnv
from .reward import TILT_TARGET, AmountRewardConfig
from .tasks import AMOUNT_ENV_ID

__all__ = ["ViperXPourAmountEnv", "TARGET_RANGE", "POUR_OVER_TILT", "FLIGHT_SPEED"]

TARGET_RANGE = (0.25, 0.75)  # target drawn uniformly in this range of the cup's liquid
POUR_OVER_TILT = 0.6  # the pour is over once the cup is back within this of upright, rad ...
FLIGHT_SPEED = 0.05  # ... and no particle outside both containers moves faster vertically, m/s
AMOUNT_SPILL = 0.05  # success allows at most this fraction of the liquid outside the containers


class ViperXPourAmountEnv(ViperXPourEnv):
    """Pour a target amount (ml) of the cup's liquid into the glass with the ViperX 300 S.

    The scene, actions, controllers, liquid counting and arguments are those of
    :class:`envs.pour_env.ViperXPourEnv` (``ViperXPour-v0``), plus ``tolerance_ml``.

    **Goal.** Each reset draws a target uniformly between 25 % and 75 % of the cup's
    liquid (25..75 ml of the default 100 ml), in millilitres. ``reset(options={"target_ml":
    v})`` sets it instead (``v`` in that range, else refused; the seed's layout is unchanged);
    other option keys are refused.

    **Observations.** As ``ViperXPour-v0`` with one more element at the end of the
    ``"state"`` vector (``Box(43,)``) and of the ``"rgb"`` ``proprio`` vector
    (``Box(21,)``): ``target_ml``, the target in ml. ``info["target_ml"]`` carries it too.

    **Pour over.** The pour is over (``info["pour_over"]``) at every step at which some
    liquid has left the cup, the cup is within 0.6 rad of upright, and no particle outside
    both containers moves vertically faster than 0.05 m/s (nothing in flight). Tilting the
    cup again resumes the pour: it is not over until the cup is back and nothing flies.

    **Success.** ``info["is_success"]`` at every step at which the pour is over,
    ``|poured_ml - target_ml| <= tolerance_ml`` (default 10 ml), ``spilled_ml`` (liquid
    outside both containers) is at most 5 % of the liquid, and the cup is neither in nor
    touching the glass. So once the pour is over, success holds at every later step while
    the amounts stay right and the cup is not tilted again.

    **Reward** (per step, every term in ``info["reward_terms"]``), with ``p`` the poured
    ml, ``T`` the target, ``V`` the cup's liquid and ``fill = 1 - min(|p - T|, T) / T``
    (1 at the target, 0 with nothing poured or with twice the target poured)::

        r = 0.1 reach + 0.2 grasped + 0.3 lift + 0.3 over + 0.3 tilt [p < T]
            + 0.3 upright [p >= T - tolerance] + 1.0 fill + 10 (fill - fill_prev)
            - 10 (spilled_ml - spilled_ml_prev) / V - 0.5 cup_in_glass + 1.0 success

    ``reach``, ``grasped``, ``lift``, ``over``, ``tilt`` and ``cup_in_glass`` are those of
    ``ViperXPour-v0``; ``upright = grasped * (1 - clip(cup tilt / 2 rad, 0, 1))`` pays for
    turning the cup back once enough is poured. Moving the full cup into or over the glass
    raises none of the liquid terms (liquid in the cup is never counted as poured).

    **Episode end.** ``terminated`` when success has become impossible: more than 5 % of
    the liquid spilled (landed outside the glass), more than ``target + tolerance`` poured,
    the glass tipped over, or the cup fell off the table (``info["termination"]``:
    "spill", "overpoured", "glass_tipped", "cup_fell"). ``truncated`` at 400 steps (16 s:
    a metered pour takes longer than emptying the cup) or when the simulation goes unstable.

    **Info.** As ``ViperXPour-v0`` plus ``target_ml``, ``tolerance_ml``,
    ``abs_error_ml`` (``|poured_ml - target_ml|``) and ``pour_over``.

    **Arguments.** Those of ``ViperXPour-v0`` plus ``tolerance_ml`` (10.0, ml; at least half
    a particle's share of the liquid, else most targets could not be hit).

    **Version history.**

    * v0: first version (2026-12).
    * v0, revision (same id): ``reset(options={"target_ml": v})`` sets the episode's target
      (it was silently ignored), bounded to the drawn range; unknown option keys are refused.
      The argument checks and pickling of ``ViperXPour-v0``'s revision. Its ``robot``, ``belief``,
      ``robot_randomization`` arguments and the ``joint_sensor`` argument (default unchanged).
    """

    _KWARGS = ViperXPourEnv._KWARGS + ("tolerance_ml",)
    RESET_OPTIONS = ("target_ml",)
    env_id = AMOUNT_ENV_ID

    def __init__(self, *, tolerance_ml: float = 10.0, **kwargs: Any) -> None:
        if (
            isinstance(tolerance_ml, bool)
            or not isinstance(tolerance_ml, (int, float, np.integer, np.floating))
            or not np.isfinite(tolerance_ml)
            or tolerance_ml <= 0
        ):
            raise ValueError(f"tolerance_ml must be a positive number of ml, got {tolerance_ml!r}")
        super().__init__(**kwargs)
        per_particle = self.liquid_ml / self.n_particles
        if tolerance_ml < 0.5 * per_particle:
            raise ValueError(
                f"tolerance_ml={tolerance_ml} is below half a particle's {per_particle:.2f} ml "
                f"({self.liquid_ml} ml in {self.n_particles} particles): most targets could not be "
                "hit; use a larger tolerance or more particles"
            )
        self.tolerance_ml = float(tolerance_ml)
        self.target_ml = 0.5 * self.liquid_ml
        self._pour_over = False

    # ------------------------------------------------------------- task hooks
    def target_range_ml(self) -> tuple[float, float]:
        """The targets this task draws and accepts, ml: :data:`TARGET_RANGE` of ``liquid_ml``."""
        return TARGET_RANGE[0] * self.liquid_ml, TARGET_RANGE[1] * self.liquid_ml

    def _check_options(self, options: Any) -> dict[str, Any]:
        options = super()._check_options(options)
        if "target_ml" in options:
            v, (lo, hi) = options["target_ml"], self.target_range_ml()
            if (
                isinstance(v, (bool, np.bool_))
                or not isinstance(v, (int, float, np.integer, np.floating))
                or not lo <= float(v) <= hi  # NaN fails this too
            ):
                raise ValueError(
                    f"{self.env_id}.reset: option target_ml must be a number of ml in [{lo:g}, {hi:g}] "
                    f"({TARGET_RANGE[0]:.0%}..{TARGET_RANGE[1]:.0%} of liquid_ml={self.liquid_ml:g}), got {v!r}"
                )
            options["target_ml"] = float(v)
        return options

    def _task_reset(self, rng: np.random.Generator, options: dict[str, Any]) -> None:
        # Drawn even when the options set it: the layout and the visual draws that follow
        # are those of the seed either way.
        self.target_ml = float(rng.uniform(*TARGET_RANGE) * self.liquid_ml)
        if "target_ml" in options:
            self.target_ml = options["target_ml"]
        self._pour_over = False

    def _extra_state(self) -> list[float]:
        return [self.target_ml]

    def _in_flight(self) -> bool:
        """Some particle outside both containers moves vertically faster than FLIGHT_SPEED
        (the "outside" mask is the one of this step's fractions)."""
        vz = self.data.qvel[self.particle_dofs + 2]
        return bool(np.any(self._outside_mask & (np.abs(vz) > FLIGHT_SPEED)))

    def _update_task(self, fr: Fractions) -> None:
        # Judged afresh at every step: tilting the cup again resumes the pour.
        self._pour_over = bool(
            fr.left_cup > 0.0 and self.bodies.cup_tilt(self.data) < POUR_OVER_TILT and not self._in_flight()
        )

    def _reward_config(self, reward_shaping: str) -> AmountRewardConfig:
        return AmountRewardConfig(reward_shaping=reward_shaping)

    def _fill(self, fr: Fractions) -> float:
        p, t = fr.in_glass * self.liquid_ml, self.target_ml
        return 1.0 - min(abs(p - t), t) / t

    def _reward(self, fr: Fractions, grasped: bool, cup_in_glass: bool) -> tuple[float, dict[str, float]]:
        cfg = self.reward_config
        sh = self._shaping(grasped)
        v = self.liquid_ml
        poured = fr.in_glass * v
        fill = self._fill(fr)
        upright = float(grasped) * (1.0 - min(self.bodies.cup_tilt(self.data) / TILT_TARGET, 1.0))
        terms = {
            "reach": cfg.reward_reach_weight * sh["reach"],
            "grasped": cfg.reward_grasp_weight * sh["grasped"],
            "lift": cfg.reward_lift_weight * sh["lift"],
            "over": cfg.reward_over_weight * sh["over"],
            "tilt": cfg.reward_tilt_weight * sh["tilt"] * float(poured < self.target_ml),
            "upright": cfg.reward_upright_weight * upright * float(poured >= self.target_ml - self.tolerance_ml),
            "fill": cfg.reward_fill_weight * fill,
            "pour": cfg.reward_pour_weight * (fill - self._fill(self._fr)),  # self._fr: the last step's fractions
            "spill": -cfg.reward_spill_weight * (fr.outside - self._fr.outside),
            "cup_in_glass": -cfg.reward_cup_in_glass_weight * float(cup_in_glass),
            "success": cfg.reward_success_weight * float(self._is_success(fr, cup_in_glass)),
        }
        return float(sum(terms.values())), terms

    def _is_success(self, fr: Fractions, cup_in_glass: bool) -> bool:
        err = abs(fr.in_glass * self.liquid_ml - self.target_ml)
        return bool(
            self._pour_over
            and err <= self.tolerance_ml
            and fr.outside <= AMOUNT_SPILL
            and not cup_in_glass
        )

    def _termination(self, fr: Fractions) -> str | None:
        if fr.spilled > AMOUNT_SPILL:
            return "spill"
        if fr.in_glass * self.liquid_ml > self.target_ml + self.tolerance_ml:
            return "overpoured"
        base = super()._termination(fr)
        return None if base == "spill" else base

    def _info(self, fr: Fractions, grasped: bool, terms: dict[str, float], cup_in_glass: bool) -> dict[str, Any]:
        info = super()._info(fr, grasped, terms, cup_in_glass)
        info["target_ml"] = self.target_ml
        info["tolerance_ml"] = self.tolerance_ml
        info["abs_error_ml"] = abs(info["poured_ml"] - self.target_ml)
        info["pour_over"] = self._pour_over
        return info
