"""Benchmark-only: the slower variants of the symbolic derivation that ``bench/bench_eom.py``
times against the production one (:func:`dynamics.eom.symbolic.derive_symbolic`), each idea
of the fast path switched off on its own, down to the naive SymPy pipeline (sin/cos as
functions, explicit trees, everything expanded, then ``simplify``).

Nothing in the project derives with these; the tests use them to check that every idea leaves
the result unchanged. The variants reuse the production stages
(:mod:`dynamics.eom.symbolic`) on a :class:`VariantTape`, so with the default
:class:`DeriveOptions` :func:`derive_variant` does exactly what ``derive_symbolic`` does.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable

import sympy as sp

from dynamics.eom.chain import Chain
from dynamics.eom.symbolic import (SymbolicEOM, Tape, _add, _euler_lagrange_bias, coriolis, gravity, kinematics,
                                   mass_matrix, mass_matrix_derivatives, num, seed_joint_derivatives, stage_timer)

__all__ = ["DeriveOptions", "VariantTape", "derive_variant"]

S = sp.S


@dataclass(frozen=True)
class DeriveOptions:
    """Switches of the benchmark's derivation (the defaults are the production fast path).

    Attributes:
        sincos_symbols: ``sin/cos(q_k − q0_k)`` as plain symbols ``s_k``/``c_k``; off: SymPy functions.
        tape: intermediate quantities as hash-consed tape symbols; off: explicit expression trees.
        reuse_dD: ∂D/∂q once per entry; off: recomputed for every Christoffel symbol.
        expand: ``sympy.expand`` every expression put on the tape (the old code's pipeline).
        simplify: ``sympy.simplify`` G, C and D at the end (the naive pipeline).
        lie_derivatives: the closed-form joint derivatives of the kinematics
            (:func:`~dynamics.eom.symbolic.seed_joint_derivatives`); off: the chain rule.
        momentum_bias: the Euler–Lagrange bias ``C q̇ + G`` in momentum form (needs the tape).
        christoffel: ∂D/∂q and C from the Christoffel symbols; off: ``dD``, ``C``, ``Cqd`` empty.
    """

    sincos_symbols: bool = True
    tape: bool = True
    reuse_dD: bool = True
    expand: bool = False
    simplify: bool = False
    lie_derivatives: bool = True
    momentum_bias: bool = True
    christoffel: bool = True

    def to_dict(self) -> dict:
        return asdict(self)


class VariantTape(Tape):
    """A :class:`~dynamics.eom.symbolic.Tape` that can be switched off (``enabled=False``:
    ``put`` returns the expression itself), expand what it is given, or work in *function
    mode* (``sincos_symbols=False``: ``s_k``/``c_k`` are the SymPy expressions
    ``sin/cos(q_k − q0_k)``, set by :meth:`set_angles`, and derivatives go through ``q_k``)."""

    def __init__(self, n: int, sincos_symbols: bool = True, enabled: bool = True, expand: bool = False):
        super().__init__(n)
        self.enabled = enabled
        self.expand = expand
        self.sincos_symbols = sincos_symbols
        if not sincos_symbols:
            self.s = [None] * n
            self.c = [None] * n
            self._deps = {self.q[k]: frozenset([k]) for k in range(n)}

    def set_angles(self, q0: list[float]) -> None:
        """In function mode, ``s_k = sin(q_k − q0_k)`` as an explicit SymPy expression."""
        if not self.sincos_symbols:
            self.s = [sp.sin(self.q[k] - num(q0[k])) for k in range(self.n)]
            self.c = [sp.cos(self.q[k] - num(q0[k])) for k in range(self.n)]

    def put(self, expr: sp.Expr) -> sp.Expr:
        if self.expand:
            expr = sp.expand(expr)
        if not self.enabled:
            return expr
        return super().put(expr)

    def _leaf_d(self, sym: sp.Symbol, k: int) -> sp.Expr | None:
        if self.sincos_symbols:
            return super()._leaf_d(sym, k)
        return S.One if sym == self.q[k] else None

    def _td(self, e: sp.Expr, k: int, memo: bool) -> sp.Expr:
        if self.sincos_symbols or e.is_Number or e.is_Symbol or e.is_Add or e.is_Mul or (e.is_Pow and e.exp.is_Number):
            return super()._td(e, k, memo)
        # function mode, anything else (sin/cos of q): SymPy's chain rule through q_k, plus
        # the production rule through the tape symbols the expression contains
        return sp.Add(sp.diff(e, self.q[k]), super()._td(e, k, memo))


def _christoffel_loop(tp: Tape, D, dD, reuse_dD: bool):
    """C (n×n) and C q̇ (n) summed literally over the Christoffel symbols (the old code's way)."""
    n = len(D)
    qd = tp.qd
    C = [[S.Zero] * n for _ in range(n)]
    for k in range(n):
        for j in range(n):
            terms = []
            for i in range(n):
                if reuse_dD:
                    a, b, c = dD[i][k][j], dD[j][k][i], dD[k][i][j]
                else:  # recompute every partial derivative for every symbol
                    a = tp.d(D[k][j], i, memo=False)
                    b = tp.d(D[k][i], j, memo=False)
                    c = tp.d(D[i][j], k, memo=False)
                cijk = sp.Rational(1, 2) * _add(a, b, -c)
                terms.append(cijk * qd[i])
            C[k][j] = tp.put(_add(*terms))
    Cqd = [tp.put(_add(*[C[k][j] * qd[j] for j in range(n)])) for k in range(n)]
    return C, Cqd


def derive_variant(
    chain: Chain,
    options: DeriveOptions = DeriveOptions(),
    progress: Callable[[str], None] | None = None,
) -> SymbolicEOM:
    """:func:`dynamics.eom.symbolic.derive_symbolic` with the ideas that ``options`` switches
    off; stage timings in ``.timings`` (s), as there."""
    n = chain.n
    tp = VariantTape(n, options.sincos_symbols, enabled=options.tape, expand=options.expand)
    tp.set_angles([lk.qpos0 for lk in chain.links])
    timings: dict[str, float] = {}
    say = progress or (lambda msg: None)
    with stage_timer(timings, "kinematics", say, "kinematics"):
        kin = kinematics(tp, chain)
        if options.lie_derivatives and options.tape:
            seed_joint_derivatives(tp, kin)
    with stage_timer(timings, "D", say, "mass matrix D"):
        D = mass_matrix(tp, chain, kin)
    with stage_timer(timings, "G", say, "gravity G"):
        G = gravity(tp, chain, kin)
        if options.simplify:
            G = [sp.simplify(e) for e in G]
    with stage_timer(timings, "dD", say, "dD/dq"):
        if not options.christoffel:
            dD = []
        elif options.reuse_dD:
            dD = mass_matrix_derivatives(tp, D)
        else:
            dD = [[[S.Zero] * n for _ in range(n)] for _ in range(n)]
    with stage_timer(timings, "C", say, "Coriolis C"):
        if not options.christoffel:
            C, Cqd = [], []
        elif options.reuse_dD and options.tape:
            C, Cqd = coriolis(tp, dD)
        else:
            C, Cqd = _christoffel_loop(tp, D, dD, options.reuse_dD)
        if options.simplify:
            C = [[sp.simplify(e) for e in row] for row in C]
            D = [[sp.simplify(e) for e in row] for row in D]
    with stage_timer(timings, "bias", say):
        bias = (_euler_lagrange_bias(tp, chain, kin.R, kin.z, kin.P, kin.com, G)
                if options.momentum_bias and options.tape else [])
    return SymbolicEOM(n=n, joint_names=chain.joint_names, q0=kin.q0, tape=tp, D=D, C=C, G=G, dD=dD, Cqd=Cqd,
                       bias=bias, timings=timings)
