"""Optuna sweeps (the library behind ``python -m training.sweep``): the request and its checks, the
storage, the study, pruning, the objective and the best config.
"""

from __future__ import annotations

import contextlib
import json
import random
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from outputs import OutputPathError, argtypes, check_output_dir, check_output_path, to_jsonable
from training import POUR_ENV_ID
from training.rl.config import OPTIONAL_KEYS, REQUIRED_KEYS, check_algo, load_config
from training.env_spec import CLI_NAMES, EnvSpec, EnvSpecError
from training.request import RunRequest
from training.rl.sweep_space import override_keys, overrides_for, sample, search_space

#: Journal-file suffix, as the RL Zoo uses it (``--storage logs/study.log``).
JOURNAL_SUFFIX = ".log"
#: First tuning seed: below 10 000 (reported numbers), apart from the in-training 5000.. and 6000..
DEFAULT_TUNE_SEED = 7000
#: Settings that every process joining a study must share (the study's "sweep" user attribute).
SHARED_FIELDS = ("algo", "steps", "n_envs", "seed", "obs", "controller", "env_id", "config", "overrides",
                 "eval_episodes", "tune_seed", "report_every")
INSTALL_HINT = "pip install -e '.[sweep]' (or pip install 'optuna>=4')"


class SweepError(ValueError):
    """A sweep request that cannot run (the message names the option and its value)."""


@dataclass(frozen=True, kw_only=True)
class SweepRequest(RunRequest):
    """The ``python -m training.sweep`` options as keywords (see the module docstring).

    ``steps``: RL env steps per trial; ``report_every``: RL steps between pruning reports (None:
    a quarter of ``steps``); ``overrides``: ``KEY=VALUE`` settings held fixed in every trial;
    ``out``: folder of the trials' run folders (None: ``runs/sweeps/STUDY``); ``sampler_seed``:
    None draws a fresh one (give each process its own if set, or they sample alike).
    """

    algo: str
    trials: int
    storage: str
    study_name: str
    steps: int = 20_000
    obs: str = "state"
    controller: str = "servo"
    env_id: str = POUR_ENV_ID
    config: Path | None = None
    overrides: list[str] = field(default_factory=list)
    out: Path | None = None
    eval_episodes: int = 10
    tune_seed: int = DEFAULT_TUNE_SEED
    report_every: int | None = None
    pruner: str = "median"
    sampler_seed: int | None = None
    write_best: Path | None = None
    device: str = "cpu"


@dataclass(frozen=True)
class SweepResult:
    """What a sweep process leaves: the study's size after its trials and its best trial."""

    study_name: str
    trials_run: int
    trials_in_study: int
    complete: int
    pruned: int
    best_number: int | None
    best_value: float | None
    best_params: dict[str, Any]
    best_config: Path | None


def check_request(req: SweepRequest) -> SweepRequest:
    """Refuse a bad request before any work (message names the option and value); returns it with
    ``algo`` lower-cased, ``out``/``report_every`` defaulted and output paths made absolute."""
    try:
        algo = check_algo(req.algo)
    except ValueError as exc:
        raise SweepError(f"--algo: {exc}") from None
    try:
        req.check_run_fields()
    except ValueError as exc:
        raise SweepError(str(exc)) from None
    for flag, value, low in (("--trials", req.trials, 1), ("--steps", req.steps, 1),
                             ("--eval-episodes", req.eval_episodes, 1)):
        if value < low:
            raise SweepError(f"{flag} must be >= {low}, got {value}")
    if req.report_every is not None and req.report_every < 1:
        raise SweepError(f"--report-every must be >= 1, got {req.report_every}")
    if not req.study_name.strip():
        raise SweepError(f"--study-name must not be empty, got {req.study_name!r}")
    if req.pruner not in ("median", "none"):
        raise SweepError(f"--pruner must be median or none, got {req.pruner!r}")
    sweep_owned = sorted(k for k in override_keys(req.overrides) if k.startswith("eval."))
    if sweep_owned:
        raise SweepError(f"--set {', '.join(sweep_owned)}: the sweep sets the evaluation itself "
                         f"(--tune-seed, --eval-episodes, --report-every)")
    try:  # a typo in --set or a broken --config is refused now, not in the first trial
        cfg = load_config(algo, req.config, list(req.overrides))
    except (ValueError, FileNotFoundError) as exc:
        raise SweepError(f"--config/--set: {exc}") from None
    for flag, value in (("--tune-seed", req.tune_seed), ("--sampler-seed", req.sampler_seed)):
        if value is not None:
            try:
                argtypes.check_seed(value, flag)
            except ValueError as exc:
                raise SweepError(str(exc)) from None
    try:  # the trials' env, checked once here (each trial's run_training builds the same spec)
        EnvSpec.for_run(req.env_id, req.obs, req.controller, cfg["env_kwargs"]).validate(CLI_NAMES)
    except EnvSpecError as exc:  # --obs and --controller are named in the message itself
        where = "--env-id/--set env_kwargs: " if exc.field in ("env_id", "env_kwargs") else ""
        raise SweepError(f"{where}{exc}") from None
    if not search_space(algo, override_keys(req.overrides)):
        raise SweepError(f"--set fixes every searched {algo} parameter; nothing is left to sweep")
    check_storage(req.storage)  # before --out is made: a refused storage leaves nothing behind
    write_best = None
    if req.write_best is not None:
        write_best = _check_new_json(req.write_best, "--write-best")
    out = req.out if req.out is not None else Path("runs") / "sweeps" / req.study_name
    try:
        out = check_output_dir(out, what="--out", create_parents=req.out is None)
    except OutputPathError as exc:
        raise SweepError(str(exc)) from None
    report_every = req.report_every if req.report_every is not None else max(req.steps // 4, 1)
    return SweepRequest(**{**req.__dict__, "algo": algo, "out": out, "report_every": report_every,
                           "write_best": write_best, "overrides": list(req.overrides)})


def _check_new_json(path: Path, flag: str) -> Path:
    p = Path(path)
    if p.exists():
        raise SweepError(f"{flag}: {str(p)!r} already exists; it is never overwritten (choose another path)")
    try:
        return check_output_path(p, what=flag, suffixes=(".json",))
    except OutputPathError as exc:
        raise SweepError(str(exc)) from None


def _redacted(url: str) -> str:
    """``url`` with any password replaced by ``***`` (for messages)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001 - not parseable: nothing to hide that we can find
        return url


#: The first bytes of every SQLite database file.
SQLITE_MAGIC = b"SQLite format 3\x00"
#: Keys of every record in an Optuna journal file (one JSON object a line).
JOURNAL_KEYS = ("op_code", "worker_id")


def _refuse_foreign_file(path: Path, kind: str) -> None:
    """Refuse an existing ``--storage`` file that is not an Optuna store of ``kind`` ("journal" or
    "sqlite"), before Optuna opens it: Optuna would append to any file (a user's notes) or add its
    tables to another program's database. An empty file is a new store. The file is only read."""
    if path.is_dir():
        raise SweepError(f"--storage {str(path)!r} is a folder, not a {kind} file")
    if not path.is_file() or path.stat().st_size == 0:
        return
    if kind == "sqlite":
        with path.open("rb") as f:
            magic = f.read(len(SQLITE_MAGIC))
        if magic != SQLITE_MAGIC:
            raise SweepError(f"--storage {str(path)!r} exists and is not an SQLite database; it is left as it "
                             f"is (choose another file)")
        import sqlite3

        try:  # read-only: even a look must not change the file
            con = sqlite3.connect(f"{path.absolute().as_uri()}?mode=ro", uri=True)
            try:
                tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
            finally:
                con.close()
        except sqlite3.Error as exc:
            raise SweepError(f"--storage {str(path)!r}: cannot read the SQLite database ({exc})") from None
        if tables and "studies" not in tables:
            raise SweepError(f"--storage {str(path)!r} is an SQLite database of something else (tables "
                             f"{', '.join(sorted(tables)[:5])}), not an Optuna study; it is left as it is")
        return
    line = b""
    for _ in range(10):  # another process may be writing the journal's first record right now
        with path.open("rb") as f:
            line = f.readline(1 << 20)
        if line.endswith(b"\n"):
            break
        time.sleep(0.1)
    try:
        record = json.loads(line)
    except ValueError:
        record = None
    if not (isinstance(record, dict) and all(k in record for k in JOURNAL_KEYS)):
        raise SweepError(f"--storage {str(path)!r} exists and is not an Optuna journal (its first line is not a "
                         f"journal record); it is left as it is (choose another file)")


@contextlib.contextmanager
def _creation_lock(db: Path):
    """Hold an exclusive lock on ``DB.lock`` beside an SQLite database: processes that start
    together on a new file would otherwise each create Optuna's tables, and all but one fail on a
    UNIQUE constraint or "table already exists"."""
    import fcntl

    with open(db.with_name(db.name + ".lock"), "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _rdb_storage(url: str, tries: int = 5):
    """``RDBStorage(url)``, retried with backoff while another process creates the same schema
    (a database server, where no file lock reaches the other machines)."""
    import optuna
    from sqlalchemy.exc import IntegrityError, OperationalError

    for attempt in range(tries):
        try:
            return optuna.storages.RDBStorage(url)
        except (IntegrityError, OperationalError):
            if attempt == tries - 1:
                raise
            time.sleep(0.1 * 2**attempt * (1.0 + random.random()))
    raise AssertionError("unreachable")


def check_storage(url: str) -> tuple[str, Path | None]:
    """Check ``--storage`` without opening it: ``("journal", path)``, ``("sqlite", path)`` or
    ``("database", None)``. An existing file that is not an Optuna store of its kind is refused
    (:func:`_refuse_foreign_file`), so the sweep never writes into it."""
    if "://" in url:
        if not url.split("://", 1)[0].startswith("sqlite"):
            return "database", None
        # sqlite:///rel.db -> rel.db, sqlite:////abs.db -> /abs.db; a query (?timeout=30) is no part of the file
        name = url.split("://", 1)[1][1:].split("?", 1)[0]
        if not name or name == ":memory:":
            raise SweepError(f"--storage {url!r}: an in-memory SQLite database cannot be shared; "
                             f"give a file, e.g. sqlite:///sweep.db")
        db = Path(name).expanduser().absolute()
        if not db.parent.is_dir():
            raise SweepError(f"--storage {url!r}: folder {str(Path(name).parent)!r} does not exist")
        _refuse_foreign_file(db, "sqlite")
        return "sqlite", db
    if url.endswith(JOURNAL_SUFFIX):
        try:
            path = check_output_path(url, what="--storage", suffixes=(JOURNAL_SUFFIX,))
        except OutputPathError as exc:
            raise SweepError(str(exc)) from None
        _refuse_foreign_file(Path(path), "journal")
        return "journal", Path(path)
    raise SweepError(f"--storage {url!r} is neither a journal file (ending in {JOURNAL_SUFFIX}) nor a "
                     f"database URL (sqlite:///PATH.db, postgresql://USER@HOST/DB, mysql://USER@HOST/DB)")


def open_storage(url: str):
    """The Optuna storage for ``--storage`` (checked by :func:`check_storage` first): a journal
    file (``*.log``) or a database URL."""
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    kind, path = check_storage(url)
    if kind == "journal":
        return JournalStorage(JournalFileBackend(str(path)))
    try:
        with _creation_lock(path) if kind == "sqlite" else contextlib.nullcontext():
            return _rdb_storage(url)
    except Exception as exc:  # noqa: BLE001 - SQLAlchemy/drivers raise many types for a bad URL
        raise SweepError(f"--storage {_redacted(url)!r}: cannot open the database "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None


def _shared_settings(req: SweepRequest) -> dict[str, Any]:
    values = {k: getattr(req, k) for k in SHARED_FIELDS}
    values["config"] = str(req.config) if req.config is not None else None
    return to_jsonable(values)


def open_study(req: SweepRequest, storage):
    """Create the study or join it; refuse to join one whose shared settings differ."""
    import optuna

    if req.pruner == "median":
        # No pruning before 5 trials finished, nor in a trial's first third (early success rates are noise).
        pruner = optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=req.steps // 3)
    else:
        pruner = optuna.pruners.NopPruner()
    sampler = optuna.samplers.TPESampler(n_startup_trials=5, seed=req.sampler_seed)
    study = optuna.create_study(storage=storage, study_name=req.study_name, direction="maximize",
                                sampler=sampler, pruner=pruner, load_if_exists=True)
    mine = _shared_settings(req)
    theirs = study.user_attrs.get("sweep")
    if theirs is None:
        study.set_user_attr("sweep", mine)
    else:
        diff = [k for k in SHARED_FIELDS if theirs.get(k) != mine.get(k)]
        if diff:
            k = diff[0]
            raise SweepError(f"study {req.study_name!r} was started with {k}={json.dumps(theirs.get(k))}, this "
                             f"process has {k}={json.dumps(mine.get(k))} (differing: {', '.join(diff)}); "
                             f"use the study's settings or another --study-name")
    return study


class _Pruning(BaseCallback):
    """Reports each in-training evaluation to the Optuna trial and ends RL once it should be pruned."""

    def __init__(self, trial):
        super().__init__(verbose=0)
        self.trial = trial
        self.pruned = False
        self.last: dict[str, Any] | None = None

    def on_evaluation(self, row: dict[str, Any]) -> None:
        self.last = row
        if row["phase"] != "rl":  # the cloned policy's row (demo stage) is not an RL step
            return
        self.trial.report(float(row["success_rate"]), int(row["rl_timesteps"]))
        if self.trial.should_prune():
            self.pruned = True

    def _on_step(self) -> bool:
        return not self.pruned


def _objective(req: SweepRequest):
    import optuna

    from training.rl.train_run import TrainRequest, run_training

    eval_overrides = [f"eval.seed={req.tune_seed}", f"eval.episodes={req.eval_episodes}",
                      f"eval.freq={req.report_every}"]

    def objective(trial) -> float:
        params = sample(trial, req.algo, override_keys(req.overrides))
        overrides = list(req.overrides) + overrides_for(req.algo, params)
        run_dir = Path(req.out) / f"trial_{trial.number:04d}"
        trial.set_user_attr("overrides", overrides)  # what --write-best rebuilds the config from
        trial.set_user_attr("run_dir", str(run_dir))
        trial.set_user_attr("host", socket.gethostname())
        pruning = _Pruning(trial)
        summary = run_training(TrainRequest(out=run_dir, algo=req.algo, obs=req.obs, controller=req.controller,
                                            steps=req.steps, n_envs=req.n_envs, seed=req.seed, env_id=req.env_id,
                                            config=req.config, overrides=overrides + eval_overrides,
                                            device=req.device, progress=False),
                               extra_callbacks=[pruning], on_evaluation=pruning.on_evaluation)
        if summary["status"] != "done":
            raise KeyboardInterrupt  # Ctrl-C/SIGTERM during RL: stop the sweep (the trial is marked failed)
        final = pruning.last  # run_training evaluates the final model last
        trial.set_user_attr("rl_timesteps", summary["rl_timesteps"])
        trial.set_user_attr("wall_time_s", round(float(summary["wall_time_s"]), 1))
        trial.set_user_attr("fraction_in_glass", to_jsonable(final["fraction_in_glass"]))
        if pruning.pruned:
            raise optuna.TrialPruned(f"success {final['success_rate']:.2f} at RL step {final['rl_timesteps']}")
        return float(final["success_rate"])

    return objective


def best_config(study) -> dict[str, Any]:
    """The config (``training/configs`` format) of the study's best completed trial."""
    complete = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    if not complete:
        raise SweepError(f"study {study.study_name!r} has no completed trial yet; nothing to write")
    best = study.best_trial
    settings = study.user_attrs["sweep"]
    cfg = load_config(settings["algo"], settings["config"], best.user_attrs["overrides"])
    tune = f"{settings['tune_seed']}..{settings['tune_seed'] + settings['eval_episodes'] - 1}"
    about = (f"{settings['algo'].upper()} for {settings['env_id']} ({settings['obs']} observations, "
             f"{settings['controller']} controller), found by python -m training.sweep: study "
             f"{study.study_name!r}, trial {best.number} of {len(study.trials)}, success {best.value:.2f} on "
             f"tuning seeds {tune} after {settings['steps']} RL steps (seed {settings['seed']}). Sampled: "
             + ", ".join(f"{k}={json.dumps(v)}" for k, v in best.params.items()) + ".")
    out = {"about": about}
    out.update({k: cfg[k] for k in REQUIRED_KEYS})
    out.update({k: cfg[k] for k in OPTIONAL_KEYS if k in cfg and k != "about"})
    return out


def write_best_config(study, path: Path) -> Path:
    """Write :func:`best_config` to ``path``, a new file (an existing one is refused, never replaced)."""
    text = json.dumps(to_jsonable(best_config(study)), indent=2, allow_nan=False) + "\n"
    try:
        with open(path, "x") as f:
            f.write(text)
    except FileExistsError:
        raise SweepError(f"--write-best: {str(path)!r} already exists; it is never overwritten") from None
    return Path(path)


def _check_trial_folders(study, out: Path) -> None:
    """Refuse an ``--out`` that holds trial folders this study does not know (another study's):
    trial numbers restart in every study, so its trials would collide with them mid-sweep."""
    known = {t.user_attrs.get("run_dir") for t in study.get_trials(deepcopy=False)}
    foreign = sorted(p.name for p in out.glob("trial_*") if str(p) not in known)
    if foreign:
        raise SweepError(f"--out {str(out)!r} holds {foreign[0]}, which is not a trial of study "
                         f"{study.study_name!r} (another study's run?); choose another --out")


def run_sweep(req: SweepRequest) -> SweepResult:
    """Check ``req``, join (or create) the study and run ``req.trials`` trials in this process."""
    try:
        import optuna
    except ImportError:
        raise SweepError(f"the sweep needs Optuna, which is not installed: {INSTALL_HINT}") from None
    req = check_request(req)
    study = open_study(req, open_storage(req.storage))
    _check_trial_folders(study, Path(req.out))
    before = len(study.trials)
    study.optimize(_objective(req), n_trials=req.trials, gc_after_trial=True)
    trials = study.get_trials(deepcopy=False)
    complete = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    written = write_best_config(study, req.write_best) if req.write_best is not None else None
    best = study.best_trial if complete else None
    return SweepResult(study_name=req.study_name, trials_run=len(trials) - before, trials_in_study=len(trials),
                       complete=len(complete),
                       pruned=sum(t.state == optuna.trial.TrialState.PRUNED for t in trials),
                       best_number=best.number if best else None, best_value=best.value if best else None,
                       best_params=dict(best.params) if best else {}, best_config=written)
