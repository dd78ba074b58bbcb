"""Friction identification against the MJCF ground truth (issue 4 targets).

For every friction model × method: the worst viscous and Coulomb errors against the
model file's ``damping`` / ``frictionloss``, the fit's wall time, and the held-out 5 s
open-loop error of EOM + fitted friction against MuJoCo. Targets (reported, not
asserted): least squares within 5 % (damping) and 10 % (frictionloss) in ≤ 10 s; held-out
max |Δq| ≤ 0.01 rad on every joint.

Times are printed with two same-run references: the 10 s target, and the time MuJoCo
itself takes to record the 10 s fitting trial on this machine (``trial``).

Run: ``python -m bench.bench_friction [--methods lsq,nelder-mead,pso]
[--models asymmetric,coulomb-viscous,stribeck] [--markdown PATH] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

LSQ_TARGET_S = 10.0
VISCOUS_TARGET_PCT = 5.0
COULOMB_TARGET_PCT = 10.0
HELDOUT_TARGET_RAD = 0.01


def run(methods: list[str], models: list[str], model_path: str | None = None,
        progress: bool = False) -> dict:
    import numpy as np

    from dynamics.identification.friction import get_model
    from dynamics.identification.friction_experiment import compare_to_truth, heldout_errors, setup
    from dynamics.identification.identify import fit
    from dynamics.identification.trials import excitation_trial

    exp = setup(model_path, progress=progress)
    t0 = time.perf_counter()
    excitation_trial(exp.mj, seed=0, duration=10.0)
    trial_s = time.perf_counter() - t0
    _, truth_err = heldout_errors(exp, get_model("coulomb-viscous"),
                                  get_model("coulomb-viscous").from_truth(exp.truth["damping"],
                                                                          exp.truth["frictionloss"]))
    rows = []
    for mname in models:
        mdl = get_model(mname)
        for method in methods:
            kw = {} if method == "lsq" else {"progress": progress}
            res = fit(method, exp.fit_trial, exp.eom, mdl, **kw)
            table = compare_to_truth(res, exp.truth, exp.joint_names)
            _, err = heldout_errors(exp, mdl, res.params)
            visc = [r for r in table if r["param"] in mdl.viscous(res.params)]
            coul = [r for r in table if r["param"] in mdl.coulomb(res.params)]
            rows.append({
                "friction": mname, "method": method, "wall_s": res.wall_time,
                "worst_viscous_pct": max(r["error_pct"] for r in visc),
                "worst_coulomb_pct": max(r["error_pct"] for r in coul),
                "heldout_max_rad": float(np.max(err["max_abs_q"])),
                "heldout_per_joint": [float(x) for x in err["max_abs_q"]],
                "table": table, "residual": res.residual,
            })
            r = rows[-1]
            print(f"{mname:16s} {method:12s} {r['wall_s']:7.2f} s  viscous {r['worst_viscous_pct']:7.2f} %"
                  f"  Coulomb {r['worst_coulomb_pct']:8.2f} %  held-out {r['heldout_max_rad']:.2e} rad",
                  flush=True)
    return {"joints": exp.joint_names, "truth": {k: v.tolist() for k, v in exp.truth.items()},
            "trial_s": trial_s, "heldout_truth_params_rad": [float(x) for x in truth_err["max_abs_q"]],
            "rows": rows}


def markdown(res: dict) -> str:
    out = [f"MuJoCo records the 10 s fitting trial in {res['trial_s']:.2f} s on this machine "
           "(`trial`).", "",
           "| friction model | method | fit time | / 10 s target | / trial | worst damping error "
           "| worst frictionloss error | held-out max \\|Δq\\| |",
           "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in res["rows"]:
        ok = lambda c: "✓" if c else "✗"  # noqa: E731
        out.append(
            f"| {r['friction']} | {r['method']} | {r['wall_s']:.2f} s | {r['wall_s'] / LSQ_TARGET_S:.3f} "
            f"| {r['wall_s'] / res['trial_s']:.2f} "
            f"| {r['worst_viscous_pct']:.2f} % {ok(r['worst_viscous_pct'] <= VISCOUS_TARGET_PCT)} "
            f"| {r['worst_coulomb_pct']:.2f} % {ok(r['worst_coulomb_pct'] <= COULOMB_TARGET_PCT)} "
            f"| {r['heldout_max_rad']:.2e} rad {ok(r['heldout_max_rad'] <= HELDOUT_TARGET_RAD)} |")
    out.append("")
    out.append("Per joint (truth → fitted, error %):")
    out.append("")
    joints = res["joints"]
    for r in res["rows"]:
        out.append(f"<details><summary>{r['friction']} / {r['method']}</summary>\n")
        out.append("| joint | param | truth | fitted | error % | held-out max \\|Δq\\| rad |")
        out.append("|---|---|---:|---:|---:|---:|")
        last = None
        for row in r["table"]:
            i = joints.index(row["joint"])
            dq = f"{r['heldout_per_joint'][i]:.2e}" if row["joint"] != last else ""
            out.append(f"| {row['joint'] if row['joint'] != last else ''} | {row['param']} "
                       f"| {row['truth']:.4g} | {row['fitted']:.4g} | {row['error_pct']:.2f} | {dq} |")
            last = row["joint"]
        out.append("\n</details>\n")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default="lsq,nelder-mead,pso")
    ap.add_argument("--models", default="asymmetric,coulomb-viscous,stribeck")
    ap.add_argument("--model", default=None, help="torque-actuated MJCF (default: shipped arm)")
    ap.add_argument("--markdown", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    from outputs import check_cli_outputs

    check_cli_outputs(ap, [("--json", args.json, (".json",)), ("--markdown", args.markdown, (".md",))])
    res = run(args.methods.split(","), args.models.split(","), args.model)
    from outputs import provenance

    from bench.report import publish

    print()
    publish(markdown(res), {**res, "provenance": provenance()} if isinstance(res, dict)
            else {"results": res, "provenance": provenance()}, markdown=args.markdown, json=args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
