"""Unit tests of the training pieces: behaviour cloning, normalisation from demos, atomic
checkpoints, configs, and clear errors for bad arguments."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import envs  # noqa: F401  (registers ViperXPour-v0)
from training import evaluate, train
from training.imitation import demos
from training.rl.checkpoint import CheckpointError, checkpoint_candidates, latest_checkpoint, save_checkpoint
from training.rl.config import load_config
from training.policy_io import load_policy, save_policy

torch.set_num_threads(1)


def _venv():
    return DummyVecEnv([lambda: gym.make("ViperXPour-v0", obs_mode="state")])


def _model(cls, venv):
    kw = {"policy_kwargs": {"net_arch": [64, 64]}, "seed": 0, "device": "cpu"}
    if cls is not PPO:
        kw["buffer_size"] = 1000
    return cls("MlpPolicy", venv, **kw)


@pytest.mark.parametrize("cls", [SAC, TD3, PPO])
def test_behaviour_cloning_fits_a_known_policy(cls):
    """BC must recover a known smooth map obs -> action far better than the untrained actor."""
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(2000, 42)).astype(np.float32)
    w = rng.normal(scale=0.3, size=(42, 7))
    act = (0.8 * np.tanh(obs @ w)).astype(np.float32)  # ground truth inside (-1, 1)
    venv = _venv()
    model = _model(cls, venv)
    before = np.mean((model.predict(obs, deterministic=True)[0] - act) ** 2)
    mse = demos.behaviour_clone(model, obs, act, epochs=25, batch_size=128, lr=3e-3)
    after = np.mean((model.predict(obs, deterministic=True)[0] - act) ** 2)
    assert after < 0.15 * before and after < 0.03, (before, after, mse)
    if cls is TD3:  # the target actor starts from the cloned actor
        for p, q in zip(model.actor.parameters(), model.actor_target.parameters()):
            assert torch.equal(p, q)
    venv.close()


def test_obs_stats_fitted_to_demo_observations():
    venv = _venv()
    vn = VecNormalize(venv, norm_reward=False)
    rng = np.random.default_rng(1)
    t = demos.Transitions(obs=[rng.normal(3.0, 2.0, size=(1, 42)).astype(np.float32) for _ in range(500)])
    demos.update_obs_stats(vn, [t])
    data = np.concatenate(t.obs)
    np.testing.assert_allclose(vn.obs_rms.mean, data.mean(0), atol=1e-3)
    np.testing.assert_allclose(vn.obs_rms.var, data.var(0), rtol=1e-2)
    venv.close()


def test_checkpoints_are_complete_pruned_and_pointed_to(tmp_path):
    venv = _venv()
    model = _model(TD3, venv)
    vn = VecNormalize(venv)
    for n in (100, 200, 300):
        model.num_timesteps = n
        save_checkpoint(tmp_path, model, vn, {"demo_env_steps": 7}, keep=2)
    folders = sorted(p.name for p in (tmp_path / "checkpoints").glob("step_*"))
    assert folders == ["step_000000200", "step_000000300"]
    ck = latest_checkpoint(tmp_path)
    assert ck.num_timesteps == 300 and ck.state["demo_env_steps"] == 7
    assert ck.replay_buffer.is_file() and ck.vecnormalize.is_file()
    assert not list(tmp_path.rglob("*.tmp"))  # temp files were all renamed into place
    # A pointer to a folder that is gone is reported (resuming says why it is skipped) and the
    # newest kept folder is used instead.
    (tmp_path / "checkpoints" / "latest.json").write_text(json.dumps({"folder": "step_x", "num_timesteps": 1}))
    first = checkpoint_candidates(tmp_path)[0]
    assert isinstance(first, CheckpointError) and "step_x, which does not exist" in str(first)
    assert latest_checkpoint(tmp_path).num_timesteps == 300
    venv.close()


def test_configs_load_and_reject_typos():
    for algo in ("sac", "ppo", "td3"):
        cfg = load_config(algo)
        assert cfg["algo"] == algo and cfg["demos"]["expert_episodes"] >= 0
    cfg = load_config("sac", overrides=["demos.expert_episodes=3", "hyperparameters.gamma=0.9"])
    assert cfg["demos"]["expert_episodes"] == 3 and cfg["hyperparameters"]["gamma"] == 0.9
    with pytest.raises(ValueError, match="no key 'expert_episode'"):
        load_config("sac", overrides=["demos.expert_episode=3"])
    with pytest.raises(ValueError, match="unknown algorithm 'dqn'; choose one of sac, ppo, td3"):
        load_config("dqn")


def test_train_cli_bad_arguments(tmp_path, capsys):
    assert train.main(["--algo", "a2c", "--out", str(tmp_path / "a")]) == 2
    assert "unknown algorithm 'a2c'; choose one of sac, ppo, td3" in capsys.readouterr().err
    assert train.main(["--obs", "depth", "--out", str(tmp_path / "b")]) == 2
    assert "--obs 'depth': unknown observation mode" in capsys.readouterr().err
    assert train.main(["--out", str(tmp_path / "c"), "--resume"]) == 2
    assert "run.json not found" in capsys.readouterr().err
    assert train.main(["--obs", "rgb", "--steps", "0", "--out", str(tmp_path / "d"), "--no-progress",
                       "--set", "policy_kwargs.net_arch=[8]", "--set", "hyperparameters.buffer_size=100"]) == 2
    assert "demos need obs_mode='state'" in capsys.readouterr().err


def test_evaluate_bad_arguments(tmp_path, capsys):
    assert evaluate.main(["--policy", str(tmp_path / "nope.zip"), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "policy file not found" in err and "nope.zip" in err
    # A state policy asked to run on rgb observations is refused before any episode runs.
    venv = _venv()
    model = _model(SAC, venv)
    path = tmp_path / "p.zip"
    save_policy(model, path, None, {"algo": "sac", "env_id": "envs:ViperXPour-v0",
                                    "env_kwargs": {"obs_mode": "state", "controller": "servo"}})
    venv.close()
    assert load_policy(path).meta["algo"] == "sac"
    assert evaluate.main(["--policy", str(path), "--episodes", "1", "--obs", "rgb", "--compare", ""]) == 2
    assert "observation mode mismatch" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown algorithm 'ddpg'"):
        load_policy(path, algo="ddpg")


def test_curves_plot_from_evaluation_rows(tmp_path):
    from training.rl.callbacks import EVAL_FIELDS
    from training.plot import plot_curve, plot_runs, read_evaluations

    for name, rate in (("a", 0.4), ("b", 0.6)):
        run = tmp_path / name
        run.mkdir()
        rows = [",".join(EVAL_FIELDS), f"bc,1000,0,1.0,10,{rate},0.5,0.05,10.0,300",
                f"rl,2000,1000,2.0,10,{rate + 0.1},0.6,0.04,12.0,300"]
        (run / "evaluations.csv").write_text("\n".join(rows) + "\n")
    assert [float(r["success_rate"]) for r in read_evaluations(tmp_path / "b" / "evaluations.csv")] == [0.6, 0.7]
    assert plot_curve(tmp_path / "a" / "evaluations.csv", tmp_path / "a.png").stat().st_size > 1000
    png = plot_runs({"A": tmp_path / "a", "B": tmp_path / "b"}, tmp_path / "ab.png", reference={"expert": 1.0})
    assert png.stat().st_size > 1000
    assert plot_runs({"A": tmp_path / "a"}, tmp_path / "ret.png", metric="episode_return").stat().st_size > 1000
    with pytest.raises(ValueError, match="--metric 'return'"):
        plot_runs({"A": tmp_path / "a"}, tmp_path / "x.png", metric="return")
    with pytest.raises(FileNotFoundError, match="no evaluations file"):
        read_evaluations(tmp_path / "missing.csv")
    # wall time on the x axis, in minutes of the run's own clock
    from training.plot import curve_points

    rows = read_evaluations(tmp_path / "a" / "evaluations.csv")
    assert curve_points(rows, "success_rate", "wall_time") == ([1.0 / 60, 2.0 / 60], [0.4, 0.5])
    assert curve_points(rows, "episode_return", "env_steps") == ([1000.0, 2000.0], [10.0, 12.0])
    assert plot_runs({"A": tmp_path / "a"}, tmp_path / "w.png", x="wall_time").stat().st_size > 1000
    with pytest.raises(ValueError, match="--x 'minutes'"):
        plot_runs({"A": tmp_path / "a"}, tmp_path / "y.png", x="minutes")
