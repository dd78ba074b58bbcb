"""The amount task with nothing privileged: the camera expert locates the cup and glass and stops
the pour on the joint-torque liquid observer. Shown only what a real arm measures (every object and
liquid entry NaN), it pours the drawn amount; a read of any NaN entry fails the test."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401 - registers the env ids
from envs import expert as expert_module
from envs import expert_metering
from envs import perception as P
from envs.expert import PourExpert, expert_for
from envs.observation import OBS_LAYOUT, PROPRIO_FIELDS

SEED = 10001


def test_camera_and_torque_pour_the_amount_reading_no_privileged_entry(monkeypatch):
    reads: list[str] = []
    real = expert_module._obs

    def spy(obs, key):
        value = real(obs, key)
        if not np.all(np.isfinite(value)):
            reads.append(key)  # a NaN entry read: something privileged leaked into the plan
        return value

    monkeypatch.setattr(expert_module, "_obs", spy)
    monkeypatch.setattr(expert_metering, "_obs", spy)
    env = gym.make("ViperXPourAmount-v0", controller="servo")
    try:
        expert = expert_for(env, perception="camera", estimator="torque")
        obs, info0 = env.reset(seed=SEED)
        state, start, done = None, True, False
        while not done:
            shown = P.without_object_state(obs)
            assert np.isnan(shown[OBS_LAYOUT["fractions"]]).all() and np.isfinite(shown[-1])  # the target stays
            action, state = expert.predict(shown, state, episode_start=start)
            assert np.all(np.isfinite(action))
            start = False
            obs, _, term, trunc, info = env.step(action)
            done = term or trunc
        expert.cameras.close()
    finally:
        env.close()
    plan = state[0]
    assert reads == []
    assert {"overview/cup", "overview/glass", "wrist/cup"} <= set(plan.located)
    # The judge's truth (never shown): the amount in the glass, within the task's tolerance.
    assert info["is_success"], info
    assert abs(info["poured_ml"] - info["target_ml"]) <= 10.0
    assert not any(name in PROPRIO_FIELDS for name in ("cup_pos", "glass_pos", "fractions"))


def test_camera_metering_needs_the_torque_estimator():
    with pytest.raises(ValueError, match="estimator='torque' only"):
        PourExpert(perception="camera", cameras=object(), task="amount")


def test_the_cli_refuses_camera_metering_on_the_fractions(capsys, tmp_path):
    from envs.expert_runner import main

    out = tmp_path / "never.json"
    with pytest.raises(SystemExit) as exc:
        main(["--env", "ViperXPourAmount-v0", "--perception", "camera", "--json", str(out)])
    assert exc.value.code == 2 and not out.exists()
    assert "--perception camera on ViperXPourAmount-v0 needs --estimator torque" in capsys.readouterr().err
