"""Headless by default: with MUJOCO_GL unset and no display, importing envs picks EGL and says so
once; a MUJOCO_GL the user set, a display, or another OS leave the environment alone."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

from envs.headless import NOTE, choose_gl

ROOT = Path(__file__).resolve().parents[1]


def test_the_choice_follows_the_environment():
    env, out = {}, io.StringIO()
    assert choose_gl(env, platform="linux", stream=out) == "egl"
    assert env == {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"} and out.getvalue().strip() == NOTE
    for given in ({"MUJOCO_GL": "osmesa"}, {"DISPLAY": ":0"}, {"WAYLAND_DISPLAY": "wayland-0"}):
        env, out = dict(given), io.StringIO()
        assert choose_gl(env, platform="linux", stream=out) is None
        assert env == given and out.getvalue() == ""
    env = {}
    assert choose_gl(env, platform="darwin", stream=io.StringIO()) is None and env == {}


def test_a_bare_process_renders_an_image_observation():
    """The outside user's command, with MUJOCO_GL and DISPLAY unset: it renders, and the note is printed once."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY",
                                                           "WAYLAND_DISPLAY")}
    code = ("import envs, gymnasium as gym, os; e = gym.make('ViperXPour-v0', obs_mode='rgb'); "
            "o, _ = e.reset(seed=0); print(o['image'].shape, os.environ['MUJOCO_GL'])")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip() == "(84, 84, 3) egl"
    assert res.stderr.count(NOTE) == 1
