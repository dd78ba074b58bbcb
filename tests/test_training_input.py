"""Bad input to the training CLIs is refused up front, in one line naming the flag or config key
and the value: config values out of range, an env that cannot be made, negative seeds, NaN
floats, missing files and a controller other than the policy's. Every refusal comes before any
demo, env worker, model or output file exists, so each case here takes about a second."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import pytest
import torch
from stable_baselines3 import SAC

import envs  # noqa: F401  (registers ViperXPour-v0)
from envs import rollout
from outputs import argtypes
from training import distill, estimate_check, evaluate, finetune, reward_terms, sweep, train
from training.evaluation import policy_eval
from training.imitation import demos
from training.rl.config import load_config
from training.imitation import distill_data, distill_request, distill_run
from training.rl import finetune_run, sweep_run, train_run
from training.policy_io import save_policy

torch.set_num_threads(1)


def _built(*_a, **_k):
    raise AssertionError("work started before the input was checked")


@pytest.fixture
def no_work(monkeypatch):
    """Any demo collection, vector env or episode fails the test: refusals must come first."""
    for mod in (train_run, distill_run, distill_data, finetune_run):
        monkeypatch.setattr(mod, "make_vec_env", _built)
    monkeypatch.setattr(demos, "collect", _built)
    monkeypatch.setattr(policy_eval, "evaluate_episodes", _built)
    monkeypatch.setattr(rollout, "evaluate_episodes", _built)


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and err.count("\n") == 0, err
    return err


# --- training.train --set / --env-id: the config and the env checked before any work ---------------

@pytest.mark.parametrize("argv, needles", [
    (["--set", "normalize.clip_obs=-1"], ["normalize.clip_obs must be a finite number > 0", "got -1"]),
    (["--set", "demos.bc_batch_size=0"], ["demos.bc_batch_size must be an integer >= 1", "got 0"]),
    (["--set", "eval.episodes=0"], ["eval.episodes must be an integer >= 1", "got 0"]),
    (["--set", "demos.expert_episodes=-1"], ["demos.expert_episodes must be an integer >= 0", "got -1"]),
    (["--set", "hyperparameters.learning_rate=NaN"], ["hyperparameters.learning_rate must be a finite", "NaN"]),
    (["--set", "demos.bc_learning_rate=Infinity"], ["demos.bc_learning_rate", "Infinity"]),
    (["--set", "eval.seed=-5"], ["eval.seed must be an integer in [0, 2147483647]", "got -5"]),
    (["--set", "hyperparameters.bogus=1"], ["hyperparameters ['bogus'] are not arguments of", "SAC"]),
    (["--set", "env_kwargs.n_particles=0"], ["n_particles must be an integer in 1..200, got 0"]),
    (["--set", "env_kwargs.bogus=1"], ["unknown argument(s) ['bogus']"]),
    (["--env-id", "bogus-v0"], ["'bogus-v0'", "doesn't exist"]),
    (["--seed", "-1"], ["argument --seed", "got '-1'"]),
], ids=["clip_obs", "bc_batch_size", "eval_episodes", "expert_episodes", "lr_nan", "bc_lr_inf", "eval_seed",
        "hyper_name", "n_particles", "env_kwarg_name", "env_id", "seed"])
def test_train_refuses_bad_values_before_any_work(tmp_path, capsys, no_work, argv, needles):
    out = tmp_path / "run"
    try:
        rc = train.main(["--out", str(out), "--n-envs", "1"] + argv)
    except SystemExit as exc:  # argparse's own refusal (a flag's type)
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    assert all(n in err for n in needles), err
    assert not out.exists()  # not even the run folder


def test_config_ranges_hold_for_the_shipped_configs_and_count_where_used():
    for algo in ("sac", "ppo", "td3"):
        load_config(algo)
    load_config("sac", overrides=["demos.expert_episodes=0", "demos.bc_epochs=0"])  # no demos: no cloning
    with pytest.raises(ValueError, match="demos.bc_epochs must be >= 1 with demos.expert_episodes > 0"):
        load_config("sac", overrides=["demos.bc_epochs=0"])
    with pytest.raises(ValueError, match="demos.dagger_episodes must be >= 1 with demos.dagger_iterations > 0"):
        load_config("sac", overrides=["demos.dagger_iterations=1", "demos.dagger_episodes=0"])
    with pytest.raises(ValueError, match="hyperparameters.gamma must be a finite number in"):
        load_config("ppo", overrides=["hyperparameters.gamma=1.5"])


# --- seeds: one type, every training CLI ---------------------------------------------------------

def _seed_cases(tmp: Path) -> list[tuple]:
    out = str(tmp / "out")
    sweep_base = ["--algo", "sac", "--trials", "1", "--storage", str(tmp / "s.log"), "--study-name", "x",
                  "--out", str(tmp / "runs")]
    ft = ["--start", str(tmp), "--method", "bc", "--out", out]
    return [
        (train.main, ["--out", out, "--seed", "-1"], "--seed"),
        (evaluate.main, ["--policy", "sac_state_servo", "--episodes", "1", "--seed", "-1"], "--seed"),
        (distill.main, ["--out", out, "--seed", "-1"], "--seed"),
        (distill.main, ["--out", out, "--eval-seed", "-1"], "--eval-seed"),
        (sweep.main, sweep_base + ["--tune-seed", "-1"], "--tune-seed"),
        (sweep.main, sweep_base + ["--seed", "-3"], "--seed"),
        (sweep.main, sweep_base + ["--sampler-seed", "-1"], "--sampler-seed"),
        (finetune.main, ft + ["--seed", "-1"], "--seed"),
        (finetune.main, ft + ["--eval-seed", "-1"], "--eval-seed"),
        (reward_terms.main, ["--policy", "sac_state_servo", "--seed", "-1"], "--seed"),
        (estimate_check.main, ["--policy", "bc_rgb_servo", "--seed", "-1"], "--seed"),
        (evaluate.main, ["--policy", "sac_state_servo", "--seed", "1.5"], "--seed"),
        (train.main, ["--out", out, "--seed", str(2**31)], "--seed"),
    ]


def test_every_training_cli_refuses_a_bad_seed_naming_the_flag(tmp_path, capsys, no_work):
    for fn, argv, flag in _seed_cases(tmp_path):
        with pytest.raises(SystemExit) as exc:
            fn(argv)
        err = capsys.readouterr().err
        assert exc.value.code == 2, argv
        assert f"argument {flag}: must be an integer in 0..2147483647" in err, (argv, err)
        assert not (tmp_path / "out").exists() and not (tmp_path / "s.log").exists()


def test_requests_from_python_check_their_seeds_too(tmp_path):
    with pytest.raises(ValueError, match="--eval-seed must be an integer in 0.."):
        distill_request.check_request(distill_request.DistillRequest(out=tmp_path / "o", eval_seed=-1))
    with pytest.raises(ValueError, match="--seed must be an integer in 0.."):
        finetune_run.check_request(finetune_run.FineTuneRequest(start=tmp_path, method="bc", out=tmp_path / "o", seed=-1))
    with pytest.raises(sweep_run.SweepError, match="--tune-seed must be an integer in 0.."):
        sweep_run.check_request(sweep_run.SweepRequest(algo="sac", trials=1, storage=str(tmp_path / "s.log"),
                                               study_name="x", tune_seed=-1, out=tmp_path / "r"))
    with pytest.raises(ValueError, match="--seed must be an integer in 0.."):
        evaluate.run_evaluation(policy="sac_state_servo", episodes=1, seed=-1)
    with pytest.raises(ValueError, match="--seed must be an integer"):
        train_run.resolve_args(train_run.TrainRequest(out=tmp_path / "o", seed=-1))
    assert argtypes.check_seed(0, "--seed") == 0 and argtypes.check_seed(2**31 - 1, "--seed") == 2**31 - 1


@pytest.mark.parametrize("field, value, message", [
    ("n_envs", 0, "--n-envs must be an integer >= 1, got 0"),
    ("seed", -1, "--seed must be an integer in 0.."),
])
def test_every_request_checks_the_shared_fields_in_one_place(tmp_path, field, value, message):
    """The four requests share their seed and env count (training.request.RunRequest) and refuse
    a bad one with the same message, before any work."""
    bad = {field: value}
    calls = [
        lambda: train_run.resolve_args(train_run.TrainRequest(out=tmp_path / "t", **bad)),
        lambda: sweep_run.check_request(sweep_run.SweepRequest(algo="sac", trials=1, storage=str(tmp_path / "s.log"),
                                                       study_name="x", out=tmp_path / "r", **bad)),
        lambda: distill_request.check_request(distill_request.DistillRequest(out=tmp_path / "d", **bad)),
        lambda: finetune_run.check_request(finetune_run.FineTuneRequest(start=tmp_path, method="bc", out=tmp_path / "f",
                                                                **bad)),
    ]
    for call in calls:
        with pytest.raises(ValueError, match=message):
            call()
    assert not any((tmp_path / name).exists() for name in ("t", "s.log", "r", "d", "f"))


# --- NaN and infinite floats: refused at argparse time; JSON never holds NaN -----------------------

@pytest.mark.parametrize("flag", ["--noise-std", "--learning-rate", "--estimator-fraction", "--anchor-weight",
                                  "--dagger-beta", "--grasp-weight", "--layout-grasped"])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_distill_refuses_non_finite_floats_before_any_work(tmp_path, capsys, no_work, flag, value):
    with pytest.raises(SystemExit) as exc:
        distill.main(["--out", str(tmp_path / "run"), f"{flag}={value}"])  # "-inf" would read as a flag
    assert exc.value.code == 2
    assert f"argument {flag}: must be a finite number, got '{value}'" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_distill_request_from_python_refuses_nan(tmp_path):
    with pytest.raises(ValueError, match="--noise-std must be a finite number, got nan"):
        distill_request.check_request(distill_request.DistillRequest(out=tmp_path / "o", noise_std=math.nan))


@pytest.mark.parametrize("value", ["nan", "inf"])
def test_finetune_refuses_a_non_finite_budget(tmp_path, capsys, no_work, value):
    with pytest.raises(SystemExit) as exc:
        finetune.main(["--start", str(tmp_path), "--method", "bc", "--out", str(tmp_path / "o"), "--minutes", value])
    assert exc.value.code == 2 and "argument --minutes: must be a finite number" in capsys.readouterr().err
    with pytest.raises(ValueError, match="--minutes must be a finite number"):
        finetune_run.check_request(finetune_run.FineTuneRequest(start=tmp_path, method="bc", out=tmp_path / "o",
                                                        minutes=float(value)))


def _strict_json(path: Path):
    def refuse(name):
        raise AssertionError(f"{path} holds {name}, which is not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


def test_policy_metadata_never_holds_nan(tmp_path):
    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), buffer_size=10, policy_kwargs={"net_arch": [8]}, device="cpu")
    path = tmp_path / "p" / "policy.zip"
    save_policy(model, path, None, {"algo": "sac", "distill": {"noise_std": math.nan}, "best": -math.inf})
    meta = _strict_json(tmp_path / "p" / "policy.json")
    assert meta["distill"]["noise_std"] is None and meta["best"] is None and meta["vecnormalize"] is False
    assert [p.name for p in (tmp_path / "p").iterdir() if p.name.endswith(".tmp")] == []


# --- unclear messages -------------------------------------------------------------------------------

@pytest.mark.parametrize("flag", ["--resume", "--head-init"])
def test_distill_names_a_missing_policy_file(tmp_path, capsys, no_work, flag):
    missing = tmp_path / "nope.zip"
    assert distill.main(["--out", str(tmp_path / "run"), flag, str(missing)]) == 2
    err = _one_line_error(capsys)
    assert f"{flag} {missing}: no such file" in err and "obs_mode" not in err
    assert not (tmp_path / "run").exists()


def test_evaluate_lists_the_observation_modes_for_an_unknown_one(capsys, no_work):
    assert evaluate.main(["--policy", "sac_state_servo", "--episodes", "1", "--obs", "bogus", "--compare", ""]) == 2
    err = _one_line_error(capsys)
    assert "--obs 'bogus': unknown observation mode; choose one of state, rgb, state+rgb" in err


@pytest.mark.parametrize("compare", ["", "random", "sac_state_servo"])
def test_evaluate_refuses_another_controller_than_the_policys(capsys, no_work, compare):
    assert evaluate.main(["--policy", "sac_state_servo", "--episodes", "1", "--controller", "ctc",
                          "--compare", compare]) == 2
    err = _one_line_error(capsys)
    assert "--controller 'ctc': the policy sac_state_servo was trained with controller='servo'" in err


def test_evaluate_refuses_a_compared_policy_of_another_controller_before_any_episode(tmp_path, capsys, no_work):
    from training.policy_io import POLICY_DIR

    for suffix in (".zip", ".vecnormalize.pkl"):
        (tmp_path / f"torque{suffix}").write_bytes((POLICY_DIR / f"sac_state_servo{suffix}").read_bytes())
    meta = json.loads((POLICY_DIR / "sac_state_servo.json").read_text())
    meta["env_kwargs"]["controller"] = "ctc"
    (tmp_path / "torque.json").write_text(json.dumps(meta))
    assert evaluate.main(["--policy", "sac_state_servo", "--episodes", "1", "--controller", "servo",
                          "--compare", str(tmp_path / "torque.zip")]) == 2
    assert (f"--controller 'servo': the compared policy {tmp_path / 'torque.zip'} was trained with controller='ctc'"
            in _one_line_error(capsys))
