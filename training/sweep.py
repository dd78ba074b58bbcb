"""Hyperparameter sweeps with Optuna, shared across processes and machines.

    python -m training.sweep --algo sac --trials 20 --storage runs/sweep_sac.log --study-name sac_scratch \\
        --steps 20000 --set demos.expert_episodes=0 --write-best out/sac_best.json

Each trial samples the algorithm's search space (:mod:`training.rl.sweep_space`), trains through
:func:`training.rl.train_run.run_training` for ``--steps`` RL env steps (its run folder is
``--out/trial_NNNN``), reports the in-training success rate on the tuning seeds every
``--report-every`` steps so that Optuna's ``MedianPruner`` can stop a poor trial early, and returns
the final policy's success rate on those seeds (``--tune-seed``, ``--eval-episodes`` episodes).

``--storage`` follows the SB3 RL Zoo: a path ending in ``.log`` is an Optuna journal file (one
machine, or several sharing a file system), anything with ``://`` a database URL
(``sqlite:///sweep.db`` locally; ``postgresql://user@host/db`` or ``mysql://...`` for many
machines, with the database's Python driver installed). Every process started with the same
``--storage`` and ``--study-name`` joins the same study; one whose settings (algorithm, budget,
env, base config and ``--set`` overrides, tuning seeds) differ from the study's is refused, so a
study never mixes incomparable trials. A key fixed with ``--set`` is left out of the search.

``--write-best PATH`` writes the study's best trial (over all processes) as a config file in
``training/configs/`` format, for ``python -m training.train --config PATH``; an existing file is
never overwritten. Optuna is an optional extra: ``pip install -e '.[sweep]'``.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

from envs.controllers import CONTROLLER_NAMES
from envs.pour_env import OBS_MODES
from outputs import argtypes, to_jsonable
from training import POUR_ENV_ID

#: Journal-file suffix, as the RL Zoo uses it (``--storage logs/study.log``).
from training.rl.sweep_run import DEFAULT_TUNE_SEED, SweepError, SweepRequest, run_sweep


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m training.sweep", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algo", required=True, help="sac, ppo or td3")
    ap.add_argument("--trials", type=int, required=True, help="trials this process runs (>= 1)")
    ap.add_argument("--storage", required=True, help="journal file PATH.log, or a database URL (sqlite:///PATH.db, "
                                                      "postgresql://USER@HOST/DB)")
    ap.add_argument("--study-name", required=True, help="study to create or join")
    ap.add_argument("--steps", type=int, default=20_000, help="RL env steps per trial (default 20000)")
    ap.add_argument("--n-envs", type=int, default=2, help="SubprocVecEnv workers per trial (default 2)")
    ap.add_argument("--seed", type=argtypes.seed, default=0, help="training seed of every trial (default 0)")
    ap.add_argument("--obs", default="state", help=f"{', '.join(OBS_MODES)} (default state)")
    ap.add_argument("--controller", default="servo", help=f"{', '.join(CONTROLLER_NAMES)} (default servo)")
    ap.add_argument("--env-id", default=POUR_ENV_ID)
    ap.add_argument("--config", type=Path, default=None, help="base config (default training/configs/ALGO.json)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="hold a config value fixed in every trial (its key is not searched); repeatable")
    ap.add_argument("--out", type=Path, default=None, help="folder for the trials' runs (default runs/sweeps/STUDY)")
    ap.add_argument("--eval-episodes", type=int, default=10, help="tuning episodes per evaluation (default 10)")
    ap.add_argument("--tune-seed", type=argtypes.seed, default=DEFAULT_TUNE_SEED,
                    help=f"first tuning seed (default {DEFAULT_TUNE_SEED})")
    ap.add_argument("--report-every", type=int, default=None, help="RL steps between pruning reports "
                                                                    "(default steps/4)")
    ap.add_argument("--pruner", default="median", help="median (Optuna's MedianPruner) or none")
    ap.add_argument("--sampler-seed", type=argtypes.seed, default=None, help="TPE sampler seed (default: fresh; give "
                                                                    "each process its own)")
    ap.add_argument("--write-best", type=Path, default=None, help="write the best trial as a config (new .json)")
    ap.add_argument("--device", default="cpu")
    return ap


def main(argv: list[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    req = SweepRequest(**vars(ns))
    # As in training.train: a process started in the background must still take Ctrl-C/SIGINT.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        result = run_sweep(req)
    except (SweepError, FileNotFoundError, FileExistsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # e.g. a sampled setting SB3 refuses
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted: the running trial is marked failed; finished trials stay in the study",
              file=sys.stderr)
        return 130
    print(json.dumps(to_jsonable(result.__dict__), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
