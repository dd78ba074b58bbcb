"""Rendering after a fork: refuse it, with the fix, instead of hanging.

MuJoCo renders headless through EGL (``MUJOCO_GL=egl``). An EGL display does not survive
``fork()``: a child forked from a process that had already made an EGL context hangs in the
driver on its first render, for ever. That is what a fork-based vector env does when its
parent rendered before building it (``AsyncVectorEnv``'s default context on Linux is
"fork"). Processes started with "spawn" or "forkserver" begin without the parent's EGL
state and render normally.

:func:`check_render_allowed` is called before every renderer the envs make (observation
images, ``render()``, the perception cameras); in such a forked child it raises a
``RuntimeError`` saying which start method to use. Worker processes that never render (a
``"state"`` env without ``render_mode``) are unaffected.
"""

from __future__ import annotations

import os
import sys

__all__ = ["check_render_allowed", "egl_initialised", "FORK_ADVICE"]

#: What to do instead (the message's second half).
FORK_ADVICE = (
    "start the worker processes with 'spawn' or 'forkserver' instead of 'fork', e.g. "
    "gym.make_vec(..., vectorization_mode='async', vector_kwargs={'context': 'spawn'}), "
    "gym.vector.AsyncVectorEnv(env_fns, context='spawn') or SB3's "
    "SubprocVecEnv(env_fns, start_method='forkserver'); or build the vector env before "
    "anything renders in the parent"
)

_forked_after_egl = False  # this process is a fork of one that had an EGL display


def egl_initialised() -> bool:
    """True when this process has an initialised EGL display (MuJoCo's, ``mujoco.egl``)."""
    egl = sys.modules.get("mujoco.egl")
    return egl is not None and getattr(egl, "EGL_DISPLAY", None) is not None


def _after_fork_in_child() -> None:
    global _forked_after_egl
    if egl_initialised():
        _forked_after_egl = True


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def check_render_allowed(what: str) -> None:
    """Raise ``RuntimeError`` if rendering here would hang (this process was forked after its
    parent initialised EGL); ``what`` names the renderer (e.g. "ViperXPour-v0 observation image")."""
    if _forked_after_egl:
        raise RuntimeError(
            f"{what}: this process (pid {os.getpid()}) was forked from one that had already "
            "initialised EGL (MUJOCO_GL=egl), and EGL does not survive a fork: rendering here "
            f"would hang. To fix: {FORK_ADVICE}"
        )
