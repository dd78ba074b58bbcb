"""The pour envs' constructor arguments, checked before any work (each message names the argument)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from . import scene as sc
from .controllers import CONTROLLER_NAMES
from .joint_sensor import JOINT_SENSORS
from .observation import CAMERAS, OBS_MODES
from .reward import REWARD_SHAPINGS
from .robot_draw import ROBOT_RANDOMIZATIONS, robot_file_model

__all__ = ["RENDER_CAMERAS", "RENDER_MODES", "add_robot_arguments", "check_arguments", "check_flag", "check_choice",
           "check_reset_options", "check_arm_file", "check_robot_flags", "robot_kwargs", "ROBOT_FLAGS"]

RENDER_CAMERAS = ("overview", "wrist_cam", "closeup")
RENDER_MODES = ("rgb_array", "depth_array")


def check_flag(name: str, value: Any) -> None:
    """A boolean argument must be a bool (or a NumPy bool): the string "no" or "False" is truthy."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r} ({type(value).__name__})")


def check_choice(name: str, value: Any, valid: tuple[str, ...]) -> None:
    if value not in valid:
        raise ValueError(f"unknown {name} {value!r}; valid values: {', '.join(map(repr, valid))}")


def check_arguments(
    env_id: str, valid: tuple[str, ...], unknown: dict[str, Any], *, obs_mode: str, controller: str,
    render_mode: str | None, n_particles: int, liquid_ml: float, image_size: Any, camera: str,
    render_width: int, render_height: int, render_camera: str, reset_noise: float, start_grasped_prob: float,
    ctc_friction_ff: bool, visual_randomization: bool, liquid_observer: bool, first_image: bool,
    reward_shaping: str, robot: Any = None, belief: Any = None, robot_randomization: str = "none",
    joint_sensor: str = "exact",
) -> tuple[int, int]:
    """Check ``ViperXPour-v0``'s arguments (``unknown``: any others, refused naming ``valid``);
    returns ``image_size`` as (H, W)."""
    if unknown:
        raise ValueError(f"unknown argument(s) {sorted(unknown)} for {env_id}; valid ones: {', '.join(valid)}")
    for name, v in (("ctc_friction_ff", ctc_friction_ff), ("visual_randomization", visual_randomization),
                    ("liquid_observer", liquid_observer), ("first_image", first_image)):
        check_flag(name, v)
    check_choice("obs_mode", obs_mode, OBS_MODES)
    check_choice("controller", controller, CONTROLLER_NAMES)
    check_choice("camera", camera, CAMERAS)
    check_choice("render_camera", render_camera, RENDER_CAMERAS)
    check_choice("reward_shaping", reward_shaping, REWARD_SHAPINGS)
    check_choice("robot_randomization", robot_randomization, ROBOT_RANDOMIZATIONS)
    check_choice("joint_sensor", joint_sensor, JOINT_SENSORS)
    check_arm_file("robot", robot)
    check_arm_file("belief", belief)
    if render_mode is not None:
        check_choice("render_mode", render_mode, RENDER_MODES)
    if isinstance(image_size, (int, np.integer)):
        image_size = (int(image_size), int(image_size))
    if (
        not isinstance(image_size, (tuple, list))
        or len(image_size) != 2
        or not all(isinstance(v, (int, np.integer)) and 8 <= v <= 1024 for v in image_size)
    ):
        raise ValueError(f"image_size must be an int or (H, W) in 8..1024, got {image_size!r}")
    if first_image and obs_mode == "state":
        raise ValueError("first_image=True needs an image obs_mode ('rgb' or 'state+rgb'), got obs_mode='state'")
    sc.check_liquid(n_particles, liquid_ml)
    if not 0.0 <= float(start_grasped_prob) <= 1.0:
        raise ValueError(f"start_grasped_prob must be in [0, 1], got {start_grasped_prob!r}")
    if not 0.0 <= float(reset_noise) <= 0.2:
        raise ValueError(f"reset_noise must be in [0, 0.2] rad, got {reset_noise!r}")
    for name, v in (("render_width", render_width), ("render_height", render_height)):
        if not isinstance(v, (int, np.integer)) or not 16 <= v <= 4096:
            raise ValueError(f"{name} must be an integer in 16..4096, got {v!r}")
    return (int(image_size[0]), int(image_size[1]))


def check_arm_file(name: str, value: Any) -> None:
    """``robot=`` / ``belief=``: None or the path (str or os.PathLike) of an MJCF that loads and has
    the shipped arm's joints and moving bodies (:func:`envs.robot_draw.robot_file_model`)."""
    if value is None:
        return
    if not isinstance(value, (str, os.PathLike)):
        raise ValueError(f"{name} must be None or the path of an arm MJCF, got {value!r} ({type(value).__name__})")
    robot_file_model(name, value)


def check_reset_options(env_id: str, options: Any, accepted: tuple[str, ...]) -> dict[str, Any]:
    """``reset``'s options, checked before any work: a mapping of ``accepted`` keys (None or {} for
    none; any other key is refused). Returns a copy."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"{env_id}.reset: options must be a dict or None, got {options!r}")
    unknown = [k for k in options if k not in accepted]
    if unknown:
        shown = ", ".join(map(repr, accepted)) or "none"
        raise ValueError(f"{env_id}.reset: unknown option(s) {', '.join(map(repr, unknown))}; "
                         f"accepted: {shown}")
    return dict(options)


def add_robot_arguments(parser: Any) -> None:
    """``--robot``, ``--belief``, ``--robot-randomization`` and ``--joint-sensor`` on an argparse
    ``parser``: the same flags on every command that makes pour envs (read back with
    :func:`robot_kwargs`)."""
    parser.add_argument("--robot", type=Path, default=None,
                        help="the simulated arm: an MJCF with the shipped arm's joint and body names (e.g. what "
                             "'python -m dynamics identify --write-model' writes); default the shipped arm")
    parser.add_argument("--belief", type=Path, default=None,
                        help="the arm the controller, liquid observer and expert believe (an MJCF as --robot); "
                             "default the shipped arm")
    parser.add_argument("--robot-randomization", default="none", choices=list(ROBOT_RANDOMIZATIONS),
                        help="a simulated arm drawn at every reset (envs.robot_draw): dynamics = masses, inertias, "
                             "COMs, damping, friction; full = also servo gains, a tool payload and an action latency")
    parser.add_argument("--joint-sensor", default="exact", choices=list(JOINT_SENSORS),
                        help="the joint readings (envs.joint_sensor): exact = the simulator's; dynamixel = observed "
                             "angles on 4096 ticks a turn and velocities in 0.229 rpm, and the liquid observer "
                             "reads noisy torques")


#: The env argument of each flag of :func:`add_robot_arguments`, and its default (a flag left at it is not passed).
ROBOT_FLAGS = {"--robot": ("robot", None), "--belief": ("belief", None),
               "--robot-randomization": ("robot_randomization", "none"), "--joint-sensor": ("joint_sensor", "exact")}


def robot_kwargs(args: Any) -> dict[str, Any]:
    """The env arguments of :func:`add_robot_arguments`' flags in parsed ``args`` (or any object
    with those attributes; only those given, so a run without them makes the env it always made)."""
    out: dict[str, Any] = {}
    for name, default in ROBOT_FLAGS.values():
        value = getattr(args, name)
        if value != default:
            # An arm file as an absolute path: a saved policy's metadata still finds it from elsewhere.
            out[name] = str(Path(value).absolute()) if isinstance(value, os.PathLike) else value
    return out


def check_robot_flags(args: Any) -> None:
    """Refuse bad values of :func:`add_robot_arguments`' flags in ``args`` (parsed, or any object with
    those attributes) before any work: ``ValueError`` naming the flag and the value (an arm file that
    is missing, does not load or is not this arm; a choice not offered)."""
    for flag, (name, _) in ROBOT_FLAGS.items():
        value = getattr(args, name)
        if name in ("robot", "belief"):
            check_arm_file(flag, value)
        else:
            check_choice(flag, value, ROBOT_RANDOMIZATIONS if name == "robot_randomization" else JOINT_SENSORS)
