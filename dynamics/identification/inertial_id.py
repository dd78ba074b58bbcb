"""Inertial and friction identification from a filtered robot log (library side of ``identify``).

The model is linear in its parameters,

    τ − armature ⊙ q̈ = Y(q, q̇, q̈) π + Φ(q̇) φ,

with ``Y`` the rigid-body regressor of :mod:`dynamics.identification.regressor` (10 inertial parameters per
link) and ``Φ`` the friction regressor of a :mod:`dynamics.identification.friction` model (per joint, the
exact sign). Steps (:func:`identify`):

1. **Filtering** (:mod:`dynamics.identification.log_filter`): q̇, q̈ from positions; τ, Y and Φ filtered by
   the same zero-phase low-pass (parallel filtering). Rows of joint i with
   ``|q̇_i| < v_band`` are left out (MuJoCo's soft dry friction, and any real servo's
   stiction, is no function of q̇ there).
2. **Base parameters** (:func:`base_parameters`): column-pivoted QR of ``Y`` at random states
   finds the independent columns; the others are exact combinations ``Y_d = Y_b K``, so
   only ``β = π_b + K π_d`` is identifiable.
3. **Delay** (:func:`estimate_delay`): the torque is shifted by ``d`` (grid of 1 ms up to
   ``max_delay``, refined by a parabola) and the ``d`` with the smallest least-squares
   residual is taken.
4. **Weighted least squares** on ``[Y_b Φ]``: ordinary LSQ first, then each joint's rows
   weighted by ``1/σ_i`` (its residual RMS); standard deviations from
   ``σ² (Wᵀ W)⁻¹`` of the weighted problem. The condition number is that of the weighted
   base regressor with unit-norm columns.
5. **Physical consistency** (:func:`physical_solution`): all 10 n inertial parameters from
   the same data, each link's pseudo-inertia ``J = [[½ tr(I) 1 − I, h], [hᵀ, m]]`` written
   as ``U Uᵀ`` (U upper triangular), so J ⪰ 0: positive mass, positive-definite inertia
   about the COM, triangle inequalities. Least squares in U (scipy ``least_squares``) with
   a weak pull towards the nominal file for the directions the data cannot see (the
   non-identifiable combinations), friction coefficients bounded ≥ 0.

Without ``inertial`` the inertias stay at the nominal file's and only friction is fitted
on ``τ − Y π_nominal`` (the friction-only fit, also behind ``fit-friction``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy.optimize import least_squares, lsq_linear, minimize_scalar

from .friction import FrictionModel, Stribeck
from .log_filter import Filtered, filter_log
from .regressor import NP, Regressor

__all__ = ["BaseParams", "base_parameters", "Identified", "identify", "estimate_delay", "friction_lsq",
           "friction_fit", "stribeck_velocity", "recommended_duration", "REL_STD_GOAL",
           "physical_solution", "excitation_score", "ExcitationScore", "friction_columns", "predict",
           "validation_states", "MIN_BAND_SAMPLES", "REGRESSOR_CHUNK", "check_band_rows"]

DEFAULT_V_BAND = 0.2  # rad/s (see the module docstring, step 1)
#: Rows each joint needs above the band in each direction: fewer leave its slope and Coulomb
#: level to a handful of samples (``fit-friction`` asks for the model's k each way; the pooled
#: fit shares its rows with the base parameters, so it asks for more).
MIN_BAND_SAMPLES = 20
#: States per regressor evaluation when only ``Y π`` is needed: the (rows, n, 10 n) block is
#: contracted at once, so the memory does not grow with the log beyond its (N, n) signals.
REGRESSOR_CHUNK = 4096


def check_band_rows(qd: np.ndarray, v_band: float, joint_names: list[str], *, where: str = "",
                    minimum: int = MIN_BAND_SAMPLES) -> None:
    """Raise ``ValueError`` naming the joint if fewer than ``minimum`` samples of ``qd`` (N, n),
    rad/s, lie above ``v_band`` in either direction."""
    for i, name in enumerate(joint_names):
        v = qd[:, i]
        npos, nneg = int(np.sum(v >= v_band)), int(np.sum(v <= -v_band))
        if npos < minimum or nneg < minimum:
            top = float(np.max(np.abs(v))) if v.size else 0.0
            raise ValueError(
                f"{where}joint {name!r} has {npos} samples with q̇ >= {v_band:g} rad/s and {nneg} with "
                f"q̇ <= -{v_band:g} rad/s (its largest |q̇| is {top:.3g} rad/s); the fit needs at least "
                f"{minimum} each way: move it both ways faster than the band, or lower --v-band")


@dataclass
class BaseParams:
    """``β = π[ind] + K π[dep]``; ``names`` of all 10 n parameters (``joint.param``)."""

    ind: np.ndarray
    dep: np.ndarray
    K: np.ndarray  # (len(ind), len(dep))
    names: list[str]

    def beta(self, pi: np.ndarray) -> np.ndarray:
        return pi[self.ind] + self.K @ pi[self.dep]

    def describe(self) -> list[str]:
        """Each base parameter as ``name + Σ coef·name`` (coefficients to 6 digits)."""
        out = []
        for r, i in enumerate(self.ind):
            terms = [self.names[i]]
            for c, j in zip(self.K[r], self.dep):
                if abs(c) > 1e-9:
                    terms.append(f"{c:+.6g}*{self.names[j]}")
            out.append(" ".join(terms))
        return out


def base_parameters(reg: Regressor, *, states: int = 300, seed: int = 0, tol: float = 1e-7) -> BaseParams:
    """Independent regressor columns by column-pivoted QR at random states (see module doc)."""
    rng = np.random.default_rng(seed)
    n = reg.n
    q = rng.uniform(-np.pi, np.pi, (states, n))
    qd = rng.uniform(-3, 3, (states, n))
    qdd = rng.uniform(-10, 10, (states, n))
    W = reg(q, qd, qdd).reshape(states * n, -1)
    norms = np.linalg.norm(W, axis=0)
    live = np.flatnonzero(norms > 1e-12 * norms.max())
    Wn = W[:, live] / norms[live]
    Q, R, piv = scipy.linalg.qr(Wn, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    r = int(np.sum(d > tol * d[0]))
    ind_l, dep_l = piv[:r], piv[r:]
    Kn = scipy.linalg.solve_triangular(R[:r, :r], R[:r, r:])
    order = np.argsort(live[ind_l])
    ind = live[ind_l][order]
    Kn = Kn[order]
    dead = np.setdiff1d(np.arange(W.shape[1]), live)
    dep = np.concatenate([live[dep_l], dead]).astype(int)
    K = np.zeros((r, dep.size))
    K[:, :dep_l.size] = Kn * norms[live[dep_l]][None, :] / norms[ind][:, None]
    K[np.abs(K) < 1e-10] = 0.0
    return BaseParams(ind, dep, K, reg.param_names)


def friction_columns(model: FrictionModel, qd: np.ndarray, vs: np.ndarray | None = None) -> np.ndarray:
    """(N, n, k') friction regressor with the exact sign (Stribeck: in (b, F_c, F_s) at ``vs``)."""
    if isinstance(model, Stribeck):
        return model.regressor_fixed_vs(qd, vs, v_eps=0.0)
    return model.regressor(qd, v_eps=0.0)


@dataclass
class _Normal:
    """Per-joint normal equations of the rows of ``W x ≈ y``: ``G`` (n, p, p), ``b`` (n, p),
    ``yy`` (n,), ``rows`` (n,). All fits work on these (p is at most ~80)."""

    G: np.ndarray
    b: np.ndarray
    yy: np.ndarray
    rows: np.ndarray


def _design(Yb: np.ndarray, Ff: np.ndarray, mask: np.ndarray, i: int) -> np.ndarray:
    """Rows of joint i: ``[Y_b, friction block of joint i at its columns]`` (R_i, P + n k)."""
    N, n, P = Yb.shape
    k = Ff.shape[2]
    m = mask[:, i]
    X = np.zeros((int(m.sum()), P + n * k))
    X[:, :P] = Yb[m, i]
    X[:, P + i * k:P + (i + 1) * k] = Ff[m, i]
    return X


def _normal(Yb: np.ndarray, Ff: np.ndarray, y: np.ndarray, mask: np.ndarray) -> _Normal:
    n = Yb.shape[1]
    G, b, yy, rows = [], [], [], []
    for i in range(n):
        X = _design(Yb, Ff, mask, i)
        yi = y[mask[:, i], i]
        G.append(X.T @ X), b.append(X.T @ yi), yy.append(float(yi @ yi)), rows.append(len(yi))
    return _Normal(np.array(G), np.array(b), np.array(yy), np.array(rows))


def _solve(G: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.lstsq(G, b, rcond=1e-12)[0]


@dataclass
class _Columns:
    """Filtered, trimmed columns of one log: ``Y`` (N, n, P) (None when built for one ``π``),
    ``Ypi`` = ``Y π`` (N, n) for that ``π`` (None otherwise), ``tau``, ``qd``, ``qdd`` (N, n)."""

    filt: Filtered
    Y: np.ndarray | None
    tau: np.ndarray  # filtered torque minus the filtered armature term
    qd: np.ndarray
    qdd: np.ndarray
    t: np.ndarray
    Ypi: np.ndarray | None = None


def _regressor_times(reg: Regressor, q, qd, qdd, pi: np.ndarray) -> np.ndarray:
    """``Y(q, q̇, q̈) π`` (N, n), evaluated :data:`REGRESSOR_CHUNK` states at a time."""
    out = np.empty(q.shape)
    for a in range(0, len(q), REGRESSOR_CHUNK):
        s = slice(a, a + REGRESSOR_CHUNK)
        out[s] = reg(q[s], qd[s], qdd[s]) @ pi
    return out


def _columns(t, q, tau, reg: Regressor, *, cutoff=None, delay=0.0, max_delay=0.0,
             factor: float | None = None, pi: np.ndarray | None = None) -> _Columns:
    """The log's filtered columns; with ``pi`` only ``Y π`` (the filter is linear, so filtering
    ``Y π`` equals filtering ``Y`` and then contracting, and the (N, n, 10 n) ``Y`` is never built)."""
    kw = {} if factor is None else {"factor": factor}
    filt = filter_log(t, q, tau, cutoff=cutoff, delay=delay, tail=max_delay, **kw)
    if pi is None:
        Y, Ypi = filt.parallel(reg(filt.q, filt.qd, filt.qdd)), None
    else:
        Y, Ypi = None, filt.parallel(_regressor_times(reg, filt.q, filt.qd, filt.qdd, np.asarray(pi, float)))
    arm = filt.parallel(reg.armature * filt.qdd)
    k = filt.keep
    return _Columns(filt, Y, filt.tau[k] - arm, filt.qd[k], filt.qdd[k], filt.t[k], Ypi)


def _friction_filtered(cols: _Columns, model: FrictionModel, vs=None) -> np.ndarray:
    F = friction_columns(model, cols.filt.qd, vs)
    return cols.filt.parallel(F)


def estimate_delay(t, q, tau, reg: Regressor, model: FrictionModel, *, max_delay: float = 0.04,
                   cutoff=None, v_band: float = DEFAULT_V_BAND, inertial: bool = True,
                   base: BaseParams | None = None) -> tuple[float, dict]:
    """Torque transport delay (s) minimising the least-squares residual; (delay, info)."""
    cols = _columns(t, q, tau, reg, cutoff=cutoff, max_delay=max_delay, pi=None if inertial else reg.nominal)
    vs = np.full(reg.n, 0.1) if isinstance(model, Stribeck) else None
    Ff = _friction_filtered(cols, model, vs)
    mask = np.abs(cols.qd) >= v_band
    Yb = cols.Y[..., base.ind] if inertial else np.zeros((len(cols.t), reg.n, 0))
    offset = 0.0 if inertial else cols.Ypi
    scale = 1.0 / np.maximum(np.std(cols.tau, 0), 1e-9)  # joints on a comparable footing
    X = [_design(Yb, Ff, mask, i) * scale[i] for i in range(reg.n)]
    G = sum(x.T @ x for x in X)
    filt = cols.filt
    raw_t = np.asarray(t, float)
    arm = filt.parallel(reg.armature * filt.qdd)
    grid = np.arange(0.0, max_delay + 1e-12, 0.001)
    rss = []
    for d in grid:
        tau_d = np.stack([np.interp(filt.t + d, raw_t, tau[:, i]) for i in range(tau.shape[1])], 1)
        y = (filt.parallel(tau_d) - arm - offset) * scale
        ys = [y[mask[:, i], i] for i in range(reg.n)]
        b = sum(x.T @ yi for x, yi in zip(X, ys))
        rss.append(float(sum(yi @ yi for yi in ys) - b @ _solve(G, b)))
    rss = np.array(rss)
    j = int(np.argmin(rss))
    d = float(grid[j])
    if 0 < j < len(grid) - 1:  # parabola through the three grid points around the minimum
        a, b, c = rss[j - 1], rss[j], rss[j + 1]
        den = a - 2 * b + c
        if den > 0:
            d += 0.5 * (a - c) / den * (grid[1] - grid[0])
    return max(d, 0.0), {"grid_s": grid.tolist(), "rss": rss.tolist()}


@dataclass
class Identified:
    """Result of :func:`identify` (units: SI; arrays per joint in ``joint_names`` order)."""

    joint_names: list[str]
    model: FrictionModel
    inertial: bool
    friction: np.ndarray  # (n, k) in model.param_names order
    pi: np.ndarray  # (10 n,) physically consistent inertial parameters (nominal if not inertial)
    base: BaseParams | None
    beta: np.ndarray | None  # WLS base parameters
    beta_std: np.ndarray | None
    beta_physical: np.ndarray | None  # β of the physically consistent solution
    condition_number: float
    delay: float
    cutoff_hz: float
    excitation_hz: float
    sigma: np.ndarray  # (n,) per-joint residual RMS of the WLS fit, N·m
    friction_std: np.ndarray  # (n, k) WLS standard deviations of the friction parameters
    info: dict = field(default_factory=dict)

    def damping(self) -> np.ndarray:
        return np.mean(np.stack(list(self.model.viscous(self.friction).values()), -1), -1)

    def frictionloss(self) -> np.ndarray:
        return np.mean(np.stack(list(self.model.coulomb(self.friction).values()), -1), -1)


def _wls(ne: _Normal, inflate: float = 1.0):
    """OLS, then each joint's rows weighted by 1/σ_joint (its OLS residual RMS).

    Returns (x, std, σ (n,), cond, weighted normal equations (G, b, yy)). ``std`` is
    multiplied by ``inflate`` (the filtered residual is not white; see :func:`identify`).
    """
    x0 = _solve(ne.G.sum(0), ne.b.sum(0))
    rss = ne.yy - 2 * ne.b @ x0 + np.einsum("p,ipq,q->i", x0, ne.G, x0)
    sig = np.maximum(np.sqrt(np.maximum(rss, 0) / np.maximum(ne.rows, 1)), 1e-9)
    w2 = 1.0 / sig**2
    Gw = np.einsum("i,ipq->pq", w2, ne.G)
    bw = w2 @ ne.b
    yyw = float(w2 @ ne.yy)
    x = _solve(Gw, bw)
    rw = yyw - 2 * bw @ x + x @ Gw @ x
    dof = max(int(ne.rows.sum()) - len(x), 1)
    cov = max(rw, 0) / dof * np.linalg.pinv(Gw)
    std = inflate * np.sqrt(np.maximum(np.diag(cov), 0))
    dn = 1.0 / np.sqrt(np.maximum(np.diag(Gw), 1e-300))
    ev = np.linalg.eigvalsh(dn[:, None] * Gw * dn[None, :])
    cond = float(np.sqrt(ev[-1] / max(ev[0], 1e-300)))
    return x, std, sig, cond, (Gw, bw, yyw)


def _nonneg_solve(G: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``argmin ||W x − y||²`` subject to ``x ≥ 0`` from the normal equations ``G = WᵀW``,
    ``b = Wᵀy`` (scipy ``lsq_linear`` on ``R x ≈ qy``, ``RᵀR = G`` over G's non-null
    eigenvectors). Equals the unconstrained solution whenever that one is non-negative."""
    x = _solve(G, b)
    if np.all(x >= 0):
        return x
    lam, V = np.linalg.eigh(G)
    ok = lam > 1e-12 * max(lam.max(), 1e-300)
    R = np.sqrt(lam[ok])[:, None] * V[:, ok].T
    qy = (V[:, ok].T @ b) / np.sqrt(lam[ok])
    return lsq_linear(R, qy, bounds=(0.0, np.inf), method="bvls").x


def friction_lsq(y: np.ndarray, Phi: np.ndarray, mask: np.ndarray, inflate: float = 1.0):
    """The friction-only least squares: residual torques ``y`` (N, n) = ``Φ`` (N, n, k) φ on
    the rows ``mask`` (N, n) (OLS, then each joint's rows weighted by 1/σ_joint), every
    coefficient bounded below by 0 (a negative slope or Coulomb level is not physical, and
    MuJoCo would integrate it as a source of energy; the inertial fit's friction has the same
    bound). The standard deviations are those of the unconstrained problem: a coefficient at
    its bound 0 is "not told from zero" (:func:`recommended_duration`).

    The joints' problems are independent, so each is solved on its own (one pooled solve
    would mix weights 1/σ² that differ by orders of magnitude between joints, e.g. on
    noise-free data, and lose the small joints to the solver's cutoff).

    Returns (φ (n, k), std (n, k), residual RMS per joint (n,), condition number of the
    weighted, column-normalised problem).
    """
    N, n, k = Phi.shape
    phi, std, sig, ev = np.zeros((n, k)), np.zeros((n, k)), np.zeros(n), []
    for i in range(n):
        ne = _normal(np.zeros((N, 1, 0)), Phi[:, i:i + 1], y[:, i:i + 1], mask[:, i:i + 1])
        _, std[i], sig[i:i + 1], _, (Gw, bw, _) = _wls(ne, inflate)
        phi[i] = _nonneg_solve(Gw, bw)
        dn = 1.0 / np.sqrt(np.maximum(np.diag(Gw), 1e-300))
        ev.extend(np.linalg.eigvalsh(dn[:, None] * Gw * dn[None, :]))
    cond = float(np.sqrt(max(ev) / max(min(ev), 1e-300)))
    return phi, std, sig, cond


def stribeck_velocity(rss, *, n: int, model: Stribeck, v_band: float, shared: bool) -> np.ndarray:
    """The Stribeck velocities (n,) by variable projection: the one search behind every
    Stribeck fit (``identify`` with and without ``--inertial``, ``fit-friction --method lsq``).

    ``rss(vs (n,), joints)`` is the residual sum of squares of the linear fit in
    ``(b, F_c, F_s)`` at those velocities, for the listed joints. ``shared``: one ``v_s``
    for all joints minimising the total (the inertial fit, whose joints share the base
    parameters); otherwise the joints' fits are independent (friction only) and each
    joint's ``v_s`` minimises its own residual. Bounded 1-D search (scipy) in ``log v_s``
    over ``[max(v_band, lower bound), upper bound]``: below the band the exponential term
    is zero on every row used, and F_s would be undetermined.
    """
    lo_b, hi_b = model.bounds(1)
    lo = max(float(lo_b[0, 3]), v_band)
    bounds = (np.log(lo), np.log(max(float(hi_b[0, 3]), 2 * lo)))
    opts = {"xatol": 1e-3}
    if shared:
        every = np.arange(n)
        opt = minimize_scalar(lambda s: float(np.sum(rss(np.full(n, np.exp(s)), every))),
                              bounds=bounds, method="bounded", options=opts)
        return np.full(n, float(np.exp(opt.x)))
    vs = np.full(n, np.sqrt(lo * np.exp(bounds[1])))
    for i in range(n):
        def one(s, i=i):
            v = vs.copy()
            v[i] = np.exp(s)
            return float(np.sum(rss(v, np.array([i]))))

        vs[i] = float(np.exp(minimize_scalar(one, bounds=bounds, method="bounded", options=opts).x))
    return vs


def friction_fit(y: np.ndarray, qd: np.ndarray, model: FrictionModel, mask: np.ndarray, *,
                 v_band: float, columns=None, inflate: float = 1.0):
    """Friction-only fit of residual torques ``y`` (R, n) on the rows ``mask`` (R, n): the one
    implementation behind ``identify`` without ``--inertial`` and ``fit-friction --method lsq``.

    ``qd`` (N, n) velocities the friction columns are built from (exact sign); ``columns``
    maps those (N, n, k) columns to the R fitted rows (``identify``: its parallel filter and
    trim; default: none, R = N). Linear models: :func:`friction_lsq`. Stribeck: per-joint
    ``v_s`` by :func:`stribeck_velocity`, then :func:`friction_lsq` at it.

    Returns (φ (n, model.k), std (n, model.k) (NaN for ``v_s``), residual RMS (n,), cond).
    """
    cols = columns or (lambda x: x)
    n = y.shape[1]
    if not isinstance(model, Stribeck):
        return friction_lsq(y, cols(friction_columns(model, qd)), mask, inflate)

    def rss(vs, joints):
        _, _, sig, _ = friction_lsq(y[:, joints], cols(friction_columns(model, qd[:, joints], vs[joints])),
                                    mask[:, joints])
        return sig**2 * mask[:, joints].sum(0)

    vs = stribeck_velocity(rss, n=n, model=model, v_band=v_band, shared=False)
    phi, std, sig, cond = friction_lsq(y, cols(friction_columns(model, qd, vs)), mask, inflate)
    return (np.concatenate([phi, vs[:, None]], 1), np.concatenate([std, np.full((n, 1), np.nan)], 1),
            sig, cond)


def _pseudo(p: np.ndarray) -> np.ndarray:
    """4×4 pseudo-inertia of one link's 10 parameters."""
    m, h = p[0], p[1:4]
    I = np.array([[p[4], p[5], p[6]], [p[5], p[7], p[8]], [p[6], p[8], p[9]]])
    J = np.zeros((4, 4))
    J[:3, :3] = 0.5 * np.trace(I) * np.eye(3) - I
    J[:3, 3] = J[3, :3] = h
    J[3, 3] = m
    return J


def _from_pseudo(J: np.ndarray) -> np.ndarray:
    S = J[:3, :3]
    I = np.trace(S) * np.eye(3) - S
    return np.array([J[3, 3], *J[:3, 3], I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2]])


_TRIU = np.triu_indices(4)


def _upper_factor(J: np.ndarray) -> np.ndarray:
    """U upper triangular with U Uᵀ = J (J ≻ 0; nudged to PD if it is not)."""
    w, V = np.linalg.eigh(J)
    J = (V * np.maximum(w, 1e-9 * max(w.max(), 1e-12))) @ V.T
    P = np.eye(4)[::-1]
    L = np.linalg.cholesky(P @ J @ P)
    return P @ L @ P


def physical_solution(G: np.ndarray, b: np.ndarray, reg: Regressor, x_friction: np.ndarray,
                      *, nonneg: np.ndarray, reg_weight: float = 1.0,
                      max_nfev: int = 100) -> tuple[np.ndarray, np.ndarray, dict]:
    """Physically consistent (π, φ) from the weighted normal equations of ``W [π; φ] ≈ y``.

    ``G = Wᵀ W`` (10 n + nf square), ``b = Wᵀ y``; ``x_friction`` (nf,) start, ``nonneg``
    (nf,) bool: friction coefficients bounded below by 0. Returns (π (10 n,), φ (nf,), info).
    """
    t0 = time.perf_counter()
    n, P = reg.n, NP * reg.n
    # ||W x − y||² = ||R x − qy||² + const with R = Λ^½ Vᵀ over G's non-null eigenvectors.
    lam, V = np.linalg.eigh(G)
    ok = lam > 1e-12 * lam.max()
    R = np.sqrt(lam[ok])[:, None] * V[:, ok].T
    qy = (V[:, ok].T @ b) / np.sqrt(lam[ok])
    nom = reg.nominal.reshape(n, NP)
    scale = np.empty((n, NP))
    for k in range(n):
        m = max(nom[k, 0], 1e-3)
        tr = max(nom[k, 4] + nom[k, 7] + nom[k, 9], 1e-6)
        scale[k] = [m, *[0.02 * m] * 3, *[tr / 3] * 6]
    scale = scale.ravel()
    # Start: the regularised unconstrained solution, each link's pseudo-inertia projected on
    # the positive-definite cone (eigenvalues clipped); from there few iterations are needed.
    nf = G.shape[0] - P
    reg_diag = np.concatenate([reg_weight / scale**2, np.zeros(nf)])
    x_lin = np.linalg.lstsq(G + np.diag(reg_diag),
                            b + np.concatenate([reg_weight * reg.nominal / scale**2, np.zeros(nf)]),
                            rcond=1e-12)[0]
    U0 = np.concatenate([_upper_factor(_pseudo(x_lin[NP * k:NP * (k + 1)]))[_TRIU] for k in range(n)])
    x_friction = x_lin[P:]

    def pi_of(u):
        out = np.empty(P)
        for k in range(n):
            U = np.zeros((4, 4))
            U[_TRIU] = u[10 * k:10 * (k + 1)]
            out[NP * k:NP * (k + 1)] = _from_pseudo(U @ U.T)
        return out

    nu = U0.size
    sw = np.sqrt(reg_weight)
    E = []  # the 10 unit upper-triangular matrices
    for a, b in zip(*_TRIU):
        e = np.zeros((4, 4))
        e[a, b] = 1.0
        E.append(e)

    def res(x):
        pi = pi_of(x[:nu])
        full = np.concatenate([pi, x[nu:]])
        return np.concatenate([R @ full - qy, sw * (pi - reg.nominal) / scale])

    def jac(x):
        # π is linear in J and J = U Uᵀ, so ∂J/∂U_ab = E_ab Uᵀ + U E_abᵀ.
        dpi = np.zeros((P, nu))
        for k in range(n):
            U = np.zeros((4, 4))
            U[_TRIU] = x[10 * k:10 * (k + 1)]
            for j, e in enumerate(E):
                dJ = e @ U.T + U @ e.T
                dpi[NP * k:NP * (k + 1), 10 * k + j] = _from_pseudo(dJ)
        top = np.concatenate([R[:, :P] @ dpi, R[:, P:]], 1)
        bot = np.concatenate([sw * dpi / scale[:, None], np.zeros((P, x.size - nu))], 1)
        return np.concatenate([top, bot], 0)

    x0 = np.concatenate([U0, np.where(nonneg, np.maximum(x_friction, 0), x_friction)])
    lo = np.concatenate([np.full(nu, -np.inf), np.where(nonneg, 0.0, -np.inf)])
    # lsmr: no dense SVD per iteration (the exact solver is slow under BLAS oversubscription).
    sol = least_squares(res, x0, jac=jac, bounds=(lo, np.full(x0.size, np.inf)), method="trf", tr_solver="lsmr",
                        x_scale="jac", max_nfev=max_nfev)
    pi = pi_of(sol.x[:nu])
    mins = [float(np.linalg.eigvalsh(_pseudo(pi[NP * k:NP * (k + 1)])).min()) for k in range(n)]
    return pi, sol.x[nu:], {"nfev": int(sol.nfev), "status": int(sol.status), "cost": float(sol.cost),
                            "min_pseudo_inertia_eig": mins, "wall_s": time.perf_counter() - t0,
                            "reg_weight": reg_weight}


def _fit_once(cols: _Columns, reg: Regressor, model: FrictionModel, base: BaseParams | None,
              inertial: bool, v_band: float, vs=None, physical: bool = True) -> dict:
    mask = np.abs(cols.qd) >= v_band
    # Residual correlation after filtering: ~2 f_c independent samples per second.
    inflate = float(np.sqrt(max(1.0, 1.0 / (2 * cols.filt.cutoff * cols.filt.dt))))
    check_band_rows(cols.qd, v_band, list(reg.joint_names), where="after filtering, ")
    if not inertial:
        y0 = cols.tau - cols.Ypi  # the friction-only columns hold Y π_nominal, never Y itself
        phi, std, sig, cond = friction_fit(y0, cols.filt.qd, model, mask, v_band=v_band,
                                           columns=cols.filt.parallel, inflate=inflate)
        return {"x": phi.ravel(), "std": std.ravel(), "sigma": sig, "cond": cond, "nb": 0, "k": phi.shape[1],
                "rows": int(mask.sum()), "std_inflation": inflate, "pi": reg.nominal.copy(), "phi": phi.ravel()}
    Ff = _friction_filtered(cols, model, vs)
    k = Ff.shape[2]
    ne = _normal(cols.Y[..., base.ind], Ff, cols.tau, mask)
    x, std, sig, cond, (Gw, bw, yyw) = _wls(ne, inflate)
    nb = len(base.ind)
    out = {"x": x, "std": std, "sigma": sig, "cond": cond, "nb": nb, "k": k, "rows": int(ne.rows.sum()),
           "rss": float(yyw - 2 * bw @ x + x @ Gw @ x), "std_inflation": inflate}
    phi = x[nb:]
    if inertial and physical:
        full = _normal(cols.Y, Ff, cols.tau, mask)
        w2 = 1.0 / sig**2
        pi, phi, pinfo = physical_solution(np.einsum("i,ipq->pq", w2, full.G), w2 @ full.b, reg, phi,
                                           nonneg=np.ones(phi.size, bool))
        out.update(pi=pi, phi=phi, physical=pinfo)
    else:
        out.update(pi=reg.nominal.copy(), phi=phi)
    return out


def identify(t: np.ndarray, q: np.ndarray, tau: np.ndarray, reg: Regressor, model: FrictionModel, *,
             inertial: bool = True, delay: float | str = "auto", max_delay: float = 0.04,
             cutoff: float | None = None, v_band: float = DEFAULT_V_BAND,
             base: BaseParams | None = None) -> Identified:
    """Identify friction (and, with ``inertial``, the link inertias) from one log.

    ``t`` (N,) s, ``q``, ``tau`` (N, n); ``delay`` a number of seconds or ``"auto"``
    (:func:`estimate_delay`); ``cutoff`` Hz overrides the filter rule.
    """
    t0 = time.perf_counter()
    if inertial:  # the friction-only fit has no base parameters to find
        base = base or base_parameters(reg)
    info: dict = {}
    if delay == "auto":
        delay, dinfo = estimate_delay(t, q, tau, reg, model, max_delay=max_delay, cutoff=cutoff,
                                      v_band=v_band, inertial=inertial, base=base)
        info["delay_search"] = dinfo
    delay = float(delay)
    cols = _columns(t, q, tau, reg, cutoff=cutoff, delay=delay, max_delay=max_delay,
                    pi=None if inertial else reg.nominal)
    vs = None
    if isinstance(model, Stribeck) and inertial:
        # One v_s shared by the joints (they share the base parameters); friction only, each
        # joint has its own (friction_fit).
        vs = stribeck_velocity(lambda v, joints: _fit_once(cols, reg, model, base, True, v_band, v,
                                                           physical=False)["rss"],
                               n=reg.n, model=model, v_band=v_band, shared=True)
    fit = _fit_once(cols, reg, model, base, inertial, v_band, vs)
    n, k, nb = reg.n, fit["k"], fit["nb"]
    phi = fit["phi"].reshape(n, k)
    phi_std = fit["std"][nb:].reshape(n, k)
    if vs is not None:
        phi = np.concatenate([phi, vs[:, None]], 1)
        phi_std = np.concatenate([phi_std, np.full((n, 1), np.nan)], 1)
    beta = fit["x"][:nb] if inertial else None
    res = Identified(
        joint_names=list(reg.joint_names), model=model, inertial=inertial, friction=phi, pi=fit["pi"],
        base=base if inertial else None, beta=beta, beta_std=fit["std"][:nb] if inertial else None,
        beta_physical=base.beta(fit["pi"]) if inertial else None, condition_number=fit["cond"],
        delay=delay, cutoff_hz=cols.filt.cutoff, excitation_hz=cols.filt.excitation_hz,
        sigma=fit["sigma"], friction_std=phi_std,
        info={**info, "rows": fit["rows"], "samples": int(len(cols.t)), "v_band": v_band,
              "duration_s": cols.filt.duration_s, "segments": cols.filt.segments,
              "gaps_s": cols.filt.gaps_s, "rows_per_joint": (np.abs(cols.qd) >= v_band).sum(0).tolist(),
              "physical": fit.get("physical"), "wall_s": time.perf_counter() - t0})
    return res


#: Relative standard deviation each friction parameter should reach: a 20 % tolerance at 3 σ.
REL_STD_GOAL = 0.2 / 3


def recommended_duration(ident: Identified, goal: float = REL_STD_GOAL) -> dict:
    """How long a log would pin every joint's damping and frictionloss to ``goal`` (relative std).

    The standard deviations fall as 1/√duration, so ``T_rec = T · max_i (std_i / value_i / goal)²``
    over the viscous and Coulomb parameters the log resolves. A parameter whose value is not
    above one standard deviation (at its bound 0, where the physically consistent fit puts a
    level the data push negative, or ≤ 0 in an unconstrained fit) has no meaningful relative
    std (it grows without limit as the value nears 0: a value of 1e-9 would ask for a log of
    centuries): it is left out of the rule and listed in ``unresolved`` instead.

    Returns ``{"recommended_duration_s": float | None (None: no parameter resolved), "rel_std":
    (n, k) per joint [viscous…, Coulomb…] (-1 where unresolved), "worst": "joint.param" | None,
    "unresolved": ["joint.param", …], "goal": goal, "log_duration_s": T}``.
    """
    names = [*ident.model.viscous(ident.friction), *ident.model.coulomb(ident.friction)]
    cols = [ident.model.param_names.index(p) for p in names]
    val, std = ident.friction[:, cols], ident.friction_std[:, cols]
    resolved = np.isfinite(val) & (val > np.maximum(std, 0.0))  # NaN or infinite std fails the comparison
    rel = np.where(resolved, std / np.where(resolved, val, 1.0), -1.0)
    unresolved = [f"{ident.joint_names[i]}.{names[j]}" for i, j in zip(*np.nonzero(~resolved))]
    T = ident.info.get("duration_s", 0.0)
    out = {"recommended_duration_s": None, "rel_std": rel.tolist(), "worst": None, "unresolved": unresolved,
           "goal": goal, "log_duration_s": T}
    if resolved.any():
        i, j = np.unravel_index(int(np.argmax(rel)), rel.shape)
        out.update(recommended_duration_s=float(T * (rel[i, j] / goal) ** 2),
                   worst=f"{ident.joint_names[i]}.{names[j]}")
    return out


def predict(ident: Identified, reg: Regressor, t, q, tau, *, cutoff: float | None = None) -> dict[str, np.ndarray]:
    """Predicted vs measured (filtered) torque on another log, with the identified delay.

    Both sides go through the torque check's filter: the cutoff rule at
    :data:`~dynamics.identification.log_filter.TORQUE_CHECK_FACTOR` × the log's own excitation
    band (``cutoff`` Hz overrides it), narrower than the fit's so that the measured torque's
    white noise above the motion's band does not count as model error.
    Returns ``t``, ``tau`` (measured, filtered) and ``tau_hat`` (N, n), and ``nrmse`` (n,),
    ``nrmse_overall``: RMS(τ̂ − τ) / RMS(τ) per joint and pooled, and ``cutoff_hz``.
    """
    from .log_filter import TORQUE_CHECK_FACTOR

    cols = _columns(t, q, tau, reg, cutoff=cutoff, delay=ident.delay, factor=TORQUE_CHECK_FACTOR, pi=ident.pi)
    model = ident.model
    vs = ident.friction[:, 3] if isinstance(model, Stribeck) else None
    Ff = _friction_filtered(cols, model, vs)
    k = Ff.shape[2]
    arm = cols.filt.tau[cols.filt.keep] - cols.tau
    tau_hat = cols.Ypi + np.einsum("nik,ik->ni", Ff, ident.friction[:, :k]) + arm
    meas = cols.filt.tau[cols.filt.keep]
    err = tau_hat - meas
    nrmse = np.sqrt(np.mean(err**2, 0)) / np.maximum(np.sqrt(np.mean(meas**2, 0)), 1e-12)
    overall = float(np.sqrt(np.mean(err**2)) / max(np.sqrt(np.mean(meas**2)), 1e-12))
    return {"t": cols.t, "tau": meas, "tau_hat": tau_hat, "nrmse": nrmse, "nrmse_overall": overall,
            "q": cols.filt.q[cols.filt.keep], "qd": cols.qd, "cutoff_hz": cols.filt.cutoff}


def validation_states(t, q, tau, *, delay: float, cutoff: float | None = None) -> dict[str, np.ndarray]:
    """A held-out log's states for an open-loop check, by the validation's own state filter.

    The same resampling, Butterworth and trim as the fit (:func:`~dynamics.identification.log_filter.filter_log`),
    with the cutoff rule at :data:`~dynamics.identification.log_filter.STATE_CUTOFF_FACTOR` ×
    the held-out log's excitation band (``cutoff`` Hz overrides it): the start state of the run
    and the trajectory it is compared with. The torque (``tau``, delay-corrected) goes through
    the same filter. Returns ``t (N,)``, ``q``, ``qd``, ``tau`` (N, n) and ``cutoff_hz``; the
    same for every model validated on the log (the identified ones and the true robot's).
    A log split at gaps gives its first segment used (an open-loop run cannot cross a gap).
    """
    from .log_filter import STATE_CUTOFF_FACTOR

    f = filter_log(t, q, tau, cutoff=cutoff, delay=delay, factor=STATE_CUTOFF_FACTOR)
    s = f.grid_segments[0]
    k = slice(s.start + f.edge, s.stop - f.edge)
    return {"t": f.t[k], "q": f.q[k], "qd": f.qd[k], "tau": f.tau[k], "cutoff_hz": f.cutoff}


#: σ of the torque noise assumed when scoring an excitation, fraction of each joint's torque
#: limit (the documented sensor model; pass a measured one for a real arm).
DEFAULT_NOISE_FRAC = 0.01


@dataclass
class ExcitationScore:
    """Score of an excitation reference ``(q, q̇, q̈)`` (N, n) sampled evenly over its period.

    ``score(q, qd, qdd)`` (lower is better) is the **predicted relative standard deviation of
    the worst-determined friction parameter** — max over joints of std(F_i)/F_i and
    std(b_i)/b_i, F and b the nominal file's frictionloss and damping — for a 1 s log
    sampled at ``rate`` Hz with white torque noise ``noise`` (n,) N·m, from the weighted
    normal equations of ``[Y_base, q̇, sign q̇]`` on the rows ``|q̇_i| ≥ v_band`` (what
    :func:`identify` fits). The std of a log of T seconds is ``score / √T``. A small Coulomb
    level under large torque noise (the shoulder's: 0.06 N·m against σ = 0.57 N·m) is what
    sets it; the regressor's condition number does not see it (it is scale-free), and is
    reported beside it (:meth:`metrics`). ``inf`` when the reference needs more than
    ``torque_fraction`` of a joint's torque limit (rigid body + the file's friction).
    """

    reg: Regressor
    base: BaseParams
    damping: np.ndarray
    frictionloss: np.ndarray
    limit: np.ndarray  # (n,) N·m, the torque the reference may use
    noise: np.ndarray  # (n,) N·m
    rate: float = 500.0
    v_band: float = DEFAULT_V_BAND

    def metrics(self, q, qd, qdd) -> dict:
        """``{"rel_std_1s": (n, 2) [b, F] relative std for 1 s, "cond": float, "torque_ok": bool}``."""
        tau = self.reg.torque(q, qd, qdd) + self.damping * qd + self.frictionloss * np.sign(qd)
        ok = bool(np.all(np.abs(tau) <= self.limit))
        Y = self.reg(q, qd, qdd)[..., self.base.ind]
        N, n, P = Y.shape
        F = np.zeros((N, n, 2))
        F[..., 0], F[..., 1] = qd, np.sign(qd)
        G = _normal(Y, F, np.zeros((N, n)), np.abs(qd) >= self.v_band).G
        # The N rows span N·dt s; a 1 s log at `rate` Hz has rate/N times their information.
        Gw = np.einsum("i,ipq->pq", 1.0 / self.noise**2, G) * (self.rate / N)
        dn = 1.0 / np.sqrt(np.maximum(np.diag(Gw), 1e-300))
        ev = np.linalg.eigvalsh(dn[:, None] * Gw * dn[None, :])
        cond = float(np.sqrt(ev[-1] / max(ev[0], 1e-300)))
        std = np.sqrt(np.maximum(np.diag(np.linalg.pinv(Gw)), 0))[P:].reshape(n, 2)
        nominal = np.stack([self.damping, self.frictionloss], 1)
        rel = np.where(nominal > 0, std / np.where(nominal > 0, nominal, 1.0), 0.0)
        return {"rel_std_1s": rel, "cond": cond, "torque_ok": ok}

    def __call__(self, q, qd, qdd) -> float:
        m = self.metrics(q, qd, qdd)
        if not m["torque_ok"]:
            return float("inf")
        worst = float(m["rel_std_1s"].max())
        return worst if worst > 0 else m["cond"]  # a file without friction: fall back to cond


def excitation_score(m, torque_fraction: float = 0.9, *, noise_frac: float = DEFAULT_NOISE_FRAC,
                     rate: float = 500.0) -> ExcitationScore:
    """:class:`ExcitationScore` of the (nominal) trial model ``m``: its regressor, base
    parameters, damping and frictionloss; noise σ = ``noise_frac`` × each joint's torque
    limit; the reference may use ``torque_fraction`` of the limits."""
    from dynamics.eom.chain import extract_chain
    from .trials import torque_limits

    reg = Regressor(extract_chain(m))
    lim = np.min(np.abs(torque_limits(m)), axis=1)
    return ExcitationScore(reg, base_parameters(reg), np.array(m.dof_damping, float),
                           np.array(m.dof_frictionloss, float), torque_fraction * lim,
                           noise_frac * np.abs(torque_limits(m)).max(1), rate=rate)
