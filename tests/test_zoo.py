"""The RL Zoo as an outside client: its trainer runs PPO on the pour task from the hyperparameter
file shipped in training/configs (skipped without the ``zoo`` extra)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

yaml = pytest.importorskip("yaml", reason="PyYAML (installed with optuna or rl_zoo3) reads the zoo files")

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "training" / "configs"


def test_the_zoo_files_cover_both_tasks_with_the_projects_settings():
    import json

    for algo in ("ppo", "sac"):
        zoo = yaml.safe_load((CONFIGS / f"zoo_{algo}.yaml").read_text())
        assert set(zoo) == {"ViperXPour-v0", "ViperXPourAmount-v0"}
        ours = json.loads((CONFIGS / f"{algo}.json").read_text())["hyperparameters"]
        for env_id, hp in zoo.items():
            assert hp["policy"] == "MlpPolicy" and hp["n_timesteps"] > 0, env_id
            for key, value in ours.items():
                if key != "learning_starts":  # the zoo's SAC waits for data of its own (no demonstrations)
                    assert hp[key] == value, (algo, env_id, key)
            wrapper = hp["env_wrapper"][0]["sb3_contrib.common.wrappers.TimeFeatureWrapper"]
            assert wrapper["max_steps"] == 400


def test_the_zoo_trains_ppo_through_the_config(tmp_path):
    pytest.importorskip("rl_zoo3", reason="the zoo extra (rl_zoo3) is not installed")
    env = dict(os.environ, MUJOCO_GL="egl")
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "ViperXPour-v0", "--gym-packages", "envs",
           "--conf-file", str(CONFIGS / "zoo_ppo.yaml"), "-n", "1000", "--log-folder", str(tmp_path),
           "--eval-freq", "-1", "--seed", "0", "-params", "n_envs:2", "n_steps:64", "batch_size:64"]
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    (model,) = (tmp_path / "ppo").glob("ViperXPour-v0_*/ViperXPour-v0.zip")
    from stable_baselines3 import PPO

    assert PPO.load(model, device="cpu").num_timesteps >= 1000
