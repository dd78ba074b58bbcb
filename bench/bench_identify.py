"""Issue 14 targets: identify robots that differ from their model file, from robot-like logs.

For each robot seed: a fitting log (300 s by default, the length docs/identify.md
recommends) and a held-out log (another excitation) of the same robot from ``make-log``
(the noise of point 1: 4096-tick encoders, 0.229 rpm velocity steps, torque noise σ = 1 % of
the limit quantised at 5 mN·m, jittered sampling, a torque delay; the log also holds the
commanded torque ``tau_cmd``), then ``identify`` twice — with the inertias (``--inertial``)
and friction-only on the nominal inertias — each validated on the held-out log. Reported per
seed and mode: the damping / frictionloss errors against the robot's truth, held-out torque
NRMSE, and the 5 s open-loop max |Δq| driven by the commanded torque (what the target is
judged on) and by the measured torque; and a reference row, the robot's *true* model on the
same held-out log driven both ways (the floor each drive sets). ``--gain-error-seeds`` adds
robots whose log has a per-joint torque gain error (inertial only). Optionally
(``--sysid``) ``mujoco.sysid`` on the same logs.

Targets (reported, not asserted): damping within 10 %, frictionloss within 20 % on every
joint; held-out NRMSE ≤ 5 % overall and ≤ 10 % per joint; open-loop max |Δq| ≤ 0.02 rad.

Run: ``python -m bench.bench_identify --seeds 10000-10004 --gain-error-seeds 10000 --json docs/results/identify_targets.json``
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


def _make_logs(seed: int, *, duration: float, heldout: float, rate: float, delay: float, gain_pct: float,
               tmp: Path, tag: str = "") -> dict:
    """Fitting and held-out logs of robot ``seed`` (truth files beside them, as make-log writes)."""
    import numpy as np

    from dynamics.identification.cli_identify import truth_paths
    from dynamics.identification.robot_log import SensorModel, make_log
    from outputs import write_json

    logs = {}
    for kind, exc_seed, dur in (("fit", seed, duration), ("heldout", seed + 500000, heldout)):
        r = make_log(robot_seed=seed, excitation_seed=exc_seed, duration=dur,
                     sensor=SensorModel(rate=rate, delay=delay, gain_pct=gain_pct))
        p = tmp / f"{kind}_{seed}{tag}.npz"
        np.savez(p, **r.log)
        tp = truth_paths(p)
        np.savez(tp["npz"], **r.truth_arrays)
        tp["xml"].write_text(r.robot_xml)
        write_json(tp["json"], r.truth)
        logs[kind] = (p, r)
    return logs


def _open_loop(doc: dict) -> dict:
    v = doc["validation"]["open_loop"]
    return {"max_abs_dq_rad_tau_cmd": v["tau_cmd"]["max_abs_dq_rad"], "max_abs_dq_rad_tau": v["tau"]["max_abs_dq_rad"],
            "max_abs_dq_per_joint_tau_cmd": list(v["tau_cmd"]["max_abs_dq_per_joint"].values()),
            "max_abs_dq_per_joint_tau": list(v["tau"]["max_abs_dq_per_joint"].values())}


def run_seed(seed: int, *, duration: float, heldout: float, rate: float, delay: float, tmp: Path,
             reg, plot_dir: Path | None = None, gain_pct: float = 0.0, modes=("inertial", "friction_only"),
             truth_row: bool = True) -> dict:
    import numpy as np

    from dynamics.identification.cli_identify import truth_paths
    from dynamics.identification.identify_pipeline import load_log, open_loop_runs, run_identification

    t0 = time.perf_counter()
    tag = f"_gain{gain_pct:g}" if gain_pct else ""
    logs = _make_logs(seed, duration=duration, heldout=heldout, rate=rate, delay=delay, gain_pct=gain_pct,
                      tmp=tmp, tag=tag)
    make_s = time.perf_counter() - t0
    truth = logs["fit"][1].truth["robot"]
    gain = np.array(logs["fit"][1].truth["sensor"]["gain"])
    names = truth["joint_names"]
    d_true, f_true = np.array(truth["damping"]), np.array(truth["frictionloss"])
    out = {"seed": seed, "payload_kg": truth["payload_kg"], "gain_error_pct": gain_pct, "gain": gain.tolist(),
           "truth": {"damping": d_true.tolist(), "frictionloss": f_true.tolist()}, "make_log_s": make_s,
           "excitation": logs["fit"][1].truth["excitation"], "modes": {}}
    held_p = logs["heldout"][0]
    for mode in modes:
        inertial = mode == "inertial"
        xml = tmp / f"id_{mode}_{seed}{tag}.xml"
        plot = plot_dir / f"identify_heldout_{mode}_{seed}{tag}.png" if plot_dir else None
        doc = run_identification(model=None, data=logs["fit"][0], inertial=inertial,
                                 validate=held_p, write_model=xml, plot=plot, regressor=reg)
        damp = np.array([doc["joints"][n]["damping"] for n in names])
        fl = np.array([doc["joints"][n]["frictionloss"] for n in names])
        fl_std = np.array([doc["joints"][n]["F_std"] for n in names])
        v = doc["validation"]
        m = {"damping": damp.tolist(), "frictionloss": fl.tolist(), "frictionloss_std": fl_std.tolist(),
             "damping_err_pct": (100 * (damp / d_true - 1)).tolist(),
             "frictionloss_err_pct": (100 * (fl / f_true - 1)).tolist(),
             # A torque gain g scales what the log sees of the robot: g ⊙ truth is what a fit can reach.
             "damping_err_vs_gain_pct": (100 * (damp / (gain * d_true) - 1)).tolist(),
             "frictionloss_err_vs_gain_pct": (100 * (fl / (gain * f_true) - 1)).tolist(),
             "nrmse_per_joint": [v["torque_nrmse"]["per_joint"][n] for n in names],
             "nrmse_overall": v["torque_nrmse"]["overall"], "max_abs_dq_rad": v["max_abs_dq_rad"],
             "open_loop_torque": v["open_loop_torque"], **_open_loop(doc),
             "recommended_duration_s": doc["recommended_duration_s"],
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
        out["filter"] = {"cutoff_hz": doc["filter"]["cutoff_hz"], "delay_s": doc["delay_s"]}
    if truth_row:
        # The floor of the open-loop numbers: the robot's own model on the same held-out log,
        # through the same validation (state filter, the inertial fit's delay), driven both ways.
        from dynamics.identification.inertial_id import validation_states

        held = load_log(held_p, reg.joint_names)
        p = validation_states(held.t, held.q, held.tau, delay=out["filter"]["delay_s"])
        runs = open_loop_runs(truth_paths(held_p)["xml"], p, held)
        out["truth_model"] = {"max_abs_dq_rad_tau_cmd": runs["tau_cmd"]["max_abs_dq_rad"],
                              "max_abs_dq_rad_tau": runs["tau"]["max_abs_dq_rad"],
                              "max_abs_dq_per_joint_tau_cmd": runs["tau_cmd"]["per_joint"].tolist(),
                              "max_abs_dq_per_joint_tau": runs["tau"]["per_joint"].tolist(),
                              "one_lsb_offset": lsb_sensitivity(truth_paths(held_p)["xml"], p, held)}
    return out


def lsb_sensitivity(model_xml, p: dict, held) -> dict:
    """How far one torque quantum moves the open loop: the robot's own model under the commanded
    torque plus a constant ±1 LSB (5 mN·m) on one joint at a time, from the same start state.

    Returns ``max_abs_dq_rad`` (n,) per perturbed joint (the larger of both signs), ``lsb_nm``.
    A model whose low-frequency torque error on that joint is one LSB drifts about this far.
    """
    import numpy as np

    from dynamics.identification.identified_model import open_loop_error
    from dynamics.identification.robot_log import TORQUE_LSB

    n = held.tau_cmd.shape[1]
    out = []
    for j in range(n):
        e = np.zeros(n)
        e[j] = TORQUE_LSB
        out.append(max(open_loop_error(model_xml, p["t"], p["q"], p["qd"], held.tau_cmd + sg * e,
                                       tau_t=held.t)["max_abs_dq_rad"] for sg in (1.0, -1.0)))
    return {"max_abs_dq_rad": out, "lsb_nm": TORQUE_LSB}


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
    """Markdown rows of ``results`` (the tables of :mod:`bench.identify_tables`)."""
    from bench.identify_tables import summary

    return summary({"targets": TARGETS, "joint_names": names, "results": results})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="10000-10004", help="robot seeds, e.g. 10000-10004 or 1,2")
    ap.add_argument("--duration", type=float, default=300.0,
                    help="fitting log, s (300: the length docs/identify.md recommends for this arm's noise)")
    ap.add_argument("--heldout", type=float, default=15.0, help="held-out log, s")
    ap.add_argument("--rate", type=float, default=500.0, help="log sample rate, Hz")
    ap.add_argument("--delay", type=float, default=0.005, help="torque transport delay, s")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--markdown", type=Path, default=None)
    ap.add_argument("--plots", type=Path, default=None, help="folder for the held-out plots")
    ap.add_argument("--sysid", action="store_true", help="also run mujoco.sysid (optional dependency)")
    ap.add_argument("--gain-error-seeds", default="", help="robots also run with a torque gain error (inertial only)")
    ap.add_argument("--gain-error", type=float, default=5.0, help="its size, ± %% per joint (make-log --gain-error)")
    args = ap.parse_args(argv)
    from outputs import check_cli_outputs, check_output_dir, provenance

    from bench.report import publish

    check_cli_outputs(ap, [("--json", args.json, (".json",)), ("--markdown", args.markdown, (".md",))])
    if args.plots is not None:
        check_output_dir(args.plots, what="--plots")
    from dynamics.identification.identify_pipeline import nominal_regressor

    prov = provenance()  # the code as the run starts (files edited while it runs are not what ran)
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
            print("\n".join(table([r], reg.joint_names).splitlines()[2:]), flush=True)
        gain_results = []
        for s in _seeds(args.gain_error_seeds) if args.gain_error_seeds else []:
            r = run_seed(s, duration=args.duration, heldout=args.heldout, rate=args.rate, delay=args.delay,
                         tmp=Path(tmp), reg=reg, gain_pct=args.gain_error, modes=("inertial",))
            gain_results.append(r)
            print("\n".join(table([r], reg.joint_names).splitlines()[2:]), flush=True)
    md = table(results + gain_results, reg.joint_names)
    doc = {"command": "python -m bench.bench_identify " + " ".join(argv if argv is not None else sys.argv[1:]),
           "settings": {"duration_s": args.duration, "heldout_s": args.heldout, "rate_hz": args.rate,
                        "delay_s": args.delay, "jitter": 0.05, "torque_noise": "1 % of the limit",
                        "data": "simulated robot (MuJoCo) with simulated sensor noise"},
           "targets": TARGETS, "joint_names": reg.joint_names, "results": results,
           "gain_error_results": gain_results, "gain_error_pct": args.gain_error,
           "all_met": {mode: {k: all(r["modes"][mode]["met"][k] for r in results)
                              for k in results[0]["modes"][mode]["met"]} for mode in results[0]["modes"]},
           "regressor_backend": reg.backend, "wall_s": time.perf_counter() - t0, "provenance": prov}
    publish(md, doc, markdown=args.markdown, json=args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
