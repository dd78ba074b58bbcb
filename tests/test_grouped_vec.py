"""Several envs per worker process (training.rl.grouped_vec) behave as SB3's one-env-per-process
vector envs, and the configs' vec_env block sets training.train's defaults."""

from __future__ import annotations

import json

import numpy as np
import pytest

from training import POUR_ENV_ID, train
from training.rl import train_run
from training.rl.config import load_config
from training.rl.grouped_vec import GroupedSubprocVecEnv
from training.rl.vec import close_vec_env, make_vec_env

KW = {"obs_mode": "state", "controller": "servo", "time_feature": True, "max_episode_steps": 30}


def _run(venv, actions):
    obs = [venv.reset()]
    dones, ends = [], []
    for a in actions:
        o, r, d, infos = venv.step(a)
        obs.append(o)
        dones.append(d)
        ends += [(k, info["terminal_observation"], info["TimeLimit.truncated"], r[k]) for k, info in enumerate(infos)
                 if d[k]]
    return np.asarray(obs), np.asarray(dones), ends


def test_grouped_workers_step_exactly_as_one_process_does():
    """Five envs in two workers (3 + 2) against DummyVecEnv on the same seeds and actions, across
    time-limit resets: the same observations, dones, terminal observations and truncation flags."""
    actions = np.random.default_rng(0).uniform(-1, 1, (70, 5, 7)).astype(np.float32)
    ref_env = make_vec_env(POUR_ENV_ID, KW, 5, seed=11, subprocess=False)
    grouped = make_vec_env(POUR_ENV_ID, KW, 5, seed=11, envs_per_worker=3)
    try:
        assert isinstance(grouped, GroupedSubprocVecEnv) and grouped.groups == [[0, 1, 2], [3, 4]]
        ref, got = _run(ref_env, actions), _run(grouped, actions)
        assert np.array_equal(ref[0], got[0]) and np.array_equal(ref[1], got[1])
        assert len(ref[2]) == 10 and len(got[2]) == len(ref[2])  # two time-outs per env
        for (k1, t1, tr1, r1), (k2, t2, tr2, r2) in zip(ref[2], got[2]):
            # (DummyVecEnv keeps rewards in float32, the subprocess envs as the env returned them)
            assert k1 == k2 and tr1 == tr2 is True and r1 == pytest.approx(r2, rel=1e-6) and np.array_equal(t1, t2)
        # Attribute access and methods reach the right env, across the worker boundary.
        grouped.set_attr("custom_tag", "x", indices=[2, 3])
        assert grouped.get_attr("custom_tag", indices=[3, 2]) == ["x", "x"]
        assert grouped.env_method("get_wrapper_attr", "max_steps", indices=[4, 0]) == [30, 30]
        assert grouped.has_attr("max_steps") and not grouped.has_attr("no_such_attribute")
    finally:
        close_vec_env(ref_env)
        close_vec_env(grouped)


def test_the_configs_vec_env_sets_the_training_default_and_the_command_line_wins(tmp_path):
    args = train_run.resolve_args(train.parse_args(["--algo", "ppo", "--out", str(tmp_path / "a")]))
    want = load_config("ppo")["vec_env"]
    assert (args["n_envs"], args["envs_per_worker"]) == (want["n_envs"], want["envs_per_worker"])
    # The block applies as a whole: sizing the vector env on the command line means one env per
    # worker unless said otherwise.
    args = train_run.resolve_args(train.parse_args(["--algo", "ppo", "--out", str(tmp_path / "b"), "--n-envs", "3"]))
    assert (args["n_envs"], args["envs_per_worker"]) == (3, 1)
    args = train_run.resolve_args(train.parse_args(["--algo", "ppo", "--out", str(tmp_path / "d"), "--envs-per-worker",
                                                "2"]))
    assert (args["n_envs"], args["envs_per_worker"]) == (train_run.DEFAULTS["n_envs"], 2)
    args = train_run.resolve_args(train.parse_args(["--algo", "sac", "--out", str(tmp_path / "c")]))
    assert (args["n_envs"], args["envs_per_worker"]) == (2, 1)  # sac.json has no vec_env


@pytest.mark.parametrize("vec, message", [({"n_envs": 0}, "n_envs=0"), ({"workers": 2}, "workers"),
                                          ({"envs_per_worker": 1.5}, "envs_per_worker=1.5")])
def test_a_bad_vec_env_block_is_refused_naming_the_entry(tmp_path, vec, message):
    cfg = load_config("ppo")
    cfg.pop("algo")
    cfg["vec_env"] = vec
    path = tmp_path / "ppo_bad.json"
    path.write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match=message) as err:
        load_config("ppo", path)
    assert str(path) in str(err.value)


def test_envs_per_worker_below_one_is_refused(tmp_path, capsys):
    assert train.main(["--algo", "ppo", "--out", str(tmp_path / "run"), "--envs-per-worker", "0"]) == 2
    assert "--envs-per-worker must be >= 1" in capsys.readouterr().err
    assert not (tmp_path / "run" / "run.json").exists()
