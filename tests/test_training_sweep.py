"""Hyperparameter sweeps (issue 16, item 4): two processes join one Optuna study through a journal
file, pruning ends a trial's RL early, the best trial becomes a loadable config, and bad input is
refused before any trial trains. Skipped where Optuna (the ``sweep`` extra) is not installed."""

from __future__ import annotations

import json
import multiprocessing
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
import torch

optuna = pytest.importorskip("optuna")

from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

from training.rl.config import load_config  # noqa: E402
from training.rl.sweep_run import (SweepError, SweepRequest, _objective, check_request, open_storage,  # noqa: E402
                                   open_study, write_best_config)
from training.sweep import main  # noqa: E402
from training.rl.sweep_space import SPACES, overrides_for, sample, search_space  # noqa: E402
from training.rl.train_run import _make_model  # noqa: E402
from training.rl.vec import make_vec_env  # noqa: E402

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]

# Tiny trials: short episodes, a small fixed network, one tuning episode; the plumbing is under test.
TINY_SET = ["demos.expert_episodes=0", "env_kwargs.max_episode_steps=20", "policy_kwargs.net_arch=[32, 32]",
            "hyperparameters.learning_starts=20", "hyperparameters.batch_size=16", "checkpoint.freq=1000"]
TINY = dict(steps=60, n_envs=1, eval_episodes=1, report_every=20, overrides=TINY_SET)


def _cli(tmp: Path, storage: str, study: str, *extra: str) -> list[str]:
    argv = ["--algo", "sac", "--trials", "1", "--storage", storage, "--study-name", study,
            "--steps", "60", "--n-envs", "1", "--eval-episodes", "1", "--report-every", "20",
            "--out", str(tmp / "runs")]
    for s in TINY_SET:
        argv += ["--set", s]
    return argv + list(extra)


def test_two_processes_join_one_study(tmp_path, capsys):
    storage = str(tmp_path / "study.log")
    env = dict(os.environ, MUJOCO_GL="egl", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "training.sweep"] + _cli(tmp_path, storage, "two")
    procs = [subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=600)[0] for p in procs]
    for p, out in zip(procs, outs):
        assert p.returncode == 0, out[-3000:]

    study = optuna.load_study(study_name="two", storage=open_storage(storage))
    trials = study.get_trials()
    assert len(trials) == 2 and all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    assert trials[0].params.keys() == trials[1].params.keys()
    assert trials[0].params != trials[1].params  # each process sampled its own point
    assert "policy_kwargs.net_arch" not in trials[0].params  # fixed with --set: not searched
    for t in trials:
        assert 0.0 <= t.value <= 1.0
        assert t.user_attrs["rl_timesteps"] >= 60
        run = Path(t.user_attrs["run_dir"])
        assert (run / "final" / "model.zip").is_file()
        cfg = json.loads((run / "run.json").read_text())["config"]
        # The trial trained with the values it recorded.
        for key in ("learning_rate", "train_freq", "gradient_steps", "gamma"):
            assert cfg["hyperparameters"][key] == t.params[f"hyperparameters.{key}"], key
        assert cfg["eval"]["seed"] == 7000 and cfg["eval"]["episodes"] == 1
    assert {Path(t.user_attrs["run_dir"]) for t in trials} == {tmp_path / "runs" / "trial_0000",
                                                               tmp_path / "runs" / "trial_0001"}

    # The best trial as a training/configs file: it loads, holds the sampled values, and the
    # sweep's own evaluation schedule is not in it.
    path = write_best_config(study, tmp_path / "best.json")
    best = study.best_trial
    cfg = load_config("sac", path)
    assert cfg["hyperparameters"]["learning_rate"] == best.params["hyperparameters.learning_rate"]
    assert cfg["hyperparameters"]["ent_coef"] == best.params["hyperparameters.ent_coef"]
    assert cfg["policy_kwargs"]["net_arch"] == [32, 32] and cfg["demos"]["expert_episodes"] == 0
    assert cfg["eval"] == load_config("sac")["eval"]
    assert f"trial {best.number}" in cfg["about"]
    before = path.read_text()
    with pytest.raises(SweepError, match="never overwritten"):
        write_best_config(study, path)
    assert path.read_text() == before

    # Joining the study with another budget would mix incomparable trials: refused, nothing trains.
    capsys.readouterr()
    rc = main(_cli(tmp_path, storage, "two", "--steps", "80", "--out", str(tmp_path / "runs2")))
    assert rc == 2 and not list((tmp_path / "runs2").iterdir())
    assert "was started with steps=60, this process has steps=80" in capsys.readouterr().err
    assert len(optuna.load_study(study_name="two", storage=open_storage(storage)).trials) == 2
    # A new study writing into the same --out would collide with trial_0000: refused before training.
    rc = main(_cli(tmp_path, storage, "other"))
    assert "holds trial_0000, which is not a trial of study 'other'" in capsys.readouterr().err
    assert rc == 2 and len(optuna.load_study(study_name="other", storage=open_storage(storage)).trials) == 0


class _AlwaysPrune(optuna.pruners.BasePruner):
    def prune(self, study, trial) -> bool:  # noqa: D102
        return True


def test_pruning_ends_rl_early(tmp_path):
    req = check_request(SweepRequest(algo="sac", trials=1, storage="unused.log", study_name="p",
                                     out=tmp_path / "runs", **dict(TINY, steps=200)))
    study = optuna.create_study(direction="maximize", pruner=_AlwaysPrune())
    study.optimize(_objective(req), n_trials=1)
    t = study.trials[0]
    assert t.state == optuna.trial.TrialState.PRUNED
    assert list(t.intermediate_values) == [20]  # the first report, at RL step 20
    assert t.user_attrs["rl_timesteps"] < 200  # RL stopped at the pruned report


def test_search_space_builds_every_algorithm(tmp_path):
    """Every searched key reaches its SB3 class (a misspelt key would fail to build the model)."""
    venv = VecNormalize(make_vec_env("envs:ViperXPour-v0", {"obs_mode": "state", "controller": "servo"}, 1, 0,
                                     subprocess=False))
    try:
        for algo in SPACES:
            for seed in range(2):
                study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=seed))
                trial = study.ask()
                params = sample(trial, algo)
                assert set(params) == {p.key for p in SPACES[algo]}
                cfg = load_config(algo, None, overrides_for(algo, params))
                for key, value in params.items():  # every sampled value lands where SB3 reads it
                    section, name = key.split(".", 1) if "." in key else (None, key)
                    got = cfg[section][name] if section else cfg[name]
                    spec = {q.key: q for q in SPACES[algo]}[key]
                    assert got == (spec.presets[value] if spec.presets else value), key
                if algo != "ppo":  # a small replay buffer: only the construction is under test
                    cfg["hyperparameters"]["buffer_size"] = 1000
                model = _make_model(algo, cfg, venv, 0, "cpu")
                assert model.learning_rate == params["hyperparameters.learning_rate"]
    finally:
        venv.close()
    fixed = {p.key for p in search_space("sac", {"hyperparameters.gradient_steps"})}
    assert "hyperparameters.gradient_steps" not in fixed and "hyperparameters.train_freq" in fixed


@pytest.mark.parametrize("argv, needle", [
    (["--algo", "dqn"], "--algo: unknown algorithm 'dqn'"),
    (["--trials", "0"], "--trials must be >= 1, got 0"),
    (["--storage", "study.txt"], "--storage 'study.txt' is neither a journal file"),
    (["--storage", "sqlite:///no/such/dir/s.db"], "folder 'no/such/dir' does not exist"),
    (["--storage", "nosuchdb://host/db"], "--storage 'nosuchdb://host/db': cannot open the database"),
    (["--set", "eval.seed=3"], "--set eval.seed: the sweep sets the evaluation itself"),
    (["--set", "hyperparameters.nope"], "--config/--set: override 'hyperparameters.nope'"),
    (["--write-best", "EXISTING"], "already exists; it is never overwritten"),
    (["--write-best", "best.yaml"], "--write-best path must end in .json"),
    (["--set", "env_kwargs.n_particles=0"], "--env-id/--set env_kwargs: env_kwargs"),
    (["--set", "normalize.clip_obs=0"], "normalize.clip_obs must be a finite number > 0, got 0"),
])
def test_bad_input_is_refused_before_work(tmp_path, capsys, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.json").write_text("{}")
    argv = [str(tmp_path / "mine.json") if a == "EXISTING" else a for a in argv]
    base = _cli(tmp_path, str(tmp_path / "s.log"), "bad")
    rc = main(base + argv)  # later options win over the base's
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and "Traceback" not in err
    assert (tmp_path / "mine.json").read_text() == "{}"
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").iterdir())


def test_sqlite_url_and_journal_file_open_shared_studies(tmp_path, monkeypatch):
    """Both local storages hold a study that a second opening sees (what another process gets)."""
    monkeypatch.chdir(tmp_path)
    for url in (f"sqlite:///{tmp_path / 'a.db'}", "sqlite:///rel.db", str(tmp_path / "j.log")):
        req = check_request(SweepRequest(algo="td3", trials=1, storage=url, study_name="s", out=tmp_path / "r",
                                         **TINY))
        study = open_study(req, open_storage(url))
        study.enqueue_trial({"hyperparameters.learning_rate": 1e-4})
        again = optuna.load_study(study_name="s", storage=open_storage(url))
        assert again.user_attrs["sweep"]["algo"] == "td3" and len(again.trials) == 1, url
    assert (tmp_path / "a.db").is_file() and (tmp_path / "rel.db").is_file() and (tmp_path / "j.log").is_file()


def test_without_optuna_the_sweep_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "optuna", None)  # `import optuna` now raises ImportError
    rc = main(_cli(tmp_path, str(tmp_path / "s.log"), "x"))
    err = capsys.readouterr().err
    assert rc == 2 and "pip install -e '.[sweep]'" in err and "Traceback" not in err
    assert not (tmp_path / "runs").exists() and not (tmp_path / "s.log").exists()  # nothing made


@pytest.mark.parametrize("name, url_of, make, needle", [
    ("notes.log", str, lambda p: p.write_text("my notes\nline two\n"), "is not an Optuna journal"),
    ("half.log", str, lambda p: p.write_text('{"op_code": 0'), "is not an Optuna journal"),
    ("notes.db", lambda p: f"sqlite:///{p}", lambda p: p.write_text("my notes\n"), "is not an SQLite database"),
    ("other.db", lambda p: f"sqlite:///{p}", lambda p: _other_sqlite(p), "an SQLite database of something else"),
    # a URL's query string is no part of the file's name: the file itself is checked
    ("query.db", lambda p: f"sqlite:///{p}?timeout=30", lambda p: _other_sqlite(p), "an SQLite database of something else"),
])
def test_a_storage_file_that_is_not_optunas_is_refused_and_left_alone(tmp_path, capsys, name, url_of, make, needle):
    path = tmp_path / name
    make(path)
    before = path.read_bytes()
    rc = main(_cli(tmp_path, url_of(path), "notes"))
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and str(path) in err and "Traceback" not in err
    assert path.read_bytes() == before  # not one byte appended
    assert not (tmp_path / "runs").exists()


def _other_sqlite(path: Path) -> None:
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE mine (x)")
    con.commit()
    con.close()


def _join(url: str, barrier, results) -> None:
    barrier.wait()  # every process opens the new file at the same moment
    try:
        study = optuna.create_study(storage=open_storage(url), study_name="race", load_if_exists=True)
        results.put(("joined", study._study_id))
    except Exception as exc:  # noqa: BLE001 - the failure itself is what the test reports
        results.put(("failed", f"{type(exc).__name__}: {exc}"))


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="needs fork (cheap children)")
def test_processes_starting_together_on_a_new_sqlite_file_all_join(tmp_path):
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    # The parent opens one database first so that the children share its imports (SQLAlchemy,
    # Alembic): each then spends its time in the schema creation that races.
    open_storage(f"sqlite:///{tmp_path / 'warm.db'}")
    ctx = multiprocessing.get_context("fork")
    for rnd in range(4):
        url = f"sqlite:///{tmp_path / f'race{rnd}.db'}"
        barrier, results = ctx.Barrier(4), ctx.Queue()
        procs = [ctx.Process(target=_join, args=(url, barrier, results)) for _ in range(4)]
        for p in procs:
            p.start()
        got = [results.get(timeout=120) for _ in procs]
        for p in procs:
            p.join(timeout=60)
        assert [g[0] for g in got] == ["joined"] * 4, (rnd, got)
        assert len({g[1] for g in got}) == 1  # one study, which every process joined
        assert len(optuna.get_all_study_summaries(open_storage(url))) == 1


def test_the_sqlite_schema_is_created_under_a_lock_beside_the_database(tmp_path):
    """A process that finds the lock held waits for it before it opens (creates) the database."""
    import threading

    from training.rl.sweep_run import _creation_lock

    db = tmp_path / "locked.db"
    opened = []
    with _creation_lock(db):
        t = threading.Thread(target=lambda: opened.append(open_storage(f"sqlite:///{db}")))
        t.start()
        t.join(timeout=1.0)
        assert t.is_alive() and not opened and not db.exists()  # waiting, nothing created yet
    t.join(timeout=60)
    assert opened and db.is_file() and (tmp_path / "locked.db.lock").is_file()


def test_database_creation_is_retried_while_another_process_creates_it(monkeypatch):
    """Where no file lock reaches (a database server), a creation race is retried with backoff."""
    from sqlalchemy.exc import IntegrityError

    from training.rl import sweep_run as sweep

    calls = []

    def flaky(url):
        calls.append(url)
        if len(calls) < 3:
            raise IntegrityError("INSERT INTO alembic_version", {}, Exception("UNIQUE constraint failed"))
        return "storage"

    monkeypatch.setattr(optuna.storages, "RDBStorage", flaky)
    monkeypatch.setattr(sweep.time, "sleep", lambda s: None)
    assert sweep._rdb_storage("postgresql://h/db") == "storage" and len(calls) == 3

    def always(url):
        raise IntegrityError("INSERT INTO alembic_version", {}, Exception("UNIQUE constraint failed"))

    monkeypatch.setattr(optuna.storages, "RDBStorage", always)
    with pytest.raises(IntegrityError):  # a lasting failure is reported, not retried forever
        sweep._rdb_storage("postgresql://h/db", tries=2)
