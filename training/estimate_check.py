"""How far off an image policy's state estimate is *while it drives* (closed loop).

    python -m training.estimate_check --policy runs/bc_rgb/policy.zip --episodes 3 --seed 6000

The held-out error that ``training.distill`` reports is measured on the expert's episodes; a
student that drives differently may see frames no expert episode showed. This runs the student
in its own env (``"state+rgb"``, so the truth is at hand; the student is shown only its
``"rgb"`` part) and prints, per episode, the estimate's error at a few steps and its median over
the episode for the cup's and the glass's positions and the pinch-to-grasp vector (mm), with the
episode's outcome. ``--json`` writes the same. Nothing here trains or changes the policy.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path

from outputs import argtypes
from training.evaluation.estimate_report import FIELDS, REPORT_STEPS, EpisodeCheck, check_policy

__all__ = ["FIELDS", "REPORT_STEPS", "EpisodeCheck", "check_policy", "main"]


def main(argv: list[str] | None = None) -> int:
    from outputs import check_cli_outputs, write_json

    p = argparse.ArgumentParser(prog="python -m training.estimate_check", description=__doc__.split("\n")[0])
    p.add_argument("--policy", required=True, help="an image policy zip (training.distill's policy.zip)")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--seed", type=argtypes.seed, default=6000, help="first episode seed")
    p.add_argument("--visual-randomization", action="store_true")
    p.add_argument("--json", type=Path, default=None, help="write the rows here (.json; its folder must exist)")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    check_cli_outputs(p, [("--json", args.json, (".json",))])
    try:
        rows = check_policy(policy=args.policy, seeds=range(args.seed, args.seed + args.episodes),
                            visual_randomization=args.visual_randomization)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for r in rows:
        at = "  ".join(f"{f} " + "/".join(f"{v:.0f}" for v in r.error_mm[f]) for f in FIELDS)
        med = ", ".join(f"{f} {r.median_mm[f]:.1f}" for f in FIELDS)
        print(f"seed {r.seed}: error mm at steps {r.steps}: {at}; episode median: {med}; "
              f"success {r.success}, poured {r.poured_ml:.0f} ml")
    if args.json is not None:
        write_json(args.json, {"policy": str(args.policy), "rows": [asdict(r) for r in rows]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
