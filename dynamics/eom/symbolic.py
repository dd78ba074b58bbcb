"""Symbolic Lagrangian equations of motion of a serial hinge chain, with SymPy.

The Lagrangian route, term by term:

* kinetic energy ``K = ½ q̇ᵀ D(q) q̇`` with ``D = Σ_k m_k Jv_kᵀ Jv_k + Jw_kᵀ R_k I_k R_kᵀ Jw_k``
  from the link Jacobians (``Jv[:, j] = z_j × (c_k − p_j)``, ``Jw[:, j] = z_j``), plus each joint's
  armature on the diagonal;
* potential energy ``P = −Σ_k m_k g·c_k`` and ``G = ∂P/∂q``;
* Coriolis/centrifugal matrix from the Christoffel symbols
  ``c_ijk = ½ (∂d_kj/∂q_i + ∂d_ki/∂q_j − ∂d_ij/∂q_k)``, ``C_kj = Σ_i c_ijk q̇_i``, using
  ``∂D/∂q`` computed once into a 3-D array.

How it stays fast (each idea can be switched off in the benchmark's variant of this derivation,
:mod:`bench.naive_derive`, whose ``DeriveOptions`` ``bench/bench_eom.py`` times one by one):

* ``sincos_symbols``: each ``sin(q_k − q0_k)``/``cos(q_k − q0_k)`` is a plain symbol ``s_k``/``c_k``
  (with ``∂s_k/∂q_k = c_k``, ``∂c_k/∂q_k = −s_k``) instead of a SymPy function;
* ``tape``: every intermediate quantity (a rotation-matrix entry, a Jacobian entry, a product of
  them, ...) becomes a new symbol defined once on a *tape* (a straight-line program), hash-consed so
  that an identical expression is never stored twice (common-subexpression elimination while
  deriving). Derivatives are taken symbolically on the tape by the chain rule (forward mode): the
  derivative of a tape symbol is itself a tape symbol, memoised. No expression is ever expanded, so
  nothing grows exponentially and no simplification pass is needed (none can hang);
* ``reuse_dD``: ``∂D/∂q_i`` is computed once per (entry, i) and reused by every Christoffel symbol
  that needs it;
* the derivation works in the frame of the first link, where ``D`` does not depend on ``q_0``
  symbolically, and ``∂d_jk/∂q_i`` is set to its exact value 0 for ``i <= min(j, k)`` (a rigid
  rotation of everything ``d_jk`` involves; see the comment in the code) instead of being
  computed as a long expression that evaluates to zero.

This module holds only that fast path, as stages (:func:`kinematics`, :func:`mass_matrix`,
:func:`gravity`, :func:`mass_matrix_derivatives`, :func:`coriolis`) that :func:`derive_symbolic`
runs in order; the only switch is ``christoffel`` (code generation needs no ∂D/∂q). The slower
variants (explicit trees, sin/cos as functions, the naive expand-then-simplify pipeline) are
benchmark-only and live in :mod:`bench.naive_derive`, which reuses these stages.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np
import sympy as sp

from dynamics.eom.chain import Chain

__all__ = ["Kinematics", "SymbolicEOM", "Tape", "coriolis", "derive_symbolic", "gravity", "kinematics",
           "mass_matrix", "mass_matrix_derivatives", "seed_joint_derivatives", "stage_timer"]

S = sp.S


def num(x: float) -> sp.Expr:
    """A model constant as a SymPy number; exact 0 and ±1 so that they fold away."""
    x = float(x)
    if x == 0.0:
        return S.Zero
    if x == 1.0:
        return S.One
    if x == -1.0:
        return S.NegativeOne
    return sp.Float(x)


class Tape:
    """A straight-line program of SymPy definitions with forward-mode symbolic derivatives.

    ``put(expr)`` returns a symbol standing for ``expr`` (or ``expr`` itself when it is a number or
    a symbol, or when the tape is disabled). ``d(expr, k)`` is the total derivative of ``expr``
    with respect to joint angle ``q_k``, following tape symbols through their definitions.
    """

    def __init__(self, n: int):
        self.n = n
        self.q = sp.symbols(f"q0:{n}", real=True)
        self.qd = sp.symbols(f"qd0:{n}", real=True)
        self.defs: list[tuple[sp.Symbol, sp.Expr]] = []
        self.value: dict[sp.Symbol, sp.Expr] = {}
        self._memo: dict[sp.Expr, sp.Symbol] = {}
        self._deps: dict[sp.Symbol, frozenset[int]] = {}
        self._dmemo: dict[tuple[sp.Expr, int], sp.Expr] = {}
        # s_k, c_k stand for sin/cos(q_k − q0_k): plain symbols, with their derivatives in _leaf_d.
        self.s = sp.symbols(f"s0:{n}", real=True)
        self.c = sp.symbols(f"c0:{n}", real=True)
        for k in range(n):
            self._deps[self.s[k]] = frozenset([k])
            self._deps[self.c[k]] = frozenset([k])

    def deps(self, expr: sp.Expr) -> frozenset[int]:
        out: frozenset[int] = frozenset()
        for sym in expr.free_symbols:
            dep = self._deps.get(sym)
            if dep:
                out = out | dep
        return out

    def put(self, expr: sp.Expr) -> sp.Expr:
        if expr.is_Number or expr.is_Symbol:
            return expr
        hit = self._memo.get(expr)
        if hit is not None:
            return hit
        sym = sp.Symbol(f"t{len(self.defs)}", real=True)
        self.defs.append((sym, expr))
        self.value[sym] = expr
        self._memo[expr] = sym
        self._deps[sym] = self.deps(expr)
        return sym

    def _leaf_d(self, sym: sp.Symbol, k: int) -> sp.Expr | None:
        """Derivative of a leaf symbol w.r.t. q_k, or None if ``sym`` is not a leaf."""
        # Compare with ==, never `is`: SymPy's LRU cache may hand back an equal but distinct
        # Symbol object built in an earlier derivation (this once silently dropped terms).
        if sym == self.s[k]:
            return self.c[k]
        if sym == self.c[k]:
            return -self.s[k]
        return None

    def seed_derivative(self, expr: sp.Expr, k: int, value: sp.Expr) -> None:
        """Record ``value`` (put on the tape) as ``∂expr/∂q_k``, so :meth:`d` returns it instead of
        differentiating ``expr`` (used for derivatives known in closed form)."""
        self._dmemo[(expr, k)] = self.put(value)

    def d(self, expr: sp.Expr, k: int, memo: bool = True) -> sp.Expr:
        """Total derivative ``∂expr/∂q_k`` (a tape symbol, an expression or 0)."""
        if expr.is_Number or k not in self.deps(expr):
            return S.Zero
        key = (expr, k)
        if memo and key in self._dmemo:
            return self._dmemo[key]
        if expr in self.value:  # a tape symbol: differentiate its definition, store the result
            out = self.put(self._td(self.value[expr], k, memo))
        else:
            out = self._td(expr, k, memo)
        if memo:
            self._dmemo[key] = out
        return out

    def _td(self, e: sp.Expr, k: int, memo: bool) -> sp.Expr:
        """Total derivative by one structural pass (sum, product and power rules): much
        cheaper than ``sympy.diff`` per free symbol on these small tape expressions."""
        if e.is_Number:
            return S.Zero
        if e.is_Symbol:
            if e in self.value:
                return self.d(e, k, memo)
            leaf = self._leaf_d(e, k)
            return S.Zero if leaf is None else leaf
        if e.is_Add:
            return sp.Add(*[self._td(a, k, memo) for a in e.args])
        if e.is_Mul:
            args = e.args
            terms = []
            for i, a in enumerate(args):
                da = self._td(a, k, memo)
                if da is not S.Zero:
                    terms.append(sp.Mul(*args[:i], da, *args[i + 1 :]))
            return sp.Add(*terms)
        if e.is_Pow and e.exp.is_Number:
            db = self._td(e.base, k, memo)
            return S.Zero if db is S.Zero else e.exp * e.base ** (e.exp - 1) * db
        # anything else: SymPy's chain rule through the tape symbols it contains
        terms = []
        for sym in e.free_symbols:
            if sym in self.value:
                dsym = self.d(sym, k, memo)
                if dsym is not S.Zero:
                    terms.append(sp.diff(e, sym) * dsym)
        return sp.Add(*terms)

    def substitute(self, expr: sp.Expr) -> sp.Expr:
        """``expr`` with every tape symbol replaced by its definition (can be huge)."""
        for sym, value in reversed(self.defs):
            if sym in expr.free_symbols:
                expr = expr.subs(sym, value)
        return expr


@dataclass
class SymbolicEOM:
    """The derived EOM: entries are SymPy expressions over tape symbols, ``s``, ``c`` and ``qd``.

    ``D`` and ``C`` are ``n×n`` nested lists, ``G`` a list of ``n``; ``dD[i][j][k] = ∂d_jk/∂q_i``.
    ``tape.defs`` holds the intermediate definitions in evaluation order.
    """

    n: int
    joint_names: tuple[str, ...]
    q0: list[float]  # angle offsets: s_k = sin(q_k - q0[k])
    tape: Tape
    D: list[list[sp.Expr]]
    C: list[list[sp.Expr]]
    G: list[sp.Expr]
    dD: list[list[list[sp.Expr]]]
    #: ``C(q, q̇) q̇`` (n): the Coriolis/centrifugal torques, from the same Christoffel sum
    Cqd: list[sp.Expr] = field(default_factory=list)
    #: ``C q̇ + G`` (n) from the Euler–Lagrange equations in momentum form (see
    #: ``_euler_lagrange_bias``); empty only in the benchmark's variants without it
    bias: list[sp.Expr] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)

    def matrices(self) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
        """``D``, ``C``, ``G`` as SymPy matrices (entries still use the tape symbols)."""
        return sp.Matrix(self.D), sp.Matrix(self.C), sp.Matrix(self.G)

    def christoffel(self) -> list[list[list[sp.Expr]]]:
        """``c[i][j][k] = ½ (∂d_kj/∂q_i + ∂d_ki/∂q_j − ∂d_ij/∂q_k)`` from the ``dD`` array."""
        n, dD = self.n, self.dD
        half = sp.Rational(1, 2)
        return [[[half * (dD[i][k][j] + dD[j][k][i] - dD[k][i][j]) for k in range(n)]
                 for j in range(n)] for i in range(n)]

    def evaluate(self, exprs, q, qd=None) -> np.ndarray:
        """Plain-float evaluation of expressions (nested lists) over the tape at one state, by
        substituting number after number: slow, independent of the generated code (for checks)."""
        tp = self.tape
        vals: dict = {}
        for k in range(self.n):
            a = float(q[k]) - self.q0[k]
            vals[tp.q[k]] = sp.Float(float(q[k]))
            # (a tape whose s_k, c_k are the expressions sin/cos(q_k − q0_k) gets them replaced
            # by the same values, so this works for bench.naive_derive's variants too)
            vals[tp.s[k]], vals[tp.c[k]] = sp.Float(np.sin(a)), sp.Float(np.cos(a))
            vals[tp.qd[k]] = sp.Float(0.0 if qd is None else float(qd[k]))
        for sym, e in tp.defs:
            vals[sym] = sp.Float(float(e.xreplace(vals).evalf()))

        def ev(x):
            if isinstance(x, (list, tuple)):
                return [ev(y) for y in x]
            return float(sp.sympify(x).xreplace(vals).evalf())

        return np.array(ev(exprs), dtype=np.float64)


# ----------------------------------------------------------------------------- small linear algebra
def _add(*terms: sp.Expr) -> sp.Expr:
    return sp.Add(*[t for t in terms if t is not S.Zero])


def _matvec(tp: Tape, A: list[list[sp.Expr]], x: list[sp.Expr]) -> list[sp.Expr]:
    return [tp.put(_add(*[A[i][j] * x[j] for j in range(3)])) for i in range(3)]


def _matTvec(tp: Tape, A: list[list[sp.Expr]], x: list[sp.Expr]) -> list[sp.Expr]:
    return [tp.put(_add(*[A[j][i] * x[j] for j in range(3)])) for i in range(3)]


def _matmul(tp: Tape, A: list[list[sp.Expr]], B: list[list[sp.Expr]]) -> list[list[sp.Expr]]:
    return [[tp.put(_add(*[A[i][k] * B[k][j] for k in range(3)])) for j in range(3)] for i in range(3)]


def _vadd(tp: Tape, a: list[sp.Expr], b: list[sp.Expr], sign: int = 1) -> list[sp.Expr]:
    return [tp.put(a[i] + sign * b[i]) for i in range(3)]


def _cross(tp: Tape, a: list[sp.Expr], b: list[sp.Expr]) -> list[sp.Expr]:
    return [
        tp.put(_add(a[1] * b[2], -a[2] * b[1])),
        tp.put(_add(a[2] * b[0], -a[0] * b[2])),
        tp.put(_add(a[0] * b[1], -a[1] * b[0])),
    ]


def _dot(a: list[sp.Expr], b: list[sp.Expr]) -> sp.Expr:
    return _add(*[a[i] * b[i] for i in range(len(a))])


def _rot(axis: np.ndarray, s: sp.Expr, c: sp.Expr) -> list[list[sp.Expr]]:
    """Rotation by angle θ (s = sin θ, c = cos θ) about a unit ``axis`` (Rodrigues' formula)."""
    a = [num(v) for v in axis]
    omc = 1 - c
    K = [[S.Zero, -a[2], a[1]], [a[2], S.Zero, -a[0]], [-a[1], a[0], S.Zero]]
    R = [[S.Zero] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(3):
            aa = a[i] * a[j]
            if i == j:
                # c + (1 - c) a_i² ; exactly 1 when the axis is this coordinate axis
                R[i][j] = S.One if aa == 1 else (c if aa == 0 else c + omc * aa)
            else:
                R[i][j] = _add(s * K[i][j], omc * aa if aa != 0 else S.Zero)
    return R


def _const_mat(M: np.ndarray) -> list[list[sp.Expr]]:
    return [[num(M[i, j]) for j in range(M.shape[1])] for i in range(M.shape[0])]


def _const_vec(v: np.ndarray) -> list[sp.Expr]:
    return [num(x) for x in v]


def seed_joint_derivatives(tp: Tape, kin: "Kinematics") -> None:
    """Store the exact derivatives of the kinematic quantities w.r.t. q_i (i ≥ 1) on the tape.

    Turning joint i rotates everything beyond it about the axis z_i through the anchor P_i, so
    for every link k ≥ i: ∂R_k/∂q_i = [z_i]× R_k, ∂x/∂q_i = z_i × (x − P_i) for a point x of
    link k (o_k, com_k, and P_k, z_k of the joints k > i that sit on link k−1 ≥ i), and
    ∂z_k/∂q_i = z_i × z_k. These are the same derivatives the chain rule through the rotation-matrix
    products gives (3 cross products instead of a 3×3 matrix product per link), so ∂D/∂q, and
    with it every Christoffel symbol, is unchanged but cheaper to evaluate. Joint 0 needs
    nothing: everything here is in link 0's frame, which q_0 does not move.
    """
    R, o, z, P, com = kin.R, kin.o, kin.z, kin.P, kin.com
    n = len(R)

    def seed(expr, i, value):
        if expr in tp.value and i in tp.deps(expr):
            tp.seed_derivative(expr, i, value)

    for i in range(1, n):
        zi, Pi = z[i], P[i]
        for k in range(i, n):
            cols = [_cross(tp, zi, [R[k][r][c] for r in range(3)]) for c in range(3)]
            for r in range(3):
                for c in range(3):
                    seed(R[k][r][c], i, cols[c][r])
            for x in (o[k], com[k]) + ((P[k],) if k > i else ()):
                dx = _cross(tp, zi, _vadd(tp, x, Pi, -1))
                for r in range(3):
                    seed(x[r], i, dx[r])
            if k > i:
                dz = _cross(tp, zi, z[k])
                for r in range(3):
                    seed(z[k][r], i, dz[r])


def _scale(tp: Tape, a: sp.Expr, x: list[sp.Expr]) -> list[sp.Expr]:
    return [tp.put(a * xi) for xi in x]


def _euler_lagrange_bias(tp: Tape, chain: Chain, R, z, P, com, G) -> list[sp.Expr]:
    """``C(q, q̇) q̇ + G(q)`` as ``d/dt ∂K/∂q̇ − ∂K/∂q + ∂P/∂q`` at q̈ = 0, in O(n) operations.

    With link COM velocities ``v_b``, angular velocities ``ω_b`` and ``h_b = Ī_b ω_b``
    (``Ī_b = R_b I_b R_bᵀ``), the generalised momentum is ``∂K/∂q̇_i = z_i·(L_i − P_i × M_i +
    H_i)`` (+ armature·q̇_i), where ``L_i, M_i, H_i`` sum ``m_b c_b × v_b``, ``m_b v_b``, ``h_b``
    over the links ``b ≥ i``. Using ``∂v_b/∂q_i = ż_i × (c_b − P_i) + z_i × (v_b − Ṗ_i)`` and
    ``∂ω_b/∂q_i = ż_i`` (q̇ fixed; ``ż_i = ω_{i−1} × z_i``), the ``ż_i`` and ``Ṗ_i × M_i`` terms
    of ``d/dt ∂K/∂q̇_i`` and ``∂K/∂q_i`` cancel, leaving

        (C q̇)_i = z_i · Σ_{b ≥ i} (m_b (c_b − P_i) × a_b + ω_b × h_b + Ī_b α_b)

    with the q̈ = 0 accelerations ``a_b`` (COM) and ``α_b`` (angular) from the usual recursions.
    The same vector as the Christoffel ``C`` times ``q̇`` (tested), without ∂D/∂q. Vectors are
    inertial quantities written in link 0's frame, whose own rotation ω_0 is included.
    """
    L = chain.links
    n = len(L)
    qd = tp.qd
    zero = [S.Zero] * 3
    w_prev, al_prev = zero, zero  # ω and α of link i−1 (the fixed base for i = 0)
    Pd_prev, Pdd_prev, P_prev = zero, zero, None
    terms = []  # per link b: (m_b a_b, m_b c_b × a_b + ω_b × h_b + Ī_b α_b)
    for i, lk in enumerate(L):
        if i == 0:
            Pd, Pdd = zero, zero  # joint 0's anchor sits on the fixed base
        else:
            r = _vadd(tp, P[i], P_prev, -1)
            Pd = _vadd(tp, Pd_prev, _cross(tp, w_prev, r))
            Pdd = _vadd(tp, _vadd(tp, Pdd_prev, _cross(tp, al_prev, r)),
                        _cross(tp, w_prev, _cross(tp, w_prev, r)))
        zdot = _cross(tp, w_prev, z[i])
        w = _vadd(tp, w_prev, _scale(tp, qd[i], z[i]))
        al = _vadd(tp, al_prev, _scale(tp, qd[i], zdot))
        d = _vadd(tp, com[i], P[i], -1)
        wd = _cross(tp, w, d)
        a = _vadd(tp, _vadd(tp, Pdd, _cross(tp, al, d)), _cross(tp, w, wd))
        Iw = _matvec(tp, _const_mat(lk.inertia), _matTvec(tp, R[i], w))
        h = _matvec(tp, R[i], Iw)
        Ia = _matvec(tp, R[i], _matvec(tp, _const_mat(lk.inertia), _matTvec(tp, R[i], al)))
        ma = _scale(tp, num(lk.mass), a)
        terms.append((ma, _vadd(tp, _vadd(tp, _cross(tp, com[i], ma), _cross(tp, w, h)), Ia)))
        w_prev, al_prev, Pd_prev, Pdd_prev, P_prev = w, al, Pd, Pdd, P[i]
    out = [S.Zero] * n
    F, N_ = zero, zero  # Σ_{b ≥ i} m_b a_b and Σ_{b ≥ i} (m_b c_b × a_b + ω_b × h_b + Ī_b α_b)
    for i in reversed(range(n)):
        F = _vadd(tp, F, terms[i][0])
        N_ = _vadd(tp, N_, terms[i][1])
        moment = _vadd(tp, N_, _cross(tp, P[i], F), -1)  # about the anchor P_i
        out[i] = tp.put(_add(_dot(z[i], moment), G[i]))
    return out


# ----------------------------------------------------------------------------- derivation
@contextmanager
def stage_timer(timings: dict[str, float], key: str, say: Callable[[str], None], label: str | None = None
                ) -> Iterator[None]:
    """Time the block into ``timings[key]`` (s), announcing ``label`` first (if given)."""
    t = time.perf_counter()
    if label is not None:
        say(label)
    yield
    timings[key] = time.perf_counter() - t


@dataclass
class Kinematics:
    """The chain's frames in the frame F of link 0 (so ``D`` is free of ``q_0``), on a tape.

    ``R[k]`` (3×3) and ``o[k]`` (3): link k's orientation and origin; ``z[k]``, ``P[k]`` (3):
    joint k's axis and anchor; ``com[k]`` (3): link k's centre of mass; ``q0``: the angle
    offsets (``s_k = sin(q_k − q0[k])``)."""

    R: list[list[list[sp.Expr]]]
    o: list[list[sp.Expr]]
    z: list[list[sp.Expr]]
    P: list[list[sp.Expr]]
    com: list[list[sp.Expr]]
    q0: list[float]


def kinematics(tp: Tape, chain: Chain) -> Kinematics:
    """Every link's frame, joint axis, anchor and COM in F, link by link (on ``tp``)."""
    L = chain.links
    R: list[list[list[sp.Expr]]] = []
    o: list[list[sp.Expr]] = []
    z: list[list[sp.Expr]] = []
    P: list[list[sp.Expr]] = []
    com: list[list[sp.Expr]] = []
    for k, lk in enumerate(L):
        if k == 0:
            R.append(_const_mat(np.eye(3)))
            o.append([S.Zero] * 3)
            z.append(_const_vec(lk.axis))
            P.append(_const_vec(lk.anchor))
        else:
            Rpre = _matmul(tp, R[k - 1], _const_mat(lk.R_pre))
            ppre = _vadd(tp, o[k - 1], _matvec(tp, R[k - 1], _const_vec(lk.p_pre)))
            Rk = _matmul(tp, Rpre, _rot(lk.axis, tp.s[k], tp.c[k]))
            anchor = _const_vec(lk.anchor)
            Pk = _vadd(tp, ppre, _matvec(tp, Rpre, anchor))
            R.append(Rk)
            o.append(_vadd(tp, Pk, _matvec(tp, Rk, anchor), -1))
            z.append(_matvec(tp, Rpre, _const_vec(lk.axis)))
            P.append(Pk)
        com.append(_vadd(tp, o[k], _matvec(tp, R[k], _const_vec(lk.com))))
    return Kinematics(R=R, o=o, z=z, P=P, com=com, q0=[lk.qpos0 for lk in L])


def mass_matrix(tp: Tape, chain: Chain, kin: Kinematics) -> list[list[sp.Expr]]:
    """``D`` (n×n, symmetric) from the link Jacobians, plus each joint's armature."""
    n, L = chain.n, chain.links
    com, z, P, R = kin.com, kin.z, kin.P, kin.R
    D = [[S.Zero] * n for _ in range(n)]
    for k, lk in enumerate(L):
        Jv = [_cross(tp, z[j], _vadd(tp, com[k], P[j], -1)) for j in range(k + 1)]
        # Rotational part: (R_kᵀ z_i)ᵀ I_k (R_kᵀ z_j), axes taken into the link frame.
        w = [_matTvec(tp, R[k], z[j]) for j in range(k + 1)]
        Iw = [_matvec(tp, _const_mat(lk.inertia), w[j]) for j in range(k + 1)]
        m = num(lk.mass)
        for i in range(k + 1):
            for j in range(i, k + 1):
                D[i][j] = _add(D[i][j], m * tp.put(_dot(Jv[i], Jv[j])), tp.put(_dot(w[i], Iw[j])))
    for i in range(n):
        for j in range(i, n):
            D[i][j] = tp.put(D[i][j] + (num(L[i].armature) if i == j else S.Zero))
            D[j][i] = D[i][j]
    return D


def gravity(tp: Tape, chain: Chain, kin: Kinematics) -> list[sp.Expr]:
    """``G = ∂P/∂q`` (n) with ``P = −Σ m g·c`` (world frame: ``c_w = o_F + R_F c``)."""
    n, L = chain.n, chain.links
    com = kin.com
    l0 = L[0]
    RF = _matmul(tp, _const_mat(l0.R_pre), _rot(l0.axis, tp.s[0], tp.c[0]))
    anchor0 = _const_vec(l0.anchor)
    oF = _vadd(
        tp,
        _vadd(tp, _const_vec(l0.p_pre), _matvec(tp, _const_mat(l0.R_pre), anchor0)),
        _matvec(tp, RF, anchor0),
        -1,
    )
    g = _const_vec(chain.gravity)
    gF = _matTvec(tp, RF, g)  # gravity in F
    mtot = num(sum(lk.mass for lk in L))
    first = [_add(*[num(lk.mass) * com[k][i] for k, lk in enumerate(L)]) for i in range(3)]
    Pot = tp.put(-_add(mtot * _dot(g, oF), _dot(gF, first)))
    return [tp.d(Pot, k) for k in range(n)]


def mass_matrix_derivatives(tp: Tape, D: list[list[sp.Expr]]) -> list[list[list[sp.Expr]]]:
    """``dD[i][j][k] = ∂d_jk/∂q_i`` (n×n×n), each entry differentiated once."""
    n = len(D)
    dD = [[[S.Zero] * n for _ in range(n)] for _ in range(n)]
    for i in range(n):
        for j in range(n):
            for k in range(j, n):
                # d_jk is unchanged by q_i for i <= min(j, k): moving joint i turns every
                # body that d_jk involves rigidly about z_i (z_j, z_k and the link terms of
                # bodies >= max(j, k) all turn together), and d_jk is a sum of dot products
                # of those vectors, which a common rotation leaves alone. The tape cannot see
                # that cancellation, so the exact zero is set here instead of computed.
                if i > j:
                    dD[i][j][k] = dD[i][k][j] = tp.d(D[j][k], i)
    return dD


def coriolis(tp: Tape, dD: list[list[list[sp.Expr]]]) -> tuple[list[list[sp.Expr]], list[sp.Expr]]:
    """``C`` (n×n) and ``C q̇`` (n) from the Christoffel symbols of ``dD``, regrouped."""
    n = len(dD)
    qd = tp.qd
    C = [[S.Zero] * n for _ in range(n)]
    # C_kj = Σ_i c_ijk q̇_i regrouped (same sum): ½ (Ḋ_kj + (∂_j D q̇)_k − (∂_k D q̇)_j)
    Ddot = [[S.Zero] * n for _ in range(n)]
    for k in range(n):
        for j in range(k, n):
            Ddot[k][j] = Ddot[j][k] = tp.put(_add(*[dD[i][k][j] * qd[i] for i in range(n)]))
    v = [[tp.put(_add(*[dD[j][k][i] * qd[i] for i in range(n)])) for k in range(n)] for j in range(n)]
    half = sp.Rational(1, 2)
    for k in range(n):
        for j in range(n):
            C[k][j] = tp.put(half * _add(Ddot[k][j], v[j][k], -v[k][j]))
    # C q̇ needs neither Ḋ nor C: with V_kj = v[j][k], Ḋ q̇ = V q̇ (both are
    # Σ_ij ∂_i d_kj q̇_i q̇_j), so C q̇ = ½ (Ḋ q̇ + V q̇ − Vᵀ q̇) = V q̇ − ½ Vᵀ q̇ (the
    # Euler–Lagrange form Ḋ q̇ − ½ ∂(q̇ᵀ D q̇)/∂q): 2n dot products instead of Ḋ and C.
    Cqd = [tp.put(_add(*[v[j][k] * qd[j] for j in range(n)],
                       *[-half * v[k][j] * qd[j] for j in range(n)])) for k in range(n)]
    return C, Cqd


def derive_symbolic(
    chain: Chain,
    *,
    christoffel: bool = True,
    progress: Callable[[str], None] | None = None,
) -> SymbolicEOM:
    """Derive ``D``, ``C``, ``G`` and the bias ``C q̇ + G`` of ``chain`` symbolically; stage
    timings in ``.timings`` (s). ``christoffel=False`` (code generation, which takes C from the
    velocity Jacobian of the momentum-form bias instead) leaves ``dD``, ``C`` and ``Cqd`` empty.
    ``progress(stage)`` is told each stage as it starts."""
    tp = Tape(chain.n)
    timings: dict[str, float] = {}
    say = progress or (lambda msg: None)
    with stage_timer(timings, "kinematics", say, "kinematics"):
        kin = kinematics(tp, chain)
        seed_joint_derivatives(tp, kin)
    with stage_timer(timings, "D", say, "mass matrix D"):
        D = mass_matrix(tp, chain, kin)
    with stage_timer(timings, "G", say, "gravity G"):
        G = gravity(tp, chain, kin)
    with stage_timer(timings, "dD", say, "dD/dq"):
        dD = mass_matrix_derivatives(tp, D) if christoffel else []
    with stage_timer(timings, "C", say, "Coriolis C"):
        C, Cqd = coriolis(tp, dD) if christoffel else ([], [])
    with stage_timer(timings, "bias", say):
        bias = _euler_lagrange_bias(tp, chain, kin.R, kin.z, kin.P, kin.com, G)
    return SymbolicEOM(n=chain.n, joint_names=chain.joint_names, q0=kin.q0, tape=tp, D=D, C=C, G=G, dD=dD,
                       Cqd=Cqd, bias=bias, timings=timings)
