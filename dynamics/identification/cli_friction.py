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
from dataclasses import dataclass
import json
import sys
import time
from pathlib import Path

from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from dynamics.eom.derive import BACKENDS

from outputs.argtypes import seed

from .argtypes import auto_or_number

if TYPE_CHECKING:  # annotations only: the CLI imports the heavy modules when it runs
    import mujoco

    from .friction import FrictionModel
    from .friction_experiment import Experiment, FitOutcome, FitSettings
    from .simulate import SimResult
    from .trials import Trial

__all__ = ["add_parser", "run_simulate", "run_fit", "SimulateResult", "FitRun"]


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, default=None,
                   help="torque-actuated MJCF (default: the shipped vx300s arm_torque); "
                        "the friction truth is read from it")
    p.add_argument("--dt", type=float, default=0.001,
                   help="MuJoCo RK4 / EOM RK4 step, s (default 0.001; 0.002 is unstable for "
                        "the vx300s wrist)")
    p.add_argument("--backend", default="auto", choices=list(BACKENDS),
                   help="EOM backend")
    p.add_argument("--v-eps", type=auto_or_number("--v-eps", "rad/s"), default="auto",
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


def add_parser(sub) -> None:
    from .friction import MODELS
    from .identify import METHODS

    s = sub.add_parser("simulate", help="EOM + friction vs MuJoCo under the same torques",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(s)
    s.add_argument("--seed", type=seed, default=1, help="excitation seed of the torque profile")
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
    f.add_argument("--seed", type=seed, default=0, help="excitation seed of the fitting trial")
    f.add_argument("--duration", type=float, default=10.0, help="fitting trial length, s")
    f.add_argument("--heldout-seed", type=seed, default=1, help="seed of the held-out trial")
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

    from dynamics.eom import EOMError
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
    from recording import open_recording

    if _guard(lambda a: check_outputs(a, save=True), args):
        return 2
    with open_recording(args.rerun, "viperx-pour-dynamics") as rec:
        rc = _guard(lambda a: _simulate(a, rec), args)
    # Said only once the recording is closed: a failed write raises there, and then no file exists.
    if rc == 0 and args.rerun is not None:
        print(f"rerun recording: {args.rerun} (open it with: rerun {args.rerun})")
    return rc


def _simulate(args, recorder) -> int:
    res = run_simulate(model=args.model, dt=args.dt, backend=args.backend, v_eps=args.v_eps, seed=args.seed,
                       duration=args.duration, friction=args.friction, params=args.params, method=args.method,
                       integrator=args.integrator)
    info = res.info()
    log_result(recorder, mujoco_trial=res.mujoco, sim=res.eom, model=res.model, errors=res.errors,
               meta={k: info[k] for k in ("model", "seed", "friction", "eom_wall_s")}, name="simulate")
    return _print_simulate(res, args, _simulate_outputs(res, args))


def _fit_cmd(args) -> int:
    from recording import open_recording

    if _guard(check_outputs, args):
        return 2
    with open_recording(args.rerun, "viperx-pour-friction") as rec:
        return _guard(lambda a: _fit(a, rec), args)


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


@dataclass
class SimulateResult:
    """One open-loop torque trial run in MuJoCo and through the EOM + a friction model.

    Attributes:
        model: the compiled, fingers-welded trial model both ran on (for drawing it).
        model_name: the MJCF it came from (``"arm_torque"``: the shipped arm).
        mujoco: the MuJoCo trial (``t``, ``q``, ``qd``, ``qdd``, ``tau``; (N,) / (N, n)).
        eom: the EOM simulation under the same torques.
        friction: the friction model (smooth-sign width resolved); ``params`` (n, k) its values.
        truth: ``{"damping": (n,), "frictionloss": (n,)}`` read from the model.
        errors: ``{"max_abs_q": (n,) rad, "max_abs_qd": (n,) rad/s}`` EOM vs MuJoCo.
        seed: the excitation seed; ``eom_wall_s``: the EOM simulation's wall time, s.
    """

    model: mujoco.MjModel
    model_name: str
    mujoco: Trial
    eom: SimResult
    friction: FrictionModel
    params: np.ndarray
    truth: dict[str, np.ndarray]
    errors: dict[str, np.ndarray]
    seed: int
    eom_wall_s: float

    @property
    def joint_names(self) -> list[str]:
        return list(self.mujoco.joint_names)

    def info(self) -> dict:
        """The run's settings and timing (the ``info`` block of the JSON output)."""
        return {"model": self.model_name, "seed": self.seed, "friction": self.friction.name,
                "params": self.params, "integrator": self.eom.info, "eom_wall_s": self.eom_wall_s}


def run_simulate(
    *,
    model: str | Path | None = None,
    dt: float = 0.001,
    backend: str = "auto",
    v_eps: str | float = "auto",
    seed: int = 1,
    duration: float = 5.0,
    friction: str = "coulomb-viscous",
    params: str = "truth",
    method: str = "lsq",
    integrator: str = "rk4",
) -> SimulateResult:
    """Run a seeded open-loop torque trial in MuJoCo and the same torques through the EOM +
    ``friction`` with ``params`` ("truth", "zero" or a fit-friction JSON file, whose
    ``friction``/``method`` entry is used); ``integrator`` "rk4" (fixed step ``dt``, s) or
    "ivp" (scipy, adaptive). Arguments as the ``simulate`` command's options."""
    from .friction import get_model
    from .friction_experiment import eom_for
    from .simulate import min_inertia, resolve_width, simulate_fixed, simulate_ivp
    from .trials import excitation_trial, joint_names, torque_trial, trial_model, truth_friction

    m = trial_model(model, dt=dt)
    eom = eom_for(m, backend=backend)
    names = joint_names(m)
    src, _ = excitation_trial(m, seed=seed, duration=duration)
    mj = torque_trial(m, src.tau, src.q[0], src.qd[0])
    fmodel = get_model(friction)
    truth = truth_friction(m)
    values = _load_params(params, fmodel, method, truth, len(names))
    fmodel = resolve_width(fmodel, values, v_eps, d_min=min_inertia(eom, mj.q), dt=mj.dt)
    t0 = time.perf_counter()
    if integrator == "rk4":
        sim = simulate_fixed(eom, mj.tau, mj.q[0], mj.qd[0], mj.dt, fmodel, values)
    else:
        sim = simulate_ivp(eom, mj.tau, mj.q[0], mj.qd[0], mj.t, fmodel, values, progress=True)
    wall = time.perf_counter() - t0
    errors = {"max_abs_q": np.max(np.abs(sim.q - mj.q), 0),
              "max_abs_qd": np.max(np.abs(sim.qd - mj.qd), 0)}
    return SimulateResult(model=m, model_name=str(model or "arm_torque"), mujoco=mj, eom=sim, friction=fmodel,
                          params=values, truth=truth, errors=errors, seed=seed, eom_wall_s=wall)


def log_result(recorder, *, mujoco_trial: Trial, sim: SimResult, model: mujoco.MjModel, errors: dict,
               meta: dict, name: str) -> None:
    """Log one EOM-vs-MuJoCo run into ``recorder`` (its arrays, the model to draw, the
    per-joint errors beside ``meta``)."""
    from recording import log_simulation

    meta = dict(meta, **{f"{k} per joint": np.array2string(np.asarray(v), precision=3) for k, v in errors.items()})
    log_simulation(recorder, t=mujoco_trial.t, joint_names=mujoco_trial.joint_names,
                   mujoco_arrays=mujoco_trial.arrays(), eom_arrays=sim.arrays(), model=model, meta=meta, name=name)


def _simulate_outputs(res: SimulateResult, args) -> Path | None:
    """Write what the simulate command's options ask for (npz, plot, JSON); the plot's path."""
    mj, sim = res.mujoco, res.eom
    if args.save:
        from outputs import save_npz_atomic

        save_npz_atomic(args.save, **mj.arrays(), **{f"eom_{k}": v for k, v in sim.arrays().items()},
                        joint_names=np.array(res.joint_names), dt=np.array(mj.dt))
    plot = None
    if not args.no_plots:
        from .friction_report import plot_heldout

        which = args.params if args.params in ("truth", "zero") else args.method
        plot = plot_heldout(mj, sim, args.out / f"simulate_{res.friction.name}_{which}.png",
                            title=f"open-loop torque trial (seed {res.seed}): MuJoCo vs "
                                  f"EOM + {res.friction.name} ({args.params})")
    if args.json:
        from outputs import write_json

        write_json(args.json, {"joint_names": res.joint_names, "errors": res.errors, "info": res.info()})
    return plot


def _print_simulate(res: SimulateResult, args, plot: Path | None) -> int:
    from rich.console import Console
    from rich.table import Table

    tab = Table(title=f"EOM ({res.eom.info['integrator']}) + {res.friction.name} "
                      f"({args.params}) vs MuJoCo RK4, {args.duration:g} s open-loop")
    for c in ("joint", "max |Δq| rad", "max |Δq̇| rad/s"):
        tab.add_column(c, justify="left" if c == "joint" else "right")
    for i, name in enumerate(res.joint_names):
        tab.add_row(name, f"{res.errors['max_abs_q'][i]:.2e}", f"{res.errors['max_abs_qd'][i]:.2e}")
    con = Console()
    con.print(tab)
    con.print(f"EOM simulation wall time {res.eom_wall_s:.2f} s")
    if plot is not None:
        con.print(f"plot: {plot}")
    return 0


@dataclass
class FitRun:
    """What :func:`run_fit` did.

    Attributes:
        experiment: the trial model, EOM, truth, fitting and held-out trials.
        outcomes: one :class:`~dynamics.identification.friction_experiment.FitOutcome` per
            (friction model, method), models outer, methods inner, in the order asked for.
        setup_s: wall time of the setup (model, EOM, trials), s.
    """

    experiment: Experiment
    outcomes: list[FitOutcome]
    setup_s: float


def run_fit(
    *,
    model: str | Path | None = None,
    dt: float = 0.001,
    backend: str = "auto",
    frictions: Sequence[str] = ("coulomb-viscous",),
    methods: Sequence[str] = ("lsq",),
    seed: int = 0,
    duration: float = 10.0,
    heldout_seed: int = 1,
    heldout_duration: float = 5.0,
    data: str | Path | None = None,
    settings: FitSettings | None = None,
    progress: bool = False,
    on_setup: Callable[[Experiment, float], None] | None = None,
    on_fit: Callable[[FitOutcome], None] | None = None,
) -> FitRun:
    """Set up the friction experiment (fitting trial of ``duration`` s from ``seed``, or the log
    ``data``; held-out trial from ``heldout_seed``) and fit every friction model of ``frictions``
    by every method of ``methods``, each scored against the MJCF truth and on the held-out trial.

    ``settings`` (default: ``FitSettings(seed=seed, progress=progress)``) says how the methods
    fit. ``on_setup(experiment, setup_s)`` is called once the trials exist and ``on_fit(outcome)``
    after each fit, so that a caller can report as the work goes. Arguments as the
    ``fit-friction`` command's options."""
    from .friction_experiment import FitSettings, fit_and_score, setup

    settings = FitSettings(seed=seed, progress=progress) if settings is None else settings
    t0 = time.perf_counter()
    exp = setup(model, seed=seed, duration=duration, heldout_seed=heldout_seed,
                heldout_duration=heldout_duration, dt=dt, data=data, backend=backend, progress=progress)
    setup_s = time.perf_counter() - t0
    if on_setup is not None:
        on_setup(exp, setup_s)
    outcomes = []
    for friction in frictions:
        for method in methods:
            outcomes.append(fit_and_score(exp, friction, method, settings))
            if on_fit is not None:
                on_fit(outcomes[-1])
    return FitRun(experiment=exp, outcomes=outcomes, setup_s=setup_s)


def _fit(args, recorder) -> int:
    """The fit-friction command: :func:`run_fit` with the options, then its tables and plots as
    each fit ends, each held-out comparison logged into ``recorder``, and the JSON."""
    from rich.console import Console

    from .friction import MODELS
    from .friction_experiment import FitSettings
    from .friction_report import plot_friction_curves, plot_heldout, print_table, result_entry, results_json
    from .identify import METHODS, friction_residual

    con = Console()
    models = list(MODELS) if args.friction == "all" else [args.friction]
    methods = list(METHODS) if args.method == "all" else [args.method]
    settings = FitSettings(v_band=args.v_band, maxfev=args.maxfev, particles=args.particles, iters=args.iters,
                           windows=args.windows, window=args.window, v_eps=args.v_eps, seed=args.seed,
                           progress=not args.quiet)
    # Filled in as the run goes: the experiment and its fitting trial's friction residual (for
    # the curve plots), the JSON entries, the fits of the current friction model.
    state: dict = {"exp": None, "residual": None}
    entries: list[dict] = []
    fits: list = []

    def on_setup(exp: Experiment, setup_s: float) -> None:
        state["exp"] = exp
        con.print(f"model {exp.model_path}  joints {', '.join(exp.joint_names)}; "
                  f"fitting trial {len(exp.fit_trial) * exp.fit_trial.dt:.1f} s, held-out "
                  f"{len(exp.heldout) * exp.heldout.dt:.1f} s open-loop (setup {setup_s:.1f} s)")
        if not args.no_plots:
            state["residual"] = friction_residual(exp.fit_trial, exp.eom)

    def on_fit(out: FitOutcome) -> None:
        exp = state["exp"]
        res, rows, sim, err = out.fit, out.rows, out.heldout, out.errors
        mname, method = res.model.name, res.method
        print_table(rows, err, exp.joint_names,
                    title=f"{mname} / {method}: fit {res.wall_time:.2f} s, residual {res.residual:.3g}")
        con.print(f"  worst viscous error {out.worst_viscous_pct:.2f} % (target 5 %), worst Coulomb error "
                  f"{out.worst_coulomb_pct:.2f} % (target 10 %), held-out max |Δq| "
                  f"{np.max(err['max_abs_q']):.2e} rad (target 0.01), wall {res.wall_time:.2f} s")
        entry = result_entry(res, rows, err)
        if not args.no_plots and sim is not None:
            p = plot_heldout(exp.heldout, sim, args.out / f"heldout_{mname}_{method}.png",
                             title=f"held-out open-loop trial: MuJoCo vs EOM + {mname} ({method})")
            entry["heldout_plot"] = str(p)
            con.print(f"  plot: {p}")
        entries.append(entry)
        fits.append(res)
        if sim is not None and recorder is not None:
            log_result(recorder, mujoco_trial=exp.heldout, sim=sim, model=exp.mj, errors=err,
                       meta={"model": str(exp.model_path), "friction": mname}, name=f"heldout/{mname}/{method}")
        if len(fits) == len(methods):  # this friction model's last method: its curves
            if not args.no_plots:
                p = plot_friction_curves(exp.fit_trial, state["residual"], fits, exp.truth,
                                         args.out / f"friction_curves_{mname}.png", v_band=args.v_band)
                con.print(f"plot: {p}")
            fits.clear()

    run = run_fit(model=args.model, dt=args.dt, backend=args.backend, frictions=models, methods=methods,
                  seed=args.seed, duration=args.duration, heldout_seed=args.heldout_seed,
                  heldout_duration=args.heldout_duration, data=args.data, settings=settings,
                  progress=not args.quiet, on_setup=on_setup, on_fit=on_fit)
    if args.json:
        exp = run.experiment
        p = results_json(args.json, model_path=str(exp.model_path), settings=exp.settings,
                         names=exp.joint_names, truth=exp.truth, results=entries)
        con.print(f"json: {p}")
    return 0
