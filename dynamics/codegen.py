"""Generate C and NumPy source for the numeric EOM functions from a :class:`SymbolicEOM`.

The symbolic result is a tape of definitions plus output expressions. For each kernel we keep
only the tape entries its outputs need (dead-code elimination), optionally run SymPy's ``cse``
over them, and print one straight-line function. Constants are printed with ``repr(float)``
(17 significant digits, exact round trip).

Kernels (``q``, ``qd``, ``qdd``, ``tau`` are ``(n,)``; outputs row-major):

    D(q) -> D (n×n)      G(q) -> G (n)      dcg(q, qd) -> D, C (n×n), G
    dbias(q, qd) -> D (n×n), bias = C q̇ + G (n)

(``C`` is built on ``dcg``; ``bias``, inverse and forward dynamics on ``dbias``, whose
``C q̇ = V q̇ − ½ Vᵀ q̇`` skips Ḋ and the matrix C.)
"""

from __future__ import annotations

import sympy as sp

from dynamics.symbolic import SymbolicEOM

__all__ = ["KERNELS", "Kernel", "build_kernels", "c_source", "numpy_source", "count_ops"]

#: kernel name -> (inputs, outputs); an output is (name, kind) with kind "mat" or "vec".
KERNELS: dict[str, tuple[tuple[str, ...], tuple[tuple[str, str], ...]]] = {
    "D": (("q",), (("D", "mat"),)),
    "G": (("q",), (("G", "vec"),)),
    # C needs nearly all of the tape anyway, so C, bias and the dynamics share this kernel.
    "dcg": (("q", "qd"), (("D", "mat"), ("C", "mat"), ("G", "vec"))),
    # D and C q̇ + G without the matrix C (see SymbolicEOM.Cqd): bias, the dynamics, control.
    "dbias": (("q", "qd"), (("D", "mat"), ("bias", "vec"))),
}

class Kernel:
    """One straight-line function: ``body`` assignments then ``outs`` (target, expression)."""

    def __init__(self, name: str, body: list[tuple[sp.Symbol, sp.Expr]], outs: list[tuple[str, int, sp.Expr]]):
        self.name = name
        self.body = body  # [(symbol, expression)] in evaluation order
        self.outs = outs  # [(output array name, flat index, expression)]

    def ops(self) -> int:
        return count_ops([e for _, e in self.body] + [e for _, _, e in self.outs])


def count_ops(exprs: list[sp.Expr]) -> int:
    """Arithmetic operations (+, −, ×, ÷, powers; sin/cos) in a list of small expressions."""
    return int(sum(sp.count_ops(e) for e in exprs))


def _outputs(sym: SymbolicEOM, kind: str) -> list[tuple[str, int, sp.Expr]]:
    n = sym.n
    if kind == "D":
        return [("D", i * n + j, sym.D[i][j]) for i in range(n) for j in range(n)]
    if kind == "C":
        return [("C", i * n + j, sym.C[i][j]) for i in range(n) for j in range(n)]
    if kind == "G":
        return [("G", i, sym.G[i]) for i in range(n)]
    if kind == "bias":
        if sym.bias:  # Euler–Lagrange momentum form, O(n)
            return [("bias", k, sym.bias[k]) for k in range(n)]
        return [("bias", k, sp.Add(sym.Cqd[k], sym.G[k])) for k in range(n)]
    raise KeyError(kind)


def _closure(sym: SymbolicEOM, exprs: list[sp.Expr]) -> list[tuple[sp.Symbol, sp.Expr]]:
    """The tape entries that ``exprs`` need, in tape order."""
    value = sym.tape.value
    need: set[sp.Symbol] = set()
    stack = [s for e in exprs for s in e.free_symbols if s in value]
    while stack:
        s = stack.pop()
        if s in need:
            continue
        need.add(s)
        stack.extend(t for t in value[s].free_symbols if t in value and t not in need)
    return [(s, e) for s, e in sym.tape.defs if s in need]


def _leaf_names(sym: SymbolicEOM) -> dict:
    """In function mode, replace sin/cos(q_k − q0_k) by plain symbols for printing."""
    tp = sym.tape
    if tp.sincos_symbols:
        return {}
    out = {}
    for k in range(sym.n):
        out[tp.s[k]] = sp.Symbol(f"s{k}", real=True)
        out[tp.c[k]] = sp.Symbol(f"c{k}", real=True)
    return out


def build_kernels(sym: SymbolicEOM, cse: bool = False) -> dict[str, Kernel]:
    """Every kernel of :data:`KERNELS` as straight-line code (optionally SymPy-``cse``'d)."""
    rename = _leaf_names(sym)
    kernels = {}
    for name, (_, outputs) in KERNELS.items():
        outs: list[tuple[str, int, sp.Expr]] = []
        for out_name, _kind in outputs:
            outs.extend(_outputs(sym, out_name))
        body = _closure(sym, [e for _, _, e in outs])
        if rename:
            body = [(s, e.xreplace(rename)) for s, e in body]
            outs = [(a, i, e.xreplace(rename)) for a, i, e in outs]
        if cse:
            # SymPy's CSE over the whole straight-line program (tape entries and outputs).
            exprs = [e for _, e in body] + [e for _, _, e in outs]
            repl, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("x"), optimizations=None)
            nb = len(body)
            body = list(repl) + [(s, reduced[i]) for i, (s, _) in enumerate(body)]
            outs = [(a, i, reduced[nb + m]) for m, (a, i, _) in enumerate(outs)]
        kernels[name] = Kernel(name, body, outs)
    return kernels


class _Printer:
    """Prints the tape's small expressions (sums, products, integer powers, numbers, symbols)
    in the syntax shared by C and Python, memoised: ``sympy.ccode`` is ~30x slower here."""

    def __init__(self):
        self.memo: dict[sp.Expr, str] = {}

    def __call__(self, e: sp.Expr) -> str:
        hit = self.memo.get(e)
        if hit is None:
            hit = self.memo[e] = self._p(e)
        return hit

    def _p(self, e: sp.Expr) -> str:
        if e.is_Symbol:
            return e.name
        if e.is_Integer or e.is_Float:
            v = float(e)
            return f"({v!r})" if v < 0 else repr(v)
        if e.is_Rational:
            return f"({float(e.p)!r}/{float(e.q)!r})"
        if e.is_Add:
            parts = [self._p(a) for a in e.args]
            return "(" + " + ".join(parts) + ")"
        if e.is_Mul:
            args = list(e.args)
            if args[0] == -1:
                return "(-" + self._p(sp.Mul(*args[1:])) + ")"
            return "*".join(self._p(a) for a in args)
        if e.is_Pow and e.exp.is_Integer:
            b, x = self._p(e.base), int(e.exp)
            if x == 0:
                return "1.0"
            if 0 < x <= 4:
                return "(" + "*".join([b] * x) + ")"
            if -4 <= x < 0:
                return "(1.0/(" + "*".join([b] * -x) + "))"
        raise TypeError(f"codegen cannot print {sp.srepr(e)[:200]}")


def _vec(e: sp.Expr, pr: "_Printer") -> str:
    """``e`` printed as a C vector (``vd``) expression. A constant (no symbols) is a plain
    double in C, which cannot initialise a vector: broadcast it by adding it to a zero vector."""
    if e.free_symbols:
        return pr(e)
    return f"((vd){{0.0}} + {pr(e)})"


def c_source(sym: SymbolicEOM, kernels: dict[str, Kernel], module: str, header: str = "") -> str:
    """C source: lane-vectorised kernels, exported batch loops and (under ``VXP_PYEXT``) a
    CPython extension module named ``module`` wrapping them with NumPy arrays.

    Each kernel ``kv_<name>(lanes, q, [qd,] outs...)`` evaluates ``lanes`` (1..VXP_W) consecutive
    states at once: every tape variable is a GCC/Clang vector of VXP_W doubles, so the same
    straight-line code runs VXP_W states per instruction (AVX2: 4). One state uses lane 0.
    """
    n = sym.n
    pr = _Printer()
    out = [
        f"/* Generated by dynamics.codegen for joints {', '.join(sym.joint_names)}. Do not edit. */",
        header,
        "#define _GNU_SOURCE /* sincos */",
        "#include <math.h>",
        "#if !defined(__GLIBC__) /* sincos is a GNU extension */",
        "#define sincos(x, s, c) (*(s) = sin(x), *(c) = cos(x))",
        "#endif",
        "#include <stddef.h>",
        f"#define VXP_N {n}",
        "#ifndef VXP_W",
        "#define VXP_W 4",
        "#endif",
        "#define NN (VXP_N * VXP_N)",
        f"#define VXP_MODNAME {module}",
        f'#define VXP_MODULE "{module}"',
        "typedef double vd __attribute__((vector_size(VXP_W * sizeof(double))));",
        _C_SINCOS,
    ]
    for name, kern in kernels.items():
        inputs, outputs = KERNELS[name]
        args = ["int lanes", "const double *restrict q"]
        if "qd" in inputs:
            args.append("const double *restrict qd")
        args += [f"double *restrict {o}" for o, _ in outputs]
        out.append(f"static void kv_{name}({', '.join(args)}) {{")
        out.append("  vd " + ", ".join(f"s{k}, c{k}" for k in range(n)) + ";")
        if "qd" in inputs:
            out.append("  vd " + ", ".join(f"qd{k}" for k in range(n)) + ";")
        # Angles of the used lanes (unused lanes repeat lane 0: finite, results dropped), then
        # sin/cos of all lanes at once (vsincos: polynomial, ~1 ulp; far cheaper than libm).
        out.append("  vd " + ", ".join(f"a{k}" for k in range(n)) + ";")
        out.append("  for (int l = 0; l < VXP_W; ++l) {")
        out.append("    const int m = l < lanes ? l : 0;")
        for k in range(n):
            out.append(f"    a{k}[l] = q[m * VXP_N + {k}] - ({sym.q0[k]!r});")
        if "qd" in inputs:
            for k in range(n):
                out.append(f"    qd{k}[l] = qd[m * VXP_N + {k}];")
        out.append("  }")
        for k in range(n):
            out.append(f"  vsincos(a{k}, &s{k}, &c{k});")
        for sy, e in kern.body:
            out.append(f"  const vd {sy} = {_vec(e, pr)};")
        stride = {o: ("NN" if kind == "mat" else "VXP_N") for o, kind in outputs}
        for arr, i, e in kern.outs:
            if e == 0:
                out.append(f"  for (int l = 0; l < lanes; ++l) {arr}[l * {stride[arr]} + {i}] = 0.0;")
            else:
                out.append(f"  {{ const vd o = {_vec(e, pr)}; for (int l = 0; l < lanes; ++l) {arr}[l * {stride[arr]} + {i}] = o[l]; }}")
        out.append("}")
        out.append("")
    out.append(_C_RUNTIME)
    return "\n".join(out)


def numpy_source(sym: SymbolicEOM, kernels: dict[str, Kernel]) -> str:
    """Python source of the kernels: each works on floats (one state) or on ``(N,)`` arrays
    (a batch, vectorised by NumPy). Signature ``k_<name>(s, c, qd, *outs)``; outputs are
    pre-zeroed arrays of shape ``(n, n)``/``(n,)`` or ``(N, n, n)``/``(N, n)``."""
    n = sym.n
    pr = _Printer()
    out = [
        f'"""Generated by dynamics.codegen for joints {", ".join(sym.joint_names)}. Do not edit."""',
        "",
        f"N_JOINTS = {n}",
        f"Q0 = {[float(v) for v in sym.q0]!r}",
        "",
    ]
    for name, kern in kernels.items():
        inputs, outputs = KERNELS[name]
        outs = ", ".join(o for o, _ in outputs)
        comma = "," if n == 1 else ""
        out.append(f"def k_{name}(s, c, qd, {outs}):")
        out.append(f"    {', '.join(f's{k}' for k in range(n))}{comma} = s")
        out.append(f"    {', '.join(f'c{k}' for k in range(n))}{comma} = c")
        if "qd" in inputs:
            out.append(f"    {', '.join(f'qd{k}' for k in range(n))}{comma} = qd")
        for s, e in kern.body:
            out.append(f"    {s} = {pr(e)}")
        shapes = dict(outputs)
        for arr, i, e in kern.outs:
            if e == 0:
                continue  # outputs arrive zeroed
            idx = f"{i // n}, {i % n}" if shapes[arr] == "mat" else f"{i}"
            out.append(f"    {arr}[..., {idx}] = {pr(e)}")
        out.append("")
    return "\n".join(out)


# Vector sin/cos for the kernels' prologue (GCC/Clang vector extensions, any VXP_W).
_C_SINCOS = r"""
typedef long long vl __attribute__((vector_size(VXP_W * sizeof(long long))));
/* sin and cos of every lane of x. |x| <= 1e5: reduction by k·π/2 with π/2 split into three
   parts (the first two with 33 significant bits, so k·part is exact for |k| < 2^20), then
   minimax polynomials on [-π/4, π/4]; error about 1 ulp. Other lanes (huge, inf, NaN) use libm. */
static inline void vsincos(vd x, vd *s_out, vd *c_out) {
  const vd zero = {0.0};
  const vd magic = zero + 6755399441055744.0; /* 1.5·2^52: adding it rounds to an integer */
  vd t = x * 0.63661977236758134308 + magic;     /* 2/π */
  vl k = (vl)t;                                   /* low mantissa bits hold k (two's complement) */
  t = t - magic;                                  /* k as a double */
  vd r = x - t * 1.57079632673412561417e+00;
  r = r - t * 6.07710050630396597660e-11;
  r = r - t * 2.02226624879595063154e-21;
  const vd z = r * r;
  const vd ps = -1.66666666666666324348e-01 + z * (8.33333333332248946124e-03 + z * (-1.98412698298579493134e-04
              + z * (2.75573137070700676789e-06 + z * (-2.50507602534068634195e-08 + z * 1.58969099521155010221e-10))));
  const vd pc = 4.16666666666666019037e-02 + z * (-1.38888888888741095749e-03 + z * (2.48015872894767294178e-05
              + z * (-2.75573143513906633035e-07 + z * (2.08757232129817482790e-09 + z * -1.13596475577881948265e-11))));
  const vd sr = r + r * z * ps;
  const vd cr = 1.0 - 0.5 * z + z * z * pc;
  const vl swap = (k & 1) != 0;                   /* odd quadrant: sin <-> cos */
  const vl signbit = (k & 0) + (-0x7fffffffffffffffLL - 1); /* 0x8000000000000000 in every lane */
  vl sv = ((vl)cr & swap) | ((vl)sr & ~swap);
  vl cv = ((vl)sr & swap) | ((vl)cr & ~swap);
  sv ^= ((k & 2) != 0) & signbit;                 /* quadrants 2, 3: sin < 0 */
  cv ^= (((k + 1) & 2) != 0) & signbit;           /* quadrants 1, 2: cos < 0 */
  vd s = (vd)sv, c = (vd)cv;
  for (int l = 0; l < VXP_W; ++l)
    if (!(__builtin_fabs(x[l]) <= 1e5)) { double a, b; sincos(x[l], &a, &b); s[l] = a; c[l] = b; }
  *s_out = s; *c_out = c;
}
"""

# The hand-written part of the C file: batch loops, Cholesky solve, CPython wrappers.
_C_RUNTIME = r"""
/* Solve D x = b for symmetric positive definite D (n×n, row-major) by Cholesky; D is
   overwritten. Returns 0, or -1 if D is not positive definite (x is then NaN). */
static int chol_solve(double *D, const double *b, double *x) {
  for (int j = 0; j < VXP_N; ++j) {
    double d = D[j * VXP_N + j];
    for (int k = 0; k < j; ++k) d -= D[j * VXP_N + k] * D[j * VXP_N + k];
    if (!(d > 0.0)) { for (int i = 0; i < VXP_N; ++i) x[i] = NAN; return -1; }
    d = sqrt(d);
    D[j * VXP_N + j] = d;
    for (int i = j + 1; i < VXP_N; ++i) {
      double s = D[i * VXP_N + j];
      for (int k = 0; k < j; ++k) s -= D[i * VXP_N + k] * D[j * VXP_N + k];
      D[i * VXP_N + j] = s / d;
    }
  }
  double y[VXP_N];
  for (int i = 0; i < VXP_N; ++i) {
    double s = b[i];
    for (int k = 0; k < i; ++k) s -= D[i * VXP_N + k] * y[k];
    y[i] = s / D[i * VXP_N + i];
  }
  for (int i = VXP_N - 1; i >= 0; --i) {
    double s = y[i];
    for (int k = i + 1; k < VXP_N; ++k) s -= D[k * VXP_N + i] * x[k];
    x[i] = s / D[i * VXP_N + i];
  }
  return 0;
}

/* Exported batch entry points (also used through ctypes when no Python headers exist).
   States are processed VXP_W at a time by the lane kernels; a batch of at least
   2 * VXP_MIN_PER_THREAD states is split over up to vxp_threads POSIX threads (created per call
   and joined before returning: nothing outlives the call, so it is safe with fork()). */
#include <pthread.h>
#define EXPORT __attribute__((visibility("default")))
#define LANES(N, i) ((N) - (i) < VXP_W ? (int)((N) - (i)) : VXP_W)
#define VXP_MIN_PER_THREAD 2048
#define VXP_MAX_THREADS 256
static int vxp_threads = 1;
EXPORT int vxp_n(void) { return VXP_N; }
EXPORT void vxp_set_threads(int t) { vxp_threads = t < 1 ? 1 : (t > VXP_MAX_THREADS ? VXP_MAX_THREADS : t); }
EXPORT int vxp_get_threads(void) { return vxp_threads; }

typedef void (*range_fn)(const double *const *in, double *const *out, long lo, long hi);
typedef struct { range_fn fn; const double *const *in; double *const *out; long lo, hi; } job_t;
static void *job_run(void *p) { job_t *j = (job_t *)p; j->fn(j->in, j->out, j->lo, j->hi); return NULL; }
static void run_batch(range_fn fn, const double *const *in, double *const *out, long N) {
  long T = vxp_threads;
  if (T > N / VXP_MIN_PER_THREAD) T = N / VXP_MIN_PER_THREAD;
  if (T <= 1) { fn(in, out, 0, N); return; }
  job_t jobs[VXP_MAX_THREADS];
  pthread_t tid[VXP_MAX_THREADS];
  int started[VXP_MAX_THREADS];
  const long chunk = ((N + T - 1) / T + VXP_W - 1) / VXP_W * VXP_W; /* lane-aligned chunks */
  for (long t = 0; t < T; ++t) {
    const long lo = t * chunk < N ? t * chunk : N, hi = (t + 1) * chunk < N ? (t + 1) * chunk : N;
    jobs[t] = (job_t){fn, in, out, lo, hi};
  }
  for (long t = 1; t < T; ++t) started[t] = pthread_create(&tid[t], NULL, job_run, &jobs[t]) == 0;
  job_run(&jobs[0]);
  for (long t = 1; t < T; ++t) {
    if (started[t]) pthread_join(tid[t], NULL);
    else job_run(&jobs[t]); /* no thread available: do that chunk here */
  }
}

static void r_D(const double *const *in, double *const *out, long lo, long hi) {
  for (long i = lo; i < hi; i += VXP_W) kv_D(LANES(hi, i), in[0] + i * VXP_N, out[0] + i * NN);
}
static void r_G(const double *const *in, double *const *out, long lo, long hi) {
  for (long i = lo; i < hi; i += VXP_W) kv_G(LANES(hi, i), in[0] + i * VXP_N, out[0] + i * VXP_N);
}
static void r_dcg(const double *const *in, double *const *out, long lo, long hi) {
  for (long i = lo; i < hi; i += VXP_W)
    kv_dcg(LANES(hi, i), in[0] + i * VXP_N, in[1] + i * VXP_N, out[0] + i * NN, out[1] + i * NN,
           out[2] + i * VXP_N);
}
static void r_C(const double *const *in, double *const *out, long lo, long hi) {
  double D[VXP_W * NN], G[VXP_W * VXP_N];
  for (long i = lo; i < hi; i += VXP_W)
    kv_dcg(LANES(hi, i), in[0] + i * VXP_N, in[1] + i * VXP_N, D, out[0] + i * NN, G);
}
static void r_bias(const double *const *in, double *const *out, long lo, long hi) {
  double D[VXP_W * NN];
  for (long i = lo; i < hi; i += VXP_W)
    kv_dbias(LANES(hi, i), in[0] + i * VXP_N, in[1] + i * VXP_N, D, out[0] + i * VXP_N);
}
static void r_dbias(const double *const *in, double *const *out, long lo, long hi) {
  for (long i = lo; i < hi; i += VXP_W)
    kv_dbias(LANES(hi, i), in[0] + i * VXP_N, in[1] + i * VXP_N, out[0] + i * NN, out[1] + i * VXP_N);
}
static void r_inverse(const double *const *in, double *const *out, long lo, long hi) {
  double D[VXP_W * NN];
  for (long i = lo; i < hi; i += VXP_W) {
    const int lanes = LANES(hi, i);
    double *tau = out[0] + i * VXP_N;
    kv_dbias(lanes, in[0] + i * VXP_N, in[1] + i * VXP_N, D, tau);
    for (int l = 0; l < lanes; ++l) {
      const double *a = in[2] + (i + l) * VXP_N;
      for (int r = 0; r < VXP_N; ++r)
        for (int c = 0; c < VXP_N; ++c) tau[l * VXP_N + r] += D[l * NN + r * VXP_N + c] * a[c];
    }
  }
}
static void r_forward(const double *const *in, double *const *out, long lo, long hi) {
  double D[VXP_W * NN], h[VXP_W * VXP_N];
  for (long i = lo; i < hi; i += VXP_W) {
    const int lanes = LANES(hi, i);
    kv_dbias(lanes, in[0] + i * VXP_N, in[1] + i * VXP_N, D, h);
    for (int l = 0; l < lanes; ++l) {
      const double *tau = in[2] + (i + l) * VXP_N;
      for (int r = 0; r < VXP_N; ++r) h[l * VXP_N + r] = tau[r] - h[l * VXP_N + r];
      chol_solve(D + l * NN, h + l * VXP_N, out[0] + (i + l) * VXP_N);
    }
  }
}

EXPORT void vxp_D(const double *q, double *D, long N) {
  const double *in[] = {q}; double *out[] = {D}; run_batch(r_D, in, out, N);
}
EXPORT void vxp_G(const double *q, double *G, long N) {
  const double *in[] = {q}; double *out[] = {G}; run_batch(r_G, in, out, N);
}
EXPORT void vxp_dcg(const double *q, const double *qd, double *D, double *C, double *G, long N) {
  const double *in[] = {q, qd}; double *out[] = {D, C, G}; run_batch(r_dcg, in, out, N);
}
EXPORT void vxp_C(const double *q, const double *qd, double *C, long N) {
  const double *in[] = {q, qd}; double *out[] = {C}; run_batch(r_C, in, out, N);
}
EXPORT void vxp_bias(const double *q, const double *qd, double *b, long N) {
  const double *in[] = {q, qd}; double *out[] = {b}; run_batch(r_bias, in, out, N);
}
EXPORT void vxp_dbias(const double *q, const double *qd, double *D, double *b, long N) {
  const double *in[] = {q, qd}; double *out[] = {D, b}; run_batch(r_dbias, in, out, N);
}
EXPORT void vxp_inverse(const double *q, const double *qd, const double *qdd, double *tau, long N) {
  const double *in[] = {q, qd, qdd}; double *out[] = {tau}; run_batch(r_inverse, in, out, N);
}
EXPORT void vxp_forward(const double *q, const double *qd, const double *tau, double *qdd, long N) {
  const double *in[] = {q, qd, tau}; double *out[] = {qdd}; run_batch(r_forward, in, out, N);
}

#ifdef VXP_PYEXT
/* CPython wrappers: one call from Python per evaluation, no ctypes marshalling. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

/* Convert obj to a C-contiguous float64 array of shape (n,) or (N, n); *batch gets N or -1. */
static PyArrayObject *as_states(PyObject *obj, const char *what, npy_intp *batch) {
  PyArrayObject *a = (PyArrayObject *)PyArray_FROMANY(obj, NPY_DOUBLE, 0, 0, NPY_ARRAY_IN_ARRAY);
  if (!a) {
    PyErr_Clear();
    PyErr_Format(PyExc_TypeError, "%s must be an array of numbers of shape (%d,) or (N, %d)",
                 what, VXP_N, VXP_N);
    return NULL;
  }
  int nd = PyArray_NDIM(a);
  npy_intp *sh = PyArray_DIMS(a);
  if (nd == 1 && sh[0] == VXP_N) { *batch = -1; return a; }
  if (nd == 2 && sh[1] == VXP_N) { *batch = sh[0]; return a; }
  PyObject *shape = PyObject_GetAttrString((PyObject *)a, "shape");
  PyObject *text = shape ? PyObject_Repr(shape) : NULL;
  if (text)
    PyErr_Format(PyExc_ValueError, "%s must have shape (%d,) or (N, %d), got %U", what, VXP_N,
                 VXP_N, text);
  Py_XDECREF(text);
  Py_XDECREF(shape);
  Py_DECREF(a);
  return NULL;
}

static PyObject *new_out(npy_intp batch, int mat) {
  npy_intp dims[3];
  int nd = 0;
  if (batch >= 0) dims[nd++] = batch;
  dims[nd++] = VXP_N;
  if (mat) dims[nd++] = VXP_N;
  return PyArray_SimpleNew(nd, dims, NPY_DOUBLE);
}

/* Parse up to three state arguments that must agree on single/batch and N. */
static int get_states(PyObject *args, int count, const char **names, PyArrayObject **arr, npy_intp *batch) {
  PyObject *obj[3] = {NULL, NULL, NULL};
  if (PyTuple_GET_SIZE(args) != count) {
    PyErr_Format(PyExc_TypeError, "expected %d arguments (%s%s%s%s%s), got %zd", count, names[0],
                 count > 1 ? ", " : "", count > 1 ? names[1] : "", count > 2 ? ", " : "",
                 count > 2 ? names[2] : "", PyTuple_GET_SIZE(args));
    return -1;
  }
  for (int i = 0; i < count; ++i) obj[i] = PyTuple_GET_ITEM(args, i);
  npy_intp b0 = 0;
  for (int i = 0; i < count; ++i) {
    npy_intp b;
    arr[i] = as_states(obj[i], names[i], &b);
    if (!arr[i]) { for (int k = 0; k < i; ++k) Py_DECREF(arr[k]); return -1; }
    if (i == 0) b0 = b;
    else if (b != b0) {
      PyErr_Format(PyExc_ValueError, "%s and %s must have the same shape (one state or the same batch size N)",
                   names[0], names[i]);
      for (int k = 0; k <= i; ++k) Py_DECREF(arr[k]);
      return -1;
    }
  }
  *batch = b0;
  return 0;
}

#define DATA(a) ((const double *)PyArray_DATA(a))
#define ODATA(o) ((double *)PyArray_DATA((PyArrayObject *)(o)))
#define COUNT(b) ((b) < 0 ? 1 : (long)(b))
/* Release the GIL only for real batches: for one state the release costs more than the work. */
#define NOGIL_BEGIN(b) { PyThreadState *_save = NULL; if ((b) >= 64) _save = PyEval_SaveThread();
#define NOGIL_END if (_save) PyEval_RestoreThread(_save); }

static PyObject *py_D(PyObject *self, PyObject *args) {
  static const char *names[] = {"q"};
  PyArrayObject *a[1]; npy_intp b;
  if (get_states(args, 1, names, a, &b)) return NULL;
  PyObject *o = new_out(b, 1);
  if (o) { NOGIL_BEGIN(b) vxp_D(DATA(a[0]), ODATA(o), COUNT(b)); NOGIL_END }
  Py_DECREF(a[0]);
  return o;
}
static PyObject *py_G(PyObject *self, PyObject *args) {
  static const char *names[] = {"q"};
  PyArrayObject *a[1]; npy_intp b;
  if (get_states(args, 1, names, a, &b)) return NULL;
  PyObject *o = new_out(b, 0);
  if (o) { NOGIL_BEGIN(b) vxp_G(DATA(a[0]), ODATA(o), COUNT(b)); NOGIL_END }
  Py_DECREF(a[0]);
  return o;
}
static PyObject *py_C(PyObject *self, PyObject *args) {
  static const char *names[] = {"q", "qd"};
  PyArrayObject *a[2]; npy_intp b;
  if (get_states(args, 2, names, a, &b)) return NULL;
  PyObject *o = new_out(b, 1);
  if (o) { NOGIL_BEGIN(b) vxp_C(DATA(a[0]), DATA(a[1]), ODATA(o), COUNT(b)); NOGIL_END }
  Py_DECREF(a[0]); Py_DECREF(a[1]);
  return o;
}
static PyObject *py_bias(PyObject *self, PyObject *args) {
  static const char *names[] = {"q", "qd"};
  PyArrayObject *a[2]; npy_intp b;
  if (get_states(args, 2, names, a, &b)) return NULL;
  PyObject *o = new_out(b, 0);
  if (o) { NOGIL_BEGIN(b) vxp_bias(DATA(a[0]), DATA(a[1]), ODATA(o), COUNT(b)); NOGIL_END }
  Py_DECREF(a[0]); Py_DECREF(a[1]);
  return o;
}
static PyObject *py_dcg(PyObject *self, PyObject *args) {
  static const char *names[] = {"q", "qd"};
  PyArrayObject *a[2]; npy_intp b;
  if (get_states(args, 2, names, a, &b)) return NULL;
  PyObject *D = new_out(b, 1), *C = new_out(b, 1), *G = new_out(b, 0);
  PyObject *res = NULL;
  if (D && C && G) {
    NOGIL_BEGIN(b) vxp_dcg(DATA(a[0]), DATA(a[1]), ODATA(D), ODATA(C), ODATA(G), COUNT(b)); NOGIL_END
    res = PyTuple_Pack(3, D, C, G);
  }
  Py_XDECREF(D); Py_XDECREF(C); Py_XDECREF(G);
  Py_DECREF(a[0]); Py_DECREF(a[1]);
  return res;
}
static PyObject *py_dbias(PyObject *self, PyObject *args) {
  static const char *names[] = {"q", "qd"};
  PyArrayObject *a[2]; npy_intp b;
  if (get_states(args, 2, names, a, &b)) return NULL;
  PyObject *D = new_out(b, 1), *h = new_out(b, 0);
  PyObject *res = NULL;
  if (D && h) {
    NOGIL_BEGIN(b) vxp_dbias(DATA(a[0]), DATA(a[1]), ODATA(D), ODATA(h), COUNT(b)); NOGIL_END
    res = PyTuple_Pack(2, D, h);
  }
  Py_XDECREF(D); Py_XDECREF(h);
  Py_DECREF(a[0]); Py_DECREF(a[1]);
  return res;
}
static PyObject *py_inverse(PyObject *self, PyObject *args) {
  static const char *names[] = {"q", "qd", "qdd"};
  PyArrayObject *a[3]; npy_intp b;
  if (get_states(args, 3, names, a, &b)) return NULL;
  PyObject *o = new_out(b, 0);
  if (o) { NOGIL_BEGIN(b) vxp_inverse(DATA(a[0]), DATA(a[1]), DATA(a[2]), ODATA(o), COUNT(b)); NOGIL_END }
  Py_DECREF(a[0]); Py_DECREF(a[1]); Py_DECREF(a[2]);
  return o;
}
static PyObject *py_forward(PyObject *self, PyObject *args) {
  static const char *names[] = {"q", "qd", "tau"};
  PyArrayObject *a[3]; npy_intp b;
  if (get_states(args, 3, names, a, &b)) return NULL;
  PyObject *o = new_out(b, 0);
  if (o) { NOGIL_BEGIN(b) vxp_forward(DATA(a[0]), DATA(a[1]), DATA(a[2]), ODATA(o), COUNT(b)); NOGIL_END }
  Py_DECREF(a[0]); Py_DECREF(a[1]); Py_DECREF(a[2]);
  return o;
}

static PyObject *py_set_threads(PyObject *self, PyObject *arg) {
  long t = PyLong_AsLong(arg);
  if (t == -1 && PyErr_Occurred()) return NULL;
  if (t < 1) { PyErr_Format(PyExc_ValueError, "threads must be >= 1, got %ld", t); return NULL; }
  vxp_set_threads(t > VXP_MAX_THREADS ? VXP_MAX_THREADS : (int)t);
  Py_RETURN_NONE;
}
static PyObject *py_get_threads(PyObject *self, PyObject *unused) { return PyLong_FromLong(vxp_get_threads()); }

static PyMethodDef methods[] = {
  {"set_threads", py_set_threads, METH_O, "set_threads(n): threads for batches of >= 4096 states"},
  {"get_threads", py_get_threads, METH_NOARGS, "get_threads() -> threads used for large batches"},
  {"D", py_D, METH_VARARGS, "D(q) -> mass matrix (n, n) or (N, n, n)"},
  {"C", py_C, METH_VARARGS, "C(q, qd) -> Coriolis matrix (n, n) or (N, n, n)"},
  {"G", py_G, METH_VARARGS, "G(q) -> gravity vector (n,) or (N, n)"},
  {"bias", py_bias, METH_VARARGS, "bias(q, qd) -> C(q, qd) qd + G(q)"},
  {"dcg", py_dcg, METH_VARARGS, "dcg(q, qd) -> (D, C, G)"},
  {"dbias", py_dbias, METH_VARARGS, "dbias(q, qd) -> (D, C qd + G)"},
  {"inverse_dynamics", py_inverse, METH_VARARGS, "inverse_dynamics(q, qd, qdd) -> tau"},
  {"forward_dynamics", py_forward, METH_VARARGS, "forward_dynamics(q, qd, tau) -> qdd"},
  {NULL, NULL, 0, NULL}};

static struct PyModuleDef moddef = {PyModuleDef_HEAD_INIT, VXP_MODULE, NULL, -1, methods};

#define VXP_CAT2(a, b) a##b
#define VXP_CAT(a, b) VXP_CAT2(a, b)
PyMODINIT_FUNC VXP_CAT(PyInit_, VXP_MODNAME)(void) {
  import_array();
  return PyModule_Create(&moddef);
}
#endif
"""
