"""Friction identification from recorded trials: least squares, Nelder–Mead, particle swarm.

Input is a :class:`dynamics.identification.trials.Trial` (q, q̇, q̈, τ arrays — a MuJoCo trial or a real
robot log) and an EOM (``inverse_dynamics`` / ``forward_dynamics``, batched).

* :func:`fit_lsq` — linear least squares on the inverse-dynamics residual
  ``r = τ − D q̈ − C q̇ − G``, which equals the friction torque ``τ_f(q̇)``. Samples with
  ``|q̇| < v_band`` are excluded: there MuJoCo's ``frictionloss`` is a soft constraint
  whose force depends on the acceleration as well as the velocity (it reverses about
  ``q̈ / 105 s⁻¹`` ahead of the velocity and is proportional to it while sticking), so
  it is not a function of q̇ at all. Outside the band the residual is exactly
  ``damping·q̇ + frictionloss·sign(q̇)``. The fit is ``identify``'s friction-only least
  squares (:func:`dynamics.identification.inertial_id.friction_fit`); the Stribeck model,
  nonlinear in ``v_s``, by its variable projection (linear least squares for each ``v_s``,
  a bounded 1-D search per joint).
* :func:`fit_nelder_mead` / :func:`fit_pso` — minimise the simulation error: the EOM +
  friction model is simulated (fixed-step RK4, the trial's torques) over many short
  windows that start from the measured states (multiple shooting, all windows in one
  batch), and the mean squared position/velocity error against the trial is the cost.
  Nelder–Mead is scipy's bounded simplex; the swarm is pyswarms' ``GlobalBestPSO``, and
  it simulates the whole swarm as one batch.

Each returns a :class:`FitResult` with the fitted parameters, the residual and the wall time.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from .friction import FrictionModel
from .simulate import min_inertia, resolve_width
from .trials import Trial, TrialError

__all__ = [
    "FitResult",
    "METHODS",
    "friction_residual",
    "fit_lsq",
    "fit_nelder_mead",
    "fit_pso",
    "fit",
    "ShootingProblem",
]

METHODS = ("lsq", "nelder-mead", "pso")
DEFAULT_V_BAND = 0.2  # rad/s; see the module docstring


@dataclass
class FitResult:
    """Outcome of one fit.

    Attributes:
        model: the friction model.
        method: ``lsq``, ``nelder-mead`` or ``pso``.
        params: (n, k) fitted parameters (rows: joints, columns: ``model.param_names``).
        residual: RMS torque residual, N·m (lsq), or the simulation-error cost (others:
            mean of squared position error rad² + (w·velocity error)²).
        wall_time: seconds spent fitting (not counting the trial).
        info: method details (samples used, evaluations, ...).
    """

    model: FrictionModel
    method: str
    params: np.ndarray
    residual: float
    wall_time: float
    info: dict = field(default_factory=dict)


def _check_trial(trial: Trial, eom) -> None:
    names = list(getattr(eom, "joint_names", trial.joint_names))
    if len(names) != trial.n:
        raise TrialError(f"trial has {trial.n} joints but the EOM has {len(names)}: {names}")
    if list(trial.joint_names) != names and not all(n.startswith("joint") for n in trial.joint_names):
        raise TrialError(f"trial joints {trial.joint_names} do not match the EOM's {names}")


def friction_residual(trial: Trial, eom) -> np.ndarray:
    """(N, n) inverse-dynamics residual ``τ − D q̈ − C q̇ − G`` = friction torque, N·m."""
    _check_trial(trial, eom)
    return trial.tau - eom.inverse_dynamics(trial.q, trial.qd, trial.qdd)


# --------------------------------------------------------------------------------------
# Least squares
# --------------------------------------------------------------------------------------

def fit_lsq(trial: Trial, eom, model: FrictionModel, *, v_band: float = DEFAULT_V_BAND) -> FitResult:
    """Least squares on the inverse-dynamics residual, excluding ``|q̇| < v_band`` (rad/s).

    The fit is :func:`dynamics.identification.inertial_id.friction_fit` (hard sign outside the
    band; the smooth sign is for simulation only), the same code as ``identify`` without
    ``--inertial``, Stribeck's ``v_s`` included.

    Raises:
        TrialError: a joint has too few samples outside the band, or moves in one
            direction only (its Coulomb levels would not be identifiable).
    """
    from .inertial_id import friction_fit

    t0 = time.perf_counter()
    r = friction_residual(trial, eom)
    qd = trial.qd
    k = model.k
    mask = np.abs(qd) >= v_band
    for i, name in enumerate(trial.joint_names):
        npos, nneg = int(np.sum(qd[mask[:, i], i] > 0)), int(np.sum(qd[mask[:, i], i] < 0))
        if npos < k or nneg < k:
            raise TrialError(
                f"joint {name!r}: only {npos} samples with q̇ > {v_band} rad/s and {nneg} "
                f"with q̇ < -{v_band} rad/s; the excitation must move it both ways faster "
                "than the excluded band")
    params, _, sig, _ = friction_fit(r, qd, model, mask, v_band=v_band)
    used = mask.sum(0)
    rms = float(np.sqrt(np.sum(sig**2 * used) / used.sum()))
    return FitResult(model, "lsq", params, rms, time.perf_counter() - t0,
                     {"v_band": v_band, "samples_used": used.astype(int).tolist(), "samples": len(trial)})


# --------------------------------------------------------------------------------------
# Simulation error (multiple shooting)
# --------------------------------------------------------------------------------------

class ShootingProblem:
    """Simulation-error cost of friction parameters on short windows of a trial.

    ``n_windows`` windows of ``window`` seconds are spread evenly over the trial; each
    starts from the measured state and is driven by the measured torques. All windows
    (and, for the swarm, all particles) are integrated as one batch.

    Cost = mean over windows, samples and joints of ``Δq² + (w_vel Δq̇)²`` (rad²), with
    ``w_vel`` in s. A diverged simulation costs ``1e3``.
    """

    def __init__(self, trial: Trial, eom, model: FrictionModel, *, window: float = 0.15,
                 n_windows: int = 8, w_vel: float = 0.05, v_eps="auto"):
        _check_trial(trial, eom)
        self.v_eps = v_eps
        self.d_min = min_inertia(eom, trial.q)
        self.trial, self.eom, self.model = trial, eom, model
        L = max(int(round(window / trial.dt)), 2)
        N = len(trial)
        if N < L + 1:
            raise TrialError(f"trial of {N} samples is shorter than one {window} s window")
        starts = np.linspace(0, N - L, n_windows).astype(int)
        idx = starts[:, None] + np.arange(L)[None]  # (W, L)
        self.L, self.W = L, len(starts)
        self.q0, self.qd0 = trial.q[starts], trial.qd[starts]  # (W, n)
        self.tau = np.transpose(trial.tau[idx], (1, 0, 2))  # (L, W, n)
        self.q_ref = np.transpose(trial.q[idx], (1, 0, 2))
        self.qd_ref = np.transpose(trial.qd[idx], (1, 0, 2))
        self.w_vel = w_vel
        self.evaluations = 0

    def cost_batch(self, P: np.ndarray) -> np.ndarray:
        """Costs (B,) of a batch of parameter sets ``P`` (B, n, k)."""
        B, n = P.shape[0], self.trial.n
        W = self.W
        tau = np.repeat(self.tau[:, None], B, axis=1).reshape(self.L, B * W, n)
        q0 = np.tile(self.q0, (B, 1))
        qd0 = np.tile(self.qd0, (B, 1))
        Pb = np.repeat(P, W, axis=0)  # (B*W, n, k)
        model = resolve_width(self.model, Pb, self.v_eps, d_min=self.d_min, dt=self.trial.dt)
        with np.errstate(all="ignore"):
            try:
                sim = _rollout(self.eom, tau, q0, qd0, self.trial.dt, model, Pb)
            except FloatingPointError:
                return np.full(B, 1e3)
            dq = sim[0].reshape(self.L, B, W, n) - self.q_ref[:, None]
            dqd = sim[1].reshape(self.L, B, W, n) - self.qd_ref[:, None]
            c = np.mean(dq**2 + (self.w_vel * dqd) ** 2, axis=(0, 2, 3))
        self.evaluations += B
        return np.where(np.isfinite(c), np.minimum(c, 1e3), 1e3)

    def cost(self, p: np.ndarray) -> float:
        return float(self.cost_batch(np.asarray(p, float)[None])[0])


def _rollout(eom, tau, q0, qd0, dt, model, P):
    """Batched RK4 that tolerates divergence (returns NaN instead of raising)."""
    from .simulate import acceleration

    L = tau.shape[0]
    Q = np.empty((L,) + q0.shape)
    QD = np.empty((L,) + q0.shape)
    q, qd = q0.copy(), qd0.copy()
    h = dt
    for k in range(L):
        Q[k], QD[k] = q, qd
        if k == L - 1:
            break
        u = tau[k]
        a1 = acceleration(eom, q, qd, u, model, P)
        q2, qd2 = q + 0.5 * h * qd, qd + 0.5 * h * a1
        a2 = acceleration(eom, q2, qd2, u, model, P)
        q3, qd3 = q + 0.5 * h * qd2, qd + 0.5 * h * a2
        a3 = acceleration(eom, q3, qd3, u, model, P)
        q4, qd4 = q + h * qd3, qd + h * a3
        a4 = acceleration(eom, q4, qd4, u, model, P)
        q = q + h / 6 * (qd + 2 * qd2 + 2 * qd3 + qd4)
        qd = qd + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        # Diverged rows would poison the batched solve: reset them (their cost is capped,
        # and a reset row keeps a velocity of 1e3 so it stays costly). Checked every 8 steps.
        if k % 8 == 7:
            bad = ~(np.abs(qd) < 1e3).all(-1)  # also catches NaN
            if bad.any():
                q[bad], qd[bad] = q0[bad], 1e3
    return Q, QD


def search_bounds(trial: Trial, eom, model: FrictionModel) -> tuple[np.ndarray, np.ndarray]:
    """Search box (lower, upper), each (n, k), for the simulation-error optimisers.

    From the data, not the truth: a Coulomb level is at most the largest applied torque of
    its joint; a viscous slope at most twice that torque over the peak speed, and below
    the slope that makes explicit RK4 at the trial's dt unstable (damping eigenvalue
    ``b / D_ii · dt`` < 2.78; a larger slope could not be simulated at that step anyway).
    The model's own :meth:`~FrictionModel.bounds` give the remaining columns.
    """
    lo, hi = model.bounds(trial.n)
    dmin = min_inertia(eom, trial.q)
    tmax = np.max(np.abs(trial.tau), axis=0)
    vmax = np.maximum(np.max(np.abs(trial.qd), axis=0), 1e-3)
    bmax = np.minimum(2.5 * dmin / trial.dt, 2 * tmax / vmax)
    for j, pname in enumerate(model.param_names):
        if pname in ("b", "a_pos", "a_neg"):
            hi[:, j] = np.maximum(bmax, lo[:, j] + 1e-3)
        elif pname in ("F", "F_c", "F_s", "b_pos", "b_neg"):
            hi[:, j] = np.maximum(tmax, lo[:, j] + 1e-3)
    return lo, hi


def fit_nelder_mead(trial: Trial, eom, model: FrictionModel, *, x0: np.ndarray | None = None,
                    maxfev: int = 2500, window: float = 0.15, n_windows: int = 8,
                    v_eps="auto", progress: bool = True) -> FitResult:
    """Bounded Nelder–Mead simplex on the multiple-shooting simulation error.

    Starts from ``x0`` (default: the model's neutral guess, not the truth), with at most
    ``maxfev`` cost evaluations. Parameters are scaled by the search box so the simplex
    steps are comparable across joints.
    """
    t0 = time.perf_counter()
    prob = ShootingProblem(trial, eom, model, window=window, n_windows=n_windows, v_eps=v_eps)
    lo, hi = search_bounds(trial, eom, model)
    scale = hi - lo
    x0 = model.initial_guess(trial.n) if x0 is None else model.check_params(x0, trial.n)
    x0 = np.clip(x0, lo, hi)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=maxfev, desc="Nelder-Mead", unit="sim", leave=False)

    def f(z):
        c = prob.cost(lo + z.reshape(lo.shape) * scale)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(cost=f"{c:.3g}", refresh=False)
        return c

    z0 = ((x0 - lo) / scale).ravel()
    res = minimize(f, z0, method="Nelder-Mead",
                   bounds=[(0.0, 1.0)] * z0.size,
                   options={"maxfev": maxfev, "xatol": 1e-6, "fatol": 1e-14, "adaptive": True,
                            # A larger first simplex than scipy's 5 %: the neutral start is far.
                            "initial_simplex": _simplex(z0, 0.15)})
    if bar is not None:
        bar.close()
    params = lo + res.x.reshape(lo.shape) * scale
    return FitResult(model, "nelder-mead", params, float(res.fun), time.perf_counter() - t0,
                     {"nfev": int(res.nfev), "nit": int(res.nit), "message": str(res.message),
                      "window": window, "n_windows": prob.W})


def _simplex(z0: np.ndarray, step: float) -> np.ndarray:
    pts = [z0]
    for i in range(z0.size):
        z = z0.copy()
        z[i] = z[i] + step if z[i] + step <= 1 else z[i] - step
        pts.append(z)
    return np.array(pts)


@contextlib.contextmanager
def _quiet_pyswarms_reporter():
    """Stop pyswarms' Reporter from reconfiguring logging on construction.

    By default it installs root handlers at INFO, one of them a ``report.log`` file in the
    current directory: every later log line of the process (ours, OpenGL's) ends up there.
    Pointing its ``LOG_CFG`` at an empty logging config makes that set-up a no-op.
    """
    import os
    import tempfile

    old = os.environ.get("LOG_CFG")
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "pyswarms_logging.yaml"
        cfg.write_text("version: 1\ndisable_existing_loggers: false\n")
        os.environ["LOG_CFG"] = str(cfg)
        try:
            yield
        finally:
            if old is None:
                os.environ.pop("LOG_CFG", None)
            else:
                os.environ["LOG_CFG"] = old


def fit_pso(trial: Trial, eom, model: FrictionModel, *, n_particles: int = 48, iters: int = 150,
            window: float = 0.15, n_windows: int = 8, seed: int = 0, v_eps="auto",
            log_space: bool = True, options: dict | None = None,
            progress: bool = True) -> FitResult:
    """pyswarms ``GlobalBestPSO`` on the same simulation error, the swarm simulated as one batch.

    With ``log_space`` the particles move in log10 of the parameters, over
    ``[max(lower, 1e-3·upper), upper]``: the Coulomb levels span two decades across the
    joints, and a linear box would almost never sample the small ones. The inertia weight
    falls linearly from 0.9 to 0.4 (pyswarms' ``lin_variation``) and particles reflect off
    the box: with pyswarms' defaults (constant w = 0.7 here, periodic wrap-around) the
    swarm collapsed within ~20 iterations at a 200× higher cost on this problem.
    ``seed`` seeds NumPy's global generator, which pyswarms draws from.
    """
    import logging

    with _quiet_pyswarms_reporter():  # its import already configures logging
        import pyswarms as ps

    t0 = time.perf_counter()
    prob = ShootingProblem(trial, eom, model, window=window, n_windows=n_windows, v_eps=v_eps)
    lo, hi = search_bounds(trial, eom, model)
    np.random.seed(seed)  # pyswarms uses the global NumPy generator
    opts = {"c1": 1.5, "c2": 1.5, "w": 0.9, **(options or {})}
    if log_space:
        lo = np.maximum(lo, 1e-3 * hi)
        to_params = lambda X: 10.0 ** X.reshape((-1,) + lo.shape)  # noqa: E731
        box = (np.log10(lo).ravel(), np.log10(hi).ravel())
    else:
        to_params = lambda X: X.reshape((-1,) + lo.shape)  # noqa: E731
        box = (lo.ravel(), hi.ravel())
    with _quiet_pyswarms_reporter():
        opt = ps.single.GlobalBestPSO(n_particles=n_particles, dimensions=lo.size, options=opts,
                                      bounds=box, oh_strategy={"w": "lin_variation"},
                                      bh_strategy="reflective")
    # pyswarms logs every run at INFO; keep the console to its progress bar.
    logging.getLogger("pyswarms").setLevel(logging.WARNING)
    opt.rep.logger.setLevel(logging.WARNING)
    with _quiet_pyswarms_reporter():
        best, pos = opt.optimize(lambda X: prob.cost_batch(to_params(X)), iters=iters,
                                 verbose=progress)
    params = to_params(np.asarray(pos)[None])[0]
    return FitResult(model, "pso", params, float(best), time.perf_counter() - t0,
                     {"n_particles": n_particles, "iters": iters, "evaluations": prob.evaluations,
                      "bounds": (lo, hi), "log_space": log_space,
                      "window": window, "n_windows": prob.W, "seed": seed})


def fit(method: str, trial: Trial, eom, model: FrictionModel, **kw) -> FitResult:
    """Dispatch to :func:`fit_lsq`, :func:`fit_nelder_mead` or :func:`fit_pso` by name."""
    fns = {"lsq": fit_lsq, "nelder-mead": fit_nelder_mead, "pso": fit_pso}
    if method not in fns:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    return fns[method](trial, eom, model, **kw)
