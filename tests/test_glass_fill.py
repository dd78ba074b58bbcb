"""The camera's glass fill (:mod:`envs.glass_fill`) against particles placed in the glass and
settled by MuJoCo: the simulator's count is the truth, the estimate reads only the renders."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401 - registers the env ids
from envs import glass_fill as G


@pytest.fixture(scope="module")
def env():
    e = gym.make("ViperXPour-v0")
    yield e
    e.close()


def _scene(env, n: int, seed: int) -> tuple[float, G.FillEstimate]:
    env.reset(seed=seed)
    cam = G.CameraGlassFill(env, seed=seed)
    try:
        assert cam.reset(seed=seed), cam.reason
        truth = G.fill_scene(env, n, rng=np.random.default_rng(seed))
        return truth, cam.update()
    finally:
        cam.close()


def test_the_estimate_follows_the_particles_in_the_glass(env):
    """An empty glass reads about nothing (the table seen through the floor is empty floor), and
    more particles read more, each within the documented error of the simulator's count."""
    rows = [_scene(env, n, seed) for n, seed in ((0, 21), (15, 22), (45, 23))]
    truths = [t for t, _ in rows]
    assert truths == pytest.approx([0.0, 30.0, 90.0])  # all placed particles stayed in the glass
    ests = [e.ml for _, e in rows]
    assert abs(ests[0]) < 5.0
    assert all(np.diff(ests) > 10.0), ests
    for truth, est in rows:
        assert abs(est.ml - truth) < 20.0, (truth, est)
        assert est.seen_fraction > 0.5 and est.reason == ""


def test_a_missed_glass_gives_no_estimate(env):
    """Nothing to look at (the glass moved out of the camera's view): NaN and the reason, never a number."""
    env.reset(seed=25)
    u = env.unwrapped
    u.data.qpos[u.bodies.glass_qpos:u.bodies.glass_qpos + 3] += [5.0, 0.0, 0.0]
    import mujoco

    mujoco.mj_forward(u.model, u.data)
    cam = G.CameraGlassFill(env)
    try:
        assert not cam.reset(seed=25)
        est = cam.update()
    finally:
        cam.close()
    assert np.isnan(est.ml) and "missed the glass" in est.reason


def test_the_wrapper_reports_the_pour_as_the_glass_fills():
    """An expert pour under GlassFillInfo: about nothing in the glass at the start, and at the end
    the camera's number is the simulator's within the documented error."""
    from envs.expert import expert_for

    env = G.GlassFillInfo(gym.make("ViperXPour-v0"), every=50)
    try:
        expert = expert_for(env.unwrapped)
        obs, info = env.reset(seed=26)
        assert abs(info["camera_glass_ml"]) < 5.0 and info["camera_glass_seen"] > 0.5
        state, start, done, seen = None, True, False, []
        while not done:
            action, state = expert.predict(obs, state, episode_start=start)
            start = False
            obs, _, term, trunc, info = env.step(action)
            seen.append(info["camera_glass_ml"])
            done = term or trunc
    finally:
        env.close()
    assert info["is_success"] and len(set(seen)) >= 3  # a new estimate every 50 steps, held between
    assert abs(info["camera_glass_ml"] - info["poured_ml"]) < 20.0, (info["camera_glass_ml"], info["poured_ml"])


def test_too_little_of_the_floor_seen_gives_no_number(env):
    """A frame whose depth has no return at all (a sensor dropout): NaN and the reason, never the
    mean of nothing."""
    import dataclasses

    from envs import perception as P

    env.reset(seed=27)
    u = env.unwrapped
    cam = P.RGBDCamera(u.model, calibration=u.nominal_cameras)
    try:
        frame = cam.capture(u.data, "overview")
    finally:
        cam.close()
    start = P.estimate(frame, seed=27)
    blind = dataclasses.replace(frame, depth=np.full_like(frame.depth, np.nan))
    est = G.glass_fill(blind, start.plane, start.glass.position)
    assert np.isnan(est.ml) and est.seen_fraction == 0.0 and "of the glass's floor seen" in est.reason
    assert np.isfinite(G.glass_fill(frame, start.plane, start.glass.position).ml)
