"""Where the identified model's open-loop error comes from (docs/identify.md), on development robots.

Per robot seed, a fitting and a held-out log with :mod:`bench.bench_identify`'s settings (300 s
and 15 s at 500 Hz, 5 ms delay), then, each number against make-log's truth (never read by the
identification):

1. **The validation's start state**: the held-out log's first state by a filter at 3 × the
   excitation band (the fit's former rule) and by the validation's state filter
   (``inertial_id.validation_states``), against the noise-free truth; the robot's own model's
   5 s open loop (commanded torque) from each.
2. **The fit's filter**: ``identify --inertial`` at 3 × and at 8 × the band (the rule), from the
   measured torque (delay estimated) and from the noise-free command (``tau_cmd``, delay 0:
   only the filter and the encoders remain): the base parameters' distance from the robot's
   (Euclidean norm), the held-out *low-frequency torque error* — the model's torque minus the
   robot's on the noise-free held-out states (exact q̈ from MuJoCo), averaged over 1 s, RMS
   per joint in mN·m, what an open loop integrates — and the open loop itself.
3. **The trajectory's sensitivity**: the robot's own model's open loop with a constant ±1 LSB
   (5 mN·m) on one joint (``bench.bench_identify.lsb_sensitivity``).

Run: ``python -m bench.identify_diagnose --seeds 1-4 --json docs/results/identify_diagnose.json``
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def _exact_qdd(robot_xml, q, qd, tau):
    """q̈ of the robot (its MJCF, dry friction included) at each state under the applied torque."""
    import mujoco
    import numpy as np

    from dynamics.identification.trials import trial_model

    m = trial_model(robot_xml)
    m.actuator_gainprm[:] = 0.0
    m.actuator_biasprm[:] = 0.0
    d = mujoco.MjData(m)
    out = np.empty_like(q)
    for i in range(len(q)):
        d.qpos[:], d.qvel[:], d.qfrc_applied[:] = q[i], qd[i], tau[i]
        mujoco.mj_forward(m, d)
        out[i] = d.qacc
    return out


def run_seed(seed: int, *, duration: float, heldout: float, rate: float, delay: float, tmp: Path, reg, base) -> dict:
    import numpy as np
    from scipy.interpolate import CubicHermiteSpline
    from scipy.ndimage import uniform_filter1d

    from bench.bench_identify import _make_logs, lsb_sensitivity
    from dynamics.eom.chain import extract_chain
    from dynamics.identification.cli_identify import truth_paths
    from dynamics.identification.friction import get_model
    from dynamics.identification.identified_model import write_model
    from dynamics.identification.identify_pipeline import load_log, open_loop_runs
    from dynamics.identification.inertial_id import _columns, identify, validation_states
    from dynamics.identification.log_filter import CUTOFF_FACTOR, TORQUE_CHECK_FACTOR
    from dynamics.identification.regressor import Regressor
    from dynamics.identification.trials import trial_model

    names = reg.joint_names
    logs = _make_logs(seed, duration=duration, heldout=heldout, rate=rate, delay=delay, gain_pct=0.0, tmp=tmp)
    fit_p, held_p = logs["fit"][0], logs["heldout"][0]
    robot_xml = truth_paths(held_p)["xml"]
    truth = logs["fit"][1].truth["robot"]
    pi_true = Regressor(extract_chain(trial_model(robot_xml))).nominal
    beta_true = base.beta(pi_true)
    held = load_log(held_p, names)
    ta = logs["heldout"][1].truth_arrays
    out = {"seed": seed, "payload_kg": truth["payload_kg"]}

    # 1. start state: 3x filter vs the validation's state filter.
    qdd_true = _exact_qdd(robot_xml, ta["q"], ta["qd"], ta["tau"])
    st = validation_states(held.t, held.q, held.tau, delay=delay)
    c3 = _columns(held.t, held.q, held.tau, reg, delay=delay, factor=TORQUE_CHECK_FACTOR)
    k = c3.filt.keep
    three = {"t": c3.t, "q": c3.filt.q[k], "qd": c3.qd, "tau": c3.filt.tau[k], "cutoff_hz": c3.filt.cutoff}
    start = {}
    for name, p in (("3x", three), ("state_filter", st)):
        q0 = CubicHermiteSpline(held.t, ta["q"], ta["qd"], axis=0)(p["t"][0])
        qd0 = CubicHermiteSpline(held.t, ta["qd"], qdd_true, axis=0)(p["t"][0])
        start[name] = {"cutoff_hz": p["cutoff_hz"], "q_err_rad": float(np.abs(p["q"][0] - q0).max()),
                       "qd_err_rad_s": float(np.abs(p["qd"][0] - qd0).max()),
                       "truth_open_loop_rad": open_loop_runs(robot_xml, p, held)["tau_cmd"]["max_abs_dq_rad"]}
    out["start_state"] = start

    # 2. the fit's filter, measured torque and noise-free command.
    z = np.load(fit_p)
    Y = reg(ta["q"], ta["qd"], qdd_true)
    n1s = max(int(round(1.0 / np.median(np.diff(held.t)))), 1)
    fits = {}
    for src in ("measured", "command"):
        tau, dl = (z["tau"], "auto") if src == "measured" else (z["tau_cmd"], 0.0)
        rule_fc = None
        for label in ("rule", "3x"):
            t0 = time.perf_counter()
            fc = None if label == "rule" else rule_fc * 3.0 / CUTOFF_FACTOR
            idn = identify(z["t"], z["q"], tau, reg, get_model("coulomb-viscous"), inertial=True, delay=dl,
                           cutoff=fc, base=base)
            rule_fc = idn.cutoff_hz if label == "rule" else rule_fc
            err = (np.einsum("nip,p->ni", Y, idn.pi - pi_true) + (idn.damping() - truth["damping"]) * ta["qd"]
                   + (idn.frictionloss() - np.array(truth["frictionloss"])) * np.sign(ta["qd"]))
            lf = uniform_filter1d(err, n1s, axis=0)
            xml = tmp / f"diag_{seed}_{src}_{label}.xml"
            write_model(None, names, idn.pi, idn.damping(), idn.frictionloss(), xml)
            ol = open_loop_runs(xml, st, held)["tau_cmd"]
            fits[f"{src}_{label}"] = {
                "cutoff_hz": idn.cutoff_hz, "delay_s": idn.delay,
                "beta_err_norm": float(np.linalg.norm(idn.beta - beta_true)),
                "lowfreq_torque_err_mNm": (1000 * np.sqrt(np.mean(lf**2, 0))).tolist(),
                "frictionloss_err_pct": (100 * (idn.frictionloss() / np.array(truth["frictionloss"]) - 1)).tolist(),
                "open_loop_rad": ol["max_abs_dq_rad"], "open_loop_joint": names[int(np.argmax(ol["per_joint"]))],
                "wall_s": time.perf_counter() - t0}
    out["fits"] = fits

    # 3. what one torque quantum does on this held-out trajectory.
    out["one_lsb_offset"] = lsb_sensitivity(robot_xml, st, held)
    out["truth_open_loop_rad"] = start["state_filter"]["truth_open_loop_rad"]  # the same run as in step 1
    return out


def table(results: list[dict], names: list[str]) -> str:
    """Markdown: per robot, start state, the four fits and the one-LSB sensitivity."""
    import numpy as np

    lines = ["| robot | start \\|Δq̇\\|, 3× / state filter | true model's open loop, 3× / state filter | "
             "fit from | β error, 3× / 8× | low-freq. torque error Σ joints, 3× / 8× | open loop, 3× / 8× | "
             "one 5 mN·m offset (worst joint) |", "|---|---:|---:|---|---:|---:|---:|---:|"]
    for r in results:
        s = r["start_state"]
        lsb = np.array(r["one_lsb_offset"]["max_abs_dq_rad"])
        for i, src in enumerate(("measured", "command")):
            a, b = r["fits"][f"{src}_3x"], r["fits"][f"{src}_rule"]
            head = (f"| {r['seed']} | {s['3x']['qd_err_rad_s']:.3f} / {s['state_filter']['qd_err_rad_s']:.3f} rad/s | "
                    f"{s['3x']['truth_open_loop_rad']:.3f} / {s['state_filter']['truth_open_loop_rad']:.3f} rad | ") if i == 0 \
                else "| | | | "
            tail = f"{lsb.max():.3f} rad ({names[int(np.argmax(lsb))]}) |" if i == 0 else " |"
            lines.append(head + f"{'measured τ' if src == 'measured' else 'command (noise-free)'} | "
                         f"{a['beta_err_norm']:.4f} / {b['beta_err_norm']:.4f} | "
                         f"{sum(a['lowfreq_torque_err_mNm']):.1f} / {sum(b['lowfreq_torque_err_mNm']):.1f} mN·m | "
                         f"{a['open_loop_rad']:.3f} / {b['open_loop_rad']:.3f} rad | " + tail)
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="1-4", help="development robot seeds (not the report's 10000+)")
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--heldout", type=float, default=15.0)
    ap.add_argument("--rate", type=float, default=500.0)
    ap.add_argument("--delay", type=float, default=0.005)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    from outputs import check_cli_outputs, provenance, write_json

    check_cli_outputs(ap, [("--json", args.json, (".json",))])
    from bench.bench_identify import _seeds
    from dynamics.identification.identify_pipeline import nominal_regressor
    from dynamics.identification.inertial_id import base_parameters

    prov = provenance()
    _, reg = nominal_regressor(None)
    base = base_parameters(reg)
    results = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for s in _seeds(args.seeds):
            results.append(run_seed(s, duration=args.duration, heldout=args.heldout, rate=args.rate,
                                    delay=args.delay, tmp=Path(tmp), reg=reg, base=base))
            print("\n".join(table(results[-1:], reg.joint_names).splitlines()[2:]), flush=True)
    md = table(results, reg.joint_names)
    print(md)
    if args.json:
        write_json(args.json, {"command": "python -m bench.identify_diagnose " + " ".join(argv if argv is not None else sys.argv[1:]),
                               "settings": {k: v for k, v in vars(args).items() if k != "json"},
                               "data": "simulated robots (MuJoCo) with simulated sensor noise; development seeds",
                               "joint_names": reg.joint_names, "results": results, "markdown": md,
                               "wall_s": time.perf_counter() - t0, "provenance": prov})
    return 0


if __name__ == "__main__":
    sys.exit(main())
