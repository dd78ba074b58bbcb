"""How much liquid is in the glass, from the overview camera's RGB-D frames alone.

The depth camera sees through the glass (its walls and floor are transparent to it, see
:mod:`envs.perception`), so inside the glass it sees the liquid, or the glass's floor where
there is none. The estimate is the volume under the liquid's visible top surface:

1. The glass's axis comes from :func:`envs.perception.find_glass` on a frame of the start (the
   glass does not move during a pour; pass its bottom centre, world, m) and the table plane
   from :func:`envs.perception.fit_plane`.
2. The depth points inside the glass's inner cylinder (less a margin at the wall, where the
   depth edges drop out) between its floor and its rim are the liquid's surface as seen.
3. They are binned on a grid over the glass's floor (:data:`CELL` m); each cell's height is the
   highest point in it above the floor; where there is no liquid the depth sees the table
   through the floor, which counts as empty floor (height 0); a cell the camera does not see
   (behind the liquid) takes the mean height of the cells it does see.
4. ``ml = FILL_GAIN * sum(height * cell area)``: the liquid's particles do not fill the volume
   under their top surface; :data:`FILL_GAIN` (the fraction that counts as liquid, per ml of
   the volume under the surface) was fitted on scenes of known fill with seeds below 10 000
   (``python -m bench.bench_glass_fill --fit``), never on the seeds of the reported table.

Limits (measured in ``docs/results/glass_fill.json``): one layer of spheres (up to about
80 ml of the default 100 ml in 50 spheres) is a surface of bumps whose volume the grid
resolves only to a sphere's diameter, so the error grows with the fill's unevenness; liquid
still falling inside the glass counts as in it; an arm or cup between the camera and the
glass hides cells, which then take the mean of the rest (the reported ``seen_fraction``
says how much was seen). It is a simulated camera with a modelled depth noise, not a real
one.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np

from . import scene as sc
from .perception import GLASS_R, Frame, Plane, points_of

__all__ = ["FillEstimate", "glass_fill", "fill_scene", "CameraGlassFill", "GlassFillInfo", "FILL_GAIN", "CELL", "WALL_MARGIN"]

CELL = 0.005  # grid cell over the glass's floor, m
WALL_MARGIN = 0.004  # points nearer the inner wall than this are left out (edge dropouts), m
#: Liquid ml per ml of volume under the visible top surface (fitted, see the module doc).
FILL_GAIN = 1.00  # fitted 0.999 on seeds 1000-1099 (100 scenes)
MIN_SEEN = 0.3  # below this fraction of the floor's cells seen, no estimate (NaN)
INNER_R = GLASS_R - (sc.GLASS_RADIUS - sc.GLASS_INNER_RADIUS)  # the inner wall's mean radius, m


@dataclass(frozen=True)
class FillEstimate:
    """The glass's liquid from one frame.

    Attributes:
        ml: the estimate, ml (NaN when too little of the glass's floor was seen).
        volume_ml: the volume under the visible top surface, ml (``ml / FILL_GAIN``).
        mean_height_mm: the surface's mean height above the floor over the seen cells, mm.
        seen_fraction: the fraction of the floor's cells with depth points, in [0, 1].
        n_points: depth points inside the glass.
        reason: why there is no estimate ("" when there is one).
    """

    ml: float
    volume_ml: float
    mean_height_mm: float
    seen_fraction: float
    n_points: int
    reason: str = ""


def _grid(radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres (M, 2) of the grid cells whose centre lies within ``radius`` of the axis, and
    their indices (M, 2) on the square grid of side ``2 * radius``."""
    n = int(np.ceil(radius / CELL))
    ij = np.stack(np.meshgrid(np.arange(-n, n), np.arange(-n, n), indexing="ij"), -1).reshape(-1, 2)
    centres = (ij + 0.5) * CELL
    keep = np.linalg.norm(centres, axis=1) <= radius
    return centres[keep], ij[keep] + n


def glass_fill(frame: Frame, plane: Plane, glass_pos: np.ndarray, *, points: np.ndarray | None = None,
               gain: float = FILL_GAIN) -> FillEstimate:
    """The liquid in the glass standing at ``glass_pos`` (3,) (bottom centre on the table, world,
    m), from ``frame`` (any camera that sees into the glass; the overview one in the tasks) and the
    table ``plane``. ``points``: the frame's world points (:func:`envs.perception.points_of`), when
    already computed. ``gain``: :data:`FILL_GAIN` unless refitting it."""
    pts = (points_of(frame) if points is None else points).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    n, base = plane.normal, np.asarray(glass_pos, dtype=float)
    # The glass's frame: its axis is the plane's normal through its bottom centre.
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    rel = pts - base
    h = rel @ n - sc.GLASS_BOTTOM  # height above the glass's floor
    xy = np.stack([rel @ u, rel @ v], axis=1)
    radius = INNER_R - WALL_MARGIN
    # Where there is no liquid the depth sees the table through the glass's floor (GLASS_BOTTOM
    # below it): that counts as empty floor, height 0.
    inside = ((np.linalg.norm(xy, axis=1) < radius) & (h > -sc.GLASS_BOTTOM - 0.006)
              & (h < sc.GLASS_HEIGHT - sc.GLASS_BOTTOM))
    xy, h = xy[inside], np.clip(h[inside], 0.0, None)
    centres, cells = _grid(radius)
    side = int(cells.max()) + 1
    top = np.full((side, side), np.nan)
    if len(h):
        k = np.clip(np.floor(xy / CELL).astype(int) + side // 2, 0, side - 1)
        flat = k[:, 0] * side + k[:, 1]
        best = np.full(side * side, -np.inf)
        np.maximum.at(best, flat, h)
        top = np.where(np.isfinite(best), best, np.nan).reshape(side, side)
    heights = top[cells[:, 0], cells[:, 1]]
    seen = np.isfinite(heights)
    frac = float(seen.mean())
    if frac < MIN_SEEN:
        return FillEstimate(float("nan"), float("nan"), float("nan"), frac, int(len(h)),
                            f"{frac:.0%} of the glass's floor seen (< {MIN_SEEN:.0%})")
    mean_h = float(heights[seen].mean())
    heights = np.where(seen, heights, mean_h)  # unseen cells: behind the liquid, as high as the rest
    volume_ml = float(heights.sum() * CELL**2 * 1e6)
    return FillEstimate(gain * volume_ml, volume_ml, mean_h * 1e3, frac, int(len(h)))


def fill_scene(env, n_in_glass: int, *, rng: np.random.Generator, settle_steps: int = 30) -> float:
    """Make a scene of known fill in a reset pour env (its arm at the start pose): move
    ``n_in_glass`` of the cup's liquid particles to random, non-overlapping places inside the
    glass, let them settle for ``settle_steps`` env steps (the arm holding still), and return the
    liquid in the glass then, ml (the simulator's count: the truth to score an estimate with)."""
    u = env.unwrapped
    m, d, b = u.model, u.data, u.bodies
    r = b.particle_radius
    glass = d.xpos[b.glass_id].copy()
    # A lattice of sphere places in the glass, filled from the floor up in a random order per layer.
    step = 2.05 * r
    inner = sc.GLASS_INNER_RADIUS - r - 0.001
    g = np.arange(-inner, inner + 1e-9, step)
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    xy = xy[np.linalg.norm(xy, axis=1) <= inner]
    places = []
    layer = 0
    while len(places) < n_in_glass:
        z = sc.GLASS_BOTTOM + r + 0.001 + layer * step
        shift = (layer % 2) * step / 2  # offset layers nest between the ones below
        here = xy + shift
        here = here[np.linalg.norm(here, axis=1) <= inner]
        places.extend(np.column_stack([here[rng.permutation(len(here))], np.full(len(here), z)]))
        layer += 1
    ids = rng.choice(len(b.particle_ids), size=n_in_glass, replace=False)
    for pid, adr, dof, p in zip(b.particle_ids[ids], b.particle_qpos[ids], b.particle_dofs[ids], places):
        # Slide joints along the world axes: qpos is the offset from the body's model position.
        d.qpos[adr:adr + 3] = glass + p - m.body_pos[pid]
        d.qvel[dof:dof + 3] = 0.0
    mujoco.mj_forward(m, d)
    hold = np.zeros(env.action_space.shape, dtype=np.float32)
    info = {}
    for _ in range(settle_steps):
        _, _, _, _, info = env.step(hold)
    return float(info["fraction_in_glass"]) * float(u.liquid_ml)


class CameraGlassFill:
    """The overview camera watching the glass of a made pour env: :meth:`reset` locates the
    glass and the table on a capture of the start; :meth:`update` estimates the fill from a new
    capture (:func:`glass_fill`). Nothing but the rendered RGB-D frames is read (the renders
    are the simulator's; their pose is the camera's calibration, ``env.nominal_cameras``).

    Args:
        env: a made ``ViperXPour-v0`` / ``ViperXPourAmount-v0`` env (or a wrapper of one).
        width, height: the capture's size, px (the glass is about 50 px wide at 640x480).
        noise: the depth camera's errors (:class:`envs.perception.DepthNoise`).
        seed: seed of the capture noise (:meth:`reset` reseeds it per episode when given one).
    """

    def __init__(self, env, *, width: int = 640, height: int = 480, noise=None, seed: int | None = 0) -> None:
        from .perception import DepthNoise, RGBDCamera

        u = env.unwrapped
        self._u = u
        self._cam = RGBDCamera(u.model, width=width, height=height, noise=noise or DepthNoise(), seed=seed,
                               calibration=u.nominal_cameras)
        self.plane: Plane | None = None
        self.glass_pos: np.ndarray | None = None
        self.reason = "not reset"

    def reseed(self, seed: int | None) -> None:
        """Seed the capture noise (per episode, for runs whose episodes reproduce one by one)."""
        self._cam.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> bool:
        """Locate the glass on a capture of the current (start) state; False when it is missed."""
        from .perception import estimate

        if seed is not None:
            self.reseed(seed)
        est = estimate(self._cam.capture(self._u.data, "overview"), seed=0 if seed is None else seed)
        found = bool(est.glass.found and est.plane is not None)
        self.plane, self.glass_pos = (est.plane, est.glass.position) if found else (None, None)
        self.reason = "" if found else f"overview camera missed the glass ({est.glass.reason})"
        return found

    def update(self) -> FillEstimate:
        """The glass's liquid now, from a new overview capture."""
        if self.plane is None:
            return FillEstimate(float("nan"), float("nan"), float("nan"), 0.0, 0, self.reason)
        return glass_fill(self._cam.capture(self._u.data, "overview"), self.plane, self.glass_pos)

    def close(self) -> None:
        self._cam.close()


class GlassFillInfo(gym.Wrapper):
    """Adds ``info["camera_glass_ml"]`` (the camera's estimate of the glass's liquid, ml; NaN
    while it has none) and ``info["camera_glass_seen"]`` (the fraction of the glass's floor seen)
    to a pour env's reset and steps, from an overview capture every ``every`` steps (the last
    estimate in between: a 640x480 capture costs more than an env step). Nothing else changes.

        env = GlassFillInfo(gym.make("ViperXPourAmount-v0"), every=5)
    """

    def __init__(self, env: gym.Env, *, every: int = 1, width: int = 640, height: int = 480) -> None:
        super().__init__(env)
        if not isinstance(every, int) or every < 1:
            raise ValueError(f"every must be an integer >= 1, got {every!r}")
        self.every = every
        self.camera = CameraGlassFill(env, width=width, height=height)
        self._k = 0
        self._last = FillEstimate(float("nan"), float("nan"), float("nan"), 0.0, 0, "not reset")

    def _add(self, info: dict) -> dict:
        info["camera_glass_ml"] = self._last.ml
        info["camera_glass_seen"] = self._last.seen_fraction
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.camera.reset(seed=seed)
        self._k = 0
        self._last = self.camera.update()
        return obs, self._add(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._k += 1
        if self._k % self.every == 0 or terminated or truncated:
            self._last = self.camera.update()
        return obs, reward, terminated, truncated, self._add(info)

    def close(self) -> None:
        self.camera.close()
        super().close()
