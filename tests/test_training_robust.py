"""Training and evaluation under damaged or incomplete files and bad overrides (issue 11:
defect 3 and the training items of defect 10). No training runs here: small models only."""

from __future__ import annotations

import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import TD3
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import envs  # noqa: F401  (registers ViperXPour-v0)
from training import evaluate, train
from training.rl import train_run
from training.rl.checkpoint import Checkpoint, CheckpointError, checkpoint_candidates, latest_checkpoint, save_checkpoint
from training.rl.config import load_config
from training.policy_io import POLICY_DIR, load_policy

torch.set_num_threads(1)
SHIPPED = POLICY_DIR / "sac_state_servo"


def _venv():
    return DummyVecEnv([lambda: gym.make("ViperXPour-v0", obs_mode="state")])


def _copy_policy(tmp_path, with_stats: bool):
    for suffix in (".zip", ".json") + ((".vecnormalize.pkl",) if with_stats else ()):
        shutil.copyfile(SHIPPED.with_name(SHIPPED.name + suffix), tmp_path / f"p{suffix}")
    return tmp_path / "p.zip"


# ---------------------------------------------------------------- defect 3
def test_policy_without_its_normalisation_is_refused(tmp_path, capsys):
    path = _copy_policy(tmp_path, with_stats=False)
    with pytest.raises(FileNotFoundError, match=r"trained with observation/reward normalisation .*/p.vecnormalize.pkl is missing"):
        load_policy(path)
    assert evaluate.main(["--policy", str(path), "--episodes", "1", "--compare", ""]) == 2
    err = capsys.readouterr().err
    assert "p.vecnormalize.pkl is missing" in err and "Traceback" not in err


def test_damaged_normalisation_file_is_named(tmp_path, capsys):
    path = _copy_policy(tmp_path, with_stats=True)
    (tmp_path / "p.vecnormalize.pkl").write_bytes(b"\x80\x04garbage")
    assert evaluate.main(["--policy", str(path), "--episodes", "1", "--compare", ""]) == 2
    err = capsys.readouterr().err
    assert "p.vecnormalize.pkl are damaged or not a VecNormalize pickle" in err and "Traceback" not in err


# ---------------------------------------------------------------- checkpoints
@pytest.fixture
def three_checkpoints(tmp_path):
    venv = _venv()
    model = TD3("MlpPolicy", venv, policy_kwargs={"net_arch": [16]}, buffer_size=200, seed=0, device="cpu")
    vn = VecNormalize(venv)
    for n in (100, 200, 300):
        model.num_timesteps = n
        save_checkpoint(tmp_path, model, vn, {"demo_env_steps": 7}, keep=2)
    yield tmp_path, venv
    venv.close()


def _cfg():
    return {"normalize": {"obs": True, "reward": False, "clip_obs": 10.0}, "hyperparameters": {}}


def test_damaged_latest_model_falls_back_to_the_older_kept_one(three_checkpoints):
    run, venv = three_checkpoints
    latest = run / "checkpoints" / "step_000000300" / "model.zip"
    latest.write_bytes(latest.read_bytes()[:500])  # truncated by a full disk, say
    cands = checkpoint_candidates(run)
    assert isinstance(cands[0], CheckpointError) and "step_000000300/model.zip is damaged" in str(cands[0])
    assert latest_checkpoint(run).num_timesteps == 200


@pytest.mark.parametrize("victim", ["replay_buffer.pkl", "vecnormalize.pkl"])
def test_damaged_pickle_in_latest_is_skipped_on_resume(three_checkpoints, victim, capsys):
    run, venv = three_checkpoints
    (run / "checkpoints" / "step_000000300" / victim).write_bytes(b"not a pickle")
    ckpt, vecnorm, model = train_run._load_newest_usable(checkpoint_candidates(run), _cfg(), venv, "td3", "cpu", run)
    assert ckpt.folder.name == "step_000000200" and model.num_timesteps == 200
    assert isinstance(vecnorm, VecNormalize)
    err = capsys.readouterr().err
    assert f"step_000000300/{victim}" in err and "damaged" in err
    assert "resuming from the older step_000000200" in err and "Traceback" not in err


def test_no_usable_checkpoint_is_a_clear_error(three_checkpoints):
    run, venv = three_checkpoints
    for folder in (run / "checkpoints").glob("step_*"):
        (folder / "replay_buffer.pkl").write_bytes(b"")
    with pytest.raises(ValueError, match=r"--resume: no usable checkpoint in .*replay_buffer.pkl is damaged"):
        train_run._load_newest_usable(checkpoint_candidates(run), _cfg(), venv, "td3", "cpu", run)
    (run / "checkpoints" / "latest.json").write_text("{garbage")  # a damaged pointer is not fatal
    assert [c.num_timesteps for c in checkpoint_candidates(run) if isinstance(c, Checkpoint)] == [300, 200]


def test_resume_cli_with_a_damaged_checkpoint_gives_a_message(tmp_path, capsys):
    run = tmp_path / "run"
    (run / "checkpoints" / "step_000000010").mkdir(parents=True)
    (run / "checkpoints" / "step_000000010" / "model.zip").write_bytes(b"PK\x03\x04 truncated")
    (run / "checkpoints" / "latest.json").write_text(json.dumps({"folder": "step_000000010", "num_timesteps": 10}))
    (run / "run.json").write_text(json.dumps({"args": dict(train_run.DEFAULTS, steps=10, n_envs=1)}))
    assert train.main(["--out", str(run), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "no usable checkpoint" in err and "model.zip is damaged" in err and "Traceback" not in err


# ---------------------------------------------------------------- --set types
@pytest.mark.parametrize("item, match", [
    ("demos.expert_episodes=abc", r"demos.expert_episodes must be an integer like the config's 240, got a string \"abc\""),
    ("demos.bc_epochs=2.5", r"demos.bc_epochs must be an integer .* got a number 2.5"),
    ("normalize.obs=1", r"normalize.obs must be true/false .* got an integer 1"),
    ("hyperparameters.learning_rate=fast", r"hyperparameters.learning_rate must be a number .* got a string \"fast\""),
    ("policy_kwargs.net_arch=[256", r"policy_kwargs.net_arch must be a list .* got a string \"\[256\""),
])
def test_override_of_the_wrong_type_is_refused(item, match):
    with pytest.raises(ValueError, match=match):
        load_config("sac", overrides=[item])


def test_overrides_of_the_right_type_still_apply():
    cfg = load_config("sac", overrides=["reward_scale=2", "hyperparameters.ent_coef=0.1",
                                        "hyperparameters.buffer_size=100", "demos.expert_noise_std=0",
                                        "policy_kwargs.net_arch={\"pi\": [8], \"qf\": [8]}"])
    assert cfg["reward_scale"] == 2 and cfg["hyperparameters"]["ent_coef"] == 0.1
    assert cfg["hyperparameters"]["buffer_size"] == 100 and cfg["demos"]["expert_noise_std"] == 0
    assert cfg["policy_kwargs"]["net_arch"] == {"pi": [8], "qf": [8]}  # SB3 takes a list or a dict


def test_train_cli_bad_override_type_gives_a_message(tmp_path, capsys):
    assert train.main(["--out", str(tmp_path / "r"), "--set", "demos.expert_episodes=abc"]) == 2
    err = capsys.readouterr().err
    assert "demos.expert_episodes must be an integer" in err and "Traceback" not in err


# ---------------------------------------------------------------- demo-stage interrupt
def test_same_command_again_after_a_demo_stage_interrupt_uses_the_same_seeds(tmp_path, monkeypatch):
    seeds = []

    def fake_vec_env(env, env_kwargs=None, n_envs=1, seed=0, reward_scale=1.0, envs_per_worker=1):
        seeds.append(seed)
        raise KeyboardInterrupt  # as if Ctrl-C arrived during the expert demos

    monkeypatch.setattr(train_run, "make_vec_env", fake_vec_env)
    run = tmp_path / "run"
    argv = ["--out", str(run), "--seed", "5", "--no-progress"]
    assert train.main(argv) == 130
    (run / "sb3_logs" / "session_0").mkdir(parents=True)  # what the interrupted attempt left
    assert train.main(argv) == 130
    assert seeds == [5, 5]


# ---------------------------------------------------------------- curriculum starts
def test_a_curriculum_start_trains_but_is_not_what_is_evaluated(tmp_path, monkeypatch):
    """start_grasped_prob eases training only: the evaluations and the saved policy's env are the
    task itself (the curriculum is kept apart, as train_env_kwargs)."""
    seen = {}

    class Stop(Exception):
        pass

    class FakeEvaluator:
        def __init__(self, run_dir, make_eval_env, episodes, seed, meta, on_row=None):
            env = make_eval_env()
            seen["eval_prob"] = env.unwrapped.start_grasped_prob
            env.close()
            seen["meta"] = meta
            raise Stop

    monkeypatch.setattr(train_run, "Evaluator", FakeEvaluator)
    req = train.parse_args(["--algo", "sac", "--out", str(tmp_path / "run"), "--steps", "10", "--n-envs", "1",
                            "--set", "demos.expert_episodes=0", "--set", "env_kwargs.start_grasped_prob=0.5",
                            "--no-progress"])
    with pytest.raises(Stop):
        train_run.run_training(req)
    assert seen["eval_prob"] == 0.0
    assert "start_grasped_prob" not in seen["meta"]["env_kwargs"]
    assert seen["meta"]["train_env_kwargs"]["start_grasped_prob"] == 0.5
