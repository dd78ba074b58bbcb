"""Put a state policy's actor behind an image student's estimator: one image policy.

    python -m training.graft --student runs/bc_rgb_v10/policy.zip \
        --head training/policies/sac_state_servo.zip --out runs/bc_rgb_v10_state_head/policy.zip

The image student (:mod:`training.distill`) is an estimator (image + proprioception -> the
normalised state) and a head. A state policy's actor reads the same state vector, in its own
normalisation. The graft keeps the student's estimator and takes the state policy's actor as the
head: the estimator's state statistics become the state policy's, and the objects' MLP's last
layer is rescaled so that its estimates in metres stay exactly what they were. The result is an
SB3 SAC ``MultiInputPolicy`` zip like the student's (``training.evaluate`` loads it); its
metadata names both parts and adds their training wall times.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from training.imitation.graft_run import graft_head
from training.policy_io import save_policy

__all__ = ["graft_head", "main"]


def main(argv: list[str] | None = None) -> int:
    from outputs import check_cli_outputs

    p = argparse.ArgumentParser(prog="python -m training.graft", description=__doc__.split("\n")[0])
    p.add_argument("--student", required=True, help="an image student zip (training.distill, --no-lift)")
    p.add_argument("--head", required=True, help="a state policy zip whose actor becomes the head")
    p.add_argument("--out", type=Path, required=True, help="the grafted policy (.zip; never overwritten)")
    args = p.parse_args(argv)
    check_cli_outputs(p, [("--out", args.out, (".zip",))])
    try:
        lp = graft_head(student=args.student, head=args.head)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    save_policy(lp.model, args.out, None, lp.meta)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
