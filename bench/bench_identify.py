"""Issue 14 targets: identify robots that differ from their model file, from robot-like logs.

For each robot seed: a fitting log and a held-out log (another excitation) of the same
robot from ``make-log`` (the noise of point 1: 4096-tick encoders, 0.229 rpm velocity
steps, torque noise σ = 1 % of the limit quantised at 5 mN·m, jittered sampling, a torque
delay), then ``identify`` twice — with the inertias (``--inertial``) and friction-only on the
nominal inertias — each validated on the held-out log. Reported per seed and mode: the
damping / frictionloss errors against the robot's truth, held-out torque NRMSE, the 5 s
open-loop max |Δq| (as ``identify --validate`` measures it, with the log's noisy torques),
and two same-run references for that last number: the robot's *true* model driven by the
same noisy torques (the floor the torque noise alone sets) and the identified model driven
by the noise-free torques. Optionally (``--sysid``) ``mujoco.sysid`` on the same logs.

Targets (reported, not asserted): damping within 10 %, frictionloss within 20 % on every
joint; held-out NRMSE ≤ 5 % overall and ≤ 10 % per joint; open-loop max |Δq| ≤ 0.02 rad.

Run: ``python -m bench.bench_identify --seeds 10000-10004 --json docs/results/identify_targets.json``
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

TARGETS = {"damping_pct": 10.0, "frictionloss_pct": 20.0, "nrmse_overall": 0.05, "nrmse_joint": 0.10,
           "max_abs_dq_rad": 0.02}


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out.extend(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


def run_seed(seed: int, *, duration: float, heldout: float, rate: float, delay: float, tmp: Path,
             reg, plot_dir: Path | None = None) -> dict:
    import numpy as np

    from dynamics.identification.cli_identify import truth_paths
    from dynamics.identification.identified_model import open_loop_error
    from dynamics.identification.identify_pipeline import run_identification
    from dynamics.identification.inertial_id import _columns
    from dynamics.identification.robot_log import SensorModel, make_log
    from outputs import write_json

    logs = {}
    t0 = time.perf_counter()
    for kind, exc_seed, dur in (("fit", seed, duration), ("heldout", seed + 500000, heldout)):
        r = make_log(robot_seed=seed, excitation_seed=exc_seed, duration=dur,
                     sensor=SensorModel(rate=rate, delay=delay))
        p = tmp / f"{kind}_{seed}.npz"
        np.savez(p, **r.log)
        tp = truth_paths(p)
        np.savez(tp["npz"], **r.truth_arrays)
        tp["xml"].write_text(r.robot_xml)
        write_json(tp["json"], r.truth)
        logs[kind] = (p, r)
    make_s = time.perf_counter() - t0
    truth = logs["fit"][1].truth["robot"]
    names = truth["joint_names"]
    d_true, f_true = np.array(truth["damping"]), np.array(truth["frictionloss"])
    out = {"seed": seed, "payload_kg": truth["payload_kg"], "truth": {"damping": d_true.tolist(),
           "frictionloss": f_true.tolist()}, "make_log_s": make_s,
           "excitation": logs["fit"][1].truth["excitation"], "modes": {}}
    for mode, inertial in (("inertial", True), ("friction_only", False)):
        xml = tmp / f"id_{mode}_{seed}.xml"
        plot = plot_dir / f"identify_heldout_{mode}_{seed}.png" if plot_dir else None
        doc = run_identification(model=None, data=logs["fit"][0], inertial=inertial,
                                 validate=logs["heldout"][0], write_model=xml, plot=plot, regressor=reg)
        damp = np.array([doc["joints"][n]["damping"] for n in names])
        fl = np.array([doc["joints"][n]["frictionloss"] for n in names])
        fl_std = np.array([doc["joints"][n]["F_std"] for n in names])
        v = doc["validation"]
        # Same-run references for the open-loop number (see the module docstring).
        held_p, held_r = logs["heldout"]
        with np.load(held_p) as z:
            t, q, tau = z["t"], z["q"], z["tau"]
        cols = _columns(t, q, tau, reg, cutoff=doc["filter"]["cutoff_hz"], delay=doc["delay_s"])
        k = cols.filt.keep
        floor = open_loop_error(truth_paths(held_p)["xml"], cols.filt.t[k], cols.filt.q[k], cols.filt.qd[k],
                                cols.filt.tau[k])
        ta = held_r.truth_arrays
        cols0 = _columns(t, ta["q"], ta["tau"], reg, cutoff=doc["filter"]["cutoff_hz"], delay=0.0)
        k0 = cols0.filt.keep
        clean = open_loop_error(xml, cols0.filt.t[k0], cols0.filt.q[k0], cols0.filt.qd[k0], cols0.filt.tau[k0])
        m = {"damping": damp.tolist(), "frictionloss": fl.tolist(), "frictionloss_std": fl_std.tolist(),
             "damping_err_pct": (100 * (damp / d_true - 1)).tolist(),
             "frictionloss_err_pct": (100 * (fl / f_true - 1)).tolist(),
             "nrmse_per_joint": [v["torque_nrmse"]["per_joint"][n] for n in names],
             "nrmse_overall": v["torque_nrmse"]["overall"], "max_abs_dq_rad": v["max_abs_dq_rad"],
             "max_abs_dq_per_joint": [v["max_abs_dq_per_joint"][n] for n in names],
             "truth_model_noisy_torque_max_abs_dq_rad": floor["max_abs_dq_rad"],
             "noise_free_torque_max_abs_dq_rad": clean["max_abs_dq_rad"],
             "delay_s": doc["delay_s"], "condition_number": doc["condition_number"],
             "cutoff_hz": doc["filter"]["cutoff_hz"], "identify_wall_s": doc["identify_wall_s"],
             "heldout_plot": str(plot) if plot else None}
        if inertial:
            m["base_parameter_count"] = doc["base_parameters"]["count"]
        m["met"] = {
            "damping": bool(np.all(np.abs(m["damping_err_pct"]) <= TARGETS["damping_pct"])),
            "frictionloss": bool(np.all(np.abs(m["frictionloss_err_pct"]) <= TARGETS["frictionloss_pct"])),
            "nrmse": bool(m["nrmse_overall"] <= TARGETS["nrmse_overall"]
                          and max(m["nrmse_per_joint"]) <= TARGETS["nrmse_joint"]),
            "open_loop": bool(m["max_abs_dq_rad"] <= TARGETS["max_abs_dq_rad"])}
        out["modes"][mode] = m
    return out


def sysid_compare(seed_result: dict, tmp: Path) -> dict:
    """``mujoco.sysid`` on the same logs, if importable (optional dependency)."""
    try:
        import mujoco.sysid  # noqa: F401
        from mujoco.sysid import optimize  # noqa: F401
    except Exception as exc:  # not installed / missing extras
        return {"available": False, "reason": f"{type(exc).__name__}: {exc}"}
    return {"available": True, "ran": False,
            "reason": "mujoco.sysid is importable, but the comparison is not implemented yet"}


def table(results: list[dict], names: list[str]) -> str:
    """Markdown: one row per seed and mode, worst errors and the validation numbers."""
    import numpy as np

    lines = ["| seed | mode | worst damping err % | worst frictionloss err % (joint) | NRMSE overall % | "
             "worst joint NRMSE % | open-loop max Δq rad | truth model, same torques | noise-free torques |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        for mode, m in r["modes"].items():
            de = np.abs(m["damping_err_pct"])
            fe = np.abs(m["frictionloss_err_pct"])
            j = int(np.argmax(fe))
            lines.append(f"| {r['seed']} | {mode} | {de.max():.1f} | {fe.max():.1f} ({names[j]}) | "
                         f"{100 * m['nrmse_overall']:.2f} | {100 * max(m['nrmse_per_joint']):.2f} | "
                         f"{m['max_abs_dq_rad']:.3f} | {m['truth_model_noisy_torque_max_abs_dq_rad']:.3f} | "
                         f"{m['noise_free_torque_max_abs_dq_rad']:.3f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="10000-10004", help="robot seeds, e.g. 10000-10004 or 1,2")
    ap.add_argument("--duration", type=float, default=120.0, help="fitting log, s")
    ap.add_argument("--heldout", type=float, default=15.0, help="held-out log, s")
    ap.add_argument("--rate", type=float, default=500.0, help="log sample rate, Hz")
    ap.add_argument("--delay", type=float, default=0.005, help="torque transport delay, s")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--markdown", type=Path, default=None)
    ap.add_argument("--plots", type=Path, default=None, help="folder for the held-out plots")
    ap.add_argument("--sysid", action="store_true", help="also run mujoco.sysid (optional dependency)")
    args = ap.parse_args(argv)
    from outputs import check_cli_outputs, check_output_dir, provenance

    from bench.report import publish

    check_cli_outputs(ap, [("--json", args.json, (".json",)), ("--markdown", args.markdown, (".md",))])
    if args.plots is not None:
        check_output_dir(args.plots, what="--plots")
    from dynamics.identification.identify_pipeline import nominal_regressor

    _, reg = nominal_regressor(None)
    seeds = _seeds(args.seeds)
    results = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for s in seeds:
            r = run_seed(s, duration=args.duration, heldout=args.heldout, rate=args.rate, delay=args.delay,
                         tmp=Path(tmp), reg=reg, plot_dir=args.plots)
            if args.sysid:
                r["sysid"] = sysid_compare(r, Path(tmp))
            results.append(r)
            print(table([r], reg.joint_names).splitlines()[-2:][0])
            print(table([r], reg.joint_names).splitlines()[-1])
            sys.stdout.flush()
    md = table(results, reg.joint_names)
    doc = {"command": "python -m bench.bench_identify " + " ".join(argv if argv is not None else sys.argv[1:]),
           "settings": {"duration_s": args.duration, "heldout_s": args.heldout, "rate_hz": args.rate,
                        "delay_s": args.delay, "jitter": 0.05, "torque_noise": "1 % of the limit",
                        "data": "simulated robot (MuJoCo) with simulated sensor noise"},
           "targets": TARGETS, "joint_names": reg.joint_names, "results": results,
           "all_met": {mode: {k: all(r["modes"][mode]["met"][k] for r in results)
                              for k in results[0]["modes"][mode]["met"]} for mode in results[0]["modes"]},
           "wall_s": time.perf_counter() - t0, "provenance": provenance()}
    publish(md, doc, markdown=args.markdown, json=args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
