"""Train a pouring policy with stable-baselines3.

    python -m training.train --algo sac --obs state --controller servo --steps 50000 \\
        --n-envs 2 --seed 0 --out runs/sac_state

Pipeline (each stage configured in ``training/configs/<algo>.json``): expert demonstrations ->
behaviour cloning -> DAgger iterations -> (SAC/TD3) replay buffer prefilled with all of it and a
critic warm-up -> RL fine-tuning on the env's own reward for ``--steps`` environment steps, with
periodic evaluation (success rate, poured fraction, spill -> ``RUN/evaluations.csv``), the best
policy kept in ``RUN/best/``, atomic checkpoints in ``RUN/checkpoints/`` and logs in ``RUN/sb3_logs/``
(CSV + stdout; TensorBoard too when the ``tensorboard`` package is installed).

Resume an interrupted run with ``--out RUN --resume`` (same settings, from the last checkpoint,
replay buffer included). Ctrl-C (or SIGTERM) during RL saves a checkpoint before exiting (code 130).

``--robot``, ``--belief``, ``--robot-randomization`` and ``--joint-sensor`` set the env arguments of
the same names: each is ``--set env_kwargs.NAME=VALUE`` (kept in ``RUN/run.json``, the policy's
``env_kwargs`` and the evaluations' env), checked before any work.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

from envs.arguments import add_robot_arguments, check_robot_flags, robot_kwargs
from envs.controllers import CONTROLLER_NAMES
from envs.pour_env import OBS_MODES
from outputs import argtypes, to_jsonable
from training import POUR_ENV_ID
from training.rl.algos import ALGOS
from training.rl.train_run import TrainRequest, run_training


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m training.train", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algo", default=None, help=f"one of {', '.join(ALGOS)} (default sac)")
    ap.add_argument("--obs", default=None, help=f"observation mode: {', '.join(OBS_MODES)} (default state)")
    ap.add_argument("--controller", default=None, help=f"{', '.join(CONTROLLER_NAMES)} (default servo)")
    ap.add_argument("--steps", type=int, default=None, help="RL environment steps (after demos/DAgger)")
    ap.add_argument("--n-envs", type=int, default=None,
                    help="parallel envs (default: the config's vec_env, else 2)")
    ap.add_argument("--envs-per-worker", type=int, default=None,
                    help="envs per worker process (default: the config's vec_env when neither this nor "
                         "--n-envs is given, else 1); ppo.json's 8 envs, 4 per worker, keep two processes on "
                         "a 2-core machine")
    ap.add_argument("--seed", type=argtypes.seed, default=None, help="training seed (default 0)")
    ap.add_argument("--out", type=Path, required=True, help="run folder, e.g. runs/sac_state")
    ap.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    ap.add_argument("--config", type=Path, default=None, help="config file (default training/configs/ALGO.json)")
    ap.add_argument("--set", dest="overrides", action="append", default=None, metavar="KEY=VALUE",
                    help="override a config value, e.g. --set demos.expert_episodes=10 (repeatable)")
    ap.add_argument("--env-id", default=None, help=f"Gymnasium id (default {POUR_ENV_ID})")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_robot_arguments(ap)
    return ap


def robot_overrides(ns: argparse.Namespace) -> list[str]:
    """The robot flags given in ``ns`` as config overrides, ``env_kwargs.NAME=VALUE`` (VALUE as JSON)."""
    return [f"env_kwargs.{name}={json.dumps(value)}" for name, value in robot_kwargs(ns).items()]


def parse_args(argv: list[str] | None = None) -> TrainRequest:
    """The command line as a :class:`TrainRequest`; a bad robot flag (a missing or foreign arm file)
    exits with code 2 naming it, before any work."""
    parser = build_parser()
    ns = parser.parse_args(argv)
    try:
        check_robot_flags(ns)
    except ValueError as exc:
        parser.error(str(exc))
    robot = robot_overrides(ns)
    both = sorted({o.split("=", 1)[0] for o in robot} & {o.split("=", 1)[0].strip() for o in ns.overrides or []})
    if both:
        parser.error(f"{', '.join(both)}: set by a robot flag and by --set; give one")
    overrides = (ns.overrides or []) + robot if robot else ns.overrides
    return TrainRequest(out=ns.out, resume=ns.resume, algo=ns.algo, obs=ns.obs, controller=ns.controller,
                        steps=ns.steps, n_envs=ns.n_envs, envs_per_worker=ns.envs_per_worker, seed=ns.seed,
                        env_id=ns.env_id, config=ns.config, overrides=overrides, device=ns.device,
                        progress=not ns.no_progress)


def main(argv: list[str] | None = None) -> int:
    ns = parse_args(argv)
    # A process started in the background by a shell inherits SIGINT as ignored; the trainer always
    # wants Ctrl-C/SIGINT to reach it so that it can save a checkpoint.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        summary = run_training(ns)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted before the first checkpoint (during expert demos / cloning): nothing to resume; "
              "run the same command again", file=sys.stderr)
        return 130
    print(json.dumps(to_jsonable(summary), indent=2))
    return 130 if summary["status"] == "interrupted" else 0


if __name__ == "__main__":
    raise SystemExit(main())
