"""The 3D scene of an ``MjModel`` as rerun entities: shapes once, body poses per step.

Layout under a scene root ``<root>`` (see ``docs/recording.md``)::

    <root>                      ViewCoordinates RIGHT_HAND_Z_UP (world frame, metres)
    <root>/<body>               Transform3D: the body's world pose (per step for moving
                                bodies, once for bodies welded to the world)
    <root>/<body>/<geom>        Transform3D: the geom's pose in its body (once), plus the
                                shape: Boxes3D / Capsules3D / Cylinders3D / Ellipsoids3D
                                (spheres and ellipsoids) / Mesh3D (planes become thin boxes)
    <root>/<particles>          Points3D: one point per particle (geoms whose name starts
                                with ``particle_prefix``; the entity is ``particle_entity``),
                                positions per step

Only geoms that MuJoCo's own viewer shows by default are logged (groups 0-2, alpha > 0).
Rerun quaternions are (x, y, z, w); MuJoCo's are (w, x, y, z).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import rerun as rr

__all__ = ["SceneLogger", "ScenePoses"]

_GEOM = mujoco.mjtGeom
_VISIBLE_GROUPS = (0, 1, 2)  # MuJoCo's default geom-group visibility
_PLANE_HALF_THICKNESS = 0.001  # m, so a plane shows as a thin slab below its surface
_INFINITE_PLANE_HALF_SIZE = 5.0  # m, drawn extent of planes with size 0 (infinite)


def _entity_name(name: str, fallback: str) -> str:
    return rr.escape_entity_path_part(name) if name else fallback


def _wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return q[..., [1, 2, 3, 0]]


def _rgba_u8(model: mujoco.MjModel, geom: int) -> np.ndarray:
    rgba = model.geom_rgba[geom]
    mat = model.geom_matid[geom]
    # A geom with a material and MuJoCo's default grey takes the material's colour.
    if mat >= 0 and np.allclose(rgba, (0.5, 0.5, 0.5, 1.0)):
        rgba = model.mat_rgba[mat]
    return np.clip(np.round(np.asarray(rgba) * 255.0), 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class ScenePoses:
    """One step's configuration, copied out of an ``MjData``.

    Poses are recomputed from it with ``mj_kinematics`` when the buffer is sent, so the
    3D scene matches the logged joint positions exactly (after ``mj_step`` the data's own
    ``xpos`` still describe the state before the last integration) and the caller's
    ``MjData`` is never touched.

    Attributes:
        qpos: (nq,) generalised positions.
        mocap_pos: (nmocap, 3) mocap body positions, m.
        mocap_quat: (nmocap, 4) mocap body orientations (w, x, y, z).
    """

    qpos: np.ndarray
    mocap_pos: np.ndarray
    mocap_quat: np.ndarray


class SceneLogger:
    """Logs the geometry of an ``MjModel`` and the poses of its bodies to rerun.

    Args:
        model: the compiled model.
        root: entity path of the scene (e.g. ``"episode_000/scene"``).
        particle_prefix: geoms whose names start with this are logged as the one
            ``<root>/<particle_entity>`` point cloud instead of as shapes (``""``: none).
        particle_entity: the point cloud's entity name under ``root``.
        tint: optional RGBA (0..1) that replaces every shape's colour (used to draw a
            second, "ghost" robot, e.g. the EOM prediction next to MuJoCo's).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        root: str,
        *,
        particle_prefix: str = "",
        particle_entity: str = "particles",
        tint: tuple[float, float, float, float] | None = None,
    ) -> None:
        self.model = model
        self.root = root.rstrip("/")
        self.tint = None if tint is None else np.clip(np.round(np.asarray(tint) * 255), 0, 255).astype(np.uint8)
        names = [model.geom(g).name for g in range(model.ngeom)]
        self.particle_path = f"{self.root}/{rr.escape_entity_path_part(particle_entity)}"
        is_particle = np.array(
            [bool(particle_prefix) and n.startswith(particle_prefix) for n in names], dtype=bool
        )
        visible = np.isin(model.geom_group, _VISIBLE_GROUPS) & (model.geom_rgba[:, 3] > 0)
        self.particle_geoms = np.flatnonzero(is_particle)
        self.skipped_geoms: list[str] = []
        shape_geoms = [g for g in np.flatnonzero(visible & ~is_particle)]
        self._geoms_by_body: dict[int, list[int]] = {}
        for g in shape_geoms:
            if int(model.geom_type[g]) in (int(_GEOM.mjGEOM_HFIELD), int(_GEOM.mjGEOM_SDF)):
                self.skipped_geoms.append(names[g] or f"geom_{g}")
                continue
            self._geoms_by_body.setdefault(int(model.geom_bodyid[g]), []).append(int(g))
        self._geom_names = names
        self._body_entity = {
            b: f"{self.root}/{_entity_name(model.body(b).name, f'body_{b}')}"
            for b in self._geoms_by_body
        }
        # Bodies welded to the world (and not mocap) never move: their pose is logged once.
        welded = model.body_weldid == 0
        mocap = model.body_mocapid >= 0
        self.moving_bodies = np.array(
            [b for b in self._geoms_by_body if b != 0 and not (welded[b] and not mocap[b])],
            dtype=int,
        )
        self.static_bodies = np.array(
            [b for b in self._geoms_by_body if b not in set(self.moving_bodies.tolist())],
            dtype=int,
        )
        self._fk = mujoco.MjData(model)  # private: forward kinematics of buffered states

    @property
    def n_particles(self) -> int:
        return int(self.particle_geoms.size)

    @property
    def body_entities(self) -> dict[int, str]:
        """Body id -> entity path, for every body that has logged shapes."""
        return dict(self._body_entity)

    # -- static part ---------------------------------------------------------------

    def log_shapes(self, rec: rr.RecordingStream, data: mujoco.MjData, *, static: bool = False) -> None:
        """Log every shape, the poses of fixed bodies and the particle sizes.

        Call once per episode, at its first time point (the caller sets the time), with
        ``data`` after a forward pass so that the fixed bodies' poses are valid.
        """
        m = self.model
        rec.log(self.root, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for b, geoms in self._geoms_by_body.items():
            for g in geoms:
                self._log_geom(rec, g, static)
        for b in self.static_bodies:
            rec.log(
                self._body_entity[int(b)],
                rr.Transform3D(
                    translation=data.xpos[b], quaternion=_wxyz_to_xyzw(data.xquat[b])
                ),
                static=static,
            )
        if self.n_particles:
            colors = np.stack([self._color(int(g)) for g in self.particle_geoms])
            rec.log(
                self.particle_path,
                rr.Points3D.from_fields(radii=m.geom_size[self.particle_geoms, 0], colors=colors),
                static=static,
            )
        if self.skipped_geoms:
            rec.log(
                f"{self.root}/skipped_geoms",
                rr.TextLog(
                    "not drawn (height fields / SDFs are not supported): "
                    + ", ".join(self.skipped_geoms),
                    level=rr.TextLogLevel.WARN,
                ),
                static=static,
            )

    def log_shapes_posed(self, rec: rr.RecordingStream, data: mujoco.MjData) -> None:
        """:meth:`log_shapes` with the fixed bodies posed by this logger's own kinematics of
        ``data``'s configuration (``data`` itself is not touched, and need not be forwarded)."""
        fk = self._fk
        fk.qpos[:] = data.qpos
        fk.mocap_pos[:] = data.mocap_pos
        fk.mocap_quat[:] = data.mocap_quat
        mujoco.mj_kinematics(self.model, fk)
        self.log_shapes(rec, fk)

    def _color(self, g: int) -> np.ndarray:
        return self.tint if self.tint is not None else _rgba_u8(self.model, g)

    def _log_geom(self, rec: rr.RecordingStream, g: int, static: bool) -> None:
        m = self.model
        path = f"{self._body_entity[int(m.geom_bodyid[g])]}/{_entity_name(self._geom_names[g], f'geom_{g}')}"
        size = m.geom_size[g]
        color = self._color(g)
        t = int(m.geom_type[g])
        if t == int(_GEOM.mjGEOM_BOX):
            shape = rr.Boxes3D(half_sizes=[size], colors=[color], fill_mode="solid")
        elif t == int(_GEOM.mjGEOM_SPHERE):
            shape = rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[color], fill_mode="solid")
        elif t == int(_GEOM.mjGEOM_ELLIPSOID):
            shape = rr.Ellipsoids3D(half_sizes=[size], colors=[color], fill_mode="solid")
        elif t == int(_GEOM.mjGEOM_CAPSULE):
            # MuJoCo: centred, half-length size[1] along z; rerun: from 0 to +length along z.
            shape = rr.Capsules3D(
                lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=[color]
            )
        elif t == int(_GEOM.mjGEOM_CYLINDER):
            shape = rr.Cylinders3D(
                lengths=[2 * size[1]], radii=[size[0]], colors=[color], fill_mode="solid"
            )
        elif t == int(_GEOM.mjGEOM_PLANE):
            hx = size[0] if size[0] > 0 else _INFINITE_PLANE_HALF_SIZE
            hy = size[1] if size[1] > 0 else _INFINITE_PLANE_HALF_SIZE
            shape = rr.Boxes3D(
                half_sizes=[[hx, hy, _PLANE_HALF_THICKNESS]],
                centers=[[0, 0, -_PLANE_HALF_THICKNESS]],
                colors=[color],
                fill_mode="solid",
            )
        elif t == int(_GEOM.mjGEOM_MESH):
            mesh = int(m.geom_dataid[g])
            v0, nv = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
            f0, nf = m.mesh_faceadr[mesh], m.mesh_facenum[mesh]
            shape = rr.Mesh3D(
                vertex_positions=m.mesh_vert[v0 : v0 + nv],
                triangle_indices=m.mesh_face[f0 : f0 + nf],
                albedo_factor=color,
            )
        else:  # pragma: no cover - every other type was filtered in __init__
            return
        # One call for the geom's pose in its body and its shape (one row per episode).
        pose = rr.Transform3D(translation=m.geom_pos[g], quaternion=_wxyz_to_xyzw(m.geom_quat[g]))
        rec.log(path, pose, shape, static=static)

    # -- per-step part -------------------------------------------------------------

    def capture(self, data: mujoco.MjData) -> ScenePoses:
        """Copy this step's configuration out of ``data`` (whole-array copies, ~1 µs)."""
        return ScenePoses(data.qpos.copy(), data.mocap_pos.copy(), data.mocap_quat.copy())

    def poses(self, states: list[ScenePoses]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Forward kinematics of buffered states.

        Returns:
            body positions (T, n_moving, 3), body quaternions (T, n_moving, 4) as
            (x, y, z, w), particle centres (T, n_particles, 3).
        """
        m, d = self.model, self._fk
        T = len(states)
        pos = np.empty((T, self.moving_bodies.size, 3))
        quat = np.empty((T, self.moving_bodies.size, 4))
        pts = np.empty((T, self.n_particles, 3))
        for k, s in enumerate(states):
            d.qpos[:] = s.qpos
            d.mocap_pos[:] = s.mocap_pos
            d.mocap_quat[:] = s.mocap_quat
            mujoco.mj_kinematics(m, d)
            pos[k] = d.xpos[self.moving_bodies]
            quat[k] = d.xquat[self.moving_bodies][:, [1, 2, 3, 0]]
            pts[k] = d.geom_xpos[self.particle_geoms]
        return pos, quat, pts

    def send(
        self, rec: rr.RecordingStream, indexes: list[rr.TimeColumn], states: list[ScenePoses]
    ) -> None:
        """Send buffered states (one per index row) as columns: one call per entity."""
        if not states:
            return
        pos, quat, pts = self.poses(states)
        for i, b in enumerate(self.moving_bodies):
            rec.send_columns(
                self._body_entity[int(b)],
                indexes=indexes,
                columns=rr.Transform3D.columns(translation=pos[:, i], quaternion=quat[:, i]),
            )
        if self.n_particles:
            rec.send_columns(
                self.particle_path,
                indexes=indexes,
                columns=rr.Points3D.columns(positions=pts.reshape(-1, 3)).partition(
                    [self.n_particles] * len(states)
                ),
            )

    def clear(self, rec: rr.RecordingStream) -> None:
        """Hide the whole scene from the current time on (the end of an episode)."""
        rec.log(self.root, rr.Clear(recursive=True))
