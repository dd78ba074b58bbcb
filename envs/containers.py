"""The cup, the glass and the liquid in a pour env's model: their ids and what the task asks of them.

:class:`Containers` is built once from the model (:meth:`Containers.from_model`) and answers
the task's questions about a state (an ``MjData`` of that model): where the liquid is, whether
the pads grasp the cup, whether the cup is in the glass, how far it is lifted and tilted. It
reads the state and changes nothing; the episode's reference heights (where the cup rested at
reset) are the env's and are passed in.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from . import scene as sc
from .liquid import Fractions, fractions_of, inside_container, liquid_masks
from .obs_render import hidden_liquid_geoms

__all__ = ["Containers", "cup_probe_points"]


def cup_probe_points() -> np.ndarray:
    """Points of the cup (its frame, m) that must stay out of the glass, (18, 3): the bottom and
    mouth centres and eight points on each of their outer rims."""
    ang = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    ring = np.stack([sc.CUP_RADIUS * np.cos(ang), sc.CUP_RADIUS * np.sin(ang)], axis=1)
    return np.vstack(
        [[0, 0, 0], [0, 0, sc.CUP_HEIGHT]]
        + [np.column_stack([ring, np.full(8, z)]) for z in (0.0, sc.CUP_HEIGHT)]
    )


@dataclass(frozen=True, eq=False)
class Containers:
    """The cup, glass and liquid particles of one model, and the task's queries on its states.

    Attributes:
        cup_id / glass_id: the cup's and glass's body ids.
        cup_qpos / glass_qpos: where their free joints start in ``qpos`` (7 each: position, w x y z).
        particle_ids / particle_geoms: the liquid particles' body and geom ids (n_particles,).
        particle_qpos / particle_dofs: where their slide joints start in ``qpos`` / ``qvel``
            (x, y, z follow), (n_particles,).
        particle_radius: the particles' radius, m.
        cup_geoms: the cup's geom ids.
        is_cup_geom / is_glass_geom: per geom of the model, whether it belongs to the cup / glass (ngeom,).
        pad_geoms: the finger pads' geom ids (2,), what a grasp must touch the cup with.
        cup_probe: :func:`cup_probe_points`, the cup's points that must stay out of the glass.
    """

    cup_id: int
    glass_id: int
    cup_qpos: int
    glass_qpos: int
    particle_ids: np.ndarray
    particle_geoms: np.ndarray
    particle_qpos: np.ndarray
    particle_dofs: np.ndarray
    particle_radius: float
    cup_geoms: np.ndarray
    is_cup_geom: np.ndarray
    is_glass_geom: np.ndarray
    pad_geoms: tuple[int, int]
    cup_probe: np.ndarray

    @classmethod
    def from_model(cls, model: mujoco.MjModel, *, n_particles: int, particle_radius: float,
                   pad_geoms: tuple[int, int]) -> Containers:
        """The handles of the scene's "cup", "glass" and ``liquid_{i}`` bodies in ``model``."""
        m = model
        cup_id, glass_id = m.body("cup").id, m.body("glass").id
        return cls(
            cup_id=cup_id,
            glass_id=glass_id,
            cup_qpos=m.joint("cup_free").qposadr[0],
            glass_qpos=m.joint("glass_free").qposadr[0],
            particle_ids=np.array([m.body(f"liquid_{i}").id for i in range(n_particles)]),
            particle_geoms=np.array([m.geom(f"liquid_{i}").id for i in range(n_particles)]),
            particle_qpos=np.array([m.joint(f"liquid_{i}_x").qposadr[0] for i in range(n_particles)]),
            particle_dofs=np.array([m.joint(f"liquid_{i}_x").dofadr[0] for i in range(n_particles)]),
            particle_radius=particle_radius,
            cup_geoms=np.flatnonzero(m.geom_bodyid == cup_id),
            is_cup_geom=m.geom_bodyid == cup_id,
            is_glass_geom=m.geom_bodyid == glass_id,
            pad_geoms=pad_geoms,
            cup_probe=cup_probe_points(),
        )

    def fractions(self, d: mujoco.MjData) -> tuple[Fractions, np.ndarray]:
        """The liquid's fractions in state ``d``, and which particles are outside both containers
        (n_particles,) bool."""
        masks = liquid_masks(
            d.xpos[self.particle_ids],
            d.xpos[self.cup_id], d.xmat[self.cup_id].reshape(3, 3),
            d.xpos[self.glass_id], d.xmat[self.glass_id].reshape(3, 3),
            sc.CUP_INNER_RADIUS, sc.CUP_HEIGHT + self.particle_radius,
            sc.GLASS_INNER_RADIUS, sc.GLASS_HEIGHT,
        )
        return fractions_of(masks), masks[2]

    def is_grasped(self, d: mujoco.MjData) -> bool:
        """Both finger pads touch the cup."""
        g = d.contact.geom[: d.ncon]
        if len(g) == 0:
            return False
        a, b = self.is_cup_geom[g[:, 0]], self.is_cup_geom[g[:, 1]]
        other = np.where(a, g[:, 1], g[:, 0])[a | b]
        return bool(self.pad_geoms[0] in other and self.pad_geoms[1] in other)

    def cup_in_glass(self, d: mujoco.MjData) -> bool:
        """The cup touches the glass, or part of its bottom or mouth is inside the glass."""
        g = d.contact.geom[: d.ncon]
        if len(g) and np.any(
            (self.is_cup_geom[g[:, 0]] & self.is_glass_geom[g[:, 1]])
            | (self.is_glass_geom[g[:, 0]] & self.is_cup_geom[g[:, 1]])
        ):
            return True
        probe = d.xpos[self.cup_id] + self.cup_probe @ d.xmat[self.cup_id].reshape(3, 3).T
        inside = inside_container(
            probe, d.xpos[self.glass_id], d.xmat[self.glass_id].reshape(3, 3),
            sc.GLASS_RADIUS, sc.GLASS_HEIGHT,
        )
        return bool(inside.any())

    def rest_heights(self, d: mujoco.MjData, *, held: bool, lift: float) -> tuple[float, float]:
        """The episode's reference heights, m, at reset: the cup's centre of mass at rest (for a cup
        ``held`` ``lift`` up, that far below it) and where its bottom rests (measured on the table,
        or for a held cup the table top its spot was drawn on, z = 0)."""
        com_z = float(d.xipos[self.cup_id][2])
        if held:
            return com_z - lift, 0.0
        return com_z - 0.0, float(d.xpos[self.cup_id][2])

    def cup_rise(self, d: mujoco.MjData, rest_z: float) -> float:
        """How far the cup's centre of mass is above ``rest_z`` (its rest height), m."""
        return float(d.xipos[self.cup_id][2] - rest_z)

    def cup_clearance(self, d: mujoco.MjData, floor_z: float) -> float:
        """How far the cup's lowest point (on its bottom rim) is above ``floor_z`` (where its bottom
        rests), m; 0 for a cup tipped onto its edge, which raises its centre of mass."""
        n_z = float(d.xmat[self.cup_id][8])  # the cup axis' vertical component
        low = float(d.xpos[self.cup_id][2]) - sc.CUP_RADIUS * float(np.sqrt(max(0.0, 1.0 - n_z * n_z)))
        return low - floor_z

    def cup_tilt(self, d: mujoco.MjData) -> float:
        """The cup axis' angle from vertical, rad."""
        return float(np.arccos(np.clip(d.xmat[self.cup_id][8], -1.0, 1.0)))

    def glass_tilt(self, d: mujoco.MjData) -> float:
        """The glass axis' angle from vertical, rad."""
        return float(np.arccos(np.clip(d.xmat[self.glass_id][8], -1.0, 1.0)))

    def hidden_liquid(self, d: mujoco.MjData, cam_pos: np.ndarray) -> np.ndarray:
        """Geom ids of the particles that a camera at ``cam_pos`` (3,) m cannot see (inside the cup;
        :func:`envs.obs_render.hidden_liquid_geoms`)."""
        return hidden_liquid_geoms(
            cam_pos, d.xpos[self.cup_id], d.xmat[self.cup_id].reshape(3, 3),
            d.xpos[self.particle_ids], self.particle_geoms,
            radius=self.particle_radius, cup_height=sc.CUP_HEIGHT, cup_inner_radius=sc.CUP_INNER_RADIUS,
        )

    def points(self, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The cup's grasp point, the cup's mouth centre and the glass's mouth centre (3,) each,
        world m, and the cup's rotation matrix (3, 3)."""
        cup_mat = d.xmat[self.cup_id].reshape(3, 3)
        cup_pos = d.xpos[self.cup_id]
        grasp = cup_pos + cup_mat[:, 2] * sc.GRASP_HEIGHT
        cup_mouth = cup_pos + cup_mat[:, 2] * sc.CUP_HEIGHT
        glass_mat = d.xmat[self.glass_id].reshape(3, 3)
        glass_mouth = d.xpos[self.glass_id] + glass_mat[:, 2] * sc.GLASS_HEIGHT
        return grasp, cup_mouth, glass_mouth, cup_mat
