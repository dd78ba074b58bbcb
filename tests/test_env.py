"""ViperXPour-v0: registration, spaces, seeding, liquid counting, robustness, bad input."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs
from envs import OBS_LAYOUT, scene as sc
from envs.liquid import inside_container, liquid_fractions
from envs.pour_env import STATE_DIM


def make(**kw) -> gym.Env:
    return gym.make("ViperXPour-v0", **kw)


# --------------------------------------------------------------- registration
def test_registered_with_time_limit():
    spec = gym.spec("ViperXPour-v0")
    assert spec.max_episode_steps == envs.MAX_EPISODE_STEPS == 400
    env = make()
    assert env.unwrapped.dt == pytest.approx(0.04)
    env.close()


@pytest.mark.parametrize("task", envs.TASK_TABLE, ids=lambda t: t.name)
def test_the_task_table_is_what_registration_observations_and_the_expert_read(task):
    """Each row of envs.tasks.TASK_TABLE is the registered id's entry point and time limit, and the
    task's observation is the state (and proprio) layout plus the row's extra fields."""
    from envs.expert import PourExpert
    from envs.observation import PROPRIO_DIM, PROPRIO_FIELDS, STATE_FIELDS, ObsLayout

    spec = gym.spec(task.env_id)
    assert (spec.entry_point, spec.max_episode_steps) == (task.entry_point, task.max_episode_steps)
    assert envs.TASK_ENV_IDS[task.name] == task.env_id and envs.task_of(task.env_id) == task.name
    extra = sum(size for _, size, _ in task.extra_fields)
    env = gym.make(task.env_id, obs_mode="rgb", image_size=16, liquid_observer=False)
    u = env.unwrapped
    assert f"{type(u).__module__}:{type(u).__name__}" == task.entry_point and u.task_entry == task
    assert env.observation_space["proprio"].shape == (PROPRIO_DIM + extra,)
    assert u.state_dim == STATE_DIM + extra == ObsLayout.for_task(task.name).state_dim
    names = [f[0] for f in task.extra_fields]
    assert [f[0] for f in u.state_fields][len(STATE_FIELDS):] == names
    assert list(u.proprio_layout)[len(PROPRIO_FIELDS):] == names
    env.close()
    state = gym.make(task.env_id, liquid_observer=False)
    obs, _ = state.reset(seed=0)
    assert state.observation_space.shape == obs.shape == (STATE_DIM + extra,)
    state.close()
    assert PourExpert(task=task.name).obs_dim == STATE_DIM + extra


def test_step_before_reset_is_refused_clearly():
    env = envs.ViperXPourEnv()
    with pytest.raises(RuntimeError, match="call reset\\(\\) before step\\(\\)"):
        env.step(np.zeros(7, dtype=np.float32))
    env.close()


def test_make_with_module_prefix_in_fresh_process():
    code = (
        "import gymnasium as gym; e = gym.make('envs:ViperXPour-v0'); o, _ = e.reset(seed=0); "
        "print(o.shape)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
        cwd=str(__import__("pathlib").Path(envs.__file__).parent.parent),
    )
    assert out.returncode == 0, out.stderr
    assert f"({STATE_DIM},)" in out.stdout


# ------------------------------------------------------------------ checkers
@pytest.mark.parametrize("obs_mode", ["state", "rgb", "state+rgb"])
def test_gymnasium_and_sb3_check_env(obs_mode):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make(obs_mode=obs_mode, image_size=32)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=False)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    if obs_mode != "state":
        img = obs["image"]
        assert img.dtype == np.uint8 and img.shape == (32, 32, 3)
        assert img.std() > 5  # a real render, not a blank buffer
    env.close()


def test_first_image_is_the_reset_view_at_every_step():
    """With first_image the observation keeps the reset's image while the arm moves, and the next
    reset replaces it with the new scene's; the state mode has no image to keep."""
    env = make(obs_mode="rgb", image_size=32, first_image=True)
    try:
        obs, _ = env.reset(seed=3)
        assert env.observation_space.contains(obs)
        first = obs["image"].copy()
        np.testing.assert_array_equal(obs["first_image"], first)
        for _ in range(20):
            obs, *_ = env.step(np.array([1, 1, -1, 0, 1, 0, 1], np.float32))
        np.testing.assert_array_equal(obs["first_image"], first)
        assert np.abs(obs["image"].astype(int) - first).max() > 50  # the arm did move in the image
        obs, _ = env.reset(seed=4)
        np.testing.assert_array_equal(obs["first_image"], obs["image"])
        assert np.abs(obs["first_image"].astype(int) - first).max() > 50  # another layout
    finally:
        env.close()
    with pytest.raises(ValueError, match="first_image=True needs an image obs_mode"):
        make(obs_mode="state", first_image=True)
    # Off, the observation is what it always was.
    env = make(obs_mode="state+rgb", image_size=16)
    assert set(env.reset(seed=0)[0]) == {"image", "state"}
    env.close()


def test_rgb_image_size_camera_and_render_modes():
    env = make(obs_mode="rgb", image_size=(24, 40), camera="wrist_cam",
               render_mode="rgb_array", render_width=64, render_height=48)
    obs, _ = env.reset(seed=1)
    assert obs["image"].shape == (24, 40, 3)
    assert obs["proprio"].shape == (20,)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    env.close()
    env = make(render_mode="rgb_array", render_camera="closeup", render_width=64, render_height=48)
    env.reset(seed=1)
    assert env.render().shape == (48, 64, 3)
    env.close()
    env = make(render_mode="depth_array", render_width=64, render_height=48)
    env.reset(seed=1)
    depth = env.render()
    assert depth.shape == (48, 64) and np.all(np.isfinite(depth)) and depth.max() > depth.min()
    env.close()
    assert "human" not in envs.ViperXPourEnv.metadata["render_modes"]


# ------------------------------------------------------------------- seeding
def _rollout(seed: int, n: int = 25) -> list[np.ndarray]:
    env = make()
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    out = [obs]
    for _ in range(n):
        obs, *_ = env.step(rng.uniform(-1, 1, 7).astype(np.float32))
        out.append(obs)
    env.close()
    return out


def test_reset_seed_reproduces_episode_exactly():
    a, b = _rollout(7), _rollout(7)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    c = _rollout(8, n=0)
    assert not np.allclose(a[0][OBS_LAYOUT["cup_pos"]], c[0][OBS_LAYOUT["cup_pos"]])


def test_layout_within_reach_and_apart():
    env = make()
    for seed in range(12):
        obs, info = env.reset(seed=seed)
        cup, glass = obs[OBS_LAYOUT["cup_pos"]], obs[OBS_LAYOUT["glass_pos"]]
        assert 0.385 <= np.hypot(*cup[:2]) <= 0.525
        assert 0.295 <= np.hypot(*glass[:2]) <= 0.505
        assert abs(cup[1]) <= 0.5 and abs(glass[1]) <= 0.5
        assert np.linalg.norm(cup[:2] - glass[:2]) >= 0.17
        # The liquid starts in the cup, the cup and glass stand upright on the table.
        assert info["fraction_in_container"] == 1.0 and info["fraction_in_glass"] == 0.0
        assert abs(cup[2]) < 3e-3 and abs(glass[2]) < 3e-3
    env.close()


# -------------------------------------------------------------- the liquid
def test_inside_container_respects_the_body_frame():
    # A cup tipped 90 degrees about x: its axis points along world -y.
    mat = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)
    pos = np.zeros(3)
    along_axis = np.array([[0.0, -0.04, 0.0]])  # 4 cm along the tipped axis
    straight_up = np.array([[0.0, 0.0, 0.04]])  # inside only if the cup were upright
    assert inside_container(along_axis, pos, mat, 0.02, 0.08).tolist() == [True]
    assert inside_container(straight_up, pos, mat, 0.02, 0.08).tolist() == [False]


def test_fractions_of_hand_placed_particles():
    env = make(n_particles=10, liquid_ml=40.0)
    env.reset(seed=2)
    u = env.unwrapped
    m, d = u.model, u.data
    cup = d.xpos[u.cup_id].copy()
    glass = d.xpos[u.glass_id].copy()
    r = u.particle_radius
    places = (
        [glass + [(2 * r + 0.001) * k, 0.0, sc.GLASS_BOTTOM + r] for k in range(-2, 2)]  # 4 in the glass
        + [cup + [0.0, 0.0, sc.CUP_BOTTOM + r + (2 * r + 0.001) * k] for k in range(3)]  # 3 in the cup
        + [np.array([0.0, -0.45, r]), np.array([0.6, 0.5, r])]  # 2 on the table
        + [glass + [0.0, 0.2, 0.3]]  # 1 in the air, above the rim, outside both
    )
    for adr, p in zip(u.particle_qpos, places):
        d.qpos[adr : adr + 3] = p
    mujoco.mj_forward(m, d)
    fr = u._fractions()
    assert fr.in_glass == pytest.approx(0.4)
    assert fr.in_container == pytest.approx(0.3)
    assert fr.spilled == pytest.approx(0.2)
    assert fr.above_rim == pytest.approx(0.1)
    env.close()


def test_liquid_fractions_rejects_empty():
    eye = np.eye(3)
    with pytest.raises(ValueError, match="at least one particle"):
        liquid_fractions(np.zeros((0, 3)), np.zeros(3), eye, np.ones(3), eye, 0.02, 0.08, 0.04, 0.07)


def test_particles_are_named_geoms():
    env = make(n_particles=5, liquid_ml=20.0)
    m = env.unwrapped.model
    names = [m.geom(i).name for i in range(m.ngeom) if m.geom(i).name.startswith("liquid_")]
    assert names == [f"liquid_{i}" for i in range(5)]
    env.close()


# ------------------------------------------------------------ actions/reward
def test_out_of_range_actions_are_clipped():
    a, b = make(), make()
    a.reset(seed=4)
    b.reset(seed=4)
    act = np.array([5, -7, 3, -2, 9, -9, 4], dtype=np.float32)
    oa, *_ = a.step(act)
    ob, *_ = b.step(np.clip(act, -1, 1))
    np.testing.assert_array_equal(oa, ob)
    a.close()
    b.close()


def test_targets_move_by_the_documented_increment():
    env = make(reset_noise=0.0)
    obs, _ = env.reset(seed=0)
    q0 = obs[OBS_LAYOUT["qpos"]] + obs[OBS_LAYOUT["target_offset"]]
    obs, *_ = env.step(np.array([1, 0, 0, 0, 0, -1, 1], dtype=np.float32))
    q1 = obs[OBS_LAYOUT["qpos"]] + obs[OBS_LAYOUT["target_offset"]]
    np.testing.assert_allclose(q1 - q0, [0.04, 0, 0, 0, 0, -0.04], atol=1e-6)
    env.close()


def test_reward_terms_and_info_keys():
    env = make()
    env.reset(seed=5)
    _, r, *_, info = env.step(np.zeros(7, dtype=np.float32))
    assert set(info["reward_terms"]) == {
        "reach", "grasped", "lift", "over", "tilt", "in_glass", "pour", "spill", "cup_in_glass"}
    for key in ("fraction_in_glass", "fraction_in_container", "fraction_outside", "fraction_spilled",
                "liquid_ml", "poured_ml", "spilled_ml", "cup_in_glass", "is_success", "termination"):
        assert key in info
    env.close()


def test_start_grasped_holds_the_cup():
    env = make(start_grasped_prob=1.0)
    obs, info = env.reset(seed=3)
    assert info["start_grasped"]
    for _ in range(20):
        obs, _, term, trunc, info = env.step(np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float32))
    assert info["grasped"] and not term
    assert obs[OBS_LAYOUT["cup_pos"]][2] > 0.05  # still held up
    assert info["fraction_in_container"] == 1.0
    env.close()


def test_ctc_holds_still_with_small_tracking_error():
    env = make(controller="ctc")
    env.reset(seed=0)
    for _ in range(15):
        obs, *_ = env.step(np.zeros(7, dtype=np.float32))
    assert np.max(np.abs(obs[OBS_LAYOUT["target_offset"]])) < 0.01
    assert env.unwrapped.controller.track_max < 0.01
    env.close()


# --------------------------------------------------------------- robustness
def test_2000_random_steps_no_nan():
    env = make()
    env.reset(seed=11)
    env.action_space.seed(11)
    for _ in range(2000):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and np.isfinite(r)
        if term or trunc:
            env.reset()
    env.close()


def test_unstable_simulation_truncates_with_finite_obs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to ./MUJOCO_LOG.TXT
    env = make()
    obs0, _ = env.reset(seed=0)
    env.unwrapped.data.qvel[:] = 1e12  # blows up the next step
    obs, r, term, trunc, info = env.step(np.zeros(7, dtype=np.float32))
    assert trunc and not term and info["unstable"]
    assert np.all(np.isfinite(obs))
    np.testing.assert_array_equal(obs, obs0)
    env.close()


# ----------------------------------------------------------------- bad input
def test_non_finite_and_misshapen_actions_raise():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.array([0, np.nan, 0, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.array([np.inf, 0, 0, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        env.step(np.zeros(6))
    env.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"obs_mode": "pixels"}, "valid values: 'state', 'rgb', 'state\\+rgb'"),
        ({"controller": "pid"}, "valid values: 'servo', 'ctc'"),
        ({"camera": "top"}, "valid values: 'overview', 'wrist_cam'"),
        ({"render_camera": "top"}, "valid values: 'overview', 'wrist_cam', 'closeup'"),
        ({"render_mode": "human"}, "valid values: 'rgb_array', 'depth_array'"),
        ({"n_particles": 0}, "n_particles must be an integer in 1\\.\\.200"),
        ({"n_particles": 10_000}, "n_particles must be an integer in 1\\.\\.200"),
        ({"liquid_ml": -5}, "liquid_ml must be a number in 5\\.\\.105"),
        ({"image_size": 2}, "image_size"),
        ({"start_grasped_prob": 1.5}, "start_grasped_prob"),
        ({"particles": 3}, "unknown argument.*valid ones: obs_mode, controller"),
    ],
)
def test_bad_kwargs_are_refused_with_valid_choices(kwargs, match):
    with pytest.raises(ValueError, match=match):
        envs.ViperXPourEnv(**kwargs)


@pytest.mark.parametrize("camera", ["overview", "wrist_cam"])
def test_leaving_hidden_liquid_out_of_the_render_changes_no_pixel(camera):
    from envs.expert import PourExpert

    env = make(obs_mode="state+rgb", image_size=84, camera=camera, start_grasped_prob=1.0)
    u = env.unwrapped
    obs, _ = env.reset(seed=6)
    expert = PourExpert()
    state, start, compared, culled = None, True, 0, 0
    for t in range(200):
        action, state = expert.predict(obs["state"], state, episode_start=start)
        start = False
        obs, *_ = env.step(action)
        if t % 20 == 0:  # at rest, lifted, carried, tilted, pouring
            culled += len(u._hidden_liquid_geoms())
            u.cull_hidden_liquid = False
            full = u._camera_image()
            u.cull_hidden_liquid = True
            np.testing.assert_array_equal(obs["image"], full)
            compared += 1
    assert compared == 10 and culled > 0  # it did leave spheres out, and nothing showed
    env.close()
    # The cup standing on the table, liquid at rest: most spheres hidden, the image the same.
    env = make(obs_mode="rgb", image_size=84, camera=camera)
    u = env.unwrapped
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        hidden = len(u._hidden_liquid_geoms())
        u.cull_hidden_liquid = False
        full = u._camera_image()
        u.cull_hidden_liquid = True
        np.testing.assert_array_equal(obs["image"], full)
        assert camera == "wrist_cam" or hidden > 20
    env.close()
