"""``make-log`` and ``identify``: robot-like logs, and inertia + friction identification from a log.

    python -m dynamics make-log --robot-seed 10000 --out log.npz
    python -m dynamics make-log --robot-seed 10000 --excitation-seed 1 --duration 15 --out heldout.npz
    python -m dynamics identify --data log.npz --inertial --json id.json --write-model id.xml \\
        --validate heldout.npz

``make-log`` writes the log (``t, q, qd, tau, joint_names``) and, beside it, the robot's
truth: ``LOG.truth.json`` (masses, COMs, payload, damping, frictionloss, sensor gains and
delay), ``LOG.truth.npz`` (noise-free q, qd, tau at the log times) and ``LOG.robot.xml``
(the robot's MJCF). ``identify`` reads only the log. See docs/identify.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from outputs.argtypes import bounded_int, finite_number, seed

from .argtypes import auto_or_number

__all__ = ["add_parser", "truth_paths", "MAX_LOG_S"]

#: Longest log ``make-log`` makes, s: its 1 ms simulation holds about 1.25 MB per second of
#: log in memory (3600 s: about 4.5 GB; measured 0.64 GB peak for 300 s at 500 Hz) and runs
#: about 0.12 s per second of log on one core (3600 s: about 7 minutes).
MAX_LOG_S = 3600.0
_MB_PER_LOG_S = 1.25


def truth_paths(out: Path) -> dict[str, Path]:
    """The truth files ``make-log --out out`` writes beside the log."""
    stem = out.with_suffix("")
    return {"json": Path(f"{stem}.truth.json"), "npz": Path(f"{stem}.truth.npz"),
            "xml": Path(f"{stem}.robot.xml")}


def add_parser(sub) -> None:
    from .friction import MODELS

    g = sub.add_parser("make-log", help="a robot-like log of a seeded robot that differs from its model",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g.add_argument("--robot-seed", type=seed, required=True,
                   help="which robot (masses, COMs, payload, friction); >= 0")
    g.add_argument("--out", type=Path, required=True, help="the log, .npz (truth files go beside it)")
    g.add_argument("--model", type=Path, default=None, help="nominal MJCF (default: the shipped arm_torque)")
    g.add_argument("--excitation-seed", type=seed, default=None,
                   help="excitation seed, >= 0 (default: the robot seed); another one gives a held-out log")
    # The ranges are SensorModel.check's and the simulation's; refused while parsing, before any work.
    g.add_argument("--duration", type=finite_number(
        "s", low=10.0, high=MAX_LOG_S,
        why=f"at least one 10 s excitation period; at most {MAX_LOG_S:g} s, whose 1 ms simulation needs about "
            f"{_MB_PER_LOG_S * MAX_LOG_S / 1000:.1f} GB of memory"),
        default=60.0, help=f"log length, s (10..{MAX_LOG_S:g}; about {_MB_PER_LOG_S:g} MB of memory and 0.12 s "
                           f"of computing per second of log)")
    g.add_argument("--rate", type=finite_number("Hz", low=100.0, high=500.0), default=200.0,
                   help="sample rate, Hz (100..500)")
    g.add_argument("--jitter", type=finite_number("of the period", low=0.0, high=0.3, high_open=True), default=0.05,
                   help="σ of the sample-time jitter, fraction of the period ([0, 0.3))")
    g.add_argument("--delay", type=finite_number("s", low=0.0, high=0.05), default=0.0,
                   help="torque transport delay, s (0..0.05)")
    g.add_argument("--gain-error", type=finite_number("%", low=0.0, high=20.0), default=0.0,
                   help="per-joint torque gain error up to ± this %% (0..20)")
    g.add_argument("--candidates", type=bounded_int(low=1, high=1000, what="excitations",
                                                    why="each is scored in about 20 ms"), default=24,
                   help="excitations drawn, 1..1000; the one that pins the friction best is used")
    g.add_argument("--unperturbed", action="store_true",
                   help="log the model file's own arm (no mass, COM, payload or friction change; same sensors)")
    g.set_defaults(func=_make_log_cmd, parser=g)

    f = sub.add_parser("identify", help="identify friction (and inertia) from a log; write an MJCF",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    f.add_argument("--model", type=Path, default=None, help="nominal MJCF (default: the shipped arm_torque)")
    f.add_argument("--data", type=Path, required=True, help="the log, .npz: q, tau, t (qd, qdd, joint_names optional)")
    f.add_argument("--friction", default="coulomb-viscous", choices=list(MODELS))
    f.add_argument("--inertial", action="store_true", help="identify the link inertias too")
    f.add_argument("--json", type=Path, required=True, help="results, .json")
    f.add_argument("--write-model", type=Path, default=None, help="the identified MJCF, .xml")
    f.add_argument("--validate", type=Path, default=None, help="held-out log, .npz")
    f.add_argument("--plot", type=Path, default=None, help="held-out plot, .png (with --validate)")
    f.add_argument("--delay", type=auto_or_number("--delay", "s", high=0.2), default="auto", help="torque delay, s, or 'auto' (estimated)")
    f.add_argument("--cutoff", type=finite_number("Hz", low=0.0, low_open=True), default=None,
                   help="filter cutoff, Hz (default: the documented rule)")
    f.add_argument("--v-band", type=finite_number("rad/s", low=0.0, why="the |q̇| below which rows are left out"),
                   default=None, help="leave out |q̇| below this, rad/s (default 0.2; must lie below the log's speeds)")
    f.set_defaults(func=_identify_cmd, parser=f)


def _write_each(writes) -> list[str]:
    """Run each zero-argument write; return the messages of those that failed (each already
    printed as one ``error:`` line), so one output that cannot be written stops no other."""
    from outputs import OutputWriteError

    failed = []
    for write in writes:
        try:
            write()
        except OutputWriteError as exc:
            print(f"error: {exc}", file=sys.stderr)
            failed.append(str(exc))
    return failed


def _errors():
    from outputs import OutputPathError

    from dynamics.eom import EOMError
    from .trials import TrialError

    return (OutputPathError, TrialError, EOMError, ValueError, FileNotFoundError)


def _make_log_cmd(args) -> int:
    from outputs import check_cli_outputs, save_npz_atomic, write_json, write_text_atomic

    from .robot_log import SensorModel, make_log

    out = args.out
    tp = truth_paths(out)
    check_cli_outputs(args.parser, [("--out", out, (".npz",)), ("--out (truth .json)", tp["json"], (".json",)),
                                    ("--out (truth .npz)", tp["npz"], (".npz",)),
                                    ("--out (robot .xml)", tp["xml"], (".xml",))])
    try:
        sensor = SensorModel(rate=args.rate, jitter=args.jitter, delay=args.delay, gain_pct=args.gain_error)
        sensor.check()
        r = make_log(robot_seed=args.robot_seed, model=args.model, excitation_seed=args.excitation_seed,
                     duration=args.duration, sensor=sensor, candidates=args.candidates,
                     unperturbed=args.unperturbed)
    except _errors() as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    # Each file complete or absent; one that cannot be written (a full disk) does not stop the
    # others: the log first (identify needs only it), then its truth, each failure one line.
    failed = _write_each([
        lambda: save_npz_atomic(out, **r.log),
        lambda: save_npz_atomic(tp["npz"], **r.truth_arrays),
        lambda: write_text_atomic(tp["xml"], r.robot_xml),
        lambda: write_json(tp["json"], {**r.truth, "log": str(out), "robot_xml": str(tp["xml"])}),
    ])
    if failed:
        return 2
    print(f"log {out}: {len(r.log['t'])} samples, {args.duration:g} s at {args.rate:g} Hz; "
          f"excitation: condition number {r.truth['excitation']['cond']:.1f}, predicted worst friction "
          f"std {100 * max(map(max, r.truth['excitation']['predicted_rel_std'])):.1f} %; "
          f"truth {tp['json']}, {tp['npz']}, {tp['xml']} ({r.info['wall_s']:.1f} s)")
    return 0


def _identify_cmd(args) -> int:
    import tempfile

    from outputs import OutputWriteError, check_cli_outputs, copy_atomic, provenance, write_json

    from .identify_pipeline import run_identification

    check_cli_outputs(args.parser, [("--json", args.json, (".json",)), ("--write-model", args.write_model, (".xml",)),
                                    ("--plot", args.plot, (".png",))])
    if args.plot is not None and args.validate is None:
        args.parser.error("--plot draws the held-out validation: give --validate HELDOUT.npz too")
    for flag, p in (("--data", args.data), ("--validate", args.validate), ("--model", args.model)):
        if p is not None and not Path(p).is_file():
            args.parser.error(f"{flag}: file not found: {p}")
    # The pipeline writes the model and the plot into a scratch folder (the validation reads the
    # model from there); each is then copied to its target, complete or absent. So a target that
    # cannot be written (a full disk) costs only that file, never the fit: the JSON is still
    # written, with the results, and names the output that failed ("error" in its entry).
    with tempfile.TemporaryDirectory(prefix="viperx-identify-") as scratch:
        staged_model = Path(scratch) / "model.xml" if args.write_model is not None else None
        staged_plot = Path(scratch) / "plot.png" if args.plot is not None else None
        try:
            doc = run_identification(model=args.model, data=args.data, friction=args.friction,
                                     inertial=args.inertial, delay=args.delay, cutoff=args.cutoff,
                                     v_band=args.v_band, validate=args.validate,
                                     write_model=staged_model, plot=staged_plot)
        except _errors() as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except OSError as exc:  # the scratch folder itself (the system's temporary folder) is full
            print(f"error: {OutputWriteError.from_os_error(exc.filename or scratch, exc)}", file=sys.stderr)
            return 2
        failed: list[str] = []
        if staged_model is not None:
            entry = doc.setdefault("written_model", {})
            try:
                copy_atomic(staged_model, args.write_model)
                entry["path"] = str(args.write_model)
            except OutputWriteError as exc:
                entry.update(path=str(args.write_model), error=str(exc))
                failed.append(str(exc))
        if staged_plot is not None and "validation" in doc:
            try:
                copy_atomic(staged_plot, args.plot)
                doc["validation"]["plot"] = str(args.plot)
            except OutputWriteError as exc:
                doc["validation"].update(plot=None, plot_error=str(exc))
                failed.append(str(exc))
    doc["provenance"] = provenance()
    json_written = True
    try:
        write_json(args.json, doc)
    except OutputWriteError as exc:
        failed.append(str(exc))
        json_written = False
    _print(doc)
    for msg in failed:  # after the table, so they are the last lines the user sees
        print(f"error: {msg}", file=sys.stderr)
    if json_written:
        print(f"json: {args.json}")
    return 2 if failed else 0


def _print(doc: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    v = doc.get("validation")
    tab = Table(title=f"identify ({doc['friction_model']}{', inertial' if doc['inertial'] else ', friction only'}): "
                      f"delay {1000 * doc['delay_s']:.1f} ms, cond {doc['condition_number']:.1f}, "
                      f"cutoff {doc['filter']['cutoff_hz']:.2f} Hz")
    cols = ["joint", "damping", "frictionloss"] + (["held-out NRMSE %", "open-loop max |Δq| rad"] if v else [])
    for c in cols:
        tab.add_column(c, justify="left" if c == "joint" else "right")
    for name, e in doc["joints"].items():
        row = [name, f"{e['damping']:.4g}", f"{e['frictionloss']:.4g}"]
        if v:
            row += [f"{100 * v['torque_nrmse']['per_joint'][name]:.2f}", f"{v['max_abs_dq_per_joint'][name]:.4f}"]
        tab.add_row(*row)
    con = Console()
    con.print(tab)
    seg = doc.get("segments")
    if seg and seg["of"] > 1:
        gaps = ", ".join(f"{g:.3g} s" for g in seg["gaps_s"])
        used = ", ".join(f"{s['t0']:.2f}-{s['t1']:.2f} s" for s in seg["list"] if s["used"])
        con.print(f"log split at {len(seg['gaps_s'])} gap(s) in t ({gaps}): {seg['count']} of {seg['of']} "
                  f"segments fitted ({used}); {doc['log_length']['log_duration_s']:.1f} s of rows")
    for w in (doc.get("written_model") or {}).get("warnings", []) + doc.get("model_warnings", []):
        con.print(f"warning: {w}")
    if v:
        ol = "; ".join(f"driven by {k} {r['max_abs_dq_rad']:.4f} rad" for k, r in v["open_loop"].items())
        con.print(f"held-out torque NRMSE overall {100 * v['torque_nrmse']['overall']:.2f} %, "
                  f"open-loop {v['open_loop_s']:.0f} s max |Δq|: {ol}")
    ll = doc["log_length"]
    rec = doc["recommended_duration_s"]
    if rec is not None:
        con.print(f"log {ll['log_duration_s']:.0f} s; worst friction std {100 * max(map(max, ll['rel_std'])):.1f} % "
                  f"({ll['worst']}); recommended length for {100 * ll['goal']:.1f} %: {rec:.0f} s")
    else:
        con.print(f"log {ll['log_duration_s']:.0f} s; no friction parameter resolved from zero: record longer")
    if ll["unresolved"]:
        con.print(f"not told from zero (value within one std of its bound 0; left out of the recommended "
                  f"length): {', '.join(ll['unresolved'])}")
