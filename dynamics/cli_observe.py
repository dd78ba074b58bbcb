"""``python -m dynamics observe``: weigh known masses welded at the gripper with the momentum observer."""

from __future__ import annotations

import argparse

DEFAULT_MASSES = (0.05, 0.1, 0.2, 0.3, 0.5)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "observe",
        help="the payload check: known masses at the gripper of the torque model, weighed by the observer",
        description="Weld each mass at the pinch site of the arm_torque model (an offset in the site "
                    "frame), hold still, then swing slowly; the momentum observer on the bare arm's EOM "
                    "(nominal friction) weighs it. Prints and writes the error vs mass table.",
    )
    p.add_argument("--masses", type=float, nargs="+", default=list(DEFAULT_MASSES), metavar="KG",
                   help="payload masses, kg (default 0.05 0.1 0.2 0.3 0.5)")
    p.add_argument("--offset", type=float, nargs=3, default=[0.0, 0.0, -0.02], metavar=("X", "Y", "Z"),
                   help="the payload's offset from the pinch site in its frame, m (default 0 0 -0.02)")
    p.add_argument("--hold", type=float, default=1.0, help="seconds held still (default 1)")
    p.add_argument("--move", type=float, default=3.0, help="seconds of slow swing (default 3)")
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
    check_cli_outputs(parser, [("--json", args.json, (".json",))])  # before any work
    for m in args.masses:
        if not 0.0 < m <= 2.0:
            parser.error(f"--masses: each mass must be in (0, 2] kg, got {m}")
    if args.hold < 0.3 or args.move < 1.0:
        parser.error(f"--hold must be >= 0.3 s and --move >= 1 s, got {args.hold} and {args.move}")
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
