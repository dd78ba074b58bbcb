"""Write a drawn arm to an MJCF: a stand-in for a real arm that differs from the shipped file.

    python -m envs.draw_arm --seed 3 --out arm.xml [--json arm.json]

The arm is the shipped bare arm with joint-torque motors (``assets`` ``arm_torque``, what
``python -m dynamics make-log --model`` and ``identify`` work on) with a ``"dynamics"`` draw of
:mod:`envs.robot_draw` from ``numpy.random.default_rng(seed)``: every moving body's mass and
inertia × U(0.85, 1.15), its centre of mass moved up to ±1 cm per axis, each arm hinge's damping
and frictionloss × U(0.7, 1.3). The same seed writes the same arm. The pour envs simulate it with
``robot=arm.xml`` (keeping their own servos, scene, cup and liquid); ``make-log --model arm.xml
--unperturbed`` logs it as a robot would, and ``identify`` finds its model from that log alone.
``--json`` writes the drawn numbers (the truth, for checking, never for identification).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from .robot_draw import RobotDraw, write_arm_file
from .vx300s import VX300S, ArmHandles, ArmSpec, RobotModel

__all__ = ["DrawnArm", "draw_arm", "main"]


@dataclass(frozen=True)
class DrawnArm:
    """A written arm: its file and the draw's numbers (``RobotDraw.summary``: per body, per hinge)."""

    path: Path
    seed: int
    summary: dict[str, Any]


def draw_arm(*, seed: int, out: str | Path, spec: ArmSpec = VX300S) -> DrawnArm:
    """Draw an arm with ``seed`` (``"dynamics"`` spread) and write it to ``out`` (.xml)."""
    template = RobotModel.shipped(spec).torque_path
    model = mujoco.MjModel.from_xml_path(str(template))
    draw = RobotDraw(model, ArmHandles.from_model(model, spec), mode="dynamics")
    drawn = draw.draw(np.random.default_rng(int(seed)))
    write_arm_file(model, draw.physics(drawn), out, template=template)
    return DrawnArm(path=Path(out), seed=int(seed), summary=draw.summary(drawn))


def main(argv: list[str] | None = None) -> int:
    from outputs import check_cli_outputs, write_json
    from outputs.argtypes import seed as seed_type

    p = argparse.ArgumentParser(prog="python -m envs.draw_arm", description=__doc__.split("\n")[0])
    p.add_argument("--seed", type=seed_type, required=True, help="which arm (the same seed, the same arm)")
    p.add_argument("--out", type=Path, required=True, help="the arm's MJCF, .xml")
    p.add_argument("--json", type=Path, default=None, help="the drawn numbers, .json")
    args = p.parse_args(argv)
    check_cli_outputs(p, [("--out", args.out, (".xml",)), ("--json", args.json, (".json",))])
    arm = draw_arm(seed=args.seed, out=args.out)
    masses = ", ".join(f"{n} ×{b['mass_scale']:.3f}" for n, b in arm.summary["bodies"].items())
    print(f"wrote {arm.path}: arm {arm.seed}, masses {masses}")
    if args.json is not None:
        write_json(args.json, {"seed": arm.seed, "file": str(arm.path), **arm.summary})
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
