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
    with pytest.raises(ValueError, match="estimator='torque', 'camera' or 'fused' only"):
        PourExpert(perception="camera", cameras=object(), task="amount")


def test_the_cli_refuses_camera_metering_on_the_fractions(capsys, tmp_path):
    from envs.expert_runner import main

    out = tmp_path / "never.json"
    with pytest.raises(SystemExit) as exc:
        main(["--env", "ViperXPourAmount-v0", "--perception", "camera", "--json", str(out)])
    assert exc.value.code == 2 and not out.exists()
    assert "--perception camera on ViperXPourAmount-v0 needs --estimator torque, camera or fused" in capsys.readouterr().err


class _Readings:
    """A scripted sensor: returns the next of ``values`` at each call (the last one after)."""

    def __init__(self, values, make):
        self.values, self.make, self.i = list(values), make, 0

    def __call__(self):
        v = self.values[min(self.i, len(self.values) - 1)]
        self.i += 1
        return self.make(v)

    # the glass source's interface
    def update(self):
        return self()

    def reset(self):
        pass


def _reading(ml):
    from envs.liquid_observer import LiquidReading

    return LiquidReading(liquid_ml=ml, valid=True, mass_kg=0.0, com_m=np.zeros(3), moving=False)


def _fill(ml):
    from envs.glass_fill import FillEstimate

    return FillEstimate(ml=ml, volume_ml=ml, mean_height_mm=0.0, seen_fraction=1.0, n_points=100)


@pytest.mark.parametrize("estimator, want", [("torque", 30.0), ("camera", 24.0), ("fused", 0.8 * 30.0 + 0.2 * 24.0)])
def test_each_estimator_reads_what_has_left_the_cup_as_documented(estimator, want):
    """By hand: the carry weighs 100 ml (readings 99, 100, 101: their median); the pour's last
    readings average 70 ml in the cup (30 ml left); the camera's last three glass estimates are
    20, 26, 24 ml (median 24, one capture every CAMERA_EVERY steps). Fused: 0.8 of the weighed and
    0.2 of the seen; with no camera estimate yet, the weighed alone."""
    from envs.expert_metering import CAMERA_EVERY, FUSED_TORQUE_WEIGHT
    from envs.expert_plan import _Plan

    assert FUSED_TORQUE_WEIGHT == 0.8
    cup = _Readings([99.0, 100.0, 101.0] + [70.0] * 20, _reading)
    glass = _Readings([20.0, 26.0, 24.0], _fill)
    expert = PourExpert(task="amount", estimator=estimator, liquid_source=cup, glass_source=glass)
    plan = _Plan()
    if estimator != "camera":
        for _ in range(3):
            expert._weigh(plan)  # the carry
    got = []
    for _ in range(3 * CAMERA_EVERY):
        got.append(expert._left_estimated(plan))
        plan.left_hist.append(got[-1])
    assert got[-1] == pytest.approx(want)
    if estimator == "fused":
        empty = PourExpert(task="amount", estimator="fused", liquid_source=_Readings([100.0, 70.0], _reading),
                           glass_source=_Readings([float("nan")], _fill))
        p = _Plan()
        empty._weigh(p)
        assert empty._left_estimated(p) == pytest.approx(30.0)  # the camera has nothing: weighed alone
