"""training.finetune: the mixed batches, the BC term, the clipped targets, the frozen-actor warm-up,
the actor's own learning rate, refusals before any work, and a tiny run end to end."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import DummyVecEnv

from training import finetune
from training.rl import finetune_run
from training.rl.finetune_run import FineTuneSAC

th.set_num_threads(1)


def _model(**kw) -> FineTuneSAC:
    env = DummyVecEnv([lambda: gym.make("Pendulum-v1")])
    return FineTuneSAC("MlpPolicy", env, learning_starts=0, batch_size=64, buffer_size=1000, seed=0, device="cpu",
                       policy_kwargs={"net_arch": [32, 32]}, **kw)


def _fill(buf: ReplayBuffer, n: int, reward: float, action: float, rng) -> None:
    for _ in range(n):
        obs = rng.normal(size=(1, 3)).astype(np.float32)
        buf.add(obs, obs + 0.01, np.full((1, 1), action, np.float32), np.array([reward], np.float32),
                np.array([False]), [{}])


def _buffers(model: FineTuneSAC, n_demo: int, n_online: int, demo_action: float = 0.5,
             demo_reward: float = 1.0) -> ReplayBuffer:
    rng = np.random.default_rng(0)
    demo = ReplayBuffer(1000, model.observation_space, model.action_space, device="cpu")
    _fill(demo, n_demo, demo_reward, demo_action, rng)
    _fill(model.replay_buffer, n_online, 0.0, -0.5, rng)
    return demo


@pytest.mark.parametrize("fraction, online, want", [(0.5, 200, 32), (0.25, 200, 16), (0.0, 200, 0),
                                                     (0.5, 10, 64)])
def test_batches_take_the_demos_share_first(fraction, online, want):
    """A fixed share of each batch comes from the demos (rows first); with less online data than a
    batch, all of it does."""
    model = _model()
    demo = _buffers(model, 300, online)
    model.configure(demo_buffer=demo, demo_fraction=fraction, bc_weight=0.0, actor_lr=None, q_clip=None)
    data, n_demo = model.sample_batch(64)
    assert n_demo == want
    rewards = data.rewards[:, 0].numpy()
    assert (rewards[:n_demo] == 1.0).all() and (rewards[n_demo:] == 0.0).all()


def test_proportional_batches_follow_the_counts():
    model = _model()
    demo = _buffers(model, 300, 100)
    model.configure(demo_buffer=demo, demo_fraction="proportional", bc_weight=0.0, actor_lr=None, q_clip=None)
    shares = [model.sample_batch(64)[1] / 64 for _ in range(200)]
    assert np.mean(shares) == pytest.approx(0.75, abs=0.02)


def _mean_action(model: FineTuneSAC, obs: np.ndarray) -> np.ndarray:
    with th.no_grad():
        mean, _, _ = model.actor.get_action_dist_params(th.as_tensor(obs))
    return th.tanh(mean).numpy()


def test_the_bc_term_holds_the_actor_on_the_demos_actions():
    """The demos act +0.5 and earn nothing; the online rows act -0.5 and earn 5, so the critic pulls
    the actor towards -1. With the BC term the actor stays near the demos' action; without it, it
    follows the critic."""
    ends = {}
    for w in (0.0, 2.5):
        model = _model()
        demo = _buffers(model, 400, 400, demo_action=0.5, demo_reward=0.0)
        # The online rows (action -0.5) are the rewarded ones.
        model.replay_buffer.rewards[:400] = 5.0
        model.configure(demo_buffer=demo, demo_fraction=0.5, bc_weight=w, actor_lr=3e-3, q_clip=None)
        model.learning_rate = 3e-3
        model.lr_schedule = lambda _: 3e-3
        from stable_baselines3.common.logger import configure

        model.set_logger(configure(None, []))
        model.train(gradient_steps=600, batch_size=64)
        ends[w] = float(_mean_action(model, demo.observations[:100, 0]).mean())
    # Measured: -0.91 without the term, +0.24 with it (the demos' +0.5, the critic's -1).
    assert ends[0.0] < -0.5 and ends[2.5] > 0.0


def test_clipped_targets_bound_the_critic():
    """Rewards of 100 per step: unclipped targets climb far past 10; clipped to [-1, 10] they stay."""
    from stable_baselines3.common.logger import configure

    qs = {}
    for clip in (None, (-1.0, 10.0)):
        model = _model(gamma=0.9, learning_rate=3e-3)
        demo = _buffers(model, 300, 0, demo_reward=100.0)
        model.configure(demo_buffer=demo, demo_fraction=1.0, bc_weight=0.0, actor_lr=None, q_clip=clip)
        model.set_logger(configure(None, []))
        model.warm_up_critic(800)
        data, _ = model.sample_batch(64)
        with th.no_grad():
            qs[clip] = float(th.cat(model.critic(data.observations, data.actions), dim=1).mean())
    assert qs[None] > 50 and qs[(-1.0, 10.0)] < 12


def test_the_warm_up_moves_the_critic_only_and_the_actor_keeps_its_rate():
    from stable_baselines3.common.logger import configure

    model = _model(learning_rate=1e-3)
    demo = _buffers(model, 300, 0)
    model.configure(demo_buffer=demo, demo_fraction=1.0, bc_weight=0.0, actor_lr=1e-5, q_clip=None)
    model.set_logger(configure(None, []))
    actor = [p.detach().clone() for p in model.actor.parameters()]
    critic = [p.detach().clone() for p in model.critic.parameters()]
    alpha = float(model.log_ent_coef.detach())
    model.warm_up_critic(50)
    assert all(th.equal(a, b) for a, b in zip(actor, model.actor.parameters()))
    assert float(model.log_ent_coef.detach()) == alpha
    assert any(not th.equal(a, b) for a, b in zip(critic, model.critic.parameters()))
    model.train(gradient_steps=5, batch_size=32)
    assert any(not th.equal(a, b) for a, b in zip(actor, model.actor.parameters()))
    assert [g["lr"] for g in model.actor.optimizer.param_groups] == [1e-5]
    assert [g["lr"] for g in model.critic.optimizer.param_groups] == [1e-3]


def _config(tmp_path: Path, **change) -> Path:
    doc = json.loads(finetune_run.CONFIG.read_text())
    for key, value in change.items():
        method, k = key.split("__")
        doc["methods"][method][k] = value
    p = tmp_path / "ft.json"
    p.write_text(json.dumps(doc))
    return p


@pytest.mark.parametrize("change, message", [
    ({"bc__bc_weight": -1}, "methods.bc.bc_weight must be >= 0, got -1"),
    ({"bc__demo_fraction": 0}, "methods.bc: bc_weight 2.5 needs demos in the batch"),
    ({"rlpd__demo_fraction": 1.5}, "methods.rlpd.demo_fraction must be 'proportional' or in [0, 1], got 1.5"),
    ({"conservative__q_clip": [5, 1]}, "methods.conservative.q_clip must be null or [low, high]"),
    ({"sac__train_freq": 0}, "methods.sac.train_freq must be an integer >= 1, got 0"),
    ({"sac__actor_lr": 0}, "methods.sac.actor_lr must be > 0"),
    ({"sac__tau": 0.1}, "methods.sac: unknown key(s) ['tau']"),
])
def test_bad_settings_are_refused_naming_file_field_and_value(tmp_path, capsys, change, message):
    cfg = _config(tmp_path, **change)
    out = tmp_path / "run"
    assert finetune.main(["--start", str(tmp_path), "--method", "bc", "--out", str(out), "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert message in err and str(cfg) in err and "Traceback" not in err
    assert not out.exists()


def test_bad_requests_are_refused_before_work(tmp_path, capsys):
    out = tmp_path / "run"
    cases = [
        (["--start", str(tmp_path), "--method", "ppo"], "--method 'ppo'"),
        (["--start", str(tmp_path), "--method", "bc"], "no run.json"),
        (["--start", str(tmp_path), "--method", "bc", "--minutes", "0"], "--minutes must be > 0"),
        (["--start", str(tmp_path), "--method", "bc", "--set", "bc.bc_weight=-2"], "bc_weight must be >= 0"),
    ]
    for argv, message in cases:
        assert finetune.main(argv + ["--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, (argv, err)
        assert not out.exists()
    (tmp_path / "file").write_text("mine")
    assert finetune.main(["--start", str(tmp_path), "--method", "bc", "--out", str(tmp_path / "file")]) == 2
    assert (tmp_path / "file").read_text() == "mine"
    capsys.readouterr()
    (tmp_path / "run.json").write_text(json.dumps({"args": {"algo": "sac"}}))
    assert finetune.main(["--start", str(tmp_path), "--method", "bc", "--out", str(out)]) == 2
    assert "has no 'env_kwargs' object" in capsys.readouterr().err
    (tmp_path / "run.json").write_text(json.dumps({"args": {"algo": "ppo"}}))
    assert finetune.main(["--start", str(tmp_path), "--method", "bc", "--out", str(out)]) == 2
    assert "args.algo is 'ppo'" in capsys.readouterr().err


def test_a_tiny_fine_tune_from_a_cloned_run(tmp_path, capsys):
    """A cloned SAC run (1 expert episode of 40 steps, --steps 0), then 120 fine-tuning steps: the
    curve starts at the cloned policy, the best and final policies load, a finished run's folder is
    never reused."""
    from training.policy_io import load_policy
    from training.train import parse_args
    from training.rl.train_run import run_training

    start = tmp_path / "cloned"
    argv = ["--algo", "sac", "--steps", "0", "--n-envs", "1", "--out", str(start), "--no-progress",
            "--set", "demos.expert_episodes=1", "--set", "demos.bc_epochs=2", "--set", "eval.episodes=1",
            "--set", "env_kwargs.max_episode_steps=40", "--set", "policy_kwargs.net_arch=[32, 32]",
            "--set", "env_kwargs.start_grasped_prob=0.5"]
    assert run_training(parse_args(argv))["status"] == "done"
    out = tmp_path / "ft"
    ft = ["--start", str(start), "--method", "bc", "--out", str(out), "--steps", "120", "--n-envs", "1",
          "--eval-freq", "60", "--eval-episodes", "1", "--set", "bc.critic_warmup_steps=10",
          "--set", "bc.batch_size=32"]
    assert finetune.main(ft) == 0
    summary = json.loads((out / "summary.json").read_text())
    phases = [r["phase"] for r in summary["rows"]]
    assert phases[:2] == ["start", "critic warm-up"] and summary["rl_steps"] == 120
    assert [r["rl_timesteps"] for r in summary["rows"] if r["phase"] == "rl"] == [60, 120]
    assert summary["provenance"]["git_commit"] and summary["method_settings"]["bc_weight"] == 2.5
    from stable_baselines3.common.save_util import load_from_zip_file

    for name in ("best", "final"):
        meta = load_policy(out / name / "model.zip").meta
        assert meta["finetune"]["method"] == "bc"
        # The curriculum trains; the evaluations and the saved policy's env are the task itself.
        assert "start_grasped_prob" not in meta["env_kwargs"] and meta["train_env_kwargs"]["start_grasped_prob"] == 0.5
        data, _, _ = load_from_zip_file(out / name / "model.zip", device="cpu")
        assert "demo_buffer" not in data and "bc_losses" not in data  # the demos stay in the start run
    # Candidates from run folders (every zip is "model") keep their own rows, and each pair is compared.
    from training import evaluate

    best, final = str(out / "best" / "model.zip"), str(out / "final" / "model.zip")
    report = evaluate.run_evaluation(policy=final, episodes=1, seed=3, compare=(best, final), progress=False)
    assert set(report["results"]) == {"trained", best, final}
    assert set(report["paired"]) == {f"trained - {best}", f"trained - {final}", f"{best} - {final}"}
    assert report["paired"][f"trained - {final}"]["difference"] == 0.0
    capsys.readouterr()
    assert finetune.main(ft) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    # A start whose checkpoint records no demonstrations is refused before any work.
    import shutil

    bare = tmp_path / "bare"
    shutil.copytree(start, bare)
    ckpt = next((bare / "checkpoints").glob("step_*"))
    state = json.loads((ckpt / "state.json").read_text())
    (ckpt / "state.json").write_text(json.dumps(dict(state, demo_env_steps=0)))
    assert finetune.main(["--start", str(bare), "--method", "bc", "--out", str(tmp_path / "ft2")]) == 2
    err = capsys.readouterr().err
    assert "records no demonstrations" in err and "Traceback" not in err and not (tmp_path / "ft2").exists()
