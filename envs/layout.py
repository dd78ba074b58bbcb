"""Where a pour env's reset puts things: the drawn cup and glass spots, a grasped start, the placement.

The draws come from the episode's generator in a fixed order (the env's reset calls
:func:`sample_layout` first), so a seed's layout is the same whatever else the reset draws
after it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from . import scene as sc
from .containers import Containers
from .kinematics import ArmIK, quat_from_yaw_tilt
from .vx300s import PAD_INSET, ArmHandles

__all__ = ["sample_layout", "grasped_start", "place", "GRASPED_LIFT"]

GRASPED_LIFT = 0.1  # a grasped start holds the cup this far above its drawn spot, m


def sample_layout(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The cup's and the glass's spots on the table (x, y) m each: cup at 0.39..0.52 m from the
    arm's base axis, glass at 0.30..0.50 m, both within +-0.75 rad of forward, at least 0.17 m
    apart, and the glass off the gripper's approach path to the cup (rejection sampling)."""
    for _ in range(1000):
        rc, ac = rng.uniform(0.39, 0.52), rng.uniform(-0.75, 0.75)
        rg, ag = rng.uniform(0.30, 0.50), rng.uniform(-0.75, 0.75)
        cup = rc * np.array([np.cos(ac), np.sin(ac)])
        glass = rg * np.array([np.cos(ag), np.sin(ag)])
        if np.linalg.norm(cup - glass) < 0.17:
            continue
        # The gripper comes in along the base->cup ray from 0.14 m short of the cup
        # (the expert starts 0.07 m short; the margin covers the wrist behind it).
        u = cup / np.linalg.norm(cup)
        start = cup - 0.14 * u
        s = np.clip((glass - start) @ u, 0.0, 0.14)
        if np.linalg.norm(glass - (start + s * u)) < sc.GLASS_RADIUS + 0.07:
            continue
        return cup, glass
    raise RuntimeError("could not place the cup and glass (layout constraints too tight)")


def grasped_start(ik: ArmIK, cup_pos: np.ndarray, q_seed: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Arm joints (6,) rad, cup position (3,) m and finger opening (m) for a cup held in a level
    side grasp :data:`GRASPED_LIFT` above ``cup_pos``; ``q_seed`` starts the IK."""
    yaw = float(np.arctan2(cup_pos[1], cup_pos[0]))
    grasp = cup_pos + np.array([0.0, 0.0, sc.GRASP_HEIGHT + GRASPED_LIFT])
    q, _ = ik.solve(grasp, quat_from_yaw_tilt(yaw), q_seed)
    pinch, _ = ik.fk(q)
    new_cup = pinch - np.array([0.0, 0.0, sc.GRASP_HEIGHT])
    finger = sc.CUP_RADIUS + PAD_INSET - 0.0005  # pads just pressing on the wall
    return q, new_cup, finger


def place(d: mujoco.MjData, arm: ArmHandles, bodies: Containers, *, q: np.ndarray, finger: float,
          cup_pos: np.ndarray, cup_yaw: float, glass_xy: np.ndarray, settled: np.ndarray) -> None:
    """Write the start into ``d.qpos``: the arm's joints ``q`` (6,) rad and fingers at ``finger`` m,
    the cup upright at ``cup_pos`` (3,) m turned by ``cup_yaw`` rad, the glass upright at
    ``glass_xy``, and the settled liquid ``settled`` ((n, 3) m, cup frame) turned with the cup."""
    d.qpos[arm.arm_qpos] = q
    d.qpos[arm.finger_qpos] = [finger, -finger]
    cup_quat = np.array([np.cos(cup_yaw / 2), 0, 0, np.sin(cup_yaw / 2)])
    d.qpos[bodies.cup_qpos : bodies.cup_qpos + 7] = [*cup_pos, *cup_quat]
    d.qpos[bodies.glass_qpos : bodies.glass_qpos + 7] = [glass_xy[0], glass_xy[1], 0.0, 1, 0, 0, 0]
    c, s_ = np.cos(cup_yaw), np.sin(cup_yaw)
    rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    pts = settled @ rz.T + cup_pos
    for adr, p in zip(bodies.particle_qpos, pts):
        d.qpos[adr : adr + 3] = p
