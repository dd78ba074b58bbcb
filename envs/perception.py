"""Where the cup and the glass stand, from an RGB-D camera (no object state read).

The pipeline is the one a lab would run on a real RGB-D camera, so that it carries over:

1. **Sensor** (:class:`RGBDCamera`): MuJoCo renders RGB and depth at a real depth camera's
   resolution (640x480 by default) from a named MJCF camera. The intrinsics come from
   the camera's ``fovy`` and the image size, the pose from the MJCF's camera pose in its
   body (the calibration; :meth:`RGBDCamera.pose`) composed with that body's pose: the
   world for the overview camera, the wrist link (forward kinematics) for the wrist camera.
   The depth
   is made realistic by :class:`DepthNoise`: Gaussian noise of ``sigma_1m`` at 1 m,
   growing with the square of the distance; dropouts (NaN) at depth edges and a few at
   random; and **transparent surfaces are not seen**: the depth of a glass pixel is what
   lies behind it, except for a small fraction of noisy returns (a structured-light or
   time-of-flight camera sees through glass or loses it). The simulator's segmentation
   render is used here, *inside the sensor model only*, to know which pixels are glass.
2. **Table plane** (:func:`fit_plane`): RANSAC on the depth points, refined by least
   squares on its inliers.
3. **Cup** (:func:`find_cup`): the depth points 10..55 mm above the plane (the outer wall
   below the rim, so the inside of the cup and its liquid are left out), grouped as
   connected regions of the image; a circle of the cup's known outer radius is fitted to
   the largest region that fits a circle well (robust least squares, ``scipy``). The
   bottom centre is the circle's centre on the plane.
4. **Glass** (:func:`find_glass`): the depth camera sees the table through it, but in RGB
   the glass tints the table behind it. Pixels that the depth calls table but whose
   chromaticity is unlike the table's (the table's colour is measured from the plane's
   inliers, so no colour is hard-coded) form the glass's silhouette; the glass is the
   cylinder of known radius and height standing on the plane whose projected silhouette
   best overlaps that mask (coarse-to-fine search over its centre). Pixels that the depth
   shows above the table (the cup, the arm) are left out of the overlap, so an occluded
   glass is still found.

A detection that fails a check (too few points, a poor fit) is reported as missed
(``found=False``, position NaN), never as a made-up value. The robot's own body is kept out
by a height band (objects are shorter than 0.1 m) and by a footprint around the arm's base;
the gripper seen by the wrist camera is removed by a depth cut (nothing the wrist camera
should localise is nearer than :data:`WRIST_NEAR` m).

All positions are world frame, metres. Images are (H, W) row-major, row 0 at the top.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy import ndimage, optimize

from . import scene as sc
from .gl import check_render_allowed

__all__ = [
    "DepthNoise",
    "Frame",
    "RGBDCamera",
    "Plane",
    "Detection",
    "SceneEstimate",
    "fit_plane",
    "find_cup",
    "find_glass",
    "estimate",
    "EnvCameras",
    "MISS_MM",
    "error_stats_with_misses",
    "without_object_state",
    "pixel_rays",
    "project",
    "WIDTH",
    "HEIGHT",
]

WIDTH, HEIGHT = 640, 480  # a common RGB-D resolution (e.g. RealSense D435 depth at 640x480)
#: Cup's outer radius as drawn: the wall is a 16-gon of apothem CUP_RADIUS; the mean radius
#: of its faces is a little more.
CUP_R = sc.CUP_RADIUS * (1.0 + 1.0 / np.cos(np.pi / sc.N_WALL)) / 2.0
GLASS_R = sc.GLASS_RADIUS * (1.0 + 1.0 / np.cos(np.pi / sc.N_WALL)) / 2.0
CUP_BAND = (0.010, 0.055)  # heights above the table of the cup's outer-wall points, m
#: The cup's inner wall as the wrist camera sees it from above, through the mouth: the
#: heights of its points (below the rim, above the liquid), m, and its radius, m.
INNER_BAND = (sc.CUP_HEIGHT - 0.013, sc.CUP_HEIGHT - 0.003)
CUP_INNER_R = sc.CUP_INNER_RADIUS * (1.0 + 1.0 / np.cos(np.pi / sc.N_WALL)) / 2.0
OBJECT_TOP = 0.12  # nothing on the table to localise is taller than this, m
BASE_FOOTPRINT = 0.2  # points within this of the arm's base axis are the arm, m
WRIST_NEAR = 0.09  # wrist camera: nearer points are the gripper itself, m
MISS_MM = 1000.0  # the localisation error a missed detection counts as, in every statistic, mm


@dataclass(frozen=True)
class DepthNoise:
    """A depth camera's errors.

    Attributes:
        sigma_1m: standard deviation of the depth noise at 1 m, m; it grows as distance^2.
        edge_jump: a pixel whose depth differs from a neighbour's by more than this
            fraction of its depth is on an edge and is dropped (NaN), m/m.
        edge_grow: the dropped edge band is widened by this many pixels.
        random_dropout: fraction of all pixels dropped at random.
        glass_return: fraction of a transparent surface's pixels that return its depth
            (with 3x the noise); the rest see through it.
        rgb_sigma: RGB noise, levels (0..255).
    """

    sigma_1m: float = 0.0015
    edge_jump: float = 0.03
    edge_grow: int = 1
    random_dropout: float = 0.005
    glass_return: float = 0.05
    rgb_sigma: float = 2.0


NOISE_FREE = DepthNoise(0.0, np.inf, 0, 0.0, 0.0, 0.0)


@dataclass
class Frame:
    """One RGB-D capture.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth: (H, W) float64, distance along the optical axis, m; NaN where there is no return.
        fovy: vertical field of view, deg.
        cam_pos: (3,) camera position, world, m.
        cam_mat: (3, 3) camera orientation (columns: camera x right, y up, z backwards), world.
        camera: the MJCF camera's name.
        truth_seg: (H, W) geom ids from the simulator, for validation only (never read
            by the estimators); None unless asked for.
    """

    rgb: np.ndarray
    depth: np.ndarray
    fovy: float
    cam_pos: np.ndarray
    cam_mat: np.ndarray
    camera: str
    truth_seg: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape

    @property
    def focal(self) -> float:
        """Focal length, px (square pixels, principal point at the image centre)."""
        return 0.5 * self.shape[0] / np.tan(np.radians(self.fovy) / 2.0)


def pixel_rays(frame: Frame) -> np.ndarray:
    """(H, W, 3) world-frame directions of the pixel centres, scaled so that depth 1 is 1 m
    along the optical axis (a point is ``cam_pos + depth * ray``)."""
    h, w = frame.shape
    f = frame.focal
    u = (np.arange(w) + 0.5 - w / 2.0) / f
    v = (np.arange(h) + 0.5 - h / 2.0) / f
    cam = np.stack(np.broadcast_arrays(u[None, :], -v[:, None], -np.ones((h, 1))), axis=-1)
    return cam @ frame.cam_mat.T


def points_of(frame: Frame) -> np.ndarray:
    """(H, W, 3) world points of the depth image, m (NaN where the depth is missing)."""
    return frame.cam_pos + frame.depth[..., None] * pixel_rays(frame)


def project(frame: Frame, points: np.ndarray) -> np.ndarray:
    """Pixel coordinates (..., 2) as (column, row), floats, of world points (..., 3)."""
    pc = (np.asarray(points) - frame.cam_pos) @ frame.cam_mat  # camera frame
    f = frame.focal
    h, w = frame.shape
    z = -pc[..., 2]
    return np.stack([w / 2.0 + f * pc[..., 0] / z, h / 2.0 - f * pc[..., 1] / z], axis=-1)


class RGBDCamera:
    """Renders :class:`Frame` s of a MuJoCo model's camera, with a depth-noise model.

    Owns its own ``mujoco.Renderer`` (so an env's renders are untouched). Transparent
    geoms (alpha < 1) are left out of the depth render: the depth camera sees through them.

    Args:
        model: the MuJoCo model (its offscreen buffer must be at least ``width`` x
            ``height``; the task scene's is 1280x960).
        width, height: image size, px.
        noise: the depth camera's errors (:data:`NOISE_FREE` for none).
        seed: seed of the noise.
        calibration: the cameras' poses in their bodies as (positions (ncam, 3),
            quaternions (ncam, 4)): what the frame's pose is computed from (with the
            body's pose, e.g. the wrist link's from the arm's joints). Default: the
            model's values now. Pass the MJCF's nominal poses when the rendered cameras
            are moved (``ViperXPourEnv.nominal_cameras``): the difference is then a
            calibration error.
    """

    def __init__(
        self, model: mujoco.MjModel, *, width: int = WIDTH, height: int = HEIGHT,
        noise: DepthNoise = DepthNoise(), seed: int | None = 0,
        calibration: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        if model.vis.global_.offwidth < width or model.vis.global_.offheight < height:
            raise ValueError(
                f"the model's offscreen buffer ({model.vis.global_.offwidth}x{model.vis.global_.offheight}) "
                f"is smaller than {width}x{height}; raise <visual><global offwidth/offheight>"
            )
        self.model = model
        self.width, self.height = int(width), int(height)
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        check_render_allowed("RGBDCamera")
        self._renderer = mujoco.Renderer(model, self.height, self.width)
        if calibration is None:
            calibration = (model.cam_pos.copy(), model.cam_quat.copy())
        self.calibration = (np.array(calibration[0], dtype=float), np.array(calibration[1], dtype=float))

    def pose(self, data: mujoco.MjData, cam_id: int) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and orientation (3, 3) of camera ``cam_id`` by the calibration."""
        body = self.model.cam_bodyid[cam_id]
        xmat = data.xmat[body].reshape(3, 3)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, self.calibration[1][cam_id])
        return data.xpos[body] + xmat @ self.calibration[0][cam_id], xmat @ rot.reshape(3, 3)

    def close(self) -> None:
        self._renderer.close()

    def capture(self, data: mujoco.MjData, camera: str, *, with_truth: bool = False) -> Frame:
        """RGB and noisy depth from ``camera`` (an MJCF camera name) for the state ``data``."""
        m, r = self.model, self._renderer
        cam_id = m.camera(camera).id
        transparent = np.flatnonzero(m.geom_rgba[:, 3] < 1.0)
        r.update_scene(data, camera=camera)
        rgb = r.render().astype(np.float64)
        r.enable_segmentation_rendering()
        seg = r.render()[..., 0].copy()  # the geoms as drawn in the RGB (glass included)
        r.disable_segmentation_rendering()
        r.enable_depth_rendering()
        depth_glass = r.render().astype(np.float64)  # depth with the transparent surfaces
        alpha = m.geom_rgba[transparent, 3].copy()
        m.geom_rgba[transparent, 3] = 0.0  # update_scene leaves out geoms of alpha 0
        try:
            r.update_scene(data, camera=camera)
            depth = r.render().astype(np.float64)
        finally:
            m.geom_rgba[transparent, 3] = alpha
        r.disable_depth_rendering()
        depth[depth > 0.999 * m.vis.map.zfar * m.stat.extent] = np.nan  # nothing hit
        depth = self._noisy(depth, depth_glass, np.isin(seg, transparent))
        nz = self.noise.rgb_sigma
        if nz > 0:
            rgb = rgb + self.rng.normal(0.0, nz, rgb.shape)
        cam_pos, cam_mat = self.pose(data, cam_id)
        return Frame(
            rgb=np.clip(np.rint(rgb), 0, 255).astype(np.uint8), depth=depth,
            fovy=float(m.cam_fovy[cam_id]), cam_pos=cam_pos, cam_mat=cam_mat, camera=camera,
            truth_seg=seg if with_truth else None,
        )

    def _noisy(self, depth: np.ndarray, depth_glass: np.ndarray, glass: np.ndarray) -> np.ndarray:
        nz, rng = self.noise, self.rng
        out = depth.copy()
        # A few returns off the transparent surface itself, noisier than the rest.
        back = glass & (rng.random(depth.shape) < nz.glass_return)
        out[back] = depth_glass[back]
        sigma = nz.sigma_1m * out**2 * np.where(back, 3.0, 1.0)
        out = out + rng.normal(0.0, 1.0, out.shape) * np.nan_to_num(sigma)
        if np.isfinite(nz.edge_jump):
            # Depth edges (mixed pixels on a real sensor) give no return.
            d = np.nan_to_num(depth, nan=1e3)
            jump = np.zeros(depth.shape, dtype=bool)
            for ax in (0, 1):
                diff = np.abs(np.diff(d, axis=ax)) > nz.edge_jump * np.minimum(
                    np.take(d, range(d.shape[ax] - 1), axis=ax), np.take(d, range(1, d.shape[ax]), axis=ax)
                )
                pad = [(0, 0), (0, 0)]
                pad[ax] = (0, 1)
                jump |= np.pad(diff, pad)
                pad[ax] = (1, 0)
                jump |= np.pad(diff, pad)
            if nz.edge_grow > 0:
                jump = ndimage.binary_dilation(jump, iterations=nz.edge_grow)
            out[jump] = np.nan
        out[rng.random(depth.shape) < nz.random_dropout] = np.nan
        return out


# ---------------------------------------------------------------- estimation
@dataclass(frozen=True)
class Plane:
    """The plane ``normal . p = offset`` (unit normal pointing up, towards the camera side)."""

    normal: np.ndarray
    offset: float
    inlier_frac: float

    def height(self, p: np.ndarray) -> np.ndarray:
        return p @ self.normal - self.offset

    def foot(self, p: np.ndarray) -> np.ndarray:
        """The point of the plane below ``p`` (3,)."""
        return p - self.height(p) * self.normal


@dataclass(frozen=True)
class Detection:
    """One object's estimate.

    Attributes:
        found: False when the object was not seen or the fit failed its checks.
        position: (3,) bottom centre, world, m (NaN when not found).
        n_support: points (cup) or mask pixels (glass) the fit used.
        residual: RMS radial residual of the cup's circle fit, m; for the glass
            1 - the silhouette overlap (IoU).
        reason: why it was missed ("" when found).
    """

    found: bool
    position: np.ndarray
    n_support: int = 0
    residual: float = float("nan")
    reason: str = ""


def _missed(reason: str, n: int = 0) -> Detection:
    return Detection(False, np.full(3, np.nan), n, float("nan"), reason)


@dataclass(frozen=True)
class SceneEstimate:
    """Both objects' estimates from one frame, and the table plane."""

    cup: Detection
    glass: Detection
    plane: Plane | None
    camera: str


def fit_plane(
    points: np.ndarray, *, rng: np.random.Generator, iters: int = 200, tol: float = 0.004,
    up: np.ndarray = np.array([0.0, 0.0, 1.0]), max_tilt: float = 0.1,
) -> Plane | None:
    """The dominant plane of ``points`` (n, 3) whose normal is within ``max_tilt`` rad of
    ``up`` (RANSAC, inlier band ``tol`` m, then least squares on the inliers); None if no
    plane holds 10 % of the points."""
    n = len(points)
    if n < 50:
        return None
    sub = points[rng.choice(n, size=min(n, 20000), replace=False)]
    best, best_count = None, 0
    for _ in range(iters):
        a, b, c = sub[rng.choice(len(sub), 3, replace=False)]
        nrm = np.cross(b - a, c - a)
        ln = np.linalg.norm(nrm)
        if ln < 1e-9:
            continue
        nrm /= ln
        if nrm @ up < 0:
            nrm = -nrm
        if np.arccos(np.clip(nrm @ up, -1, 1)) > max_tilt:
            continue
        count = int(np.count_nonzero(np.abs(sub @ nrm - nrm @ a) < tol))
        if count > best_count:
            best, best_count = (nrm, float(nrm @ a)), count
    if best is None or best_count < 0.1 * len(sub):
        return None
    nrm, off = best
    for _ in range(2):  # least squares on the inliers (smallest principal axis)
        inl = points[np.abs(points @ nrm - off) < tol]
        centre = inl.mean(axis=0)
        _, _, vt = np.linalg.svd(inl - centre, full_matrices=False)
        nrm = vt[2] if vt[2] @ up > 0 else -vt[2]
        off = float(nrm @ centre)
    frac = float(np.count_nonzero(np.abs(points @ nrm - off) < tol)) / n
    return Plane(nrm, off, frac)


def _plane_basis(plane: Plane) -> np.ndarray:
    """(3, 2) two orthonormal in-plane axes (the first along world x projected)."""
    e1 = np.array([1.0, 0.0, 0.0]) - plane.normal[0] * plane.normal
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(plane.normal, e1)], axis=1)


def _fit_circle(xy: np.ndarray, radius: float, guess: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre (2,) of the circle of ``radius`` through points ``xy`` (n, 2), robust
    least squares; and the RMS radial residual of the inliers, m."""
    res = optimize.least_squares(
        lambda c: np.hypot(*(xy - c).T) - radius, guess, loss="soft_l1", f_scale=0.002,
    )
    r = np.abs(np.hypot(*(xy - res.x).T) - radius)
    return res.x, float(np.sqrt(np.mean(np.minimum(r, 0.01) ** 2)))


def find_cup(
    frame: Frame, points: np.ndarray, plane: Plane, *, part: str = "wall", near: float = 0.0,
    min_points: int = 60, max_residual: float = 0.003,
) -> Detection:
    """The cup: a circle of known radius fitted to the points of one part of it.

    Args:
        points: (H, W, 3) world points of the frame (:func:`points_of`).
        part: "wall": the outer wall below the rim (:data:`CUP_BAND`, radius
            :data:`CUP_R`; a view from the side, the overview camera); "inner": the far
            side of the inner wall just below the rim (:data:`INNER_BAND`, radius
            :data:`CUP_INNER_R`; a view from above, the wrist camera, which sees little of
            the outer wall past the gripper).
        near: points nearer to the camera than this are ignored (the gripper), m.
    """
    band, radius = {"wall": (CUP_BAND, CUP_R), "inner": (INNER_BAND, CUP_INNER_R)}[part]
    h = plane.height(points.reshape(-1, 3)).reshape(frame.shape)
    mask = np.isfinite(h) & (h > band[0]) & (h < band[1])
    mask &= np.hypot(points[..., 0], points[..., 1]) > BASE_FOOTPRINT
    if near > 0:
        mask &= frame.depth > near
    labels, n = ndimage.label(ndimage.binary_closing(mask, iterations=2) & mask, structure=np.ones((3, 3)))
    if n == 0:
        return _missed("no points above the table")
    sizes = ndimage.sum_labels(np.ones_like(labels), labels, index=np.arange(1, n + 1))
    basis = _plane_basis(plane)
    toward = plane.foot(frame.cam_pos)
    best: Detection | None = None
    for k in np.argsort(sizes)[::-1][:4]:
        if sizes[k] < min_points:
            break
        p = points[labels == k + 1]
        xy = (p - plane.foot(np.zeros(3))) @ basis
        cam_xy = (toward - plane.foot(np.zeros(3))) @ basis
        mean = xy.mean(axis=0)
        away = (mean - cam_xy) / max(np.linalg.norm(mean - cam_xy), 1e-9)
        # The outer wall seen is the near side: the axis lies about a radius further away;
        # the inner wall seen is the far side: the axis is nearer.
        guess = mean + (0.6 if part == "wall" else -0.6) * radius * away
        c, rms = _fit_circle(xy, radius, guess)
        if rms > max_residual or np.linalg.norm(c - mean) > 2 * radius:
            continue
        pos = plane.foot(np.zeros(3)) + basis @ c
        det = Detection(True, pos, int(sizes[k]), rms)
        if best is None or det.n_support > best.n_support:
            best = det
    return best if best is not None else _missed("no region fits the cup's circle", int(sizes.max()))


def _chroma(rgb: np.ndarray) -> np.ndarray:
    s = rgb.astype(np.float64).sum(axis=-1, keepdims=True) + 1.0
    return rgb[..., :2] / s  # (r, g) chromaticity: the colour without its brightness


def _cylinder_hits(origin: np.ndarray, rays: np.ndarray, centre: np.ndarray, radius: float,
                   height: float) -> np.ndarray:
    """Which rays (n, 3) from ``origin`` hit the solid vertical cylinder on ``centre``."""
    o = origin[:2] - centre[:2]
    d = rays[:, :2]
    a = (d * d).sum(axis=1)
    b = 2 * d @ o
    c = o @ o - radius**2
    disc = b * b - 4 * a * c
    ok = disc > 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    t0, t1 = (-b - sq) / (2 * a), (-b + sq) / (2 * a)
    dz = np.where(np.abs(rays[:, 2]) < 1e-12, 1e-12, rays[:, 2])
    z0, z1 = (centre[2] - origin[2]) / dz, (centre[2] + height - origin[2]) / dz
    s0, s1 = np.minimum(z0, z1), np.maximum(z0, z1)
    return ok & (np.maximum(t0, s0) < np.minimum(t1, s1)) & (np.minimum(t1, s1) > 0)


def find_glass(
    frame: Frame, points: np.ndarray, plane: Plane, *, chroma_k: float = 6.0, min_pixels: int = 150,
    min_iou: float = 0.6,
) -> Detection:
    """The glass: the standing cylinder whose silhouette best matches the table pixels
    tinted unlike the table (see module doc)."""
    flat = points.reshape(-1, 3)
    h = plane.height(flat).reshape(frame.shape)
    table = np.isfinite(h) & (np.abs(h) < 0.004)
    above = np.isfinite(h) & (h >= 0.004)
    if np.count_nonzero(table) < 1000:
        return _missed("too little table in view")
    ch = _chroma(frame.rgb)
    ref = np.median(ch[table], axis=0)
    spread = 1.4826 * np.median(np.abs(ch[table] - ref), axis=0) + 1e-4
    odd = (np.abs(ch - ref) / spread).max(axis=-1) > chroma_k
    # Table pixels of another colour; the depth holes inside (dropouts) are filled.
    cand = ndimage.binary_opening(odd & table, iterations=2)
    cand = ndimage.binary_closing(cand, iterations=2) & ~above
    labels, n = ndimage.label(cand)
    if n == 0:
        return _missed("no tinted region on the table")
    sizes = ndimage.sum_labels(np.ones_like(labels), labels, index=np.arange(1, n + 1))
    k = int(np.argmax(sizes))
    if sizes[k] < min_pixels:
        return _missed("tinted region too small", int(sizes[k]))
    blob = labels == k + 1
    rows, cols = np.nonzero(blob)
    # Region of interest: the blob's box, grown; the cylinder is searched around the point
    # of the plane below the blob's centre.
    pad = 30
    r0, r1 = max(rows.min() - pad, 0), min(rows.max() + pad, frame.shape[0] - 1)
    c0, c1 = max(cols.min() - pad, 0), min(cols.max() + pad, frame.shape[1] - 1)
    rays = pixel_rays(frame)[r0 : r1 + 1, c0 : c1 + 1].reshape(-1, 3)
    target = blob[r0 : r1 + 1, c0 : c1 + 1].ravel()
    known = ~above[r0 : r1 + 1, c0 : c1 + 1].ravel()  # occluded pixels count for nothing
    ray_c = pixel_rays(frame)[int(rows.mean()), int(cols.mean())]
    t = (plane.offset - frame.cam_pos @ plane.normal) / (ray_c @ plane.normal)
    guess = plane.foot(frame.cam_pos + t * ray_c)
    # The tilted plane is close to level here; the cylinder stands on it along its normal.
    basis = _plane_basis(plane)

    def iou(c2: np.ndarray) -> float:
        centre = guess + basis @ c2
        pred = _cylinder_hits(frame.cam_pos, rays, centre, GLASS_R, sc.GLASS_HEIGHT)
        inter = np.count_nonzero(pred & target & known)
        union = np.count_nonzero((pred | target) & known)
        return inter / max(union, 1)

    best, best_iou = np.zeros(2), -1.0
    for span, step in ((0.06, 0.006), (0.008, 0.001), (0.0015, 0.00025)):
        centre0 = best.copy()
        offs = np.arange(-span, span + 1e-12, step)
        for dx in offs:
            for dy in offs:
                c2 = centre0 + np.array([dx, dy])
                v = iou(c2)
                if v > best_iou:
                    best, best_iou = c2, v
    if best_iou < min_iou:
        return _missed(f"silhouette overlap {best_iou:.2f} below {min_iou}", int(sizes[k]))
    return Detection(True, guess + basis @ best, int(sizes[k]), 1.0 - best_iou)


def estimate(frame: Frame, *, seed: int = 0, objects: tuple[str, ...] = ("cup", "glass")) -> SceneEstimate:
    """The ``objects`` from one :class:`Frame` (the plane, then the cup, then the glass);
    an object not asked for is reported as missed ("not looked for")."""
    rng = np.random.default_rng(seed)
    pts = points_of(frame)
    near = WRIST_NEAR if frame.camera == "wrist_cam" else 0.0
    flat = pts.reshape(-1, 3)
    ok = np.isfinite(flat).all(axis=1) & (frame.depth.ravel() > near)
    plane = fit_plane(flat[ok], rng=rng)
    if plane is None:
        return SceneEstimate(_missed("no table plane"), _missed("no table plane"), None, frame.camera)
    cup, glass = _missed("not looked for"), _missed("not looked for")
    if "cup" in objects:
        cup = find_cup(frame, pts, plane, part="inner" if frame.camera == "wrist_cam" else "wall", near=near)
    if "glass" in objects:
        glass = find_glass(frame, pts, plane)
    return SceneEstimate(cup, glass, plane, frame.camera)


class EnvCameras:
    """A made pour env's cameras as the arm's RGB-D sensors (for ``PourExpert(perception="camera")``).

    ``locate(camera, objects)`` captures a :class:`Frame` of the env's current state with
    :class:`RGBDCamera` (its own renderer, so the env's renders are untouched) and runs
    :func:`estimate` on it. ``frames`` counts the captures.

    Args:
        env: a ``ViperXPour-v0`` env (wrapped or not).
        noise: the depth camera's errors.
        seed: seed of the noise (reseed with :meth:`reseed` per episode).
    """

    def __init__(self, env, *, noise: DepthNoise = DepthNoise(), seed: int | None = 0,
                 width: int = WIDTH, height: int = HEIGHT) -> None:
        u = env.unwrapped
        self._data = u.data
        self.sensor = RGBDCamera(u.model, width=width, height=height, noise=noise, seed=seed,
                                 calibration=getattr(u, "nominal_cameras", None))
        self.frames = 0

    def reseed(self, seed: int | None) -> None:
        self.sensor.rng = np.random.default_rng(seed)

    def locate(self, camera: str, objects: tuple[str, ...] = ("cup", "glass")) -> SceneEstimate:
        self.frames += 1
        return estimate(self.sensor.capture(self._data, camera), objects=objects)

    def close(self) -> None:
        self.sensor.close()


def error_stats_with_misses(errors_mm) -> dict:
    """``outputs.error_stats`` of localisation errors (mm) where a miss (None or NaN) counts
    as :data:`MISS_MM`; plus ``n_missed``."""
    from outputs import error_stats

    v = np.array([MISS_MM if e is None or not np.isfinite(e) else float(e) for e in errors_mm])
    out = error_stats(v)
    out["n_missed"] = int(np.count_nonzero(v >= MISS_MM))
    return out


def without_object_state(obs: np.ndarray) -> np.ndarray:
    """A copy of a "state" observation (..., D) with every entry that a real arm does not
    measure (the object poses, the liquid fractions and what is derived from them: all
    but :data:`envs.pour_env.PROPRIO_FIELDS` and the task's extra fields) set to NaN."""
    from .pour_env import OBS_LAYOUT, PROPRIO_FIELDS

    out = np.array(obs, dtype=np.float32, copy=True)
    for name, sl in OBS_LAYOUT.items():
        if name not in PROPRIO_FIELDS:
            out[..., sl] = np.nan
    return out
