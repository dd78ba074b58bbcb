"""The friction-identification experiment: trial model, EOM, fitting and held-out trials.

Data flows one way: MJCF → fingers-welded trial model (MuJoCo, the "measured robot") →
EOM derived from that same compiled model → MuJoCo trials → fits → held-out comparison.
The ground truth is read from the model file (``dof_damping``, ``dof_frictionloss``), so
any torque-actuated MJCF the EOM supports works the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from .friction import FrictionModel
from .identify import FitResult
from .simulate import SimResult, SimulationError, min_inertia, resolve_width, simulate_fixed
from .trials import (
    DEFAULT_DT,
    Trial,
    TrialError,
    excitation_trial,
    joint_names,
    torque_trial,
    trial_model,
    truth_friction,
)

__all__ = ["Experiment", "eom_for", "setup", "heldout_errors", "compare_to_truth", "FitSettings", "FitOutcome",
           "fit_and_score"]


def eom_for(m: mujoco.MjModel, backend: str = "auto"):
    """EOM derived from the compiled trial model (same bodies, fingers welded the same way)."""
    from dynamics import derive_eom

    return derive_eom(m, backend=backend)


@dataclass
class Experiment:
    """Everything a fit and its evaluation need.

    Attributes:
        model_path: the MJCF the truth is read from.
        mj: the compiled trial model (MuJoCo, fingers welded, contacts off).
        eom: the EOM derived from ``mj``.
        truth: ``{"damping": (n,), "frictionloss": (n,)}`` read from the model.
        fit_trial: the trial the fits use (PD-tracked excitation, or a loaded log).
        heldout: a different, open-loop torque trial (never used for fitting).
    """

    model_path: Path
    mj: mujoco.MjModel
    eom: object
    truth: dict[str, np.ndarray]
    fit_trial: Trial
    heldout: Trial
    settings: dict = field(default_factory=dict)

    @property
    def joint_names(self) -> list[str]:
        return joint_names(self.mj)


def setup(
    model: str | Path | None = None,
    *,
    seed: int = 0,
    duration: float = 10.0,
    heldout_seed: int = 1,
    heldout_duration: float = 5.0,
    dt: float = DEFAULT_DT,
    data: str | Path | None = None,
    backend: str = "auto",
    eom=None,
    progress: bool = False,
) -> Experiment:
    """Build the trial model and EOM, and record the fitting and held-out trials.

    The held-out trial replays, open-loop, the torques a PD loop applied while tracking
    a different seeded excitation (``heldout_seed``), for ``heldout_duration`` s.

    Args:
        data: fit on this recorded trial (``.npz`` with q, qd, qdd, tau, t/dt) instead of
            a MuJoCo excitation trial; its joints must match the model's.
        eom: use this EOM instead of deriving one (tests).
    """
    from .trials import _resolve_path

    if seed == heldout_seed and data is None:
        raise TrialError(f"the held-out seed ({heldout_seed}) must differ from the fitting seed")
    fit_trial = Trial.load(data) if data is not None else None  # a bad log is refused before any work
    path = _resolve_path(model)
    m = trial_model(path, dt=dt)
    if eom is None:
        eom = eom_for(m, backend=backend)
    names = joint_names(m)
    if list(getattr(eom, "joint_names", names)) != names:
        raise TrialError(f"EOM joints {list(eom.joint_names)} differ from the model's {names}")
    if fit_trial is not None:
        if fit_trial.joint_names == [f"joint{i}" for i in range(fit_trial.n)] and fit_trial.n == len(names):
            fit_trial.joint_names = list(names)  # a log without names: columns in model order
        if fit_trial.joint_names != names:
            raise TrialError(f"{data}: joints {fit_trial.joint_names} differ from the model's {names}")
    else:
        fit_trial, _ = excitation_trial(m, seed=seed, duration=duration, progress=progress)
    src, _ = excitation_trial(m, seed=heldout_seed, duration=heldout_duration, progress=progress)
    heldout = torque_trial(m, src.tau, src.q[0], src.qd[0], progress=progress)
    heldout.meta.update({"kind": "open-loop held-out", "seed": int(heldout_seed)})
    return Experiment(path, m, eom, truth_friction(m), fit_trial, heldout,
                      {"seed": seed, "duration": duration, "heldout_seed": heldout_seed,
                       "heldout_duration": heldout_duration, "dt": dt,
                       "data": None if data is None else str(data)})


def heldout_errors(exp: Experiment, model: FrictionModel | None, params: np.ndarray | None,
                   v_eps="auto") -> tuple[SimResult | None, dict[str, np.ndarray]]:
    """Simulate the EOM + friction open-loop under the held-out torques (RK4 at the trial dt).

    ``v_eps``: smooth-sign width for the simulation, ``"auto"`` (per joint, see
    :func:`dynamics.identification.friction.stable_width`) or rad/s.

    Returns:
        (simulation or None if it diverged, {"max_abs_q": (n,) rad, "max_abs_qd": (n,) rad/s}).
    """
    h = exp.heldout
    if model is not None:
        model = resolve_width(model, params, v_eps, d_min=min_inertia(exp.eom, h.q), dt=h.dt)
    try:
        sim = simulate_fixed(exp.eom, h.tau, h.q[0], h.qd[0], h.dt, model, params)
    except SimulationError:
        inf = np.full(h.n, np.inf)
        return None, {"max_abs_q": inf, "max_abs_qd": inf}
    return sim, {"max_abs_q": np.max(np.abs(sim.q - h.q), axis=0),
                 "max_abs_qd": np.max(np.abs(sim.qd - h.qd), axis=0)}


def compare_to_truth(fit: FitResult, truth: dict[str, np.ndarray], names: list[str]) -> list[dict]:
    """Rows ``{joint, param, truth, fitted, error_pct}``: viscous slopes vs MJCF damping,
    Coulomb levels vs MJCF frictionloss (the Stribeck F_s too: MuJoCo's dry friction has
    no breakaway peak, so its truth is frictionloss)."""
    rows = []
    model = fit.model
    pairs = [(k, v, truth["damping"]) for k, v in model.viscous(fit.params).items()]
    pairs += [(k, v, truth["frictionloss"]) for k, v in model.coulomb(fit.params).items()]
    if "F_s" in model.param_names:
        pairs.append(("F_s", fit.params[:, model.param_names.index("F_s")], truth["frictionloss"]))
    for i, joint in enumerate(names):
        for pname, vals, tv in pairs:
            t, f = float(tv[i]), float(vals[i])
            err = 100.0 * abs(f - t) / abs(t) if t != 0 else (0.0 if f == 0 else float("inf"))
            rows.append({"joint": joint, "param": pname, "truth": t, "fitted": f, "error_pct": err})
    return rows


@dataclass(frozen=True)
class FitSettings:
    """How the methods fit (the ``fit-friction`` options).

    Attributes:
        v_band: lsq: |q̇| below this is left out, rad/s (MuJoCo's soft dry friction).
        maxfev: nelder-mead: cost evaluations.
        particles, iters: pso: swarm size and iterations.
        windows, window: nelder-mead/pso: number and length (s) of the shooting windows.
        v_eps: smooth-sign width in simulation, ``"auto"`` or rad/s.
        seed: pso's random seed.
        progress: progress bars.
    """

    v_band: float = 0.2
    maxfev: int = 2500
    particles: int = 48
    iters: int = 150
    windows: int = 8
    window: float = 0.15
    v_eps: str | float = "auto"
    seed: int = 0
    progress: bool = False

    def method_kwargs(self, method: str) -> dict:
        """The keyword arguments of :func:`dynamics.identification.identify.fit` for ``method``."""
        if method == "lsq":
            return {"v_band": self.v_band}
        if method == "nelder-mead":
            return {"maxfev": self.maxfev, "n_windows": self.windows, "window": self.window,
                    "v_eps": self.v_eps, "progress": self.progress}
        return {"n_particles": self.particles, "iters": self.iters, "window": self.window,
                "n_windows": self.windows, "v_eps": self.v_eps, "progress": self.progress, "seed": self.seed}


@dataclass
class FitOutcome:
    """One (friction model, method) fit scored against the truth and on the held-out trial.

    Attributes:
        fit: the fit (model, method, params (n, k), residual, wall time).
        rows: :func:`compare_to_truth` rows.
        heldout: the held-out simulation (None if it diverged); ``errors`` its
            ``{"max_abs_q": (n,) rad, "max_abs_qd": (n,) rad/s}``.
    """

    fit: FitResult
    rows: list[dict]
    heldout: SimResult | None
    errors: dict[str, np.ndarray]

    def _worst(self, params: dict) -> float:
        return max((r["error_pct"] for r in self.rows if r["param"] in params), default=0)

    @property
    def worst_viscous_pct(self) -> float:
        """Largest viscous-parameter error against the MJCF damping, %."""
        return self._worst(self.fit.model.viscous(self.fit.params))

    @property
    def worst_coulomb_pct(self) -> float:
        """Largest Coulomb-parameter error against the MJCF frictionloss, %."""
        return self._worst(self.fit.model.coulomb(self.fit.params))


def fit_and_score(exp: Experiment, friction: str, method: str, settings: FitSettings = FitSettings()) -> FitOutcome:
    """Fit ``friction`` ("asymmetric", "coulomb-viscous", "stribeck") by ``method`` ("lsq",
    "nelder-mead", "pso") to the experiment's fitting trial, compare it with the MJCF truth and
    simulate the held-out trial with it."""
    from .friction import get_model
    from .identify import fit

    model = get_model(friction)
    res = fit(method, exp.fit_trial, exp.eom, model, **settings.method_kwargs(method))
    rows = compare_to_truth(res, exp.truth, exp.joint_names)
    sim, err = heldout_errors(exp, model, res.params, settings.v_eps)
    return FitOutcome(fit=res, rows=rows, heldout=sim, errors=err)
