"""Generalised-momentum observer (De Luca) on the project's EOM, and a payload estimator.

**Observer.** With ``p = D(q) q̇`` the EOM gives ``ṗ = τ − τ_f(q̇) + C(q, q̇)ᵀ q̇ − G(q) + τ_ext``
(``C`` the Christoffel matrix, so ``Ḋ = C + Cᵀ``). The residual

    r(t) = K (p(t) − p(0) − ∫₀ᵗ (τ + Cᵀq̇ − G − τ_f + r) ds)

obeys ``ṙ = K (τ_ext − r)``: a first-order low-pass (time constant ``1/K_i`` s per joint) of
the external joint torque, from q, q̇ and the applied torque alone (no q̈). Discretely, each
:meth:`MomentumObserver.step` takes the state at the end of an interval of ``dt`` seconds and
the torque applied during it (zero-order hold, as a real arm's command is held); the state
terms are averaged over the two ends (trapezoid). Against MuJoCo's semi-implicit Euler this
leaves an O(dt) error (about 0.04 N·m at 2 ms in a fast swing of the whole arm, a quarter of
that at 0.5 ms; small in the pour's slow motions). It runs at any rate (the physics step, or
the control step with the torque averaged over it) and on a batch of ``B`` arms at once.

**Payload.** A point mass ``m`` (kg) held at a site, its centre of mass ``c`` (m, in the site's
frame), pulls on the site with ``f = m (g − a)`` (``g`` gravity, ``a`` the site's linear
acceleration, m/s²) and a moment ``(R c) × f`` about it, so the joints feel

    τ_ext = J_pᵀ f + J_rᵀ ((R c) × f) = [J_pᵀ g̃,  −J_rᵀ [g̃]ₓ R] · (m, m c)       (g̃ = g − a)

which is linear in ``θ = (m, m c)``. :class:`PayloadModel` builds this regressor with
MuJoCo's own kinematics (``mj_jacSite`` on a private ``MjData`` of the arm model set to the
*measured* joint positions, never the simulator's object state) and :func:`estimate_payload`
solves the weighted least squares over one or many samples. Only the part of ``R c``
across ``g̃`` acts on the joints at one orientation: the offset along gravity becomes
observable only across orientations, and otherwise the minimum-norm (or prior) value is
taken. The rotational inertia of the payload is neglected (a cup: ~1e-4 kg·m²).

Units: rad, rad/s, N·m, kg, m, s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import mujoco
import numpy as np

from dynamics.identification.friction import CoulombViscous, FrictionModel

__all__ = [
    "GRAVITY",
    "SOFT_FRICTION_WIDTH",
    "nominal_friction",
    "identified_friction",
    "FrictionFileError",
    "MomentumObserver",
    "ObserverTrace",
    "run_observer",
    "PayloadModel",
    "PayloadEstimate",
    "estimate_payload",
    "PayloadTracker",
    "PourMassFilter",
    "joint_sigma",
]

GRAVITY = np.array([0.0, 0.0, -9.81])  # m/s², the models' gravity (checked in PayloadModel)
#: Per-joint smooth-sign widths (rad/s) of the vx300s arm's dry friction in MuJoCo, for
#: ``FrictionModel.with_width``: MuJoCo's frictionloss is a soft constraint that reaches its
#: level only a few times this fast (fitted to the simulator's friction force on expert pours,
#: tuning seeds; the levels and viscous slopes are the MJCF's).
SOFT_FRICTION_WIDTH = np.array([0.002, 0.004, 0.016, 0.010, 0.065, 0.14])


def nominal_friction(model: mujoco.MjModel | None = None,
                     joints: Sequence[str] | None = None) -> tuple[FrictionModel, np.ndarray]:
    """The MJCF's joint friction as a (model, params (n, 2)) Coulomb-viscous pair.

    ``damping`` is the viscous slope (N·m·s/rad), ``frictionloss`` the Coulomb level (N·m).
    Default: the vx300s arm's six joints. The smooth sign has width 0.01 rad/s.
    """
    if model is None:
        import assets

        model = mujoco.MjModel.from_xml_path(str(assets.model_path("arm_torque")))
    if joints is None:
        from dynamics.eom.derive import VX300S_ARM_JOINTS as joints  # noqa: N811
    dofs = [model.joint(j).dofadr[0] for j in joints]
    fm = CoulombViscous()
    return fm, fm.from_truth(model.dof_damping[dofs], model.dof_frictionloss[dofs])


class FrictionFileError(ValueError):
    """An identification result that cannot give the observer its friction (names file and field)."""


def identified_friction(path, joints: Sequence[str] | None = None) -> tuple[FrictionModel, np.ndarray]:
    """The friction identified by ``python -m dynamics identify --json PATH`` as a
    (model, params (n, 2)) Coulomb-viscous pair, like :func:`nominal_friction`.

    Reads each joint's ``damping`` (viscous slope, N·m·s/rad) and ``frictionloss`` (Coulomb
    level, N·m) under ``joints`` in the JSON: what the identified MJCF gets for any friction
    model the fit used (a Stribeck fit's F_c, an asymmetric fit's mean level).

    Raises:
        FrictionFileError: the file is missing or not JSON, or a joint or value is missing,
            not finite or negative.
    """
    import json
    import math
    from pathlib import Path

    if joints is None:
        from dynamics.eom.derive import VX300S_ARM_JOINTS as joints  # noqa: N811
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise FrictionFileError(f"{p}: cannot read the identification JSON ({exc})") from None
    table = doc.get("joints") if isinstance(doc, dict) else None
    if not isinstance(table, dict):
        raise FrictionFileError(f"{p}: no 'joints' table (is it the --json of `python -m dynamics identify`?)")
    vals = np.zeros((len(joints), 2))
    for i, j in enumerate(joints):
        for k, key in enumerate(("damping", "frictionloss")):
            v = table.get(j, {}).get(key) if isinstance(table.get(j), dict) else None
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise FrictionFileError(f"{p}: joints.{j}.{key} must be a finite number >= 0, got {v!r}")
            vals[i, k] = v
    fm = CoulombViscous()
    return fm, fm.from_truth(vals[:, 0], vals[:, 1])


class MomentumObserver:
    """External joint torques from q, q̇ and τ (one arm, or a batch of B arms).

    Args:
        eom: the arm's :class:`dynamics.EOM` (``D``, ``C``, ``G``; batched).
        gain: ``K`` per joint (n,) or one number, 1/s (the observer's bandwidth). For
            stability of the discrete update keep ``K dt < 1``.
        friction: ``(FrictionModel, params)`` for ``τ_f(q̇)``; ``None``: the MJCF's nominal
            friction (:func:`nominal_friction`); ``False``: no friction term.
        viscous_from_positions: integrate the viscous friction ``b q̇`` as ``b Δq`` from the
            positions instead of from the velocities. With coarsely quantised velocities (a
            Dynamixel's 0.229 rpm) the velocity's error is slow and does not average out (the
            shoulder's ``b`` makes it ~0.04 N·m), while the encoder's error does not accumulate
            in Δq. Needs a friction model with one viscous slope per joint.

    Shapes: ``q``, ``qd``, ``tau`` are (n,) or (B, n); :meth:`step` returns ``r`` of the
    same shape, N·m.
    """

    def __init__(self, eom, *, gain: float | np.ndarray = 50.0,
                 friction: tuple[FrictionModel, np.ndarray] | None | bool = None,
                 viscous_from_positions: bool = False) -> None:
        self.eom = eom
        self.n = eom.n
        self.gain = np.broadcast_to(np.asarray(gain, float), (self.n,)).copy()
        if np.any(self.gain <= 0) or not np.all(np.isfinite(self.gain)):
            raise ValueError(f"observer gain must be positive and finite, got {gain!r}")
        if friction is None:
            friction = nominal_friction(joints=eom.joint_names)
        self.friction = friction if friction is not False else None
        self._b: np.ndarray | None = None  # viscous slopes integrated from positions, N·m·s/rad
        if viscous_from_positions and self.friction is not None:
            slopes = self.friction[0].viscous(self.friction[1])
            if len(slopes) != 1:
                raise ValueError(f"viscous_from_positions needs one viscous slope per joint; the "
                                 f"{self.friction[0].name} model has {', '.join(slopes)}")
            self._b = np.asarray(next(iter(slopes.values())), float)
        self.r: np.ndarray | None = None

    def friction_torque(self, qd: np.ndarray) -> np.ndarray:
        """The model's friction ``τ_f(q̇)``, N·m (zero without a friction model)."""
        if self.friction is None:
            return np.zeros_like(qd)
        fm, p = self.friction
        return fm.torque(qd, p)

    def _beta(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The state part of ṗ: Cᵀq̇ − G − τ_f, (…, n)."""
        c = self.eom.C(q, qd)
        ctq = np.einsum("...ji,...j->...i", c, qd)
        tau_f = self.friction_torque(qd)
        if self._b is not None:  # the viscous part is integrated from the positions instead
            tau_f = tau_f - self._b * qd
        return ctq - self.eom.G(q) - tau_f

    def momentum(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """p = D(q) q̇, (…, n), kg·m²/s."""
        return np.einsum("...ij,...j->...i", self.eom.D(q), qd)

    def reset(self, q: np.ndarray, qd: np.ndarray, r0: np.ndarray | None = None) -> np.ndarray:
        """Start at state (q, q̇) with residual ``r0`` (default 0: no external torque known)."""
        q = np.asarray(q, float)
        qd = np.asarray(qd, float)
        self._p_prev = self.momentum(q, qd)
        self._beta_prev = self._beta(q, qd)
        self._q_prev = q.copy()
        self.r = np.zeros_like(q) if r0 is None else np.array(r0, float, copy=True)
        return self.r

    def step(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        """Advance by ``dt`` s to state (q, q̇); ``tau``: the torque applied over the interval.

        Returns the residual ``r``, the estimate of the external joint torque, N·m.
        """
        return self.step_many(np.asarray(q, float)[None], np.asarray(qd, float)[None],
                              np.asarray(tau, float)[None], dt)

    def step_many(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        """:meth:`step` over ``T`` consecutive samples (T, …, n) in one batched EOM call.

        ``q[k], qd[k]`` is the state after interval k, ``tau[k]`` the torque applied during it.
        Returns the residual after the last one (…, n), N·m.
        """
        if self.r is None:
            raise RuntimeError("MomentumObserver: call reset(q, qd) before step()")
        q = np.asarray(q, float)
        qd = np.asarray(qd, float)
        shape = q.shape
        flat_q, flat_qd = q.reshape(-1, self.n), qd.reshape(-1, self.n)
        p = self.momentum(flat_q, flat_qd).reshape(shape)
        beta = self._beta(flat_q, flat_qd).reshape(shape)
        tau = np.asarray(tau, float)
        r, p_prev, b_prev, K = self.r, self._p_prev, self._beta_prev, self.gain
        q_prev, visc = self._q_prev, self._b
        for k in range(shape[0]):
            # Incremental form of r = K (p - p0 - ∫(τ + β + r)): no running integral is kept,
            # so long runs lose no precision. r_new = r + K (Δp - dt (τ + β̄ + r)); with the
            # viscous friction from positions, - ∫ -b q̇ dt = + b Δq joins it.
            r = r + K * (p[k] - p_prev - dt * (tau[k] + 0.5 * (beta[k] + b_prev) + r))
            if visc is not None:
                r = r + K * visc * (q[k] - q_prev)
            p_prev, b_prev, q_prev = p[k], beta[k], q[k]
        self._q_prev = np.array(q_prev, copy=True)
        self.r, self._p_prev, self._beta_prev = r, p_prev, b_prev
        return self.r


@dataclass(frozen=True)
class ObserverTrace:
    """An observer run over a recorded trajectory.

    Attributes:
        r: residuals (T, n) (or (T, B, n)), N·m; ``r[0]`` is the reset value (0).
        gain: the gain used, 1/s (n,).
        dt: the sample interval, s.
    """

    r: np.ndarray
    gain: np.ndarray
    dt: float


def run_observer(eom, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float, *,
                 gain: float | np.ndarray = 50.0,
                 friction: tuple[FrictionModel, np.ndarray] | None | bool = None) -> ObserverTrace:
    """Run :class:`MomentumObserver` over samples ``q``, ``qd`` (T, …, n) at interval ``dt`` s.

    ``tau[k]`` (T, …, n) is the torque applied from sample k to k+1 (the last row is unused).
    """
    q, qd, tau = (np.asarray(a, float) for a in (q, qd, tau))
    if not (q.shape == qd.shape == tau.shape) or q.shape[-1] != eom.n:
        raise ValueError(f"q, qd, tau must share a shape (T, ..., {eom.n}); got "
                         f"{q.shape}, {qd.shape}, {tau.shape}")
    obs = MomentumObserver(eom, gain=gain, friction=friction)
    out = np.empty_like(q)
    out[0] = obs.reset(q[0], qd[0])
    for k in range(1, len(q)):
        out[k] = obs.step(q[k], qd[k], tau[k - 1], dt)
    return ObserverTrace(r=out, gain=obs.gain, dt=float(dt))


def joint_sigma(qd: np.ndarray, coulomb: np.ndarray, *, floor: float | np.ndarray = 0.01,
                v_stick: float | np.ndarray = 0.02, sliding: float = 0.0) -> np.ndarray:
    """Per-joint uncertainty (…, n), N·m, of an external torque estimate from a friction model.

    A joint moving faster than ``v_stick`` rad/s slides: its dry friction is the model's, and
    only ``floor`` (sensor noise, model error) and ``sliding`` × ``coulomb`` (how well the
    model knows the sliding level) are left. A slower joint may be stuck, and its dry
    friction can then be anything in ``±coulomb``: the uncertainty is the whole band.
    """
    qd = np.asarray(qd, float)
    c = np.asarray(coulomb, float)
    stuck = np.abs(qd) < v_stick
    return np.sqrt(np.asarray(floor, float) ** 2 + (np.where(stuck, 1.0, sliding) * c) ** 2)


class PayloadModel:
    """The regressor of a point-mass payload at a site, from MuJoCo's kinematics of the arm.

    Args:
        model: the arm's ``MjModel`` (default the ``arm_torque`` asset: no scene objects).
        site: the site the payload hangs at (default ``"pinch"``, between the finger pads).
        joints: the joints of ``q`` (default the six arm joints), in order.
        finger_joints: slide joints whose measured positions may be passed as ``fingers``.

    The private ``MjData`` is set only from the measured joint positions.
    """

    def __init__(self, model: mujoco.MjModel | None = None, *, site: str = "pinch",
                 joints: Sequence[str] | None = None,
                 finger_joints: Sequence[str] = ("left_finger", "right_finger")) -> None:
        if model is None:
            import assets

            model = mujoco.MjModel.from_xml_path(str(assets.model_path("arm_torque")))
        if joints is None:
            from dynamics.eom.derive import VX300S_ARM_JOINTS as joints  # noqa: N811
        self.model = model
        self.data = mujoco.MjData(model)
        self.site_id = model.site(site).id
        self.qadr = np.array([model.joint(j).qposadr[0] for j in joints])
        self.dofs = np.array([model.joint(j).dofadr[0] for j in joints])
        self.finger_qadr = np.array([model.joint(j).qposadr[0] for j in finger_joints])
        self.n = len(joints)
        self.gravity = model.opt.gravity.copy()
        self._jp = np.zeros((3, model.nv))
        self._jr = np.zeros((3, model.nv))

    def kinematics(self, q: np.ndarray, fingers: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Site position (3,) m, rotation (3, 3), and Jacobians J_p, J_r (3, n) at joint angles q."""
        d = self.data
        d.qpos[self.qadr] = q
        if fingers is not None:
            d.qpos[self.finger_qadr] = fingers
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_jacSite(self.model, d, self._jp, self._jr, self.site_id)
        return (d.site_xpos[self.site_id].copy(), d.site_xmat[self.site_id].reshape(3, 3).copy(),
                self._jp[:, self.dofs].copy(), self._jr[:, self.dofs].copy())

    def regressor(self, q: np.ndarray, acc: np.ndarray | None = None,
                  fingers: np.ndarray | None = None, omega: np.ndarray | None = None,
                  alpha: np.ndarray | None = None) -> np.ndarray:
        """A (n, 4) with ``τ_ext = A @ (m, m c_x, m c_y, m c_z)`` (c in the site frame).

        ``acc``: the site's linear acceleration (3,), m/s² (default 0: quasi-static);
        ``omega``, ``alpha``: its angular velocity (rad/s) and acceleration (rad/s²), world
        frame (default 0). The payload's centre then accelerates by
        ``a + α × ρ + ω × (ω × ρ)`` (ρ = R c), which is linear in ``m c`` in the force; in the
        moment it adds a term of order ``m |ρ|² α``, neglected like the payload's own inertia.
        """
        _, rot, jp, jr = self.kinematics(q, fingers)
        g = self.gravity - (np.zeros(3) if acc is None else np.asarray(acc, float))
        # (R c) × g = −[g]ₓ R c
        a_mc = _skew(g) @ rot
        f_mc = np.zeros((3, 3))  # the force per unit m c: −(α × ρ + ω × (ω × ρ)) / m
        if omega is not None:
            w = _skew(np.asarray(omega, float))
            f_mc -= w @ w @ rot
        if alpha is not None:
            f_mc -= _skew(np.asarray(alpha, float)) @ rot
        return np.column_stack([jp.T @ g, jp.T @ f_mc - jr.T @ a_mc])

    def site_rates(self, q: np.ndarray, qd: np.ndarray,
                   fingers: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The site's linear (m/s) and angular (rad/s, world) velocities (3,) each."""
        _, _, jp, jr = self.kinematics(q, fingers)
        qd = np.asarray(qd, float)
        return jp @ qd, jr @ qd

    def site_velocity(self, q: np.ndarray, qd: np.ndarray, fingers: np.ndarray | None = None) -> np.ndarray:
        """The site's linear velocity J_p(q) q̇ (3,), m/s."""
        _, _, jp, _ = self.kinematics(q, fingers)
        return jp @ np.asarray(qd, float)


def _skew(v: np.ndarray) -> np.ndarray:
    """[v]ₓ with [v]ₓ u = v × u."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@dataclass(frozen=True)
class PayloadEstimate:
    """A least-squares payload estimate.

    Attributes:
        mass: held mass, kg.
        com: its centre of mass in the site frame (3,), m (the part along gravity is
            unobservable from one orientation; see the module docstring).
        mass_std: the mass's standard deviation from the weights, kg.
        rank: rank of the weighted regressor (4: mass and the full offset observable).
        n_samples: samples used.
    """

    mass: float
    com: np.ndarray
    mass_std: float
    rank: int
    n_samples: int


def estimate_payload(A: np.ndarray, tau_ext: np.ndarray, *, sigma: np.ndarray | float = 1.0,
                     com_prior: np.ndarray | None = None, com_prior_std: float | np.ndarray = 0.05,
                     mass_prior: float | None = None, mass_prior_std: float = np.inf
                     ) -> PayloadEstimate:
    """Weighted least squares for ``θ = (m, m c)`` from regressors and external torques.

    Args:
        A: regressors (n, 4) or (N, n, 4) (:meth:`PayloadModel.regressor`).
        tau_ext: external torque estimates (n,) or (N, n), N·m (e.g. an observer's ``r``).
        sigma: their uncertainties, N·m, broadcast to ``tau_ext`` (:func:`joint_sigma`).
        com_prior: an expected offset c (3,) m in the site frame, with ``com_prior_std`` m
            (one or per axis): it fixes what the torques leave open (the offset along gravity)
            and steadies the rest. Added as pseudo-measurements ``m c ≈ m₀ c₀``, with ``m₀``
            a first unregularised mass estimate (or ``mass_prior``).
        mass_prior, mass_prior_std: an optional prior on the mass, kg.
    """
    A = np.asarray(A, float)
    n_samples = 1 if A.ndim == 2 else A.shape[0]
    A = A.reshape(-1, 4)
    y = np.asarray(tau_ext, float).reshape(-1)
    w = 1.0 / np.broadcast_to(np.asarray(sigma, float), np.shape(tau_ext)).reshape(-1)
    rows, rhs = [A * w[:, None]], [y * w]
    if mass_prior is not None and np.isfinite(mass_prior_std):
        rows.append(np.array([[1.0, 0, 0, 0]]) / mass_prior_std)
        rhs.append(np.array([mass_prior]) / mass_prior_std)
    Aw, yw = np.vstack(rows), np.concatenate(rhs)
    if com_prior is not None:
        # m₀ from the mass-only fit with the offset at its prior (a linear prior in m c needs m).
        c0 = np.asarray(com_prior, float)
        a_m = Aw[:, 0] + Aw[:, 1:] @ c0
        m0 = float(a_m @ yw / max(a_m @ a_m, 1e-300)) if mass_prior is None else float(mass_prior)
        s = np.broadcast_to(np.asarray(com_prior_std, float), (3,)) * max(abs(m0), 1e-6)
        prior = np.zeros((3, 4))
        prior[:, 1:] = np.diag(1.0 / s)
        Aw = np.vstack([Aw, prior])
        yw = np.concatenate([yw, m0 * c0 / s])
    H = Aw.T @ Aw
    rank = int(np.sum(np.linalg.eigvalsh(H) > 1e-12 * max(np.trace(H), 1e-300)))
    # Normal equations (4 unknowns; a pseudo-inverse where the data leave a direction open).
    cov = np.linalg.inv(H) if rank == 4 else np.linalg.pinv(H)
    theta = cov @ (Aw.T @ yw)
    m = float(theta[0])
    com = theta[1:] / m if abs(m) > 1e-9 else np.zeros(3)
    return PayloadEstimate(mass=m, com=com, mass_std=float(np.sqrt(max(cov[0, 0], 0.0))), rank=rank,
                           n_samples=n_samples)


class PayloadTracker:
    """Recursive weighted least squares for ``θ = (m, m c)`` with exponential forgetting.

    Each :meth:`add` folds in one sample (regressor (n, 4), torques (n,), sigmas (n,)) after
    discounting the past by ``exp(-dt / horizon)``: the estimate follows a payload that
    changes over ``horizon`` seconds and pools the orientations visited meanwhile, which is
    what makes the offset along gravity observable. ``com_prior`` (3,) m and its spread
    regularise what the samples leave open.

    Args:
        horizon: memory, s.
        com_prior: prior centre of mass in the site frame (3,), m; ``com_prior_std``, m.
        mass_prior: kg, with ``mass_prior_std`` kg (weak by default; it only anchors ``m c``).
    """

    def __init__(self, *, horizon: float = 1.0, com_prior: np.ndarray | None = None,
                 com_prior_std: float = 0.05, mass_prior: float = 0.1, mass_prior_std: float = 1.0) -> None:
        if not horizon > 0:
            raise ValueError(f"horizon must be positive (s), got {horizon!r}")
        self.horizon = float(horizon)
        self.com_prior = np.zeros(3) if com_prior is None else np.asarray(com_prior, float)
        self.com_prior_std = float(com_prior_std)
        self.mass_prior, self.mass_prior_std = float(mass_prior), float(mass_prior_std)
        self.reset()

    def reset(self) -> None:
        self.info = np.zeros((4, 4))
        self.vec = np.zeros(4)
        self.weight = 0.0  # discounted sample count

    def add(self, A: np.ndarray, tau_ext: np.ndarray, sigma: np.ndarray | float, dt: float) -> None:
        lam = float(np.exp(-dt / self.horizon))
        w = 1.0 / np.broadcast_to(np.asarray(sigma, float), np.shape(tau_ext))
        Aw = np.asarray(A, float) * w[:, None]
        self.info = lam * self.info + Aw.T @ Aw
        self.vec = lam * self.vec + Aw.T @ (np.asarray(tau_ext, float) * w)
        self.weight = lam * self.weight + 1.0

    def estimate(self) -> PayloadEstimate:
        """The current estimate (the prior alone before any sample)."""
        m0 = self.mass_prior
        # Priors: m ~ m0 ± σ_m, and m c ~ m0 c0 ± m0 σ_c per axis.
        p_diag = np.r_[1.0 / self.mass_prior_std**2, np.full(3, 1.0 / (max(m0, 1e-6) * self.com_prior_std) ** 2)]
        p_mean = np.r_[m0, m0 * self.com_prior]
        H = self.info + np.diag(p_diag)
        cov = np.linalg.inv(H)
        theta = cov @ (self.vec + p_diag * p_mean)
        m = float(theta[0])
        com = theta[1:] / m if abs(m) > 1e-9 else np.zeros(3)
        ev = np.linalg.eigvalsh(self.info)
        rank = int(np.sum(ev > 1e-12 * max(ev[-1], 1e-300))) if ev[-1] > 0 else 0
        return PayloadEstimate(mass=m, com=com, mass_std=float(np.sqrt(max(cov[0, 0], 0.0))),
                               rank=rank, n_samples=int(round(self.weight)))


class PourMassFilter:
    """A Kalman filter on the held mass that lets it change only while the cup can pour.

    The mass ``m`` is a random walk whose process noise is zero while the cup's mouth is above
    the pour onset (nothing can leave an upright cup: the mass is constant, and the filter
    averages every reading since the lift, its noise falling as 1/√T) and ``rate`` kg²/s while
    the tilt is at or past ``onset`` rad, and for ``hold`` s after it falls back below (the
    readings lag the load, so the last of the pour still arrives then). Each reading is a
    per-step fit ``mass`` ± ``std`` kg (:attr:`PayloadEstimate.mass_std`), its std scaled by
    ``noise_scale``.

    ``lag`` (1/s, optional): the readings see the mass through a first-order lag of that
    bandwidth (the momentum observer's gain ``K``: the residual is the external torque
    low-passed), so the filter's state is ``(m, m_F)`` with ``ṁ_F = K (m − m_F)`` and the
    reading measures ``m_F``; the estimate ``m`` then leads the readings while the mass falls.
    Without it the reading measures ``m`` itself.

    Args:
        onset: tilt of the cup's axis from vertical, rad, from which liquid may leave.
        rate: the mass's random-walk intensity while pouring, kg²/s.
        hold: s the pour's process noise outlasts the tilt.
        lag: the readings' first-order bandwidth, 1/s, or None.
        noise_scale: factor on each reading's std.
        start_std: kg, the std of the first reading after :meth:`step` with ``start``.
    """

    def __init__(self, *, onset: float, rate: float, hold: float = 1.0, lag: float | None = None,
                 noise_scale: float = 1.0, start_std: float = 0.05) -> None:
        if not (onset >= 0 and rate >= 0 and hold >= 0 and noise_scale > 0 and start_std > 0
                and (lag is None or lag > 0)):
            raise ValueError(f"PourMassFilter: onset, rate, hold >= 0, lag None or > 0, noise_scale and "
                             f"start_std > 0; got {onset!r}, {rate!r}, {hold!r}, {lag!r}, {noise_scale!r}, "
                             f"{start_std!r}")
        self.onset, self.rate, self.hold = float(onset), float(rate), float(hold)
        self.lag = None if lag is None else float(lag)
        self.noise_scale, self.start_std = float(noise_scale), float(start_std)
        self.x: np.ndarray | None = None  # (m, m_F), kg
        self.P = np.full((2, 2), np.inf)
        self._since_tilt = np.inf  # s since the tilt was last past the onset

    @property
    def mass(self) -> float | None:
        """The current estimate of the mass, kg (None before the first reading)."""
        return None if self.x is None else float(self.x[0])

    def step(self, *, mass: float, std: float, tilt: float, dt: float, start: bool = False) -> float:
        """Fold in one reading (kg, its std kg) at cup ``tilt`` rad after ``dt`` s; the estimate, kg.

        ``start``: the first reading of a new hold (the filter forgets the last one; the reading
        counts with ``start_std``).
        """
        self._since_tilt = 0.0 if tilt >= self.onset else self._since_tilt + dt
        if start or self.x is None:
            self.x = np.array([float(mass), float(mass)])
            self.P = np.full((2, 2), self.start_std ** 2)  # m = m_F at the start
            return float(self.x[0])
        x, P = self.x, self.P
        if self.lag is None:  # the reading measures m: m_F is m
            a = 1.0
        else:
            a = 1.0 - np.exp(-self.lag * dt)
        F = np.array([[1.0, 0.0], [a, 1.0 - a]])
        x = F @ x
        P = F @ P @ F.T
        if self._since_tilt <= self.hold:
            q = self.rate * dt
            P = P + q * np.array([[1.0, a / 2], [a / 2, a * a / 3]])  # the walk within the step, lagged
        r = (self.noise_scale * max(float(std), 1e-9)) ** 2
        k = P[:, 1] / (P[1, 1] + r)
        x = x + k * (float(mass) - x[1])
        P = P - np.outer(k, P[1, :])
        self.x, self.P = x, 0.5 * (P + P.T)
        return float(x[0])
