"""``python -m dynamics simulate`` and ``python -m dynamics fit-friction``.

simulate:      run a seeded open-loop torque trial in MuJoCo and the same torques through
               the EOM + a friction model (truth, zero, or fitted parameters from a
               ``fit-friction --json`` file); print the per-joint error, plot q and q̇.
fit-friction:  identify friction parameters (lsq | nelder-mead | pso) for a friction model
               (asymmetric | coulomb-viscous | stribeck) on a MuJoCo trial of any
               torque-actuated MJCF (or a recorded log), print joint/truth/fitted/error %
               and the held-out open-loop error, write plots and ``--json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .eom import BACKENDS

__all__ = ["add_parser", "run_simulate", "run_fit"]


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, default=None,
                   help="torque-actuated MJCF (default: the shipped vx300s arm_torque); "
                        "the friction truth is read from it")
    p.add_argument("--dt", type=float, default=0.001,
                   help="MuJoCo RK4 / EOM RK4 step, s (default 0.001; 0.002 is unstable for "
                        "the vx300s wrist)")
    p.add_argument("--backend", default="auto", choices=list(BACKENDS),
                   help="EOM backend")
    p.add_argument("--v-eps", type=_width, default="auto",
                   help="smooth-sign width of the friction models in simulation: 'auto' "
                        "(per joint, F·dt/min D_ii: as sharp as RK4 at dt resolves) or rad/s")
    p.add_argument("--out", type=Path, default=None,
                   help=f"plot folder (default: {DEFAULT_OUT}/ under the current working directory, "
                        "created with its parents; a folder given here is created if missing, but "
                        "its parent must exist)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots (nothing is written to --out)")
    p.add_argument("--json", type=Path, default=None,
                   help="write the results as JSON here (.json; its folder must exist)")


DEFAULT_OUT = Path("out/friction")


def check_outputs(args, save: bool = False) -> None:
    """Check every output path of simulate/fit-friction before any work starts (one way for
    all: :mod:`outputs`); resolves ``args.out``. Raises :class:`outputs.OutputPathError`."""
    from outputs import check_output_dir, check_output_path

    default = args.out is None
    out = (DEFAULT_OUT if default else Path(args.out)).expanduser().absolute()
    files = [("--json", args.json, (".json",))]
    if save:
        files.append(("--save", args.save, (".npz",)))
    files = [(what, Path(p).expanduser().absolute(), sfx) for what, p, sfx in files if p is not None]
    # A file inside the plot folder can be checked only once that folder exists; the others
    # first, so that a bad one is refused before the folder is created.
    inside = [f for f in files if not args.no_plots and out in f[1].parents]
    checked = {what: check_output_path(p, what=what, suffixes=sfx) for what, p, sfx in files if (what, p, sfx) not in inside}
    if not args.no_plots:
        out = check_output_dir(out, what="--out (default)" if default else "--out", create_parents=default)
    checked.update({what: check_output_path(p, what=what, suffixes=sfx) for what, p, sfx in inside})
    args.out = out
    if "--json" in checked:
        args.json = checked["--json"]
    if "--save" in checked:
        args.save = checked["--save"]


def _width(text: str):
    if text == "auto":
        return text
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--v-eps must be 'auto' or a number (rad/s), got {text!r}")
    if not (v >= 0 and np.isfinite(v)):
        raise argparse.ArgumentTypeError(f"--v-eps must be non-negative, got {v}")
    return v


def add_parser(sub) -> None:
    from .friction import MODELS
    from .identify import METHODS

    s = sub.add_parser("simulate", help="EOM + friction vs MuJoCo under the same torques",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(s)
    s.add_argument("--seed", type=int, default=1, help="excitation seed of the torque profile")
    s.add_argument("--duration", type=float, default=5.0, help="trial length, s")
    s.add_argument("--friction", default="coulomb-viscous", choices=list(MODELS))
    s.add_argument("--params", default="truth",
                   help="'truth' (the MJCF damping/frictionloss), 'zero', or a fit-friction "
                        "--json file (the entry for --friction/--method is used)")
    s.add_argument("--method", default="lsq", choices=list(METHODS),
                   help="which fit to take from a --params JSON file")
    s.add_argument("--integrator", default="rk4", choices=["rk4", "ivp"],
                   help="rk4: fixed step like MuJoCo's RK4; ivp: scipy solve_ivp (adaptive, "
                        "restarts at velocity zero crossings)")
    s.add_argument("--save", type=Path, default=None,
                   help="save both trajectories (t, q, qd, qdd, tau; eom_*) to this .npz")
    from recording import add_rerun_argument

    add_rerun_argument(s)
    s.set_defaults(func=_simulate_cmd)

    f = sub.add_parser("fit-friction", help="identify joint friction and compare to the MJCF",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(f)
    f.add_argument("--method", default="lsq", choices=list(METHODS) + ["all"])
    f.add_argument("--friction", default="coulomb-viscous", choices=list(MODELS) + ["all"])
    f.add_argument("--seed", type=int, default=0, help="excitation seed of the fitting trial")
    f.add_argument("--duration", type=float, default=10.0, help="fitting trial length, s")
    f.add_argument("--heldout-seed", type=int, default=1, help="seed of the held-out trial")
    f.add_argument("--heldout-duration", type=float, default=5.0, help="held-out length, s")
    f.add_argument("--data", type=Path, default=None,
                   help="fit this recorded trial (.npz: q, qd, qdd, tau, t or dt) instead")
    f.add_argument("--v-band", type=float, default=0.2,
                   help="lsq: exclude |q̇| below this, rad/s (MuJoCo's soft dry friction)")
    f.add_argument("--maxfev", type=int, default=2500, help="nelder-mead: cost evaluations")
    f.add_argument("--particles", type=int, default=48, help="pso: swarm size")
    f.add_argument("--iters", type=int, default=150, help="pso: iterations")
    f.add_argument("--windows", type=int, default=8,
                   help="nelder-mead/pso: number of shooting windows")
    f.add_argument("--window", type=float, default=0.15,
                   help="nelder-mead/pso: shooting window length, s")
    f.add_argument("--quiet", action="store_true", help="no progress bars")
    add_rerun_argument(f)  # records each fit's held-out MuJoCo-vs-EOM trial
    f.set_defaults(func=_fit_cmd)


# --------------------------------------------------------------------------------------

def _errors():
    from outputs import OutputPathError

    from .eom import EOMError
    from .simulate import SimulationError
    from .trials import TrialError

    return (OutputPathError, TrialError, SimulationError, EOMError, ValueError, FileNotFoundError)


def _guard(fn, args) -> int:
    try:
        return fn(args)
    except _errors() as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _simulate_cmd(args) -> int:
    from recording import log_simulation, open_recording

    if _guard(lambda a: check_outputs(a, save=True), args):
        return 2
    with open_recording(args.rerun, "viperx-pour-dynamics") as rec:
        return _guard(lambda a: _print_simulate(log_simulation(rec, run_simulate(a)), a), args)


def _fit_cmd(args) -> int:
    from recording import open_recording

    if _guard(check_outputs, args):
        return 2
    with open_recording(args.rerun, "viperx-pour-friction") as args.recorder:
        return _guard(run_fit, args)


def _load_params(spec: str, model, method: str, truth: dict, n: int) -> np.ndarray:
    if spec == "truth":
        return model.from_truth(truth["damping"], truth["frictionloss"])
    if spec == "zero":
        return np.zeros((n, model.k))
    path = Path(spec)
    if not path.is_file():
        raise FileNotFoundError(f"--params: not 'truth', 'zero' or an existing JSON file: {spec}")
    try:
        doc = json.loads(path.read_text())
        for r in doc["results"]:
            if r["friction"] == model.name and r["method"] == method:
                return model.check_params(np.asarray(r["params"], float), n)
    except (KeyError, TypeError, json.JSONDecodeError) as exc:
        raise ValueError(f"--params {path}: not a fit-friction --json file ({exc})") from None
    raise ValueError(f"--params {path}: no {model.name}/{method} entry")


def run_simulate(args) -> dict:
    """The simulate command's work; returns plain arrays (for printing, saving, logging).

    Output paths are checked first (see :func:`check_outputs`).

    Returns a dict with ``t`` (N,), ``mujoco`` and ``eom`` (each a dict of ``q, qd, qdd``
    (N, n), plus ``tau`` for MuJoCo), ``joint_names``, ``errors`` and ``info``.
    """
    from .friction import get_model
    from .friction_experiment import eom_for
    from .simulate import simulate_fixed, simulate_ivp
    from .trials import excitation_trial, joint_names, torque_trial, trial_model, truth_friction

    check_outputs(args, save=True)  # again if the CLI did (cheap, idempotent)
    m = trial_model(args.model, dt=args.dt)
    eom = eom_for(m, backend=args.backend)
    names = joint_names(m)
    src, _ = excitation_trial(m, seed=args.seed, duration=args.duration)
    mj = torque_trial(m, src.tau, src.q[0], src.qd[0])
    model = get_model(args.friction)
    truth = truth_friction(m)
    params = _load_params(args.params, model, args.method, truth, len(names))
    from .simulate import min_inertia, resolve_width

    model = resolve_width(model, params, args.v_eps, d_min=min_inertia(eom, mj.q), dt=mj.dt)
    t0 = time.perf_counter()
    if args.integrator == "rk4":
        sim = simulate_fixed(eom, mj.tau, mj.q[0], mj.qd[0], mj.dt, model, params)
    else:
        sim = simulate_ivp(eom, mj.tau, mj.q[0], mj.qd[0], mj.t, model, params, progress=True)
    wall = time.perf_counter() - t0
    errors = {"max_abs_q": np.max(np.abs(sim.q - mj.q), 0),
              "max_abs_qd": np.max(np.abs(sim.qd - mj.qd), 0)}
    out = {"t": mj.t, "joint_names": names, "mujoco": mj.arrays(), "eom": sim.arrays(),
           "errors": errors, "truth": truth,
           "info": {"model": str(args.model or "arm_torque"), "seed": args.seed,
                    "friction": model.name, "params": params, "integrator": sim.info,
                    "eom_wall_s": wall}}
    if args.save:
        np.savez(args.save, **mj.arrays(), **{f"eom_{k}": v for k, v in sim.arrays().items()},
                 joint_names=np.array(names), dt=np.array(mj.dt))
    if not args.no_plots:
        from .friction_report import plot_heldout

        out["plot"] = plot_heldout(mj, sim, args.out / f"simulate_{model.name}_{args.params if args.params in ('truth', 'zero') else args.method}.png",
                                   title=f"open-loop torque trial (seed {args.seed}): MuJoCo vs "
                                         f"EOM + {model.name} ({args.params})")
    if args.json:
        from outputs import write_json

        write_json(args.json, {k: out[k] for k in ("joint_names", "errors", "info")})
    return out


def _print_simulate(out: dict, args) -> int:
    from rich.console import Console
    from rich.table import Table

    tab = Table(title=f"EOM ({out['info']['integrator']['integrator']}) + {out['info']['friction']} "
                      f"({args.params}) vs MuJoCo RK4, {args.duration:g} s open-loop")
    for c in ("joint", "max |Δq| rad", "max |Δq̇| rad/s"):
        tab.add_column(c, justify="left" if c == "joint" else "right")
    for i, name in enumerate(out["joint_names"]):
        tab.add_row(name, f"{out['errors']['max_abs_q'][i]:.2e}", f"{out['errors']['max_abs_qd'][i]:.2e}")
    con = Console()
    con.print(tab)
    con.print(f"EOM simulation wall time {out['info']['eom_wall_s']:.2f} s")
    if "plot" in out:
        con.print(f"plot: {out['plot']}")
    if getattr(args, "rerun", None) is not None:
        con.print(f"rerun recording: {args.rerun} (open it with: rerun {args.rerun})")
    return 0


def run_fit(args) -> int:
    """The fit-friction command: fits, tables, plots, JSON. Returns the exit code."""
    from rich.console import Console

    check_outputs(args)  # again if the CLI did (cheap, idempotent): run_fit may be called directly

    from .friction import MODELS, get_model
    from .friction_experiment import compare_to_truth, heldout_errors, setup
    from .friction_report import (plot_friction_curves, plot_heldout, print_table,
                                  result_entry, results_json)
    from .identify import METHODS, fit, friction_residual

    con = Console()
    t0 = time.perf_counter()
    exp = setup(args.model, seed=args.seed, duration=args.duration,
                heldout_seed=args.heldout_seed, heldout_duration=args.heldout_duration,
                dt=args.dt, data=args.data, backend=args.backend, progress=not args.quiet)
    con.print(f"model {exp.model_path}  joints {', '.join(exp.joint_names)}; "
              f"fitting trial {len(exp.fit_trial) * exp.fit_trial.dt:.1f} s, held-out "
              f"{len(exp.heldout) * exp.heldout.dt:.1f} s open-loop (setup {time.perf_counter() - t0:.1f} s)")
    models = list(MODELS) if args.friction == "all" else [args.friction]
    methods = list(METHODS) if args.method == "all" else [args.method]
    residual = friction_residual(exp.fit_trial, exp.eom) if not args.no_plots else None
    entries = []
    for mname in models:
        model = get_model(mname)
        fits = []
        for method in methods:
            kw = {}
            if method == "lsq":
                kw = {"v_band": args.v_band}
            elif method == "nelder-mead":
                kw = {"maxfev": args.maxfev, "n_windows": args.windows, "window": args.window,
                      "v_eps": args.v_eps, "progress": not args.quiet}
            else:
                kw = {"n_particles": args.particles, "iters": args.iters, "window": args.window,
                      "n_windows": args.windows, "v_eps": args.v_eps,
                      "progress": not args.quiet, "seed": args.seed}
            res = fit(method, exp.fit_trial, exp.eom, model, **kw)
            rows = compare_to_truth(res, exp.truth, exp.joint_names)
            sim, err = heldout_errors(exp, model, res.params, args.v_eps)
            print_table(rows, err, exp.joint_names,
                        title=f"{mname} / {method}: fit {res.wall_time:.2f} s, residual "
                              f"{res.residual:.3g}")
            worst_v = max((r["error_pct"] for r in rows if r["param"] in model.viscous(res.params)), default=0)
            worst_c = max((r["error_pct"] for r in rows if r["param"] in model.coulomb(res.params)), default=0)
            con.print(f"  worst viscous error {worst_v:.2f} % (target 5 %), worst Coulomb error "
                      f"{worst_c:.2f} % (target 10 %), held-out max |Δq| "
                      f"{np.max(err['max_abs_q']):.2e} rad (target 0.01), wall {res.wall_time:.2f} s")
            entry = result_entry(res, rows, err)
            if not args.no_plots and sim is not None:
                p = plot_heldout(exp.heldout, sim, args.out / f"heldout_{mname}_{method}.png",
                                 title=f"held-out open-loop trial: MuJoCo vs EOM + {mname} ({method})")
                entry["heldout_plot"] = str(p)
                con.print(f"  plot: {p}")
            entries.append(entry)
            fits.append(res)
            if sim is not None:
                from recording import log_simulation

                log_simulation(getattr(args, "recorder", None),
                               {"t": exp.heldout.t, "joint_names": exp.joint_names,
                                "mujoco": exp.heldout.arrays(), "eom": sim.arrays(), "errors": err,
                                "info": {"model": str(exp.model_path), "friction": mname}},
                               name=f"heldout/{mname}/{method}")
        if not args.no_plots:
            p = plot_friction_curves(exp.fit_trial, residual, fits, exp.truth,
                                     args.out / f"friction_curves_{mname}.png", v_band=args.v_band)
            con.print(f"plot: {p}")
    if args.json:
        p = results_json(args.json, model_path=str(exp.model_path), settings=exp.settings,
                         names=exp.joint_names, truth=exp.truth, results=entries)
        con.print(f"json: {p}")
    return 0
