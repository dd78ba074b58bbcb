"""The pour tasks' reward: the shaping terms and their weights (:class:`RewardConfig`).

The weights follow Gymnasium's ``reward_*_weight`` naming; every weight is a constructor
argument and the defaults are the registered tasks' reward. ``ViperXPour-v0`` pays
(:func:`pour_terms`)::

    r = 0.1 reach + 0.2 grasped + 0.3 lift + 0.3 over + 0.3 tilt
        + 1.0 f_glass + 10 (f_glass - f_glass_prev) - 10 (f_spill - f_spill_prev)
        - 0.5 cup_in_glass

and ``ViperXPourAmount-v0`` reuses the shaping terms, the pour and spill weights and the
cup-in-glass penalty with its own fill, upright and success terms (:class:`AmountRewardConfig`,
:meth:`envs.pour_amount_env.ViperXPourAmountEnv._reward`). The shaping terms
(:func:`shaping_terms`, each in [0, 1]) are described in :class:`envs.pour_env.ViperXPourEnv`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .liquid import Fractions

__all__ = [
    "RewardConfig", "AmountRewardConfig", "REWARD_SHAPINGS", "LIFT_HEIGHT", "TILT_TARGET", "OFF_TABLE_RISE",
    "IN_GLASS_PENALTY", "shaping_terms", "pour_terms",
]

LIFT_HEIGHT = 0.12  # cup lift that earns the full lift term, m
TILT_TARGET = 2.0  # cup tilt (rad from upright) that earns the full tilt term
IN_GLASS_PENALTY = 0.5  # reward per step taken away while the cup is in or touching the glass
#: Reward shapings (``reward_shaping=``): "linear", the v0 terms as first written; "lift_first"
#: pays half the grasp term while the cup is on the table and a concave lift term (the 2026-12
#: change for RL from scratch, which held the cup on the table under "linear"; docs/training.md).
REWARD_SHAPINGS = ("linear", "lift_first")
OFF_TABLE_RISE = 0.02  # "lift_first": the grasp term is paid in full from this clearance up, m


@dataclass(frozen=True)
class RewardConfig:
    """The pour reward's weights (per step) and shaping.

    Attributes:
        reward_shaping: "linear" or "lift_first" (:data:`REWARD_SHAPINGS`).
        reward_reach_weight / reward_grasp_weight / reward_lift_weight / reward_over_weight /
            reward_tilt_weight: the shaping terms' weights.
        reward_in_glass_weight: per step, times the fraction of the liquid in the glass.
        reward_pour_weight: times the change of that fraction (of the fill, for the amount task).
        reward_spill_weight: taken away times the change of the spilled fraction.
        reward_cup_in_glass_weight: taken away per step while the cup is in or touching the glass.
    """

    reward_shaping: str = "linear"
    reward_reach_weight: float = 0.1
    reward_grasp_weight: float = 0.2
    reward_lift_weight: float = 0.3
    reward_over_weight: float = 0.3
    reward_tilt_weight: float = 0.3
    reward_in_glass_weight: float = 1.0
    reward_pour_weight: float = 10.0
    reward_spill_weight: float = 10.0
    reward_cup_in_glass_weight: float = IN_GLASS_PENALTY

    def __post_init__(self) -> None:
        if self.reward_shaping not in REWARD_SHAPINGS:
            raise ValueError(f"unknown reward_shaping {self.reward_shaping!r}; valid values: "
                             f"{', '.join(map(repr, REWARD_SHAPINGS))}")


@dataclass(frozen=True)
class AmountRewardConfig(RewardConfig):
    """The amount task's reward: :class:`RewardConfig` plus its own terms' weights.

    Attributes:
        reward_upright_weight: turning the cup back once enough is poured.
        reward_fill_weight: per step, times the fill (1 at the target).
        reward_success_weight: per step of success.
    """

    reward_upright_weight: float = 0.3
    reward_fill_weight: float = 1.0
    reward_success_weight: float = 1.0


def shaping_terms(
    shaping: str, *, reach_dist: float, grasped: bool, rise: float, clearance: float, dxy: float,
    tilt_angle: float, glass_inner_radius: float,
) -> dict[str, float]:
    """The reach / grasp / lift / over / tilt terms (unweighted, each in [0, 1]) of ``shaping``.

    Args:
        reach_dist: the pinch's distance to the cup's grasp point, m.
        grasped: both pads touch the cup.
        rise: the cup's centre of mass above its rest height, m ("linear").
        clearance: the cup's lowest point above where its bottom rests, m ("lift_first").
        dxy: the horizontal distance from the cup mouth to the glass mouth, m.
        tilt_angle: the cup's tilt from upright, rad.
        glass_inner_radius: the glass mouth's radius, m (tilting pays only over it).
    """
    reach = 1.0 - np.tanh(10.0 * reach_dist)
    g = float(grasped)
    if shaping == "lift_first":
        # Holding the cup on the table pays half the grasp term, and the lift term's square
        # root pays the first centimetre most (0.29 of it at 1 cm against 0.08 linearly),
        # so a grasp that stays on the table is no longer the best risk-free return. Both
        # follow the cup's clearance off the table, not its centre of mass: PPO learned to
        # tip the cup 32 deg onto its edge, which raises the centre of mass 8 mm.
        grasped_term = g * (0.5 + 0.5 * float(np.clip(clearance / OFF_TABLE_RISE, 0, 1)))
        lift = g * float(np.sqrt(np.clip(clearance / LIFT_HEIGHT, 0, 1)))
    else:
        grasped_term, lift = g, g * float(np.clip(rise / LIFT_HEIGHT, 0, 1))
    over = lift * (1.0 - np.tanh(10.0 * dxy))
    tilt = g * float(dxy < glass_inner_radius) * min(tilt_angle / TILT_TARGET, 1.0)
    return {"reach": float(reach), "grasped": grasped_term, "lift": lift, "over": float(over), "tilt": tilt}


def pour_terms(cfg: RewardConfig, sh: dict[str, float], fr: Fractions, prev: Fractions,
               cup_in_glass: bool) -> dict[str, float]:
    """``ViperXPour-v0``'s weighted terms for shaping terms ``sh``, this step's fractions ``fr``
    and the last step's ``prev``; the reward is their sum, in this order."""
    return {
        "reach": cfg.reward_reach_weight * sh["reach"],
        "grasped": cfg.reward_grasp_weight * sh["grasped"],
        "lift": cfg.reward_lift_weight * sh["lift"],
        "over": cfg.reward_over_weight * sh["over"],
        "tilt": cfg.reward_tilt_weight * sh["tilt"],
        "in_glass": cfg.reward_in_glass_weight * fr.in_glass,
        "pour": cfg.reward_pour_weight * (fr.in_glass - prev.in_glass),
        "spill": -cfg.reward_spill_weight * (fr.spilled - prev.spilled),
        "cup_in_glass": -cfg.reward_cup_in_glass_weight * float(cup_in_glass),
    }
