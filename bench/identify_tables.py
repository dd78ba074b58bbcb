"""Markdown tables for docs/identify.md and the README from the identification results JSON.

Run: ``python -m bench.identify_tables [--targets docs/results/identify_targets.json]
[--example docs/results/identify_example_10000.json --truth docs/results/identify_example_10000.truth.json]
[--sysid docs/results/identify_sysid.json]``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def summary(doc: dict) -> str:
    """Per seed and mode: worst errors and validation numbers, ✓/✗ against the targets; then the
    robot's true model on the same held-out log (the floor of the open-loop numbers); then the
    robots run with a torque gain error (errors also against gain × truth)."""
    T = doc["targets"]
    names = doc["joint_names"]
    ok = lambda b: "✓" if b else "✗"  # noqa: E731
    lines = ["| robot | mode | worst damping err | worst frictionloss err (joint) | held-out NRMSE overall / worst joint | "
             "open-loop max \\|Δq\\| (joint), commanded τ | same, measured τ |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for r in doc["results"] + doc.get("gain_error_results", []):
        gain = r.get("gain_error_pct", 0.0)
        for mode, m in r["modes"].items():
            de, fe = np.abs(m["damping_err_pct"]), np.abs(m["frictionloss_err_pct"])
            j = int(np.argmax(fe))
            label = mode.replace("_", "-") + (f", gain ±{gain:g} %" if gain else "")
            extra = ""
            if gain:
                dg, fg = np.abs(m["damping_err_vs_gain_pct"]), np.abs(m["frictionloss_err_vs_gain_pct"])
                extra = f" (vs gain × truth: {dg.max():.1f} % / {fg.max():.1f} %)"
            lines.append(
                f"| {r['seed']} ({r['payload_kg'] * 1000:.0f} g) | {label} | {de.max():.1f} % {ok(de.max() <= T['damping_pct'])} | "
                f"{fe.max():.1f} % ({names[j]}) {ok(fe.max() <= T['frictionloss_pct'])}{extra} | "
                f"{100 * m['nrmse_overall']:.2f} / {100 * max(m['nrmse_per_joint']):.2f} % {ok(m['met']['nrmse'])} | "
                f"{m['max_abs_dq_rad_tau_cmd']:.3f} rad ({names[int(np.argmax(m['max_abs_dq_per_joint_tau_cmd']))]}) "
                f"{ok(m['max_abs_dq_rad_tau_cmd'] <= T['max_abs_dq_rad'])} | "
                f"{m['max_abs_dq_rad_tau']:.3f} rad |")
        if "truth_model" in r and not gain:
            tm = r["truth_model"]
            worst = names[int(np.argmax(tm["max_abs_dq_per_joint_tau_cmd"]))]
            lines.append(f"| {r['seed']} ({r['payload_kg'] * 1000:.0f} g) | the true robot model | — | — | — | "
                         f"{tm['max_abs_dq_rad_tau_cmd']:.3f} rad ({worst}) | {tm['max_abs_dq_rad_tau']:.3f} rad |")
    return "\n".join(lines)


def log_length(doc: dict) -> str:
    """Per robot: the worst-determined friction parameter, its predicted relative std (the
    excitation score, nominal file, at 120 s and at the log's length), the std ``identify``
    reported (relative to the robot's truth) and the length ``identify`` recommends."""
    names = doc["joint_names"]
    T = doc["settings"]["duration_s"]
    lines = [f"| robot | worst parameter (prediction) | predicted std, 120 s (of the file's value) | "
             f"predicted std, {T:.0f} s | identify's std, {T:.0f} s (of the robot's value) | error | "
             "recommended length |", "|---|---|---:|---:|---:|---:|---:|"]
    for r in doc["results"]:
        rel = np.array(r["excitation"]["rel_std_1s"])
        i, j = np.unravel_index(int(np.argmax(rel)), rel.shape)
        m = r["modes"]["inertial"]
        key = ("damping", "frictionloss")[j]
        truth = np.array(r["truth"][key])
        std = (np.array(m["frictionloss_std"]) / truth)[i] if j == 1 else float("nan")
        err = m[f"{key}_err_pct"][i]
        rec = m["recommended_duration_s"]
        lines.append(f"| {r['seed']} | {names[i]} {key} | {100 * rel[i, j] / np.sqrt(120):.1f} % | "
                     f"{100 * rel[i, j] / np.sqrt(T):.1f} % | {100 * std:.1f} % | {err:+.1f} % | "
                     + (f"{rec:.0f} s |" if rec is not None else "— |"))
    return "\n".join(lines)


def per_joint(doc: dict, seed: int) -> str:
    """Truth vs identified damping / frictionloss (± std) for one robot, both modes."""
    r = next(x for x in doc["results"] if x["seed"] == seed)
    names = doc["joint_names"]
    inn, fo = r["modes"]["inertial"], r["modes"]["friction_only"]
    lines = ["| joint | damping truth | identified (inertial) | friction-only | frictionloss truth | identified (inertial) ± std | friction-only |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for i, n in enumerate(names):
        lines.append(f"| {n} | {r['truth']['damping'][i]:.3f} | {inn['damping'][i]:.3f} | {fo['damping'][i]:.3f} | "
                     f"{r['truth']['frictionloss'][i]:.3f} | {inn['frictionloss'][i]:.3f} ± {inn['frictionloss_std'][i]:.3f} | "
                     f"{fo['frictionloss'][i]:.3f} |")
    return "\n".join(lines)


def sensitivity(doc: dict) -> str:
    """Per robot: the true model's open-loop floor and how far one torque quantum (a constant
    5 mN·m on one joint) moves it, worst joint and each joint, beside the identified model's drift."""
    names = doc["joint_names"]
    lines = ["| robot | identified model, commanded τ | true robot model | true model + 5 mN·m on one joint: worst (joint) | "
             + " | ".join(names) + " |", "|---|---:|---:|---:|" + "---:|" * len(names)]
    for r in doc["results"]:
        tm = r.get("truth_model", {})
        if "one_lsb_offset" not in tm:
            continue
        d = np.array(tm["one_lsb_offset"]["max_abs_dq_rad"])
        lines.append(f"| {r['seed']} | {r['modes']['inertial']['max_abs_dq_rad_tau_cmd']:.3f} rad | "
                     f"{tm['max_abs_dq_rad_tau_cmd']:.3f} rad | {d.max():.3f} rad ({names[int(np.argmax(d))]}) | "
                     + " | ".join(f"{x:.3f}" for x in d) + " |")
    return "\n".join(lines)


def masses(example: dict, truth_path: Path) -> str:
    """Link masses: nominal file, the robot (its bodies lumped per link), identified.

    The robot's MJCF is read from beside the truth file (``STEM.truth.json`` → ``STEM.robot.xml``,
    the names ``make-log`` writes)."""
    import mujoco

    from dynamics.eom.chain import extract_chain
    from dynamics.identification.trials import trial_model

    xml = truth_path.with_name(truth_path.name.replace(".truth.json", ".robot.xml"))
    robot = extract_chain(trial_model(xml)) if xml.is_file() else None
    lines = ["| link (joint) | nominal kg | robot kg | identified kg |", "|---|---:|---:|---:|"]
    links = list(example["links"].values())
    for i, (n, e) in enumerate(example["links"].items()):
        rob = f"{robot.links[i].mass:.3f}" if robot else "—"
        lines.append(f"| {n} | {e['nominal_mass']:.3f} | {rob} | {e['mass']:.3f} |")
    # The links beyond the elbow joint together (what the shoulder's gravity torque sees).
    rob = f"{sum(lk.mass for lk in robot.links[2:]):.3f}" if robot else "—"
    lines.append(f"| elbow … wrist_rotate together | {sum(e['nominal_mass'] for e in links[2:]):.3f} | {rob} | "
                 f"{sum(e['mass'] for e in links[2:]):.3f} |")
    del mujoco
    return "\n".join(lines)


def sysid_table(doc: dict) -> str:
    lines = ["| robot | method | wall time | worst damping err | worst frictionloss err | held-out NRMSE | open-loop max \\|Δq\\| |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for r in doc["results"]:
        for k in ("identify", "sysid"):
            e = r[k]
            lines.append(f"| {r['seed']} | {k} | {e['wall_s']:.0f} s | {np.max(np.abs(e['damping_err_pct'])):.1f} % | "
                         f"{np.max(np.abs(e['frictionloss_err_pct'])):.1f} % | {100 * e['nrmse_overall']:.2f} % | "
                         f"{e['max_abs_dq_rad']:.3f} rad |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--targets", type=Path, default=Path("docs/results/identify_targets.json"))
    ap.add_argument("--seed", type=int, default=10000)
    ap.add_argument("--example", type=Path, default=None)
    ap.add_argument("--truth", type=Path, default=None)
    ap.add_argument("--sysid", type=Path, default=None)
    args = ap.parse_args(argv)
    doc = json.loads(args.targets.read_text())
    print(summary(doc))
    print()
    print(per_joint(doc, args.seed))
    print()
    print(log_length(doc))
    if any("one_lsb_offset" in r.get("truth_model", {}) for r in doc["results"]):
        print()
        print(sensitivity(doc))
    if args.example and args.truth:
        print()
        print(masses(json.loads(args.example.read_text()), args.truth))
    if args.sysid and args.sysid.is_file():
        print()
        print(sysid_table(json.loads(args.sysid.read_text())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
