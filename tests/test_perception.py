"""Camera perception (envs.perception) and the expert that plans from it.

The estimator is checked against poses placed by the test (the simulator's truth), with
the depth noise on; a missing object must be reported as missed, never as a made-up
position; and the camera expert must pour with every object and liquid entry of its
observation set to NaN.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers the env)
from envs import perception as P
from envs.expert import PourExpert
from envs.pour_env import OBS_LAYOUT, PROPRIO_FIELDS

TOL = 0.004  # m: the target is a 5 mm median; one placed scene must be well inside


@pytest.fixture(scope="module")
def scene():
    env = gym.make("ViperXPour-v0")
    env.reset(seed=7)
    u = env.unwrapped
    cam = P.RGBDCamera(u.model, seed=0)
    yield u, cam
    cam.close()
    env.close()


def _move_cup(u, pos):
    """Put the cup (upright, as it stands) at ``pos``; its liquid goes with it."""
    d = u.data
    shift = np.asarray(pos, dtype=float) - d.qpos[u.cup_qpos : u.cup_qpos + 3]
    d.qpos[u.cup_qpos : u.cup_qpos + 3] += shift
    for adr in u.particle_qpos:  # the particles are separate bodies
        d.qpos[adr : adr + 3] += shift


def _place(u, cup_xy, glass_xy):
    d = u.data
    _move_cup(u, [*cup_xy, 0.0])
    d.qpos[u.glass_qpos : u.glass_qpos + 7] = [*glass_xy, 0.0, 1, 0, 0, 0]
    mujoco.mj_forward(u.model, d)


@pytest.mark.parametrize("cup_xy, glass_xy", [((0.45, -0.2), (0.38, 0.12)), ((0.40, 0.25), (0.33, -0.1))])
def test_overview_locates_placed_cup_and_glass(scene, cup_xy, glass_xy):
    u, cam = scene
    _place(u, cup_xy, glass_xy)
    est = P.estimate(cam.capture(u.data, "overview"))
    assert est.cup.found and est.glass.found, (est.cup.reason, est.glass.reason)
    np.testing.assert_allclose(est.cup.position, [*cup_xy, 0.0], atol=TOL)
    np.testing.assert_allclose(est.glass.position, [*glass_xy, 0.0], atol=TOL)


def test_missing_objects_are_reported_missed(scene):
    u, cam = scene
    # Cup and glass far off the table, out of view: nothing may be made up.
    _place(u, (0.45, -0.2), (0.38, 0.12))
    _move_cup(u, [3.0, 3.0, -0.7])
    mujoco.mj_forward(u.model, u.data)
    est = P.estimate(cam.capture(u.data, "overview"))
    assert not est.cup.found and np.all(np.isnan(est.cup.position)) and est.cup.reason
    assert est.glass.found  # the glass alone is still found
    u.data.qpos[u.glass_qpos : u.glass_qpos + 3] = [-3.0, 3.0, -0.7]
    mujoco.mj_forward(u.model, u.data)
    est = P.estimate(cam.capture(u.data, "overview"))
    assert not est.glass.found and np.all(np.isnan(est.glass.position))
    stats = P.error_stats_with_misses([1.0, None, float("nan")])
    assert stats["n_missed"] == 2 and stats["max"] == P.MISS_MM and stats["n"] == 3


def test_depth_sees_through_the_glass_and_noise_grows_with_distance_squared(scene):
    u, cam = scene
    _place(u, (0.45, -0.2), (0.38, 0.12))
    clean = P.RGBDCamera(u.model, noise=P.NOISE_FREE)
    f = clean.capture(u.data, "overview", with_truth=True)
    clean.close()
    glass = np.isin(f.truth_seg, np.flatnonzero(u.model.geom_bodyid == u.glass_id))
    h = P.points_of(f)[..., 2]
    assert glass.sum() > 500
    # Through the glass the depth sees the table behind it (z = 0), not the glass.
    assert np.median(np.abs(h[glass])) < 1e-3
    # The noise model: sigma_1m at 1 m, 4x at 2 m.
    flat = np.ones((200, 200))
    for dist in (1.0, 2.0):
        z = cam._noisy(flat * dist, flat * dist, np.zeros_like(flat, dtype=bool))
        assert np.nanstd(z) == pytest.approx(P.DepthNoise().sigma_1m * dist**2, rel=0.1)


def test_without_object_state_keeps_only_proprioception():
    obs = np.arange(42, dtype=np.float32)
    out = P.without_object_state(obs)
    for name, sl in OBS_LAYOUT.items():
        assert np.all(np.isnan(out[sl])) == (name not in PROPRIO_FIELDS), name
    assert np.all(np.isfinite(obs))  # the input is not changed


def test_camera_expert_refuses_what_it_cannot_do():
    with pytest.raises(ValueError, match="cameras="):
        PourExpert(perception="camera")
    with pytest.raises(ValueError, match="estimator='torque', 'camera' or 'fused' only"):
        PourExpert(perception="camera", cameras=object(), task="amount")  # the fractions are no camera's
    with pytest.raises(ValueError, match="unknown perception"):
        PourExpert(perception="lidar")


def test_camera_expert_pours_with_object_state_nan():
    env = gym.make("ViperXPour-v0", controller="servo")
    cams = P.EnvCameras(env, seed=5)
    expert = PourExpert("servo", perception="camera", cameras=cams)
    obs, _ = env.reset(seed=5)
    state, start, done = None, True, False
    while not done:
        action, state = expert.predict(P.without_object_state(obs), state, episode_start=start)
        start = False
        obs, _, term, trunc, info = env.step(action)
        done = term or trunc
    plan = state[0]
    env.close()
    cams.close()
    assert info["is_success"], info
    assert {"overview/cup", "overview/glass", "wrist/cup"} <= set(plan.located)


def test_calibrated_pose_is_the_cameras_pose_and_randomisation_moves_only_the_render():
    env = gym.make("ViperXPour-v0", visual_randomization=True)
    plain = gym.make("ViperXPour-v0")
    u, v = env.unwrapped, plain.unwrapped
    env.reset(seed=11)
    plain.reset(seed=11)
    # Same layout either way (the visual draws come last).
    np.testing.assert_array_equal(u.data.xpos[u.cup_id], v.data.xpos[v.cup_id])
    cam = P.RGBDCamera(v.model, calibration=v.nominal_cameras)
    for name in ("overview", "wrist_cam"):
        i = v.model.camera(name).id
        pos, mat = cam.pose(v.data, i)
        np.testing.assert_allclose(pos, v.data.cam_xpos[i], atol=1e-9)
        np.testing.assert_allclose(mat.ravel(), v.data.cam_xmat[i], atol=1e-9)
        # With the option on, the rendered camera is off its calibration by at most
        # 5 mm and 0.5 deg, and not by nothing.
        cal = P.RGBDCamera(u.model, calibration=u.nominal_cameras)
        pos_n, mat_n = cal.pose(u.data, i)
        shift = np.linalg.norm(u.data.cam_xpos[i] - pos_n)
        angle = np.degrees(np.arccos(np.clip((np.trace(mat_n.T @ u.data.cam_xmat[i].reshape(3, 3)) - 1) / 2, -1, 1)))
        assert 0.0 < shift <= 0.005 + 1e-9 and 0.0 < angle <= 0.5 + 1e-6
        cal.close()
    assert not np.allclose(u.model.mat_rgba, v.model.mat_rgba)
    cam.close()
    env.close()
    plain.close()


def test_cli_camera_json_carries_success_and_localisation(tmp_path):
    import json

    from envs.expert_runner import main

    out = tmp_path / "camera.json"
    assert main(["--perception", "camera", "--episodes", "1", "--seed", "3", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["perception"] == "camera" and 0.0 <= res["success_rate"] <= 1.0
    loc = res["localisation_error_mm"]
    assert loc["n"] == 2 and loc["n_missed"] == 0 and loc["p95"] < 5.0, loc
    assert set(res["localisation_error_mm_by"]) >= {"overview/cup", "overview/glass", "wrist/cup"}
    with pytest.raises(SystemExit):  # the amount task meters from the liquid: refused
        main(["--perception", "camera", "--env", "ViperXPourAmount-v0", "--episodes", "1"])
