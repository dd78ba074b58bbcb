"""Forward simulation of the EOM plus a friction model under a torque trajectory.

``D(q) q̈ = τ − C(q, q̇) q̇ − G(q) − τ_f(q̇)``, with ``τ_f`` from :mod:`dynamics.identification.friction`
(or none). Two integrators:

* :func:`simulate_fixed` — classical fixed-step RK4 with the torque held constant over
  each step, exactly what MuJoCo's ``RK4`` integrator does, so the two can be compared
  like for like at the same ``dt``. Batched: many initial states / parameter sets at
  once (used by the multiple-shooting fits and the particle swarm).
* :func:`simulate_ivp` — scipy's adaptive ``solve_ivp``. Each zero crossing of a joint
  velocity is an event: the integration stops there and restarts, so no adaptive step
  straddles the friction switch at ``q̇ = 0``.

The EOM object needs one method, ``forward_dynamics(q, qd, tau)`` taking ``(n,)`` or
``(N, n)`` arrays (``dynamics.derive_eom`` provides it). Results are plain arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

from .friction import FrictionModel, stable_width

__all__ = ["SimResult", "SimulationError", "simulate_fixed", "simulate_ivp", "acceleration",
           "min_inertia", "resolve_width"]


class SimulationError(ValueError):
    """Bad simulation input (shapes, NaN) or a diverged simulation."""


@dataclass
class SimResult:
    """Simulated trajectory: ``t (N,)`` s; ``q, qd, qdd`` (N, n) or batched (N, B, n)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    info: dict

    def arrays(self) -> dict[str, np.ndarray]:
        return {"t": self.t, "q": self.q, "qd": self.qd, "qdd": self.qdd}


def acceleration(eom, q, qd, tau, friction: FrictionModel | None = None, params=None):
    """q̈ (…, n) from the EOM with friction torque subtracted from ``tau``."""
    if friction is not None:
        tau = tau - friction.torque(qd, params)
    return eom.forward_dynamics(q, qd, tau)


def min_inertia(eom, q: np.ndarray, samples: int = 50) -> np.ndarray:
    """(n,) smallest mass-matrix diagonal of each joint over ``samples`` rows of ``q`` (N, n)."""
    q = np.asarray(q, dtype=float).reshape(-1, np.shape(q)[-1])
    sel = np.linspace(0, len(q) - 1, min(samples, len(q))).astype(int)
    return np.min(np.diagonal(eom.D(q[sel]), axis1=-2, axis2=-1), axis=0)


def resolve_width(model: FrictionModel, params: np.ndarray, v_eps, *, d_min: np.ndarray,
                  dt: float) -> FrictionModel:
    """``model`` with its smooth-sign width set: ``"auto"`` = :func:`stable_width` of the
    parameters' Coulomb levels (per joint, or per batch row for (B, n, k) parameters),
    or a number (rad/s)."""
    if isinstance(v_eps, str):
        if v_eps != "auto":
            raise ValueError(f"v_eps must be 'auto' or a velocity in rad/s, got {v_eps!r}")
        return model.with_width(stable_width(model.coulomb_level(params), d_min, dt))
    return model.with_width(v_eps)


def _check_inputs(tau, q0, qd0, n: int | None):
    q0 = np.asarray(q0, dtype=float)
    qd0 = np.zeros_like(q0) if qd0 is None else np.asarray(qd0, dtype=float)
    if q0.shape != qd0.shape:
        raise SimulationError(f"q0 has shape {q0.shape} but qd0 has shape {qd0.shape}")
    if n is not None and q0.shape[-1] != n:
        raise SimulationError(f"q0 has {q0.shape[-1]} joints, the EOM has {n}")
    for name, a in (("q0", q0), ("qd0", qd0)):
        if not np.all(np.isfinite(a)):
            raise SimulationError(f"{name} contains NaN/inf")
    if tau is not None and not callable(tau):
        tau = np.asarray(tau, dtype=float)
        if tau.ndim not in (2, 3) or tau.shape[-1] != q0.shape[-1]:
            raise SimulationError(
                f"tau must have shape (N, {q0.shape[-1]}) or (N, B, {q0.shape[-1]}), got {tau.shape}")
        if tau.ndim == 3 and q0.ndim == 2 and tau.shape[1] != q0.shape[0]:
            raise SimulationError(
                f"mismatched batch: tau has {tau.shape[1]} trajectories, q0 has {q0.shape[0]}")
        if not np.all(np.isfinite(tau)):
            k = int(np.argwhere(~np.isfinite(tau))[0, 0])
            raise SimulationError(f"tau has NaN/inf at sample {k}")
    return tau, q0, qd0


def _eom_n(eom) -> int | None:
    names = getattr(eom, "joint_names", None)
    return len(names) if names is not None else None


def simulate_fixed(
    eom,
    tau: np.ndarray,
    q0: np.ndarray,
    qd0: np.ndarray | None,
    dt: float,
    friction: FrictionModel | None = None,
    params: np.ndarray | None = None,
    *,
    feedback: Callable[[int, np.ndarray, np.ndarray], np.ndarray] | None = None,
    torque_limits: np.ndarray | None = None,
    store: bool = True,
) -> SimResult:
    """Fixed-step RK4 (MuJoCo's ``RK4``: torque held over each step).

    Args:
        eom: object with ``forward_dynamics(q, qd, tau)`` (batched).
        tau: (N, n) torques, or (N, B, n) for a batch; sample k acts over ``[t_k, t_k+dt)``.
        q0, qd0: (n,) or (B, n) initial state at ``t_0 = 0``.
        dt: step, s.
        friction, params: friction model and its (n, k) or (B, n, k) parameters.
        feedback: optional torque law ``feedback(k, q, qd) -> (…, n)`` added to ``tau[k]``
            from the state at the start of step k and held over the step (a digital
            controller; the same law in :func:`dynamics.identification.trials.torque_trial` makes the
            two simulations closed-loop, which keeps an unstable pose from amplifying
            round-off).
        torque_limits: optional (n, 2) clamp of the total torque (the motors' range).
        store: keep every sample (False: only the final state, to save memory).

    Returns:
        :class:`SimResult` with N samples aligned with ``tau`` (like a :class:`Trial`):
        ``q[k]`` at ``t_k``, ``qdd[k]`` the acceleration under ``tau[k]``; shapes (N, n)
        or (N, B, n). The last torque sample only sets the last ``qdd``.
    """
    tau, q, qd = _check_inputs(tau, q0, qd0, _eom_n(eom))
    if not (dt > 0 and np.isfinite(dt)):
        raise SimulationError(f"dt must be a positive number of seconds, got {dt}")
    if friction is not None:
        params = friction.check_params(params, q.shape[-1])
    N = tau.shape[0]
    if tau.ndim == 3 and q.ndim == 1:
        q = np.broadcast_to(q, tau.shape[1:]).copy()
        qd = np.broadcast_to(qd, tau.shape[1:]).copy()
    shape = (N,) + q.shape if store else (1,) + q.shape
    Q, QD, QDD = np.empty(shape), np.empty(shape), np.empty(shape)

    def f(q, qd, u):
        return acceleration(eom, q, qd, u, friction, params)

    h = float(dt)
    lim = None if torque_limits is None else np.asarray(torque_limits, dtype=float)
    for k in range(N):
        u = tau[k] if feedback is None else tau[k] + feedback(k, q, qd)
        if lim is not None:
            u = np.clip(u, lim[:, 0], lim[:, 1])
        a1 = f(q, qd, u)
        if store:
            Q[k], QD[k], QDD[k] = q, qd, a1
        if k == N - 1:
            break
        # Classical RK4 on x = (q, qd), the same stages as MuJoCo's mj_RungeKutta.
        q2, qd2 = q + 0.5 * h * qd, qd + 0.5 * h * a1
        a2 = f(q2, qd2, u)
        q3, qd3 = q + 0.5 * h * qd2, qd + 0.5 * h * a2
        a3 = f(q3, qd3, u)
        q4, qd4 = q + h * qd3, qd + h * a3
        a4 = f(q4, qd4, u)
        q = q + h / 6 * (qd + 2 * qd2 + 2 * qd3 + qd4)
        qd = qd + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    if not store:
        Q[0], QD[0], QDD[0] = q, qd, a1
    if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(QD))):
        raise SimulationError(
            "simulation diverged (NaN/inf state): dt may be too large for the joint "
            "damping/inertia ratio, or the friction parameters are unphysical")
    t = np.arange(N) * h if store else np.array([(N - 1) * h])
    return SimResult(t, Q, QD, QDD, {"integrator": "rk4", "dt": h,
                                     "closed_loop": feedback is not None})


def simulate_ivp(
    eom,
    tau: np.ndarray | Callable[[float], np.ndarray],
    q0: np.ndarray,
    qd0: np.ndarray | None,
    t: np.ndarray,
    friction: FrictionModel | None = None,
    params: np.ndarray | None = None,
    *,
    method: str = "RK45",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    events: bool = True,
    max_restarts: int = 100_000,
    progress: bool = False,
) -> SimResult:
    """Adaptive integration with ``scipy.integrate.solve_ivp``.

    Args:
        tau: (N, n) samples held constant over ``[t_k, t_{k+1})`` (zero-order hold, as
            a torque-controlled robot applies them), or a callable ``tau(t) -> (n,)``.
        t: (N,) output times, s, strictly increasing, ``t[0]`` is the initial time.
        method: any ``solve_ivp`` method (``RK45``, ``DOP853``, ``Radau``, ``LSODA``).
        events: stop and restart at every zero crossing of a joint velocity, so that no
            step straddles the friction switch. Joints that start a piece exactly at rest
            are not watched in that piece (their restart would otherwise loop).

    Returns:
        :class:`SimResult` sampled at ``t``, with ``info['events']`` the number of
        velocity zero crossings handled and ``info['nfev']`` the RHS evaluations.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
        raise SimulationError("t must be a strictly increasing 1-D array of at least 2 times")
    tau, q0, qd0 = _check_inputs(tau, q0, qd0, _eom_n(eom))
    if q0.ndim != 1:
        raise SimulationError("simulate_ivp integrates one trajectory: q0 must have shape (n,)")
    n = q0.shape[0]
    if not callable(tau):
        if tau.ndim != 2 or tau.shape[0] != t.shape[0]:
            raise SimulationError(
                f"mismatched lengths: tau has shape {tau.shape}, t has {t.shape[0]} samples")
    if friction is not None:
        params = friction.check_params(params, n)

    def rhs_const(u):
        def rhs(_t, x):
            q, qd = x[:n], x[n:]
            return np.concatenate([qd, acceleration(eom, q, qd, u, friction, params)])
        return rhs

    def rhs_fn(_t, x):
        q, qd = x[:n], x[n:]
        return np.concatenate([qd, acceleration(eom, q, qd, np.asarray(tau(_t), float),
                                                friction, params)])

    def make_events(x):
        evs = []
        if not events:
            return evs
        for i in range(n):
            if abs(x[n + i]) < 1e-12:
                continue

            def ev(_t, y, i=i):
                return y[n + i]

            ev.terminal = True
            evs.append(ev)
        return evs

    stats = {"events": 0, "nfev": 0, "pieces": 0}

    def integrate(fun, t0, t1, x, t_out):
        """Integrate over [t0, t1] restarting at events; return states at t_out."""
        out = []
        while True:
            sol = solve_ivp(fun, (t0, t1), x, method=method, rtol=rtol, atol=atol,
                            events=make_events(x), dense_output=True)
            stats["nfev"] += sol.nfev
            stats["pieces"] += 1
            if sol.status < 0:
                raise SimulationError(f"solve_ivp failed at t = {t0:.4f} s: {sol.message}")
            t_end = sol.t[-1]
            sel = t_out[(t_out > t0) & (t_out <= t_end)] if out or t_out[0] > t0 else \
                t_out[(t_out >= t0) & (t_out <= t_end)]
            if sel.size:
                out.append(sol.sol(sel).T)
            if sol.status == 0 or t_end >= t1:
                break
            stats["events"] += 1
            if stats["events"] > max_restarts:
                raise SimulationError(
                    f"more than {max_restarts} velocity zero crossings: a joint is sticking "
                    "and chattering; use a friction model with a smooth sign (v_eps > 0)")
            t0, x = t_end, sol.y[:, -1].copy()
            t_out = t_out[t_out > t_end]
        if not np.all(np.isfinite(x)):
            raise SimulationError("simulation diverged (NaN state)")
        return (np.concatenate(out) if out else np.empty((0, 2 * n))), sol.y[:, -1]

    x = np.concatenate([q0, qd0])
    if callable(tau):
        X, _ = integrate(rhs_fn, t[0], t[-1], x, t)
    else:
        rows = [x[None]]
        it = range(t.size - 1)
        if progress:
            from tqdm import tqdm

            it = tqdm(it, desc="solve_ivp", unit="interval", leave=False)
        for k in it:
            seg, x = integrate(rhs_const(tau[k]), t[k], t[k + 1], x, t[k + 1:k + 2])
            rows.append(seg[-1:] if seg.size else x[None])
        X = np.concatenate(rows)
    q, qd = X[:, :n], X[:, n:]
    taus = np.stack([np.asarray(tau(tk), float) for tk in t]) if callable(tau) else tau
    qdd = acceleration(eom, q, qd, taus, friction, params)
    return SimResult(t, q, qd, qdd, {"integrator": f"solve_ivp/{method}", **stats})
