"""Joint friction models, vectorised over samples and joints.

Every model gives the friction torque ``τ_f`` (N·m) that *opposes* the motion, so the
equation of motion reads ``D(q) q̈ + C(q, q̇) q̇ + G(q) = τ − τ_f(q̇)``; in MuJoCo terms
``τ_f = −(qfrc_passive + qfrc_constraint)`` for a joint with ``damping`` and
``frictionloss``.

Parameters are an array ``p`` of shape ``(n, k)`` (or a batch ``(B, n, k)``): one row
of k numbers per joint, in the order of :attr:`FrictionModel.param_names`. Velocities
``qd`` have shape ``(..., n)``; the result has the broadcast shape ``(..., n)``.

Models:

``asymmetric`` (the lab's direction-dependent linear model), ``p = [a⁺, b⁺, a⁻, b⁻]``::

    τ_f = a⁺ q̇ + b⁺   for q̇ > 0,        τ_f = a⁻ q̇ − b⁻   for q̇ < 0

  (a± N·m·s/rad viscous slopes, b± ≥ 0 N·m Coulomb levels for each direction). For
  simulation the switch is a tanh blend of width ``v_eps``.

``coulomb-viscous`` (symmetric), ``p = [b, F]``::

    τ_f = b q̇ + F tanh(q̇ / v_eps)

``stribeck`` (nonlinear), ``p = [b, F_c, F_s, v_s]``::

    τ_f = b q̇ + (F_c + (F_s − F_c) exp(−(q̇ / v_s)²)) tanh(q̇ / v_eps)

  (F_s static/breakaway level, v_s Stribeck velocity rad/s).

``v_eps`` (rad/s) is the smooth-sign width, one number or one per joint (n,); 0 means
the exact sign. For simulation the width should be as sharp as the integrator can
resolve: :func:`stable_width` gives ``v_eps,i = F_i dt / min D_ii`` (the tanh slope
``F/v_eps`` then equals the joint inertia over the step), which is also close to the
stiffness of MuJoCo's soft dry-friction constraint. Identification does not depend on it
(the least-squares fit uses the exact sign outside the excluded band).

Ground truth: MJCF ``damping`` ↔ the viscous slope (b, a±), ``frictionloss`` ↔ the
Coulomb level (F, F_c, b±).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = [
    "FrictionModel",
    "AsymmetricLinear",
    "CoulombViscous",
    "Stribeck",
    "MODELS",
    "get_model",
    "stable_width",
]

DEFAULT_V_EPS = 0.01  # rad/s, smooth-sign width used in simulation


def _sgn(qd: np.ndarray, v_eps) -> np.ndarray:
    v = np.asarray(v_eps, dtype=float)
    if v.ndim == 0:
        return np.sign(qd) if v <= 0 else np.tanh(qd / v)
    # Per-joint widths: one multiply and one tanh (this is the inner loop of the fits);
    # a zero width becomes 1e-12 rad/s, i.e. the sign for any resolvable velocity.
    return np.tanh(qd * (1.0 / np.maximum(v, 1e-12)))


def stable_width(coulomb: np.ndarray, d_min: np.ndarray, dt: float,
                 floor: float = 1e-4) -> np.ndarray:
    """Per-joint smooth-sign width (…, n), rad/s: ``max(floor, F dt / D_min)``.

    ``coulomb`` (…, n) N·m, ``d_min`` (n,) the smallest mass-matrix diagonal of each joint
    over the motion (kg·m²), ``dt`` s. Sharper than this, explicit RK4 at ``dt`` cannot
    resolve the friction switch and chatters.
    """
    return np.maximum(floor, np.abs(coulomb) * dt / np.asarray(d_min, float))


@dataclass(frozen=True, eq=False)
class FrictionModel:
    """Base class: a per-joint friction law with a documented parameter row."""

    v_eps: float | np.ndarray = DEFAULT_V_EPS
    name: ClassVar[str] = ""
    param_names: ClassVar[tuple[str, ...]] = ()
    param_units: ClassVar[tuple[str, ...]] = ()
    #: True if τ_f is linear in p for fixed q̇ (then :meth:`regressor` exists).
    linear: ClassVar[bool] = False

    @property
    def k(self) -> int:
        return len(self.param_names)

    def check_params(self, p: np.ndarray, n: int | None = None) -> np.ndarray:
        p = np.asarray(p, dtype=float)
        if p.ndim < 2 or p.shape[-1] != self.k or (n is not None and p.shape[-2] != n):
            want = f"(n, {self.k})" if n is None else f"({n}, {self.k})"
            raise ValueError(
                f"{self.name} friction parameters must have shape {want} "
                f"({', '.join(self.param_names)} per joint), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError(f"{self.name} friction parameters contain NaN/inf")
        return p

    def torque(self, qd: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Friction torque (…, n), N·m, opposing ``qd`` (…, n) rad/s, params (…, n, k)."""
        raise NotImplementedError

    def regressor(self, qd: np.ndarray, v_eps: float | None = None) -> np.ndarray:
        """(N, n, k) such that τ_f[:, i] = Φ[:, i, :] @ p[i] (linear models only)."""
        raise NotImplementedError(f"{self.name} is not linear in its parameters")

    def from_truth(self, damping: np.ndarray, frictionloss: np.ndarray) -> np.ndarray:
        """(n, k) parameters equivalent to an MJCF's damping / frictionloss."""
        raise NotImplementedError

    def viscous(self, p: np.ndarray) -> dict[str, np.ndarray]:
        """Named viscous slopes (n,) in the parameters, comparable to MJCF damping."""
        raise NotImplementedError

    def coulomb(self, p: np.ndarray) -> dict[str, np.ndarray]:
        """Named Coulomb levels (n,), comparable to MJCF frictionloss."""
        raise NotImplementedError

    def coulomb_level(self, p: np.ndarray) -> np.ndarray:
        """The largest Coulomb level per joint (…, n), N·m (sets the smooth-sign width)."""
        return np.max(np.stack(list(self.coulomb(np.asarray(p, float)).values()), -1), -1)

    def with_width(self, v_eps) -> "FrictionModel":
        """The same law with another smooth-sign width (scalar or per joint)."""
        return type(self)(v_eps=v_eps)

    def initial_guess(self, n: int) -> np.ndarray:
        """A neutral start for the simulation-error optimisers, (n, k)."""
        raise NotImplementedError

    def bounds(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Default search box (lower, upper), each (n, k), for the optimisers."""
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class AsymmetricLinear(FrictionModel):
    name: ClassVar[str] = "asymmetric"
    param_names: ClassVar[tuple[str, ...]] = ("a_pos", "b_pos", "a_neg", "b_neg")
    param_units: ClassVar[tuple[str, ...]] = ("N·m·s/rad", "N·m", "N·m·s/rad", "N·m")
    linear: ClassVar[bool] = True

    def torque(self, qd, p):
        qd = np.asarray(qd, dtype=float)
        p = np.asarray(p, dtype=float)
        # Weight of the positive branch: a tanh blend, a hard switch for v_eps = 0.
        w = 0.5 * (1 + _sgn(qd, self.v_eps))
        pos = p[..., 0] * qd + p[..., 1]
        neg = p[..., 2] * qd - p[..., 3]
        return w * pos + (1 - w) * neg

    def regressor(self, qd, v_eps=None):
        qd = np.asarray(qd, dtype=float)
        w = 0.5 * (1 + _sgn(qd, self.v_eps if v_eps is None else v_eps))
        return np.stack([w * qd, w, (1 - w) * qd, -(1 - w)], axis=-1)

    def from_truth(self, damping, frictionloss):
        return np.stack([damping, frictionloss, damping, frictionloss], -1).astype(float)

    def viscous(self, p):
        return {"a_pos": p[..., 0], "a_neg": p[..., 2]}

    def coulomb(self, p):
        return {"b_pos": p[..., 1], "b_neg": p[..., 3]}

    def initial_guess(self, n):
        return np.tile([1.0, 0.2, 1.0, 0.2], (n, 1))

    def bounds(self, n):
        return np.zeros((n, 4)), np.tile([20.0, 5.0, 20.0, 5.0], (n, 1))


@dataclass(frozen=True, eq=False)
class CoulombViscous(FrictionModel):
    name: ClassVar[str] = "coulomb-viscous"
    param_names: ClassVar[tuple[str, ...]] = ("b", "F")
    param_units: ClassVar[tuple[str, ...]] = ("N·m·s/rad", "N·m")
    linear: ClassVar[bool] = True

    def torque(self, qd, p):
        qd = np.asarray(qd, dtype=float)
        p = np.asarray(p, dtype=float)
        return p[..., 0] * qd + p[..., 1] * _sgn(qd, self.v_eps)

    def regressor(self, qd, v_eps=None):
        qd = np.asarray(qd, dtype=float)
        return np.stack([qd, _sgn(qd, self.v_eps if v_eps is None else v_eps)], axis=-1)

    def from_truth(self, damping, frictionloss):
        return np.stack([damping, frictionloss], -1).astype(float)

    def viscous(self, p):
        return {"b": p[..., 0]}

    def coulomb(self, p):
        return {"F": p[..., 1]}

    def initial_guess(self, n):
        return np.tile([1.0, 0.2], (n, 1))

    def bounds(self, n):
        return np.zeros((n, 2)), np.tile([20.0, 5.0], (n, 1))


@dataclass(frozen=True, eq=False)
class Stribeck(FrictionModel):
    name: ClassVar[str] = "stribeck"
    param_names: ClassVar[tuple[str, ...]] = ("b", "F_c", "F_s", "v_s")
    param_units: ClassVar[tuple[str, ...]] = ("N·m·s/rad", "N·m", "N·m", "rad/s")
    linear: ClassVar[bool] = False

    def torque(self, qd, p):
        qd = np.asarray(qd, dtype=float)
        p = np.asarray(p, dtype=float)
        vs = np.maximum(p[..., 3], 1e-6)
        level = p[..., 1] + (p[..., 2] - p[..., 1]) * np.exp(-((qd / vs) ** 2))
        return p[..., 0] * qd + level * _sgn(qd, self.v_eps)

    def regressor_fixed_vs(self, qd, vs, v_eps=None):
        """(N, n, 3) regressor in (b, F_c, F_s) for a fixed Stribeck velocity ``vs`` (n,)."""
        qd = np.asarray(qd, dtype=float)
        s = _sgn(qd, self.v_eps if v_eps is None else v_eps)
        e = np.exp(-((qd / np.maximum(vs, 1e-6)) ** 2))
        return np.stack([qd, (1 - e) * s, e * s], axis=-1)

    def from_truth(self, damping, frictionloss):
        # MuJoCo has no Stribeck effect: F_s = F_c; v_s is then irrelevant (0.1 rad/s).
        return np.stack([damping, frictionloss, frictionloss,
                         np.full_like(np.asarray(damping, float), 0.1)], -1).astype(float)

    def viscous(self, p):
        return {"b": p[..., 0]}

    def coulomb(self, p):
        return {"F_c": p[..., 1]}

    def coulomb_level(self, p):
        p = np.asarray(p, float)
        return np.maximum(p[..., 1], p[..., 2])

    def initial_guess(self, n):
        return np.tile([1.0, 0.2, 0.3, 0.1], (n, 1))

    def bounds(self, n):
        return np.tile([0.0, 0.0, 0.0, 0.01], (n, 1)), np.tile([20.0, 5.0, 5.0, 1.0], (n, 1))


MODELS: dict[str, type[FrictionModel]] = {
    "asymmetric": AsymmetricLinear,
    "coulomb-viscous": CoulombViscous,
    "stribeck": Stribeck,
}


def get_model(name: str, v_eps: float = DEFAULT_V_EPS) -> FrictionModel:
    """Friction model by name (``asymmetric``, ``coulomb-viscous``, ``stribeck``)."""
    try:
        cls = MODELS[name]
    except KeyError:
        raise ValueError(
            f"unknown friction model {name!r}; choose one of {', '.join(MODELS)}") from None
    v = np.asarray(v_eps, dtype=float)
    if not (np.all(v >= 0) and np.all(np.isfinite(v))):
        raise ValueError(f"v_eps must be finite, non-negative velocities (rad/s), got {v_eps}")
    return cls(v_eps=float(v) if v.ndim == 0 else v)
