"""Offscreen camera images for recordings of trials whose observations carry none."""

from __future__ import annotations

import copy
from collections.abc import Sequence

import mujoco
import numpy as np

__all__ = ["CameraRenderer"]


class CameraRenderer:
    """Renders named cameras of a model to uint8 H×W×3 images (headless with MUJOCO_GL=egl).

    Args:
        model: the compiled model.
        cameras: camera names, e.g. ``("overview", "wrist_cam")``.
        height, width: image size in pixels (must fit the model's offscreen buffer,
            ``<visual><global offheight/offwidth>``, 640×480 by default).
        shadows, reflections: render shadows / floor reflections (off by default: on the
            software renderer, llvmpipe, they cost 5-15× the rest of a small frame).
        antialias: keep the model's multisampling (``offsamples``); off by default, which
            makes llvmpipe frames ~2.5× cheaper. The renderer works on its own copy of the
            model (with an image-sized offscreen buffer), so the caller's model and the
            env's own renderers are not changed.

    Raises:
        ValueError: an unknown camera (lists the model's cameras) or a bad size.
    """

    def __init__(
        self, model: mujoco.MjModel, cameras: Sequence[str] = ("overview",), *, height: int = 84, width: int = 84,
        shadows: bool = False,
        reflections: bool = False,
        antialias: bool = False,
    ) -> None:
        valid = [model.camera(i).name for i in range(model.ncam)]
        unknown = [c for c in cameras if c not in valid]
        if unknown:
            raise ValueError(f"unknown camera(s) {unknown}; the model's cameras: {valid}")
        if not cameras:
            raise ValueError(f"give at least one camera; the model's cameras: {valid}")
        offw, offh = model.vis.global_.offwidth, model.vis.global_.offheight
        if not (0 < width <= offw and 0 < height <= offh):
            raise ValueError(
                f"image size {height}×{width} must be positive and fit the model's offscreen "
                f"buffer {offh}×{offw} (set <visual><global offheight/offwidth>)"
            )
        self.cameras = list(cameras)
        # A private copy whose GL context gets an image-sized offscreen buffer (the
        # default 640×480 one, cleared and resolved every frame, costs several times more
        # on a software GL) and no multisampling unless asked for.
        model = copy.copy(model)
        model.vis.global_.offwidth, model.vis.global_.offheight = width, height
        if not antialias:
            model.vis.quality.offsamples = 0
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = bool(reflections)

    def render(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """Camera name -> fresh (H, W, 3) uint8 image of ``data``'s current state."""
        out = {}
        for cam in self.cameras:
            self._renderer.update_scene(data, camera=cam)
            out[cam] = self._renderer.render()
        return out

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> CameraRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
