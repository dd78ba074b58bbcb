"""The observation camera of the image modes ("rgb", "state+rgb"): a small, cheap render.

:class:`ObservationCamera` renders one named camera of the scene at the observation's size
with a GL context made for it (no multisampling, coarse primitive meshes, no shadows,
reflection, skybox or haze), leaving out geoms that cannot be seen or are not worth their cost
(:func:`hidden_liquid_geoms`: the particles hidden inside the cup; the floor). Its images are
what the env observes; ``render()`` has its own, full-quality context (:class:`SceneView`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from .gl import check_render_allowed

__all__ = ["ObservationCamera", "SceneView", "hidden_liquid_geoms"]


def hidden_liquid_geoms(
    cam_pos: np.ndarray, cup_pos: np.ndarray, cup_mat: np.ndarray, particle_pos: np.ndarray,
    particle_geoms: np.ndarray, *, radius: float, cup_height: float, cup_inner_radius: float,
) -> np.ndarray:
    """Geom ids of the particles that a camera at ``cam_pos`` (3,) cannot see: inside the
    (opaque) cup at ``cup_pos`` (3,) / ``cup_mat`` (3, 3), below its rim, and not in view
    through its mouth. ``particle_pos`` (n, 3) m, ``particle_geoms`` (n,) their geom ids.

    Every ray from the camera to a sphere of radius r inside the cup crosses the mouth's
    plane within r of where the ray to its centre does; if that point is more than r
    outside the mouth's opening, all of the sphere's rays meet the cup wall first. A
    camera below the mouth's plane sees nothing inside. So leaving these spheres out
    renders the same image, at the cost of the spheres that are seen.
    """
    r, h, rin = radius, cup_height, cup_inner_radius
    eye = cup_mat.T @ (cam_pos - cup_pos)
    pts = (particle_pos - cup_pos) @ cup_mat
    # Centre within the inner radius: a sphere pressed into the 4 mm wall (soft contact,
    # under 1 mm) hides the part that is in it.
    inside = (np.hypot(pts[:, 0], pts[:, 1]) < rin) & (pts[:, 2] > 0.0) & (pts[:, 2] + r < h)
    if eye[2] > h:
        t = (eye[2] - h) / (eye[2] - pts[:, 2])  # where the ray to the centre meets the mouth plane
        at_mouth = eye[:2] + t[:, None] * (pts[:, :2] - eye[:2])
        inside &= np.hypot(at_mouth[:, 0], at_mouth[:, 1]) > rin + r
    return particle_geoms[inside]


def _geom_names(m: mujoco.MjModel) -> set[str]:
    return {m.geom(i).name for i in range(m.ngeom)}


class ObservationCamera:
    """The observation images of one camera of ``model``: (H, W, 3) uint8 at ``image_size`` (H, W).

    Args:
        model: the env's model (its geoms' alpha is set to 0 and back around each render).
        camera: the camera's name.
        image_size: (H, W), pixels.
        what: who renders, for the message when rendering is not allowed.
    """

    def __init__(self, model: mujoco.MjModel, camera: str, image_size: tuple[int, int], what: str) -> None:
        self.model = model
        self.camera = camera
        self.image_size = image_size
        self.what = what
        self.camera_id = model.camera(camera).id
        #: Geoms left out of every observation image: the floor, seen only beyond the table's
        #: far edge, cost a third of an 84x84 render on llvmpipe (a textured, lit plane
        #: behind everything); there the image shows the clear colour instead, as it does for
        #: the sky (skybox off).
        self.static_hidden = (np.array([model.geom("floor").id]) if "floor" in _geom_names(model)
                              else np.zeros(0, int))
        self._renderer: mujoco.Renderer | None = None

    def _make_renderer(self) -> mujoco.Renderer:
        h, w = self.image_size
        vis = self.model.vis
        q = vis.quality
        saved = (vis.global_.offwidth, vis.global_.offheight, q.offsamples,
                 q.numslices, q.numstacks, q.numquads)
        # The GL context takes its offscreen buffer size and its primitive meshes
        # from the model when it is made. For small observation images: a buffer of
        # the image's size without multisampling, and coarse spheres/cylinders
        # (invisible at 84 px: a 6.6 mm sphere is 1-2 px wide; 6 slices x 3 stacks
        # cost a quarter of 10 x 6 per sphere) render several times faster on a software GL
        # (llvmpipe) than the anti-aliased, finely tessellated render() context.
        vis.global_.offwidth, vis.global_.offheight, q.offsamples = w, h, 0
        q.numslices, q.numstacks, q.numquads = 6, 3, 1
        check_render_allowed(self.what)
        try:
            renderer = mujoco.Renderer(self.model, h, w)
        finally:
            (vis.global_.offwidth, vis.global_.offheight, q.offsamples,
             q.numslices, q.numstacks, q.numquads) = saved
        # Shadows and the floor's reflection cost more than the rest of a small
        # render, and the skybox and haze a tenth each (measured on llvmpipe);
        # observations go without them (the background is then the clear colour).
        flags = renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        flags[mujoco.mjtRndFlag.mjRND_HAZE] = 0
        return renderer

    def render(self, data: mujoco.MjData, hidden: np.ndarray) -> np.ndarray:
        """The camera's image of ``data`` (H, W, 3) uint8, without geoms ``hidden`` (ids) and the
        static hidden ones."""
        if self._renderer is None:
            self._renderer = self._make_renderer()
        m = self.model
        hidden = np.concatenate([hidden, self.static_hidden]).astype(int)
        alpha = m.geom_rgba[hidden, 3].copy()
        m.geom_rgba[hidden, 3] = 0.0  # update_scene leaves out geoms of alpha 0
        try:
            self._renderer.update_scene(data, camera=self.camera)
        finally:
            m.geom_rgba[hidden, 3] = alpha
        return self._renderer.render().copy()

    def __getstate__(self) -> dict:
        # A GL context cannot be pickled: a copy makes its own on its first render.
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
        self._renderer = None


class SceneView:
    """``render()``'s images: one camera of ``model`` at full quality (the model's own render settings).

    Args:
        model: the env's model (its offscreen buffer must hold ``width`` x ``height``).
        camera: a camera's name, or "closeup": a free camera on the glass.
        width / height: the image's size, pixels.
        depth: depth images (H, W) float32, m, instead of colour (H, W, 3) uint8.
        what: who renders, for the message when rendering is not allowed.
    """

    def __init__(self, model: mujoco.MjModel, *, camera: str, width: int, height: int, depth: bool,
                 what: str) -> None:
        self.model, self.camera, self.width, self.height, self.depth, self.what = (
            model, camera, width, height, depth, what)
        self._renderer: mujoco.Renderer | None = None

    def render(self, data: mujoco.MjData, *, glass_pos: np.ndarray) -> np.ndarray:
        """The image of ``data``; ``glass_pos`` (3,) m is where the "closeup" camera looks."""
        if self._renderer is None:
            check_render_allowed(self.what)
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            if self.depth:
                self._renderer.enable_depth_rendering()
        if self.camera == "closeup":
            # A free camera on the glass, from the overview camera's side of the table.
            cam = mujoco.MjvCamera()
            cam.lookat[:] = glass_pos + np.array([0.0, 0.0, 0.1])
            cam.distance, cam.azimuth, cam.elevation = 0.75, 135.0, -28.0
            self._renderer.update_scene(data, camera=cam)
        else:
            self._renderer.update_scene(data, camera=self.camera)
        return self._renderer.render().copy()

    __getstate__ = ObservationCamera.__getstate__
    close = ObservationCamera.close
