"""The training-throughput benchmark's bookkeeping (issue 16, item 3), on a tiny PPO run: the
wrapped ``collect_rollouts``/``train`` are what gets timed, the update count follows SB3's own
schedule, the bare env is sampled during the run, and per-algorithm overrides reach only their
algorithm. No speed is asserted."""

from __future__ import annotations

import json

import pytest
import torch

from bench.bench_train_throughput import main, overrides_for

torch.set_num_threads(1)


def test_overrides_route_by_algorithm():
    sets = ["env_kwargs.max_episode_steps=40", "sac:hyperparameters.train_freq=1",
            'ppo:policy_kwargs.net_arch={"pi": [8], "vf": [8]}']
    assert overrides_for("sac", sets) == ["env_kwargs.max_episode_steps=40", "hyperparameters.train_freq=1"]
    assert overrides_for("ppo", sets) == ["env_kwargs.max_episode_steps=40",
                                          'policy_kwargs.net_arch={"pi": [8], "vf": [8]}']


def test_tiny_ppo_run_accounts_for_its_updates(tmp_path, capsys):
    out = tmp_path / "t.json"
    rc = main(["--algos", "ppo", "--steps", "128", "--n-envs", "1", "--bare-every", "32", "--bare-chunk", "8",
               "--set", "env_kwargs.max_episode_steps=40", "--set", "ppo:hyperparameters.n_steps=64",
               "--set", "ppo:hyperparameters.batch_size=32", "--set", "ppo:hyperparameters.n_epochs=3",
               "--set", 'ppo:policy_kwargs.net_arch={"pi": [16], "vf": [16]}', "--json", str(out)])
    assert rc == 0
    res = json.loads(out.read_text())
    (row,) = res["rows"]
    assert row["rl_steps"] == 128 and row["hyperparameters"]["n_steps"] == 64
    assert row["sb3_updates"] == 2 * 3  # 2 rollouts of 64 steps, 3 epochs each
    assert row["gradient_steps"] == 2 * 3 * (64 // 32)
    assert row["collect_s"] > 0 and row["update_s"] > 0  # both wrappers ran inside learn
    assert row["bare_env_steps"] == 8 * (128 // 32)  # a sample every 32 RL steps
    assert row["worker_cpu_s"] == 0  # one env: DummyVecEnv, no workers
    assert res["provenance"]["git_commit"] and "| ppo | 128 |" in capsys.readouterr().out


@pytest.mark.parametrize("argv, needle", [
    (["--algos", "dqn"], "--algos: unknown"),
    (["--set", "sac:hyperparameters.nope"], "--set:"),
    (["--json", "out.txt"], "--json path must end in .json"),
])
def test_bad_input_is_refused_before_work(capsys, argv, needle):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and needle in capsys.readouterr().err
