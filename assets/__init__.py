"""The ViperX 300 S MJCF model files, shipped as package data.

Use :func:`model_path` to get a file's absolute path, so that nothing depends on the
current working directory::

    import mujoco
    from assets import model_path
    model = mujoco.MjModel.from_xml_path(str(model_path("scene")))
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["VARIANTS", "ARM_JOINTS", "model_path", "load_model"]

#: The six arm joints of the vx300s MJCF, base to tip (the hinge joints of ``vx300s_arm.xml``;
#: the two finger slides follow them). Code that holds a model reads the names from it.
ARM_JOINTS: tuple[str, ...] = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")

#: Model variant name -> file in ``assets/vx300s/``.
VARIANTS: dict[str, str] = {
    "arm": "vx300s.xml",  # the arm with position servos
    "arm_torque": "vx300s_torque.xml",  # the arm with joint-torque motors
    "scene": "scene.xml",  # servo arm on a table, cameras, lights
    "scene_torque": "scene_torque.xml",  # torque arm on a table
}


def model_path(variant: str = "arm") -> Path:
    """Absolute path of one of the shipped MJCF files.

    Args:
        variant: one of :data:`VARIANTS` (``"arm"``, ``"arm_torque"``, ``"scene"``,
            ``"scene_torque"``).

    Raises:
        ValueError: the variant is unknown (the message lists the valid ones).
        FileNotFoundError: the installed package is missing the file.
    """
    if variant not in VARIANTS:
        raise ValueError(
            f"unknown model variant {variant!r}; valid variants: {', '.join(VARIANTS)}"
        )
    path = Path(str(resources.files(__package__) / "vx300s" / VARIANTS[variant]))
    if not path.is_file():
        raise FileNotFoundError(
            f"model file for variant {variant!r} is missing: {path} "
            "(is the package installed with its data files?)"
        )
    return path


def load_model(variant: str = "arm"):
    """Compile a shipped variant into a ``mujoco.MjModel``."""
    import mujoco

    return mujoco.MjModel.from_xml_path(str(model_path(variant)))
