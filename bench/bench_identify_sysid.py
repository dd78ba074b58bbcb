"""``identify`` vs ``mujoco.sysid`` on the same robot-like logs: accuracy and wall time, one run.

``mujoco.sysid`` (the optional ``mujoco[sysid]`` extra) fits model parameters by the
simulation error of MuJoCo rollouts. Here it gets the fitting log cut into ``--windows``
windows of ``--window`` s (each rollout starts from the log's filtered state and is driven by
its filtered, delay-corrected torques — the delay ``identify`` estimated — and is scored on the
joint positions), and fits per joint ``damping`` and ``frictionloss`` and per link a mass
scale (the link's own body; COMs and inertia shapes stay nominal: a rollout cost over 60
inertial parameters is beyond a short comparison), starting from the nominal file.
``identify --inertial`` runs on the same log in the same process. Both results are scored
against the robot's truth (damping, frictionloss) and on the held-out log (torque NRMSE,
open-loop max |Δq|).

Run: ``python -m bench.bench_identify_sysid --seeds 10000-10001 --json docs/results/identify_sysid.json``
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def sysid_fit(fit_log: dict, reg, delay: float, cutoff: float, *, windows: int, window: float,
              max_iters: int) -> dict:
    """Fit damping, frictionloss and link mass scales with mujoco.sysid; returns the result."""
    import mujoco
    import numpy as np
    from mujoco import sysid

    from dynamics.identification.inertial_id import _columns
    from dynamics.identification.trials import trial_spec

    spec, _ = trial_spec(None, dt=0.001)
    names = reg.joint_names
    for n in names:
        spec.add_sensor(name=f"{n}_pos", type=mujoco.mjtSensor.mjSENS_JOINTPOS, objtype=mujoco.mjtObj.mjOBJ_JOINT,
                        objname=n)
    m = spec.compile()
    bodies = [m.body(int(m.jnt_bodyid[m.joint(n).id])).name for n in names]
    cols = _columns(fit_log["t"], fit_log["q"], fit_log["tau"], reg, cutoff=cutoff, delay=delay)
    f = cols.filt
    k = np.arange(f.keep.start, f.keep.stop)
    L = int(round(window / f.dt))
    starts = np.linspace(k[0], k[-1] - L, windows).astype(int)
    inits, ctrls, sens = [], [], []
    d = mujoco.MjData(m)
    for s in starts:
        sl = slice(s, s + L)
        tt = f.t[sl] - f.t[s]
        inits.append(sysid.create_initial_state(m, f.q[s], f.qd[s]))
        ctrls.append(sysid.TimeSeries(tt, f.tau[sl]))
        sens.append(sysid.TimeSeries.from_names(tt, f.q[sl], m, names=[f"{n}_pos" for n in names]))
    del d
    params = sysid.ParameterDict()
    for i, n in enumerate(names):
        j = spec.joint(n)
        d0, f0 = float(j.damping[0]), float(j.frictionloss)

        def set_d(s, p, n=n):
            jj = s.joint(n)
            jj.damping = np.concatenate([[p.value[0]], np.asarray(jj.damping)[1:]])

        def set_f(s, p, n=n):
            s.joint(n).frictionloss = float(p.value[0])

        params.add(sysid.Parameter(f"{n}_damping", nominal=d0, min_value=0.05 * d0 + 1e-3,
                                   max_value=3 * d0 + 0.1, modifier=set_d))
        params.add(sysid.Parameter(f"{n}_frictionloss", nominal=f0, min_value=0.0,
                                   max_value=3 * f0 + 0.1, modifier=set_f))
    for b in bodies:
        m0 = float(spec.body(b).mass)

        def set_m(s, p, b=b, m0=m0):
            body = s.body(b)
            scale = p.value[0] / float(body.mass)
            body.mass = float(p.value[0])
            body.inertia = np.asarray(body.inertia) * scale

        params.add(sysid.Parameter(f"{b}_mass", nominal=m0, min_value=0.5 * m0, max_value=2.5 * m0,
                                   modifier=set_m))
    ms = sysid.ModelSequences("robot", spec, [f"w{i}" for i in range(len(starts))], inits, ctrls, sens)
    residual_fn = sysid.build_residual_fn(models_sequences=[ms])
    t0 = time.perf_counter()
    opt, res = sysid.optimize(initial_params=params, residual_fn=residual_fn, optimizer="mujoco",
                              verbose=False, max_iters=max_iters)
    wall = time.perf_counter() - t0
    out_spec = spec.copy() if hasattr(spec, "copy") else spec
    for p in opt.values():
        p.modifier(out_spec, p)
    return {"damping": [float(opt[f"{n}_damping"].value[0]) for n in names],
            "frictionloss": [float(opt[f"{n}_frictionloss"].value[0]) for n in names],
            "masses": {b: float(opt[f"{b}_mass"].value[0]) for b in bodies},
            "wall_s": wall, "xml": out_spec.to_xml(), "windows": len(starts), "window_s": window}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="10000-10001")
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--heldout", type=float, default=15.0)
    ap.add_argument("--rate", type=float, default=500.0)
    ap.add_argument("--delay", type=float, default=0.005)
    ap.add_argument("--windows", type=int, default=40)
    ap.add_argument("--window", type=float, default=0.5, help="rollout window, s")
    ap.add_argument("--max-iters", type=int, default=30)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    from outputs import check_cli_outputs, provenance, write_json

    check_cli_outputs(ap, [("--json", args.json, (".json",))])
    try:
        import mujoco.sysid  # noqa: F401
        from mujoco.sysid import optimize  # noqa: F401
    except Exception as exc:
        print(f"mujoco.sysid is not available ({type(exc).__name__}: {exc}); install mujoco[sysid]")
        return 0
    import numpy as np

    from bench.bench_identify import _seeds
    from dynamics.identification.identified_model import open_loop_error
    from dynamics.identification.identify_pipeline import nominal_regressor, run_identification
    from dynamics.identification.inertial_id import Identified, predict, validation_states
    from dynamics.identification.friction import get_model
    from dynamics.identification.regressor import Regressor
    from dynamics.eom.chain import extract_chain
    from dynamics.identification.robot_log import SensorModel, make_log
    from dynamics.identification.trials import trial_model

    _, reg = nominal_regressor(None)
    names = reg.joint_names
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for seed in _seeds(args.seeds):
            logs = {}
            for kind, exc, dur in (("fit", seed, args.duration), ("heldout", seed + 500000, args.heldout)):
                r = make_log(robot_seed=seed, excitation_seed=exc, duration=dur,
                             sensor=SensorModel(rate=args.rate, delay=args.delay))
                np.savez(tmp / f"{kind}.npz", **r.log)
                logs[kind] = r
            truth = logs["fit"].truth["robot"]
            dt_, ft_ = np.array(truth["damping"]), np.array(truth["frictionloss"])
            t0 = time.perf_counter()
            doc = run_identification(model=None, data=tmp / "fit.npz", inertial=True,
                                     validate=tmp / "heldout.npz", write_model=tmp / "id.xml", regressor=reg)
            ours_s = time.perf_counter() - t0
            sy = sysid_fit(logs["fit"].log, reg, doc["delay_s"], doc["filter"]["cutoff_hz"],
                           windows=args.windows, window=args.window, max_iters=args.max_iters)
            (tmp / "sysid.xml").write_text(sy["xml"])
            # Score the sysid model the same way: held-out torque NRMSE and open-loop |Δq|.
            sreg = Regressor(extract_chain(trial_model(tmp / "sysid.xml")))
            fm = get_model("coulomb-viscous")
            ident = Identified(names, fm, True, np.stack([sy["damping"], sy["frictionloss"]], 1), sreg.nominal,
                               None, None, None, None, 0.0, doc["delay_s"], doc["filter"]["cutoff_hz"], 0.0,
                               np.ones(6), np.zeros((6, 2)))
            ho = logs["heldout"].log
            p = predict(ident, sreg, ho["t"], ho["q"], ho["tau"])
            st = validation_states(ho["t"], ho["q"], ho["tau"], delay=doc["delay_s"])  # identify's validation
            ol = open_loop_error(tmp / "sysid.xml", st["t"], st["q"], st["qd"], ho["tau_cmd"], tau_t=ho["t"])
            ours_d = np.array([doc["joints"][n]["damping"] for n in names])
            ours_f = np.array([doc["joints"][n]["frictionloss"] for n in names])
            row = {"seed": seed,
                   "identify": {"wall_s": ours_s, "damping_err_pct": (100 * (ours_d / dt_ - 1)).tolist(),
                                "frictionloss_err_pct": (100 * (ours_f / ft_ - 1)).tolist(),
                                "nrmse_overall": doc["validation"]["torque_nrmse"]["overall"],
                                "max_abs_dq_rad": doc["validation"]["max_abs_dq_rad"]},
                   "sysid": {"wall_s": sy["wall_s"],
                             "damping_err_pct": (100 * (np.array(sy["damping"]) / dt_ - 1)).tolist(),
                             "frictionloss_err_pct": (100 * (np.array(sy["frictionloss"]) / ft_ - 1)).tolist(),
                             "nrmse_overall": p["nrmse_overall"], "nrmse_per_joint": p["nrmse"].tolist(),
                             "max_abs_dq_rad": ol["max_abs_dq_rad"], "masses": sy["masses"],
                             "windows": sy["windows"], "window_s": sy["window_s"]}}
            results.append(row)
            for k in ("identify", "sysid"):
                e = row[k]
                print(f"seed {seed} {k:8s}: wall {e['wall_s']:.1f} s, worst damping err "
                      f"{np.max(np.abs(e['damping_err_pct'])):.1f} %, worst frictionloss err "
                      f"{np.max(np.abs(e['frictionloss_err_pct'])):.1f} %, held-out NRMSE "
                      f"{100 * e['nrmse_overall']:.2f} %, open-loop max |Δq| {e['max_abs_dq_rad']:.3f} rad")
            sys.stdout.flush()
    if args.json:
        write_json(args.json, {"command": "python -m bench.bench_identify_sysid " + " ".join(argv if argv is not None else sys.argv[1:]),
                               "settings": vars(args) | {"json": str(args.json)}, "joint_names": names,
                               "data": "simulated robot (MuJoCo) with simulated sensor noise",
                               "results": results, "provenance": provenance()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
