"""The time-feature wrapper and the expert adapter that ignores it."""

from __future__ import annotations

import numpy as np
import pytest

import envs
from training.env_spec import EnvSpec
from training.experts import expert_factory_for
from training.rl.vec import make_env


def test_time_feature_counts_down_and_expert_ignores_it():
    plain = make_env(env_kwargs={"obs_mode": "state"}, monitor=False)
    timed = make_env(env_kwargs={"obs_mode": "state", "time_feature": True}, monitor=False)
    assert timed.observation_space.shape == (43,)
    o1, _ = plain.reset(seed=5)
    o2, _ = timed.reset(seed=5)
    np.testing.assert_array_equal(o1, o2[:-1])
    assert o2[-1] == 1.0
    expert_plain, expert_timed = expert_factory_for(EnvSpec())(), expert_factory_for(EnvSpec(time_feature=True))()
    s1 = s2 = None
    for t in range(1, 4):
        a1, s1 = expert_plain.predict(o1, s1, episode_start=np.array([t == 1]))
        a2, s2 = expert_timed.predict(o2, s2, episode_start=np.array([t == 1]))
        np.testing.assert_array_equal(a1, a2)  # same actions: the clock is invisible to the expert
        o1, *_ = plain.step(a1)
        o2, *_ = timed.step(a2)
        assert o2[-1] == pytest.approx(1.0 - t / envs.MAX_EPISODE_STEPS)
    plain.close()
    timed.close()
