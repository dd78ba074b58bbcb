"""Shared test set-up: headless rendering and single-threaded numerics on small CI machines."""

import os

# Must be set before mujoco creates any GL context.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
