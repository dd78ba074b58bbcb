"""``python -m dynamics observe``: weigh known masses welded at the gripper with the momentum observer."""

from __future__ import annotations

import argparse

DEFAULT_MASSES = (0.05, 0.1, 0.2, 0.3, 0.5)
#: The ranges of the flags, checked while parsing (before any work). Hold: the observer's
#: 0.3 s fit window needs that much; move: one swing period; the upper ends bound the run
#: (about 0.1 s of computing per simulated second and mass). Offset: a load the gripper holds.
MAX_MASS_KG = 2.0
HOLD_S = (0.3, 60.0)
MOVE_S = (1.0, 300.0)
MAX_OFFSET_M = 0.25


def add_parser(sub) -> None:
    from outputs.argtypes import finite_number

    p = sub.add_parser(
        "observe",
        help="the payload check: known masses at the gripper of the torque model, weighed by the observer",
        description="Weld each mass at the pinch site of the arm_torque model (an offset in the site "
                    "frame), hold still, then swing slowly; the momentum observer on the bare arm's EOM "
                    "(nominal friction) weighs it. Prints and writes the error vs mass table.",
    )
    p.add_argument("--masses", type=finite_number("kg", low=0.0, low_open=True, high=MAX_MASS_KG), nargs="+",
                   default=list(DEFAULT_MASSES), metavar="KG",
                   help=f"payload masses, kg, each in (0, {MAX_MASS_KG:g}] (default 0.05 0.1 0.2 0.3 0.5)")
    p.add_argument("--offset", type=finite_number("m", low=-MAX_OFFSET_M, high=MAX_OFFSET_M,
                                                  why="a load held by the gripper"),
                   nargs=3, default=[0.0, 0.0, -0.02], metavar=("X", "Y", "Z"),
                   help=f"the payload's offset from the pinch site in its frame, m, each within "
                        f"±{MAX_OFFSET_M:g} (default 0 0 -0.02)")
    p.add_argument("--hold", type=finite_number(
                       "s", low=HOLD_S[0], high=HOLD_S[1],
                       why=f"at least the observer's {HOLD_S[0]:g} s fit window; the upper end bounds the run"),
                   default=1.0, help=f"seconds held still, {HOLD_S[0]:g}..{HOLD_S[1]:g} (default 1)")
    p.add_argument("--move", type=finite_number(
                       "s", low=MOVE_S[0], high=MOVE_S[1],
                       why="at least one slow swing; about 0.1 s of computing per second and mass"),
                   default=3.0, help=f"seconds of slow swing, {MOVE_S[0]:g}..{MOVE_S[1]:g} (default 3)")
    p.add_argument("--no-frictionloss", action="store_true", help="zero the joints' dry friction")
    p.add_argument("--json", type=str, default=None, help="write the table here (.json; its folder must exist)")
    p.set_defaults(func=run_observe, parser=p)


def run_observe(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from dynamics import derive_eom
    from dynamics.observer_trial import payload_trial
    from outputs import check_cli_outputs, provenance, write_json

    parser = args.parser
    check_cli_outputs(parser, [("--json", args.json, (".json",))])  # before any work (the numbers: argparse)
    started = provenance()
    eom = derive_eom()
    rows = []
    for m in args.masses:
        r = payload_trial(m, args.offset, eom=eom, hold=args.hold, move=args.move,
                          frictionloss=not args.no_frictionloss)
        rows.append({"mass_kg": m, "hold_kg": r.hold_mass, "hold_error_g": 1e3 * r.hold_error,
                     "move_kg": r.move_mass, "move_error_g": 1e3 * r.move_error,
                     "move_com_m": r.move_com.tolist(), "com_error_mm": 1e3 * r.com_error})
    table = Table(title=f"payload at the pinch (offset {args.offset} m), observer on the bare EOM, "
                        f"{'no dry friction' if args.no_frictionloss else 'MJCF friction'}")
    for col in ("mass (g)", "hold est. (g)", "hold error (g)", "swing est. (g)", "swing error (g)",
                "CoM error (mm)"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(f"{1e3 * r['mass_kg']:.0f}", f"{1e3 * r['hold_kg']:.1f}", f"{r['hold_error_g']:+.1f}",
                      f"{1e3 * r['move_kg']:.1f}", f"{r['move_error_g']:+.1f}", f"{r['com_error_mm']:.1f}")
    Console().print(table)
    if args.json:
        write_json(args.json, {
            "command": "python -m dynamics observe", "offset_m": list(args.offset), "hold_s": args.hold,
            "move_s": args.move, "frictionloss": not args.no_frictionloss,
            "data": "noise-free simulated torques (MuJoCo actuator forces)", "rows": rows,
            "provenance": started,
        })
        print(f"wrote {args.json}")
    return 0
