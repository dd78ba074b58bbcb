"""``training.load_policy``: a shipped policy acting on a plain ``gymnasium.make`` env, with its
time feature, normalisation and image size inside, acts exactly as it does behind the training
wrappers (the project's own evaluation path), and pours."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import envs  # noqa: F401 - registers the env ids
import training
from training.env_spec import EnvSpec

th.set_num_threads(1)


def _wrapped_actions(policy, seed: int, steps: int) -> np.ndarray:
    """The actions of the same saved policy in the env its metadata builds (time feature wrapper
    and all), as training.evaluate runs it."""
    env = EnvSpec.from_meta(policy.meta).make(monitor=False)
    try:
        obs, _ = env.reset(seed=seed)
        out = []
        for _ in range(steps):
            a, _ = policy.saved.predict(obs, deterministic=True)
            out.append(a)
            obs, *_ = env.step(a)
    finally:
        env.close()
    return np.array(out)


def test_the_state_policy_pours_on_a_bare_env_as_behind_its_wrappers():
    policy = training.load_policy("sac_state_servo")
    env = gym.make("ViperXPour-v0")  # nothing but the env: 42 values, no time feature, unscaled
    try:
        obs, _ = env.reset(seed=10000)
        policy.reset()
        actions, done = [], False
        while not done:
            a, _ = policy.predict(obs)
            actions.append(a)
            obs, _, term, trunc, info = env.step(a)
            done = term or trunc
    finally:
        env.close()
    assert info["is_success"], info
    np.testing.assert_allclose(np.array(actions[:80]), _wrapped_actions(policy, 10000, 80), atol=1e-6)
    # The clock: a second episode after reset() acts as the first did.
    env = gym.make("ViperXPour-v0")
    try:
        obs, _ = env.reset(seed=10000)
        policy.reset()
        np.testing.assert_allclose(policy.predict(obs)[0], actions[0], atol=1e-6)
        obs, _ = env.reset(seed=10000)
        assert not np.allclose(policy.predict(obs)[0], actions[0], atol=1e-6)  # the clock ran on
        assert np.allclose(policy.predict(obs, episode_start=np.array([True]))[0], actions[0], atol=1e-6)
    finally:
        env.close()


def test_the_image_policy_acts_on_a_bare_env_as_behind_its_wrappers():
    policy = training.load_policy("bc_rgb_servo")
    assert policy.env_kwargs["image_size"] == 112 and policy.image_size == (112, 112)
    env = gym.make("ViperXPour-v0", **policy.env_kwargs)
    try:
        obs, _ = env.reset(seed=10000)
        policy.reset()
        actions = []
        for _ in range(25):
            a, _ = policy.predict(obs)
            actions.append(a)
            obs, *_ = env.step(a)
    finally:
        env.close()
    np.testing.assert_allclose(np.array(actions), _wrapped_actions(policy, 10000, 25), atol=1e-5)
    # Another render size is resized to the policy's (an approximation: documented).
    small = gym.make("ViperXPour-v0", obs_mode="rgb", image_size=64)
    try:
        obs, _ = small.reset(seed=10000)
        a, _ = policy.predict(obs, episode_start=True)
    finally:
        small.close()
    assert a.shape == (7,) and np.all(np.isfinite(a))


def test_a_missing_policy_names_the_shipped_ones():
    with pytest.raises(FileNotFoundError, match="sac_state_servo"):
        training.load_policy("no_such_policy")
