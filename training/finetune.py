"""RL fine-tuning of a behaviour-cloned SAC policy that keeps what the cloning learned (issue 16).

    python -m training.finetune --start runs/sac_state_v10 --method bc --out runs/ft_bc --minutes 60

``--start`` is a ``training.train`` run folder whose newest checkpoint holds the cloned actor, the
replay buffer of its expert demonstrations and the observation normaliser (a run with
``--steps 0``, e.g. the one the shipped ``sac_state_servo`` came from). The BC term's targets
are the demos' *executed* actions (the DART-noised ones the replay buffer holds, clipped to
[-1, 1]), not the expert's clean labels: zero-mean noise leaves their mean where the labels are,
except near the bounds. The methods
(``training/configs/finetune.json``, one block each) are ways of doing SAC from there:

* ``sac``: plain SAC, demos and online data sampled in proportion to their counts (what
  ``training.train --resume`` does; the run that collapsed from 0.7 to 0.0);
* ``bc``: a behaviour-cloning term in the actor loss, TD3+BC's form (Fujimoto and Gu, 2021):
  ``lambda * (alpha log pi - Q) + |mu(s_demo) - a_demo|^2`` with ``lambda = w / mean|Q|``;
* ``rlpd``: symmetric sampling, half of every batch from the demos and half from online data
  (Ball et al., 2023, "Efficient online RL with offline data");
* ``rlpd_bc``: both, the BC term at ``w = 0.1`` (the one setting measured to hold the cloned
  policy's success; docs/training.md);
* ``conservative``: a ten times lower actor learning rate, a long critic warm-up on the demos
  with the actor frozen, and the critic's targets clipped to the returns the reward can give.

Every ``eval_freq`` RL steps the deterministic policy is scored on ``eval_episodes`` tuning seeds
(``evaluations.csv``, ``RUN/best/model.zip``; the start is scored too, as step 0), so a curve and
the best policy come out of each run; ``RUN/final/model.zip`` is the last. Fine-tuning stops
after ``--minutes`` of wall time (counted from the start, its evaluation and the critic warm-up
included) or ``--steps`` RL steps, whichever comes first. Curriculum options of the start run
(``start_grasped_prob``) stay in the training env and are left out of the evaluations and the
saved policies' env, as ``training.train`` does.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from outputs import to_jsonable
from outputs import argtypes
from training.rl.finetune_run import FineTuneRequest, run_finetune


def build_parser() -> argparse.ArgumentParser:
    d = FineTuneRequest(start=Path("."), method="", out=Path("."))
    ap = argparse.ArgumentParser(prog="python -m training.finetune", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--start", type=Path, required=True, help="training.train SAC run folder (cloned, with demos)")
    ap.add_argument("--method", required=True, help="a method of --config (its 'methods' block)")
    ap.add_argument("--out", type=Path, required=True, help="new run folder")
    ap.add_argument("--minutes", type=argtypes.finite_float, default=d.minutes,
                    help="wall-time budget of the fine-tuning")
    ap.add_argument("--steps", type=int, default=d.steps, help="RL env steps at most")
    ap.add_argument("--n-envs", type=int, default=d.n_envs)
    ap.add_argument("--seed", type=argtypes.seed, default=d.seed)
    ap.add_argument("--eval-freq", type=int, default=d.eval_freq, help="RL steps between evaluations")
    ap.add_argument("--eval-episodes", type=int, default=d.eval_episodes)
    ap.add_argument("--eval-seed", type=argtypes.seed, default=d.eval_seed, help="first tuning seed")
    ap.add_argument("--config", type=Path, default=d.config)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="METHOD.KEY=VALUE")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = argv if argv is not None else sys.argv[1:]
    ns = build_parser().parse_args(args)
    req = FineTuneRequest(start=ns.start, method=ns.method, out=ns.out, minutes=ns.minutes, steps=ns.steps,
                          n_envs=ns.n_envs, seed=ns.seed, eval_freq=ns.eval_freq, eval_episodes=ns.eval_episodes,
                          eval_seed=ns.eval_seed, config=ns.config, overrides=tuple(ns.overrides),
                          command="python -m training.finetune " + " ".join(shlex.quote(a) for a in args))
    try:
        res = run_finetune(req)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    best = max(res.rows, key=lambda r: r["success_rate"])
    print(json.dumps(to_jsonable({"best": str(res.best), "best_success": best["success_rate"],
                                  "rl_steps": res.rl_steps, "wall_time_s": round(res.wall_time_s, 1)}), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
