"""Training pipeline smoke tests on the real env: each algorithm trains a few hundred steps,
checkpoints, resumes with its replay buffer, survives Ctrl-C, and its saved policy acts."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback

from training.rl.checkpoint import latest_checkpoint
from training.policy_io import load_policy
from training.train import parse_args, run_training
from training.env_spec import EnvSpec

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]

# Small everything: few steps, tiny networks, quick eval; the pipeline is what is under test.
SMOKE = ["--set", "demos.expert_episodes=0", "--set", "eval.freq=100", "--set", "eval.episodes=1",
         "--set", "env_kwargs.max_episode_steps=40",
         "--set", "checkpoint.freq=100", "--set", "policy_kwargs.net_arch=[32, 32]", "--no-progress"]
PER_ALGO = {
    "sac": ["--set", "hyperparameters.learning_starts=50", "--set", "hyperparameters.batch_size=32"],
    "td3": ["--set", "hyperparameters.learning_starts=50", "--set", "hyperparameters.batch_size=32"],
    "ppo": ["--set", "hyperparameters.n_steps=64", "--set", "hyperparameters.batch_size=32",
            "--set", "hyperparameters.n_epochs=1", "--set", 'policy_kwargs.net_arch={"pi": [32], "vf": [32]}'],
}


def _ns(tmp: Path, algo: str, steps: int, n_envs: int = 1, extra: list[str] | None = None, resume=False):
    argv = ["--algo", algo, "--obs", "state", "--controller", "servo", "--steps", str(steps),
            "--n-envs", str(n_envs), "--seed", "3", "--out", str(tmp)] + SMOKE + PER_ALGO[algo] + (extra or [])
    if resume:
        argv = ["--out", str(tmp), "--resume", "--steps", str(steps), "--no-progress"]
    return parse_args(argv)


class _StopAt(BaseCallback):
    """Simulates Ctrl-C: raises KeyboardInterrupt once ``n`` RL steps are done."""

    def __init__(self, n: int):
        super().__init__()
        self.n = n

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.n:
            raise KeyboardInterrupt
        return True


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
def test_smoke_train_interrupt_resume_and_act(tmp_path, algo):
    run = tmp_path / algo
    n_envs = 2 if algo == "sac" else 1  # SAC exercises SubprocVecEnv, the others DummyVecEnv
    stop_at = 128 if algo == "ppo" else 110
    out = run_training(_ns(run, algo, 200, n_envs), extra_callbacks=[_StopAt(stop_at)])
    assert out["status"] == "interrupted"
    ck = latest_checkpoint(run)
    assert ck is not None and ck.num_timesteps >= stop_at  # saved at the interrupt, not an older one
    assert ck.model.is_file() and ck.vecnormalize.is_file()
    assert ck.replay_buffer.is_file() == (algo != "ppo")
    if algo != "ppo":
        from stable_baselines3.common.save_util import load_from_pkl

        buf = load_from_pkl(ck.replay_buffer)
        assert buf.size() * buf.n_envs >= stop_at - 50  # the transitions collected so far travel with it

    out = run_training(_ns(run, algo, 200 if algo != "ppo" else 256, resume=True))
    assert out["status"] == "done" and out["rl_timesteps"] >= 200
    rows = (run / "evaluations.csv").read_text().splitlines()
    assert rows[0].startswith("phase,env_steps_total") and len(rows) >= 3
    assert list((run / "sb3_logs").glob("session_*/progress.csv"))  # CSV logs of both sessions
    assert (run / "curve.png").stat().st_size > 1000

    policy = load_policy(run / "final" / "model.zip")
    assert policy.meta["algo"] == algo and policy.vecnorm is not None
    assert policy.meta["env_kwargs"]["obs_mode"] == "state"
    env = EnvSpec.from_meta(policy.meta).make(monitor=False)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        action, _ = policy.predict(obs)
        assert action.shape == (7,) and np.all(np.abs(action) <= 1.0)
        obs, *_ = env.step(action)
    env.close()


def test_resume_refuses_changed_settings(tmp_path):
    run = tmp_path / "r"
    run_training(_ns(run, "td3", 100))
    with pytest.raises(ValueError, match="only --steps may change"):
        run_training(parse_args(["--out", str(run), "--resume", "--algo", "sac"]))
    with pytest.raises(ValueError, match=r"only eval\.\* and checkpoint\.\* settings may change"):
        run_training(parse_args(["--out", str(run), "--resume", "--set", "hyperparameters.gamma=0.5"]))
    with pytest.raises(FileExistsError, match="--resume"):
        run_training(_ns(run, "td3", 100))


def test_ctrl_c_in_a_real_process_saves_a_checkpoint(tmp_path):
    """SIGINT to the trainer (its SubprocVecEnv workers ignore it) -> checkpoint, exit code 130."""
    run = tmp_path / "sig"
    cmd = [sys.executable, "-m", "training.train", "--algo", "sac", "--steps", "100000", "--n-envs", "2",
           "--out", str(run)] + SMOKE + PER_ALGO["sac"]
    env = dict(os.environ, MUJOCO_GL="egl")
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        pointer = run / "checkpoints" / "latest.json"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if pointer.is_file() and json.loads(pointer.read_text())["num_timesteps"] >= 100:
                break
            time.sleep(0.2)
        assert proc.poll() is None, proc.stdout.read()
        before = json.loads(pointer.read_text())["num_timesteps"]
        proc.send_signal(signal.SIGINT)
        text, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, text
    assert "interrupted: saved checkpoint" in text
    assert latest_checkpoint(run).num_timesteps >= before


def test_demo_pipeline_expert_bc_dagger_prefill_then_rl(tmp_path):
    """Expert demos -> BC -> DAgger -> replay prefill -> critic warm-up -> RL, on short episodes."""
    run = tmp_path / "demo"
    extra = ["--set", "demos.expert_episodes=1", "--set", "demos.bc_epochs=2", "--set", "demos.dagger_iterations=1",
             "--set", "demos.dagger_episodes=1", "--set", "demos.dagger_epochs=1",
             "--set", "demos.critic_warmup_steps=20"]
    argv = ["--algo", "td3", "--steps", "60", "--n-envs", "1", "--out", str(run)] + SMOKE + PER_ALGO["td3"] + extra
    # SMOKE turns demos off first; the later --set values win.
    out = run_training(parse_args(argv))
    assert out["status"] == "done"
    assert out["demo_env_steps"] == 80  # one expert + one DAgger episode of 40 steps
    phases = [line.split(",")[0] for line in (run / "evaluations.csv").read_text().splitlines()[1:]]
    assert phases[:2] == ["bc", "dagger1"] and phases[-1] == "rl"
    from stable_baselines3.common.save_util import load_from_pkl

    buf = load_from_pkl(latest_checkpoint(run).replay_buffer)
    assert buf.size() == 80 + 60  # demos and DAgger rollouts were replayed, then RL steps added
    state = json.loads((latest_checkpoint(run).folder / "state.json").read_text())
    assert state["demo_summary"]["expert"]["steps"] == 40


def test_rgb_observations_train_a_cnn_policy(tmp_path):
    """`--obs rgb` (camera image + proprioception + clock) trains SAC's MultiInputPolicy (no demos)."""
    run = tmp_path / "rgb"
    argv = ["--algo", "sac", "--obs", "rgb", "--steps", "60", "--n-envs", "1", "--out", str(run)] + SMOKE + [
        "--set", "hyperparameters.learning_starts=40", "--set", "hyperparameters.batch_size=8",
        "--set", "hyperparameters.buffer_size=200", "--set", "env_kwargs.image_size=48",
        "--set", "eval.freq=1000"]
    out = run_training(parse_args(argv))
    assert out["status"] == "done" and out["rl_timesteps"] >= 60
    policy = load_policy(run / "final" / "model.zip")
    assert "image" in policy.observation_space.spaces and "time" in policy.observation_space.spaces
    env = EnvSpec.from_meta(policy.meta).make(monitor=False)
    obs, _ = env.reset(seed=1)
    assert obs["image"].shape == (48, 48, 3) and obs["image"].dtype == np.uint8
    action, _ = policy.predict(obs)
    assert action.shape == (7,)
    env.close()


def test_run_episode_reseeds_a_seeded_policy():
    """A policy with its own randomness (envs.rollout.SeededPolicy) is reseeded with the
    episode's seed, so the same seed repeats its actions and another seed does not."""
    import gymnasium as gym

    from envs.rollout import RandomPolicy, SeededPolicy, run_episode

    class Still(gym.Env):  # three steps of nothing: only the policy's actions vary
        observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
        action_space = gym.spaces.Box(-1.0, 1.0, (4,))

        def reset(self, *, seed=None, options=None):
            self.t = 0
            return np.zeros(1, np.float32), {}

        def step(self, action):
            self.t += 1
            return np.zeros(1, np.float32), 0.0, self.t >= 3, False, {}

    env = Still()
    seen: list[np.ndarray] = []
    policy = RandomPolicy(env.action_space)
    assert isinstance(policy, SeededPolicy)
    actions = {}
    for label, seed in (("a", 5), ("b", 5), ("c", 6)):
        seen.clear()
        run_episode(env, policy, seed, on_step=lambda e, o, a, r, i, t: seen.append(a) if a is not None else None)
        actions[label] = np.array(seen)
    np.testing.assert_array_equal(actions["a"], actions["b"])
    assert not np.array_equal(actions["a"], actions["c"])
