"""Where a policy's return comes from: the env's reward terms summed per episode (issue 16).

    python -m training.reward_terms --run runs/ppo_scratch --episodes 5 --seed 8000
    python -m training.reward_terms --policy training/policies/sac_state_servo.zip --episodes 5

A return of 20 can be a policy that reaches for the cup all episode or one that pours a little;
the per-term sums (``info["reward_terms"]``), the closest the pinch came to the cup's grasp
point and the share of episodes that grasped, lifted and poured tell which. ``--run`` reads a
``training.train`` run's newest checkpoint (a run stopped before its final policy still has
one) and evaluates it on the task itself (curriculum options left out, as the run's own
evaluations do).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

from outputs import OutputPathError, check_output_path, provenance, to_jsonable, write_json
from outputs import argtypes
from training.evaluation.reward_terms_report import TermReport, policy_from_run, reward_terms
from training.policy_io import load_policy

__all__ = ["TermReport", "reward_terms", "policy_from_run", "main"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m training.reward_terms", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--policy", help="a saved policy zip (or a shipped name)")
    src.add_argument("--run", type=Path, help="a training.train run folder: its newest checkpoint")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=argtypes.seed, default=8000, help="first seed")
    ap.add_argument("--json", type=Path, default=None, help="write the report here (.json)")
    a = ap.parse_args(argv)
    try:
        if a.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {a.episodes}")
        if a.json is not None:
            a.json = check_output_path(a.json, what="--json", suffixes=(".json",))
        policy = policy_from_run(a.run) if a.run is not None else load_policy(a.policy)
        report = reward_terms(policy, episodes=a.episodes, seed=a.seed)
    except (ValueError, FileNotFoundError, OutputPathError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    doc = dict(asdict(report), source=str(a.run or a.policy), checkpoint=policy.meta.get("checkpoint"),
               rl_timesteps=policy.meta.get("rl_timesteps"), provenance=provenance())
    print(json.dumps(to_jsonable({k: v for k, v in doc.items() if k != "provenance"}), indent=2))
    if a.json is not None:
        write_json(a.json, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
