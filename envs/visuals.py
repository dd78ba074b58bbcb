"""Visual randomisation of the pour scene: what differs between the simulator and a real camera.

:class:`VisualRandomizer` keeps the model's nominal look (the MJCF's) and, drawn from a
given generator, varies it within plausible ranges (:class:`VisualRanges`): each light's
direction and intensity, the table's, the cup's and the glass's colours (and the glass's
opacity), and every camera's pose by up to a few millimetres and a fraction of a degree.
The cameras' *nominal* poses stay the calibration that perception uses
(``ViperXPourEnv.nominal_cameras``): the difference is a calibration error. Physics is not
touched.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = ["VisualRanges", "VisualRandomizer"]


@dataclass(frozen=True)
class VisualRanges:
    """How far the look varies (uniform draws).

    Attributes:
        light_angle_deg: each light's direction turns by up to this, deg.
        light_scale: each light's diffuse intensity is scaled by a factor in this range.
        table_scale: each colour channel of the table is scaled by a factor in this range.
        cup_rgb: each colour channel of the cup, in this range (opaque).
        glass_grey: the glass's grey level, in this range; its tint is that grey times
            (1 - t, 1 - t / 3, 1) with t drawn in ``glass_cool``: clear to bluish-green
            glass (a warm-coloured glass on the brown table is not a glass this scene has).
        glass_alpha: the glass's opacity, in this range.
        cam_pos_m: each camera's position moves by up to this (in a ball), m.
        cam_rot_deg: each camera turns by up to this about a random axis, deg.
    """

    light_angle_deg: float = 20.0
    light_scale: tuple[float, float] = (0.6, 1.4)
    table_scale: tuple[float, float] = (0.7, 1.3)
    cup_rgb: tuple[float, float] = (0.45, 0.95)
    glass_grey: tuple[float, float] = (0.55, 0.95)
    glass_cool: tuple[float, float] = (0.0, 0.35)
    glass_alpha: tuple[float, float] = (0.3, 0.6)
    cam_pos_m: float = 0.005
    cam_rot_deg: float = 0.5


def _turn(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    """A random rotation (3, 3) by an angle uniform in [0, max_angle] rad about a random axis."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, axis, rng.uniform(0.0, max_angle))
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


class VisualRandomizer:
    """Vary a pour model's look; :meth:`restore` brings back the nominal one.

    Args:
        model: the task model (edited in place by :meth:`apply`).
        cup_body, glass_body: body ids of the cup and the glass.
        table_material: name of the table's material.
        ranges: how far the look varies.
    """

    def __init__(self, model: mujoco.MjModel, cup_body: int, glass_body: int, *,
                 table_material: str = "table", ranges: VisualRanges = VisualRanges()) -> None:
        self.model = model
        self.ranges = ranges
        self._cup_geoms = np.flatnonzero(model.geom_bodyid == cup_body)
        self._glass_geoms = np.flatnonzero(model.geom_bodyid == glass_body)
        self._table_mat = model.material(table_material).id
        self._nominal = {
            "light_dir": model.light_dir.copy(),
            "light_diffuse": model.light_diffuse.copy(),
            "mat_rgba": model.mat_rgba.copy(),
            "geom_rgba": model.geom_rgba.copy(),
            "cam_pos": model.cam_pos.copy(),
            "cam_quat": model.cam_quat.copy(),
        }

    @property
    def nominal_cameras(self) -> tuple[np.ndarray, np.ndarray]:
        """The MJCF's camera poses in their bodies: positions (ncam, 3), quaternions (ncam, 4)."""
        return self._nominal["cam_pos"].copy(), self._nominal["cam_quat"].copy()

    def restore(self) -> None:
        m = self.model
        for name, value in self._nominal.items():
            getattr(m, name)[:] = value

    def apply(self, rng: np.random.Generator) -> None:
        """Restore the nominal look, then vary it with draws from ``rng`` (takes effect at
        the next ``mj_forward``)."""
        self.restore()
        m, r = self.model, self.ranges
        for i in range(m.nlight):
            d = _turn(rng, np.radians(r.light_angle_deg)) @ m.light_dir[i]
            m.light_dir[i] = d / np.linalg.norm(d)
            m.light_diffuse[i] *= rng.uniform(*r.light_scale)
        m.mat_rgba[self._table_mat, :3] = np.clip(
            m.mat_rgba[self._table_mat, :3] * rng.uniform(*r.table_scale, size=3), 0.0, 1.0
        )
        m.geom_rgba[self._cup_geoms, :3] = rng.uniform(*r.cup_rgb, size=3)
        t = rng.uniform(*r.glass_cool)
        tint = rng.uniform(*r.glass_grey) * np.array([1.0 - t, 1.0 - t / 3.0, 1.0])
        m.geom_rgba[self._glass_geoms] = [*tint, rng.uniform(*r.glass_alpha)]
        for i in range(m.ncam):
            v = rng.normal(size=3)
            m.cam_pos[i] += v / np.linalg.norm(v) * r.cam_pos_m * rng.uniform() ** (1.0 / 3.0)
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, _turn(rng, np.radians(r.cam_rot_deg)).ravel())
            out = np.zeros(4)
            mujoco.mju_mulQuat(out, m.cam_quat[i], quat)  # turned in the camera's own frame
            m.cam_quat[i] = out
