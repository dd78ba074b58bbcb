"""Compare an :class:`~dynamics.eom.derive.EOM` with MuJoCo over random states.

MuJoCo is the independent truth: its mass matrix (``mj_fullM``, armature included) and its
``qfrc_bias`` (Coriolis, centrifugal and gravity forces). Joints outside the chain are held at
the configuration the EOM froze them at, with zero velocity, and only the chain's rows and
columns are compared: the arm block of MuJoCo's matrix and the arm rows of ``qfrc_bias`` are then
exactly those of the rigid (welded) chain.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import mujoco
import numpy as np

from dynamics.eom.chain import load_mjmodel

__all__ = ["random_states", "mujoco_reference", "compare", "CheckResult"]


def random_states(eom, count: int, vmax: float = 3.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(q, qd)`` of shape ``(count, n)``: angles uniform over each joint's range (±π if
    unlimited), velocities uniform in ``±vmax`` rad/s."""
    rng = np.random.default_rng(seed)
    lo = np.array([lk.range[0] if lk.range else -np.pi for lk in eom.chain.links])
    hi = np.array([lk.range[1] if lk.range else np.pi for lk in eom.chain.links])
    q = rng.uniform(lo, hi, size=(count, eom.n))
    qd = rng.uniform(-vmax, vmax, size=(count, eom.n))
    return q, qd


def mujoco_reference(model: "mujoco.MjModel | str | os.PathLike", eom, q: np.ndarray, qd: np.ndarray):
    """MuJoCo's chain block of the mass matrix ``(N, n, n)`` and chain rows of ``qfrc_bias``
    ``(N, n)`` at the states ``q``, ``qd`` (frozen joints at the EOM's values)."""
    m, _ = load_mjmodel(model)
    d = mujoco.MjData(m)
    qpos = m.qpos0.copy()
    for name, value in eom.chain.fixed.items():
        qpos[m.jnt_qposadr[m.joint(name).id]] = value
    qadr = [int(m.jnt_qposadr[m.joint(j).id]) for j in eom.joint_names]
    vadr = [int(m.jnt_dofadr[m.joint(j).id]) for j in eom.joint_names]
    M = np.zeros((m.nv, m.nv))
    Ds = np.empty((len(q), eom.n, eom.n))
    bs = np.empty((len(q), eom.n))
    for i in range(len(q)):
        d.qpos[:] = qpos
        d.qpos[qadr] = q[i]
        d.qvel[:] = 0.0
        d.qvel[vadr] = qd[i]
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        Ds[i] = M[np.ix_(vadr, vadr)]
        bs[i] = d.qfrc_bias[vadr]
    return Ds, bs


@dataclass(frozen=True)
class CheckResult:
    """Largest absolute errors (max over states and entries) of an EOM against MuJoCo, and the
    checks that need no simulator. Units: kg·m² for D, N·m for torques.

    Attributes:
        states: number of random states compared.
        d_vs_mujoco: ``D`` vs ``mj_fullM``.
        bias_vs_mujoco: ``C q̇ + G`` (the Christoffel-matrix kernel) vs ``qfrc_bias``.
        bias_kernel_vs_mujoco: ``bias()`` (the momentum-form kernel) vs ``qfrc_bias``.
        symmetry: ``|D - Dᵀ|``.
        min_eig_d: smallest eigenvalue of ``D`` over the states (positive: definite).
        skew: ``|N + Nᵀ|`` with ``N = Ḋ - 2C`` (must be skew).
        inverse_roundtrip: ``|inverse(forward(τ)) - τ|``.
    """

    states: int
    d_vs_mujoco: float
    bias_vs_mujoco: float
    bias_kernel_vs_mujoco: float
    symmetry: float
    min_eig_d: float
    skew: float
    inverse_roundtrip: float

    def passes(self, tol: float = 1e-9) -> bool:
        """Both MuJoCo errors (D and C q̇ + G) within ``tol``."""
        return self.d_vs_mujoco <= tol and self.bias_vs_mujoco <= tol


def compare(model, eom, count: int = 1000, vmax: float = 3.0, seed: int = 0) -> CheckResult:
    """The errors of ``D`` and ``C q̇ + G`` against MuJoCo over ``count`` random states, plus the
    checks that need no simulator (symmetry, Ḋ − 2C skew, forward/inverse round trip)."""
    q, qd = random_states(eom, count, vmax, seed)
    Dm, bm = mujoco_reference(model, eom, q, qd)
    D, C, G = eom.dcg(q, qd)
    bias = np.einsum("nij,nj->ni", C, qd) + G
    # Ḋ by central differences along q̇ (h small: D is smooth), N = Ḋ − 2C must be skew.
    h = 1e-6
    Ddot = (eom.D(q + h * qd) - eom.D(q - h * qd)) / (2 * h)
    N = Ddot - 2 * C
    return CheckResult(
        states=int(count),
        d_vs_mujoco=float(np.max(np.abs(D - Dm))),
        bias_vs_mujoco=float(np.max(np.abs(bias - bm))),
        bias_kernel_vs_mujoco=float(np.max(np.abs(eom.bias(q, qd) - bm))),
        symmetry=float(np.max(np.abs(D - np.swapaxes(D, 1, 2)))),
        min_eig_d=float(np.min(np.linalg.eigvalsh(D))),
        skew=float(np.max(np.abs(N + np.swapaxes(N, 1, 2)))),
        inverse_roundtrip=float(
            np.max(np.abs(eom.inverse_dynamics(q, qd, eom.forward_dynamics(q, qd, bm)) - bm))
        ),
    )
