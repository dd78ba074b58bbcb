"""joint_sensor=: the arm's joints read as its Dynamixel servos report them (envs.joint_sensor)."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the ids)
from dynamics.identification.robot_log import VELOCITY_UNIT
from envs.joint_sensor import TICK
from envs.liquid_observer import NOISY_GAIN, JointSensor
from envs.pour_amount_env import ViperXPourAmountEnv
from envs.pour_env import ViperXPourEnv
from envs.tasks import AMOUNT_ENV_ID, ENV_ID

JOINT_FIELDS = ("qpos", "qvel", "target_offset")


def _rollout(env_id: str, seed: int = 3, n: int = 6, **kw) -> tuple[gym.Env, list[np.ndarray], list[float], list[dict]]:
    """``n`` steps of fixed random actions after ``reset(seed=seed)``: (env, observations, rewards, infos)."""
    env = gym.make(env_id, **kw).unwrapped
    obs, info = env.reset(seed=seed)
    out, rewards, infos = [obs], [], [info]
    for a in np.random.default_rng(0).uniform(-1, 1, (n, 7)):
        obs, r, _, _, info = env.step(a)
        out.append(obs)
        rewards.append(r)
        infos.append(info)
    return env, out, rewards, infos


def _on_grid(x: np.ndarray, unit: float) -> bool:
    """Every entry of ``x`` (float32) a multiple of ``unit``, to float32's resolution."""
    k = np.asarray(x, float) / unit
    return bool(np.all(np.abs(k - np.round(k)) < 1e-3))


@pytest.mark.parametrize("env_id", [ENV_ID, AMOUNT_ENV_ID])
def test_dynamixel_reads_the_joints_on_the_servo_grid_and_changes_nothing_else(env_id):
    exact, ex_obs, ex_r, ex_info = _rollout(env_id)
    robot, dx_obs, dx_r, dx_info = _rollout(env_id, joint_sensor="dynamixel")
    lay = exact.obs_layout
    assert robot.obs_layout == lay
    joint = np.zeros(exact.state_dim, dtype=bool)
    for name in JOINT_FIELDS:
        joint[lay[name]] = True
    moved = 0
    for e, d in zip(ex_obs, dx_obs):
        q, qd = d[lay["qpos"]], d[lay["qvel"]]
        assert _on_grid(q, TICK) and _on_grid(qd, VELOCITY_UNIT)
        assert np.all(np.abs(q - e[lay["qpos"]]) <= 0.5 * TICK + 1e-6)
        assert np.all(np.abs(qd - e[lay["qvel"]]) <= 0.5 * VELOCITY_UNIT + 1e-6)
        # target_offset: the same targets less the read angles
        np.testing.assert_allclose(d[lay["target_offset"]] + q, e[lay["target_offset"]] + e[lay["qpos"]], atol=1e-6)
        np.testing.assert_array_equal(d[~joint], e[~joint])  # the privileged parts, bit for bit
        moved += int(np.any(q != e[lay["qpos"]]))
    assert moved == len(ex_obs)  # the readings are rounded, not the exact ones
    assert dx_r == ex_r
    for a, b in zip(ex_info, dx_info):
        for k in ("is_success", "fraction_in_glass", "poured_ml", "grasped", "termination", "reward_terms"):
            assert a.get(k) == b.get(k), k
    np.testing.assert_array_equal(robot.data.qpos, exact.data.qpos)  # the same physics


def test_the_default_is_bit_identical_to_leaving_the_argument_out():
    _, base_obs, base_r, base_info = _rollout(ENV_ID)
    env, obs, r, info = _rollout(ENV_ID, joint_sensor="exact")
    assert env.liquid_observer.sensor is None
    assert r == base_r
    for a, b in zip(base_obs, obs):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(base_info, info):
        assert a["observed_mass_kg"] == b["observed_mass_kg"]
        np.testing.assert_array_equal(a["observed_com_m"], b["observed_com_m"])


def test_the_argument_travels_in_the_env_kwargs():
    assert "joint_sensor" in ViperXPourEnv._KWARGS and "joint_sensor" in ViperXPourAmountEnv._KWARGS
    env = gym.make(AMOUNT_ENV_ID, joint_sensor="dynamixel", liquid_observer=False)
    assert env.unwrapped.joint_sensor == "dynamixel"
    env.close()


@pytest.mark.parametrize("value", ["noisy", "Dynamixel", 1, None])
def test_a_bad_joint_sensor_is_refused_naming_it(value):
    with pytest.raises(ValueError) as exc:
        ViperXPourEnv(joint_sensor=value, liquid_observer=False)
    assert "joint_sensor" in str(exc.value) and repr(value) in str(exc.value)


def _noise(env: ViperXPourEnv, seed: int | None) -> np.ndarray:
    """The torques the liquid observer read during one step after ``reset(seed=seed)``, N·m (frame_skip, 6)."""
    env.reset(seed=seed)
    a = np.zeros(7)
    env.step(a)
    return env.liquid_observer._tau[:env.frame_skip].copy()


def test_the_observer_reads_noisy_torques_seeded_by_the_episode():
    env = ViperXPourEnv(joint_sensor="dynamixel")
    obs = env.liquid_observer
    assert obs.sensor is not None and obs.sensor.torque_noise == JointSensor().torque_noise > 0
    assert float(obs.observer.gain[0]) == NOISY_GAIN
    first = _noise(env, 5)
    np.testing.assert_array_equal(_noise(env, 5), first)  # the same seed: the same readings
    six = _noise(env, 6)
    assert not np.array_equal(six, first)  # another seed: other noise
    seed_six = obs.sensor.seed
    next_episode = _noise(env, None)  # the unseeded reset after seed 6: its own noise ...
    assert obs.sensor.seed != seed_six
    again = ViperXPourEnv(joint_sensor="dynamixel")
    _noise(again, 6)
    np.testing.assert_array_equal(_noise(again, None), next_episode)  # ... the same after the same seed
    exact = ViperXPourEnv()
    # the exact torques differ from the noisy ones by more than the torque quantum alone
    assert np.max(np.abs(_noise(exact, 5) - first)) > 0.01


def test_a_copy_reads_on_as_the_original():
    env = ViperXPourEnv(joint_sensor="dynamixel")
    env.reset(seed=2)
    env.step(np.zeros(7))
    for twin in (copy.deepcopy(env), pickle.loads(pickle.dumps(env))):
        a = np.full(7, 0.3)
        mine, theirs = env.step(a), twin.step(a)
        np.testing.assert_array_equal(mine[0], theirs[0])
        k = env.frame_skip  # the readings of the step just taken
        np.testing.assert_array_equal(env.liquid_observer._tau[:k], twin.liquid_observer._tau[:k])
        env.reset(seed=2)
        env.step(np.zeros(7))


def test_the_observer_weighs_a_held_cup_from_robot_like_readings():
    env = ViperXPourEnv(joint_sensor="dynamixel", start_grasped_prob=1.0)
    _, info = env.reset(seed=1)
    assert info["start_grasped"]
    hold = np.zeros(7)
    hold[6] = -1.0
    for _ in range(50):  # 2 s, holding still
        _, _, _, _, info = env.step(hold)
    assert info["observed_liquid_valid"]
    assert abs(info["observed_liquid_ml"] - info["cup_ml"]) < 25.0, (info["observed_liquid_ml"], info["cup_ml"])
