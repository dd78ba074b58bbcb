"""Headless rendering by default: pick ``MUJOCO_GL=egl`` where there is no display.

MuJoCo chooses its OpenGL backend when ``mujoco`` is first imported, from ``MUJOCO_GL``; unset,
it uses GLFW, which needs a display, so on a headless machine (a server, CI, a container) the
first render fails with "an OpenGL platform library has not been loaded". :func:`choose_gl`,
run when :mod:`envs` is imported, sets ``MUJOCO_GL=egl`` (and ``PYOPENGL_PLATFORM=egl``) when
``MUJOCO_GL`` is unset and there is no ``DISPLAY``/``WAYLAND_DISPLAY`` on Linux, and says so
once on stderr. A ``MUJOCO_GL`` you set is never changed. Child processes inherit the choice.
If ``mujoco`` was imported before :mod:`envs`, its backend is already fixed: then it only
warns, with the fix.
"""

from __future__ import annotations

import os
import sys

__all__ = ["choose_gl"]

NOTE = ("viperx-pour: no display and MUJOCO_GL unset: rendering headless with MUJOCO_GL=egl "
        "(set MUJOCO_GL to choose another backend)")


def choose_gl(environ: dict | None = None, *, platform: str | None = None, stream=None) -> str | None:
    """Set ``MUJOCO_GL=egl`` in ``environ`` (default ``os.environ``) on a headless Linux with it
    unset; return the backend it set, or None when it left the environment as it was."""
    env = os.environ if environ is None else environ
    if env.get("MUJOCO_GL") or (platform or sys.platform) != "linux":
        return None
    if env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"):
        return None
    out = sys.stderr if stream is None else stream
    if "mujoco" in sys.modules and environ is None:
        print("viperx-pour: no display and MUJOCO_GL unset, but mujoco was imported before envs, so its "
              "OpenGL backend is already chosen and rendering will fail: set MUJOCO_GL=egl before "
              "starting Python (or import envs first)", file=out)
        return None
    env["MUJOCO_GL"] = "egl"
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    print(NOTE, file=out)
    return "egl"
