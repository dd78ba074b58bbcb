"""Inverse-dynamics regressor, linear in every link's inertial parameters, from the SymPy tape.

For a serial hinge chain (a :class:`dynamics.eom.chain.Chain`) the joint torques are

    τ(q, q̇, q̈) = Y(q, q̇, q̈) π + armature ⊙ q̈

with ``π`` stacking, per link k (in :data:`PARAM_NAMES` order, link-frame axes, about the
link-frame origin):

    m, m·c_x, m·c_y, m·c_z, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz

(mass kg, first moments kg·m, inertia kg·m² about the origin, not the COM). The derivation is
Newton–Euler on the project's :class:`dynamics.eom.symbolic.Tape` (hash-consed straight-line
code): world-frame kinematics, the base accelerating at ``−g`` so gravity folds into the
link accelerations, and per link the wrench about its origin

    f = m a_o + α × h + ω × (ω × h),    n_o = I_o α + ω × I_o ω + h × a_o

which is linear in ``(m, h, I_o)``; joint ``i`` takes ``z_i · Σ_{k ≥ i} (n_o,k + (o_k − P_i) × f_k)``.
The columns are printed by :mod:`dynamics.eom.codegen`'s printer twice: as C (one state per loop
iteration, built with the EOM's compiler and flags, :func:`dynamics.eom.backends.compile_c`, and
kept in the EOM's cache) and as NumPy code run with ``compile``/``exec`` (the EOM's NumPy
backend does the same with its kernels), the fallback when no C compiler works. The EOM's
vectorised C kernels are a fixed set (:mod:`dynamics.eom.c_main`); the regressor is a
separate, scalar library beside them.

Checked in tests against the EOM: ``Y π_nominal + armature q̈`` equals ``inverse_dynamics``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from dynamics.eom.chain import Chain
from dynamics.eom.symbolic import Tape, _const_mat, _const_vec, _cross, _matmul, _matTvec, _matvec, _rot, _vadd

__all__ = ["PARAM_NAMES", "Regressor", "derive_regressor", "link_params", "params_to_inertial"]

#: Inertial parameters per link, in column order (about the link-frame origin, link axes).
PARAM_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz")
NP = len(PARAM_NAMES)


def link_params(mass: float, com: np.ndarray, inertia_com: np.ndarray) -> np.ndarray:
    """(10,) parameters of one body: mass kg, COM (3,) m, inertia about the COM (3, 3) kg·m²."""
    c = np.asarray(com, float)
    Io = np.asarray(inertia_com, float) + mass * (c @ c * np.eye(3) - np.outer(c, c))
    return np.array([mass, *(mass * c), Io[0, 0], Io[0, 1], Io[0, 2], Io[1, 1], Io[1, 2], Io[2, 2]])


def params_to_inertial(p: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Inverse of :func:`link_params`: (mass, com (3,), inertia about the COM (3, 3))."""
    p = np.asarray(p, float)
    m = float(p[0])
    c = p[1:4] / m
    Io = np.array([[p[4], p[5], p[6]], [p[5], p[7], p[8]], [p[6], p[8], p[9]]])
    return m, c, Io - m * (c @ c * np.eye(3) - np.outer(c, c))


def _skew_cols(tp: Tape, w: list) -> list[list]:
    """Columns of ``[w]×`` (three 3-vectors)."""
    z = sp.S.Zero
    return [[z, w[2], -w[1]], [-w[2], z, w[0]], [w[1], -w[0], z]]


def _L(w: list) -> list[list]:
    """Columns of the 3×6 map ``I6 ↦ I w`` for I6 = (Ixx, Ixy, Ixz, Iyy, Iyz, Izz)."""
    z = sp.S.Zero
    return [[w[0], z, z], [w[1], w[0], z], [w[2], z, w[0]], [z, w[1], z], [z, w[2], w[1]], [z, z, w[2]]]


@dataclass
class _Symbolic:
    n: int
    q0: list[float]
    tape: Tape
    qdd: tuple
    Y: list[list[sp.Expr]]  # (n, 10 n)
    timings: dict = field(default_factory=dict)


def derive_regressor(chain: Chain) -> _Symbolic:
    """Symbolic regressor ``Y`` (n × 10n) of ``chain`` on a tape (see the module docstring)."""
    t0 = time.perf_counter()
    n, L = chain.n, chain.links
    tp = Tape(n)
    qd = tp.qd
    qdd = sp.symbols(f"qdd0:{n}", real=True)
    zero = [sp.S.Zero] * 3
    # World-frame kinematics (the same frames as dynamics.eom.symbolic, without its link-0 frame).
    R_prev, o_prev = _const_mat(np.eye(3)), zero
    w_prev, al_prev = zero, zero
    a_prev = [-x for x in _const_vec(chain.gravity)]  # every base point accelerates at −g
    R, o, z, P, wl, al, ao = [], [], [], [], [], [], []
    for k, lk in enumerate(L):
        Rpre = _matmul(tp, R_prev, _const_mat(lk.R_pre))
        ppre = _vadd(tp, o_prev, _matvec(tp, R_prev, _const_vec(lk.p_pre)))
        Rk = _matmul(tp, Rpre, _rot(lk.axis, tp.s[k], tp.c[k]))
        anchor = _const_vec(lk.anchor)
        Pk = _vadd(tp, ppre, _matvec(tp, Rpre, anchor))
        ok = _vadd(tp, Pk, _matvec(tp, Rk, anchor), -1)
        zk = _matvec(tp, Rpre, _const_vec(lk.axis))
        d = _vadd(tp, Pk, o_prev, -1)
        aP = _vadd(tp, _vadd(tp, a_prev, _cross(tp, al_prev, d)), _cross(tp, w_prev, _cross(tp, w_prev, d)))
        wk = _vadd(tp, w_prev, [tp.put(qd[k] * x) for x in zk])
        alk = _vadd(tp, _vadd(tp, al_prev, [tp.put(qdd[k] * x) for x in zk]),
                    [tp.put(qd[k] * x) for x in _cross(tp, w_prev, zk)])
        r = _vadd(tp, ok, Pk, -1)
        aok = _vadd(tp, _vadd(tp, aP, _cross(tp, alk, r)), _cross(tp, wk, _cross(tp, wk, r)))
        R.append(Rk), o.append(ok), z.append(zk), P.append(Pk), wl.append(wk), al.append(alk), ao.append(aok)
        R_prev, o_prev, w_prev, al_prev, a_prev = Rk, ok, wk, alk, aok
    Y = [[sp.S.Zero] * (NP * n) for _ in range(n)]
    for k in range(n):
        w_ = _matTvec(tp, R[k], wl[k])
        a_ = _matTvec(tp, R[k], al[k])
        acc = _matTvec(tp, R[k], ao[k])
        # f' and n' (link frame) per parameter, as 3-vectors of tape symbols.
        Sa, Sw = _skew_cols(tp, a_), _skew_cols(tp, w_)
        f_cols, n_cols = [acc], [zero]
        for j in range(3):
            # K e_j = α × e_j + ω × (ω × e_j);  n' = e_j × a'
            wxe = Sw[j]
            f_cols.append(_vadd(tp, Sa[j], _cross(tp, w_, wxe)))
            e = [sp.S.One if r == j else sp.S.Zero for r in range(3)]
            n_cols.append(_cross(tp, e, acc))
        La, Lw = _L(a_), _L(w_)
        for j in range(6):
            f_cols.append(zero)
            n_cols.append(_vadd(tp, [tp.put(x) for x in La[j]], _cross(tp, w_, [tp.put(x) for x in Lw[j]])))
        for i in range(k + 1):
            u = _matTvec(tp, R[k], z[i])
            rr = _matTvec(tp, R[k], _vadd(tp, o[k], P[i], -1))
            uxr = _cross(tp, u, rr)
            for p in range(NP):
                expr = sp.Add(*[u[a] * n_cols[p][a] + uxr[a] * f_cols[p][a] for a in range(3)])
                Y[i][NP * k + p] = tp.put(expr)
    return _Symbolic(n, [lk.qpos0 for lk in L], tp, qdd, Y, {"derive_s": time.perf_counter() - t0})


def _numpy_source(sym: _Symbolic) -> str:
    """Python source of ``k_Y(s, c, qd, qdd, Y)``: straight-line code, floats or (N,) arrays."""
    # The EOM kernels' printer (same syntax, exact constants) and their tape closure.
    from dynamics.eom.codegen import _closure_of, _Printer

    outs = [(i, j, e) for i, row in enumerate(sym.Y) for j, e in enumerate(row) if e != 0]
    pr = _Printer()
    n = sym.n
    comma = "," if n == 1 else ""
    lines = ["def k_Y(s, c, qd, qdd, Y):",
             f"    {', '.join(f's{k}' for k in range(n))}{comma} = s",
             f"    {', '.join(f'c{k}' for k in range(n))}{comma} = c",
             f"    {', '.join(f'qd{k}' for k in range(n))}{comma} = qd",
             f"    {', '.join(f'qdd{k}' for k in range(n))}{comma} = qdd"]
    for s, e in _closure_of(sym.tape, [e for _, _, e in outs]):
        lines.append(f"    {s} = {pr(e)}")
    for i, j, e in outs:
        lines.append(f"    Y[..., {i}, {j}] = {pr(e)}")
    return "\n".join(lines) + "\n"


def _c_source(sym: _Symbolic) -> str:
    """C source of ``vxp_regressor(N, s, c, qd, qdd, Y)``: the same straight-line code as
    :func:`_numpy_source` (the EOM's printer prints C and Python alike), one state per loop
    iteration; inputs (N, n) row-major, ``Y`` (N, n, 10 n) zeroed by the caller."""
    from dynamics.eom.codegen import _closure_of, _Printer

    outs = [(i, j, e) for i, row in enumerate(sym.Y) for j, e in enumerate(row) if e != 0]
    pr = _Printer()
    n, P = sym.n, NP * sym.n
    lines = ["/* Generated by dynamics.identification.regressor. Do not edit. */",
             "#include <math.h>",
             "__attribute__((visibility(\"default\")))",
             "void vxp_regressor(long N, const double *restrict S, const double *restrict C,",
             "                   const double *restrict QD, const double *restrict QDD, double *restrict Y) {",
             "  for (long k = 0; k < N; ++k) {"]
    for name, arr in (("s", "S"), ("c", "C"), ("qd", "QD"), ("qdd", "QDD")):
        lines.append("    " + " ".join(f"const double {name}{i} = {arr}[k * {n} + {i}];" for i in range(n)))
    for sy, e in _closure_of(sym.tape, [e for _, _, e in outs]):
        lines.append(f"    const double {sy} = {pr(e)};")
    lines.append(f"    double *y = Y + k * {n * P};")
    for i, j, e in outs:
        lines.append(f"    y[{i * P + j}] = {pr(e)};")
    lines += ["  }", "}"]
    return "\n".join(lines) + "\n"


def _c_kernel(sym: _Symbolic):
    """The compiled :func:`_c_source` (ctypes function), built once per source and compiler
    into the EOM's cache (``cache_dir()/eom/regressor-<hash>``). Raises
    :class:`dynamics.eom.backends.BuildFailed` when no compiler works."""
    import ctypes
    import hashlib
    import tempfile
    from pathlib import Path

    from dynamics.eom.backends import build_key, compile_c, find_compiler
    from dynamics.eom.cache import cache_dir, read_entry, write_entry

    src = _c_source(sym)
    compiler = find_compiler()
    name = "regressor-" + hashlib.sha256((src + build_key(compiler, False)).encode()).hexdigest()[:20]
    root = cache_dir()
    hit = read_entry(root, name)
    if hit is None:
        with tempfile.TemporaryDirectory() as tmp:
            c, so = Path(tmp) / "regressor.c", Path(tmp) / "libregressor.so"
            c.write_text(src)
            compile_c(c, so, "regressor", False, compiler)
            write_entry(root, name, {"libregressor.so": so, "regressor.c": src}, {"kind": "regressor"})
        hit = read_entry(root, name)
    lib = ctypes.CDLL(str(hit[0] / "libregressor.so"))
    fn = lib.vxp_regressor
    dp = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [ctypes.c_long, dp, dp, dp, dp, dp]
    fn.restype = None
    fn._keep = lib  # the library lives as long as the function
    return fn


class Regressor:
    """Numeric regressor of a chain: ``Y(q, qd, qdd)`` → (N, n, 10 n), batched.

    Attributes:
        chain: the chain it was derived from (its inertials give :attr:`nominal`).
        nominal: (10 n,) the chain's own inertial parameters (:func:`link_params` per link).
        armature: (n,) rotor inertias, kg·m² (known, not identified: ``τ = Y π + armature q̈``).
        timings: derivation and compile times, s.
    """

    CHUNK = 4096  # states per generated-code call (bounds the temporaries' memory)

    def __init__(self, chain: Chain, backend: str = "auto"):
        if backend not in ("auto", "c", "numpy"):
            raise ValueError(f"regressor backend must be 'auto', 'c' or 'numpy', got {backend!r}")
        t0 = time.perf_counter()
        sym = derive_regressor(chain)
        src = _numpy_source(sym)
        t1 = time.perf_counter()
        ns: dict = {}
        exec(compile(src, "<regressor numpy kernel>", "exec"), ns)
        self._k = ns["k_Y"]
        self._c = None
        #: "c" (compiled) or "numpy"; "auto" falls back to NumPy when no C compiler works.
        self.backend = "numpy"
        self.build_error: str | None = None
        if backend != "numpy":
            from dynamics.eom.backends import BuildFailed

            try:
                self._c = _c_kernel(sym)
                self.backend = "c"
            except (BuildFailed, OSError) as exc:
                if backend == "c":
                    raise
                self.build_error = f"{type(exc).__name__}: {exc}"
        self.chain = chain
        self.n = chain.n
        self.joint_names = list(chain.joint_names)
        self._q0 = np.array(sym.q0)
        self.nominal = np.concatenate([link_params(lk.mass, lk.com, lk.inertia) for lk in chain.links])
        self.armature = np.array([lk.armature for lk in chain.links])
        self.timings = {**sym.timings, "print_s": t1 - t0 - sym.timings["derive_s"],
                        "compile_s": time.perf_counter() - t1, "tape_len": len(sym.tape.defs)}

    @property
    def param_names(self) -> list[str]:
        return [f"{j}.{p}" for j in self.joint_names for p in PARAM_NAMES]

    def __call__(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """(N, n, 10 n) regressor at the states (N, n) (or (n, 10 n) for one state)."""
        q, qd, qdd = (np.asarray(x, float) for x in (q, qd, qdd))
        single = q.ndim == 1
        q, qd, qdd = (np.atleast_2d(x) for x in (q, qd, qdd))
        N, n = q.shape
        if n != self.n or qd.shape != q.shape or qdd.shape != q.shape:
            raise ValueError(f"regressor needs q, qd, qdd of shape (N, {self.n}), got "
                             f"{q.shape}, {qd.shape}, {qdd.shape}")
        Y = np.zeros((N, n, NP * n))
        if self._c is not None:
            import ctypes

            ang = q - self._q0
            arrs = [np.ascontiguousarray(x) for x in (np.sin(ang), np.cos(ang), qd, qdd)]
            dp = ctypes.POINTER(ctypes.c_double)
            self._c(N, *(a.ctypes.data_as(dp) for a in arrs), Y.ctypes.data_as(dp))
            return Y[0] if single else Y
        for lo in range(0, N, self.CHUNK):
            sl = slice(lo, min(N, lo + self.CHUNK))
            ang = (q[sl] - self._q0).T
            self._k(list(np.sin(ang)), list(np.cos(ang)), list(np.ascontiguousarray(qd[sl].T)),
                    list(np.ascontiguousarray(qdd[sl].T)), Y[sl])
        return Y[0] if single else Y

    def torque(self, q, qd, qdd, params: np.ndarray | None = None) -> np.ndarray:
        """Rigid-body torques (N, n), N·m: ``Y π + armature q̈`` (π default: the nominal)."""
        p = self.nominal if params is None else np.asarray(params, float)
        return self(q, qd, qdd) @ p + self.armature * np.asarray(qdd, float)
