"""The liquid observer's two stages for robot-like (slow, noisy) readings: the regressor lagged
like the residual, and the Kalman filter that lets the held mass change only while the cup
can pour. Synthetic readings with a known truth for the filter; a cup held in the gripper of
the simulated arm, the simulator's count as the truth, for the regressor."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the envs)
from dynamics.observer import PourMassFilter

K = 3.0  # 1/s, the observer's gain with robot-like readings
DT = 0.04  # s, the env step
ONSET = np.radians(29.0)
UPRIGHT, TILTED = 0.0, np.radians(80.0)


def _run(f: PourMassFilter, readings, tilts, std: float) -> np.ndarray:
    out = [f.step(mass=readings[0], std=std, tilt=tilts[0], dt=DT, start=True)]
    for z, t in zip(readings[1:], tilts[1:]):
        out.append(f.step(mass=z, std=std, tilt=t, dt=DT))
    return np.array(out)


def _first_order(readings) -> np.ndarray:
    """The first-order low-pass of the observer's bandwidth, over the env steps."""
    a = 1.0 - np.exp(-K * DT)
    y, out = readings[0], []
    for z in readings:
        y += a * (z - y)
        out.append(y)
    return np.array(out)


def test_pour_filter_averages_an_upright_cup_down_to_its_noise_over_root_n():
    """A constant mass read with white noise while the cup is upright: the filter is the mean of
    all the readings (its error σ/√N), far below the first-order filter's steady error."""
    rng = np.random.default_rng(0)
    m0, sigma, n, runs = 0.16, 0.015, 100, 300
    err_kf, err_lp = [], []
    for _ in range(runs):
        z = m0 + sigma * rng.standard_normal(n)
        err_kf.append(_run(PourMassFilter(onset=ONSET, rate=3e-5, lag=K), z, np.full(n, UPRIGHT), sigma)[-1] - m0)
        err_lp.append(_first_order(z)[-1] - m0)
    rms_kf, rms_lp = np.sqrt(np.mean(np.square(err_kf))), np.sqrt(np.mean(np.square(err_lp)))
    assert rms_kf == pytest.approx(sigma / np.sqrt(n), rel=0.2)
    assert rms_kf < 0.5 * rms_lp


def test_pour_filter_follows_the_mass_only_while_the_cup_can_pour():
    """The same falling readings (40 g over 2 s, noise-free) are followed when the cup is tilted
    past the onset and ignored when it is upright (an upright cup cannot lose liquid)."""
    n = 150
    t = np.arange(n) * DT
    mass = 0.16 - 0.02 * np.clip(t - 1.0, 0.0, 2.0)  # falls from 1 s to 3 s
    est_t = _run(PourMassFilter(onset=ONSET, rate=3e-5), mass, np.full(n, TILTED), 0.01)
    est_u = _run(PourMassFilter(onset=ONSET, rate=3e-5), mass, np.full(n, UPRIGHT), 0.01)
    assert abs(est_t[-1] - mass[-1]) < 0.003  # followed the pour to within 3 g
    # Upright: the readings are taken for noise about one mass, whose estimate is their mean.
    assert est_u[-1] == pytest.approx(np.mean(mass[1:]), abs=0.001)
    assert est_u[-1] - mass[-1] > 0.01
    # The process noise outlasts the tilt by `hold`: a drop just after the tilt ends is
    # followed, one long after it is not.
    tilt = np.where(t < 2.0, TILTED, UPRIGHT)
    for drop_at, followed in ((2.3, True), (4.0, False)):
        z = np.where(t < drop_at, 0.16, 0.14)
        est = _run(PourMassFilter(onset=ONSET, rate=3e-4, hold=1.0), z, tilt, 0.01)
        assert (abs(est[-1] - 0.14) < 0.005) == followed, (drop_at, est[-1])


def test_pour_filter_with_the_observer_lag_leads_its_lagged_readings():
    """Readings that see a falling mass through the observer's first-order lag: the filter
    that models the lag (state (m, m_F)) estimates the mass itself, nearer than the one that
    takes the readings at face value (which lags with them)."""
    n = 100
    t = np.arange(n) * DT
    mass = 0.16 - 0.015 * t  # a steady pour, 15 g/s
    lagged = _first_order(mass)
    err = {}
    for lag in (None, K):
        est = _run(PourMassFilter(onset=ONSET, rate=1e-3, lag=lag), lagged, np.full(n, TILTED), 0.002)
        err[lag] = np.mean(np.abs(est[50:] - mass[50:]))
    assert err[K] < 0.5 * err[None]
    assert err[None] == pytest.approx(0.015 / K, rel=0.3)  # the first-order lag of a ramp: slope / K


def test_pour_filter_refuses_bad_settings():
    with pytest.raises(ValueError, match="PourMassFilter"):
        PourMassFilter(onset=ONSET, rate=-1.0)
    with pytest.raises(ValueError, match="PourMassFilter"):
        PourMassFilter(onset=ONSET, rate=1e-5, lag=0.0)


def test_pour_onset_is_the_design_fills_rim_angle():
    """29 degrees for the 100 ml task; an emptier cup tilts further before it spills."""
    from envs.liquid_observer import pour_onset

    onsets = {}
    for liquid in (100.0, 60.0):
        env = gym.make("ViperXPourAmount-v0", liquid_ml=liquid)
        onsets[liquid] = np.degrees(pour_onset(env.unwrapped))
        env.close()
    assert onsets[100.0] == pytest.approx(28.8, abs=1.0)
    assert onsets[60.0] > onsets[100.0] + 10.0


def test_stages_are_on_with_robot_like_readings_only():
    """Exact readings (the torque expert's) keep the fast observer's plain fit."""
    from envs.liquid_observer import JointSensor, LiquidObserver

    env = gym.make("ViperXPourAmount-v0")
    u = env.unwrapped
    assert not u.liquid_observer.lagged_regressor and u.liquid_observer.mass_filter is None
    lo = LiquidObserver(u, sensor=JointSensor(), gain=K)
    assert lo.lagged_regressor and lo.mass_filter is not None and lo.mass_filter.lag == K
    env.close()


def _carry_errors(lagged: bool) -> np.ndarray:
    """|observed - counted| ml on the valid moving steps while the expert lifts and carries the
    cup, until it tilts it to the pour onset (nothing has left the cup: the truth is the fill),
    read by the slow observer (K = 3 /s) on noise-free torques (the robot-like encoder and
    velocity readings). The cup's tilt is the simulator's (the test's truth)."""
    from envs.expert import expert_for
    from envs.liquid_observer import JointSensor, LiquidObserver, pour_onset

    env = gym.make("ViperXPourAmount-v0", controller="ctc")
    u = env.unwrapped
    u.liquid_observer = LiquidObserver(u, sensor=JointSensor(torque_noise=0.0), gain=K,
                                       lagged_regressor=lagged, pour_filter=False)
    expert = expert_for(env)
    obs, info = env.reset(seed=0)
    onset = pour_onset(u)
    state, start, errs = None, True, []
    for _ in range(400):
        action, state = expert.predict(obs, state, episode_start=start)
        start = False
        obs, _, term, trunc, info = env.step(action)
        assert not (term or trunc)
        if np.arccos(u.data.xmat[u.cup_id][8]) > onset:
            break
        if info["observed_liquid_valid"] and info["arm_moving"]:
            assert info["cup_ml"] == 100.0
            errs.append(abs(info["observed_liquid_ml"] - info["cup_ml"]))
    env.close()
    assert len(errs) > 30
    return np.array(errs)


def test_lagged_regressor_weighs_a_carried_cup_without_the_observers_lag():
    """The slow observer's residual is the cup's load low-passed: fitted against the regressor
    of the present pose it lags the lift and carry, against the regressor low-passed alike
    (and restarted with the observer at the lift) it does not."""
    plain, lagged = _carry_errors(False), _carry_errors(True)
    assert np.median(lagged) < 4.0
    assert np.median(lagged) < 0.5 * np.median(plain), (np.median(lagged), np.median(plain))


def test_noisy_observer_with_its_stages_beats_it_without_on_a_tuning_pour():
    """One expert pour (tuning seed 0, ctc) read through the robot-like sensors: both stages
    lower the moving median of |observed - counted|, and the result says which ran."""
    from envs.liquid_observer import JointSensor
    from envs.observer_eval import evaluate

    res = {}
    for on in (False, True):
        kw = {"sensor": JointSensor(seed=0), "gain": K, "lagged_regressor": on, "pour_filter": on}
        res[on] = evaluate(1, 0, "ctc", observer_kwargs=kw, trace_episode=None)
    assert res[True]["observer"]["lagged_regressor"] and res[True]["observer"]["pour_filter"]["lag_per_s"] == K
    assert res[False]["observer"]["pour_filter"] is None
    assert res[True]["coverage"]["min"] > 0.95
    assert res[True]["error_moving_ml"]["median"] < res[False]["error_moving_ml"]["median"] - 2.0, (
        res[True]["error_moving_ml"], res[False]["error_moving_ml"])
