"""What the pour envs observe: the "state" vector's fields and slices, the modes and their spaces.

The "state" observation is a flat float32 vector laid out by :data:`STATE_FIELDS` (then a
task's extra fields); the "rgb" observation pairs a camera image with the fields a real arm
measures (:data:`PROPRIO_FIELDS`); "state+rgb" pairs the image with the state. The values are
read from the simulation by :func:`state_vector`; the images come from :mod:`envs.obs_render`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
from gymnasium import spaces

from .tasks import TaskEntry, task_entry

if TYPE_CHECKING:
    from .containers import Containers
    from .joint_sensor import JointReadings
    from .liquid import Fractions
    from .vx300s import ArmHandles

__all__ = [
    "STATE_FIELDS", "PROPRIO_FIELDS", "OBS_LAYOUT", "STATE_DIM", "PROPRIO_LAYOUT", "PROPRIO_DIM", "OBS_MODES",
    "CAMERAS", "FIRST_IMAGE", "Field", "ObsLayout", "copy_obs", "layout", "obs_field", "observation_space",
    "state_vector",
]

#: One field of a flat vector: (name, size, meaning).
Field = tuple[str, int, str]

#: The "state" observation, in order: (name, size, meaning). Slices and sizes follow.
STATE_FIELDS: tuple[Field, ...] = (
    ("qpos", 6, "arm joint angles, rad (ARM_JOINTS order)"),
    ("qvel", 6, "arm joint velocities, rad/s"),
    ("gripper_gap", 1, "distance between the finger pads, m"),
    ("pinch_pos", 3, "pinch site (between the pads), world, m"),
    ("cup_pos", 3, "cup bottom centre, world, m"),
    ("cup_quat", 4, "cup orientation, w x y z"),
    ("glass_pos", 3, "glass bottom centre, world, m"),
    ("fractions", 3, "liquid in glass, in cup, spilled (each 0..1)"),
    ("target_offset", 6, "joint targets minus joint angles, rad"),
    ("gripper_cmd", 1, "last gripper command, -1 closed .. +1 open"),
    ("pinch_to_grasp", 3, "cup grasp point minus pinch position, m"),
    ("cup_mouth_to_glass", 3, "glass mouth minus cup mouth, m"),
)
#: The "proprio" vector of the "rgb" observation: the fields a real arm measures.
PROPRIO_FIELDS: tuple[str, ...] = ("qpos", "qvel", "gripper_gap", "target_offset", "gripper_cmd")


def layout(fields: tuple[Field, ...]) -> dict[str, slice]:
    """Index ranges of a flat vector made of ``fields`` (name, size, meaning), in order."""
    out, i = {}, 0
    for name, size, _ in fields:
        out[name] = slice(i, i + size)
        i += size
    return out


def _sizes(fields: tuple[Field, ...]) -> dict[str, int]:
    return {name: size for name, size, _ in fields}


def _sub_layout(fields: tuple[Field, ...], names: tuple[str, ...]) -> tuple[Field, ...]:
    by_name = {f[0]: f for f in fields}
    return tuple(by_name[n] for n in names)


#: Index ranges of the "state" observation (a flat float32 vector of length STATE_DIM).
OBS_LAYOUT: dict[str, slice] = layout(STATE_FIELDS)
STATE_DIM = sum(_sizes(STATE_FIELDS).values())
#: Index ranges of the "proprio" vector of the "rgb" observation (length PROPRIO_DIM).
PROPRIO_LAYOUT: dict[str, slice] = layout(_sub_layout(STATE_FIELDS, PROPRIO_FIELDS))
PROPRIO_DIM = sum(_sizes(_sub_layout(STATE_FIELDS, PROPRIO_FIELDS)).values())

OBS_MODES = ("state", "rgb", "state+rgb")
CAMERAS = ("overview", "wrist_cam")
FIRST_IMAGE = "first_image"  # the observation key (and the argument) of the reset's image


@dataclass(frozen=True)
class ObsLayout:
    """A task's state and proprio vectors: :data:`STATE_FIELDS` then its extra fields
    (:attr:`envs.tasks.TaskEntry.extra_fields`).

    Attributes:
        state_fields: the state vector's fields, in order.
        obs_layout / state_dim: the state vector's slices and length.
        proprio_layout / proprio_dim: the proprio vector's slices and length
            (:data:`PROPRIO_FIELDS` then the extra fields).
        proprio_index: where the proprio vector's elements sit in the state vector (proprio_dim,).
    """

    state_fields: tuple[Field, ...]
    obs_layout: dict[str, slice]
    state_dim: int
    proprio_layout: dict[str, slice]
    proprio_dim: int
    proprio_index: np.ndarray

    @classmethod
    def for_task(cls, task: TaskEntry | str) -> ObsLayout:
        """The layout of ``task`` (its :data:`envs.tasks.TASK_TABLE` entry, name or env id): its
        extra fields appended to the state (and proprio) vector."""
        extra_fields = (task if isinstance(task, TaskEntry) else task_entry(task)).extra_fields
        state_fields = STATE_FIELDS + tuple(extra_fields)
        obs_layout = layout(state_fields)
        proprio_fields = _sub_layout(state_fields, PROPRIO_FIELDS + tuple(f[0] for f in extra_fields))
        return cls(
            state_fields=state_fields,
            obs_layout=obs_layout,
            state_dim=sum(_sizes(state_fields).values()),
            proprio_layout=layout(proprio_fields),
            proprio_dim=sum(_sizes(proprio_fields).values()),
            proprio_index=np.concatenate(
                [np.arange(obs_layout[f[0]].start, obs_layout[f[0]].stop) for f in proprio_fields]
            ),
        )


def obs_field(obs: np.ndarray, key: str) -> np.ndarray:
    """One field of a "state" observation (D,) by name (:data:`OBS_LAYOUT`), as float64."""
    return np.asarray(obs[OBS_LAYOUT[key]], dtype=np.float64)


def observation_space(obs_mode: str, lay: ObsLayout, image_size: tuple[int, int], first_image: bool) -> spaces.Space:
    """The observation space of ``obs_mode`` (:data:`OBS_MODES`) for layout ``lay`` and images of
    ``image_size`` (H, W); ``first_image`` adds the reset's image (:data:`FIRST_IMAGE`)."""
    state_space = spaces.Box(-np.inf, np.inf, (lay.state_dim,), np.float32)
    image_space = spaces.Box(0, 255, (*image_size, 3), np.uint8)
    if obs_mode == "state":
        space = state_space
    elif obs_mode == "rgb":
        space = spaces.Dict(
            {"image": image_space, "proprio": spaces.Box(-np.inf, np.inf, (lay.proprio_dim,), np.float32)}
        )
    else:
        space = spaces.Dict({"image": image_space, "state": state_space})
    if first_image:
        space = spaces.Dict({**space.spaces, FIRST_IMAGE: image_space})
    return space


def state_vector(d: mujoco.MjData, arm: ArmHandles, bodies: Containers, *, target: np.ndarray, finger_cmd: float,
                 fractions: Fractions, extra: list[float], readings: JointReadings | None = None) -> np.ndarray:
    """The "state" observation of state ``d``: :data:`STATE_FIELDS` then a task's ``extra`` values,
    float32 (state_dim,). ``target`` (6,) rad and ``finger_cmd`` are the arm's last commands,
    ``fractions`` the liquid's count of this step; ``readings`` read the arm's joint angles and
    velocities (``qpos``, ``qvel`` and the angles in ``target_offset``; None: exact)."""
    q, qd = d.qpos[arm.arm_qpos], d.qvel[arm.arm_dofs]
    if readings is not None:
        q, qd = readings.read(q, qd)
    grasp, cup_mouth, glass_mouth, _ = bodies.points(d)
    pinch = d.site_xpos[arm.pinch_site]
    gap = arm.spec.pad_gap(d.qpos[arm.finger_qpos[0]])
    values = {
        "qpos": q,
        "qvel": qd,
        "gripper_gap": [gap],
        "pinch_pos": pinch,
        "cup_pos": d.xpos[bodies.cup_id],
        "cup_quat": d.xquat[bodies.cup_id],
        "glass_pos": d.xpos[bodies.glass_id],
        "fractions": [fractions.in_glass, fractions.in_container, fractions.spilled],
        "target_offset": target - q,
        "gripper_cmd": [finger_cmd],
        "pinch_to_grasp": grasp - pinch,
        "cup_mouth_to_glass": glass_mouth - cup_mouth,
    }
    out = np.concatenate([values[name] for name, _, _ in STATE_FIELDS] + [extra])
    return out.astype(np.float32)


def copy_obs(obs: Any) -> Any:
    """A copy of an observation (an array, or a dict of arrays)."""
    if isinstance(obs, dict):
        return {k: v.copy() for k, v in obs.items()}
    return obs.copy()
