"""Generate C and NumPy source for the numeric EOM functions from a :class:`SymbolicEOM`.

The symbolic result is a tape of definitions plus output expressions. For each kernel we keep
only the tape entries its outputs need (dead-code elimination), optionally run SymPy's ``cse``
over them, and print one straight-line function. Constants are printed with ``repr(float)``
(17 significant digits, exact round trip).

Kernels (``q``, ``qd``, ``qdd``, ``tau`` are ``(n,)``; outputs row-major):

    D(q) -> D (n×n)      G(q) -> G (n)      dcg(q, qd) -> D, C (n×n), G

(``C``, ``bias``, inverse and forward dynamics are built on ``dcg`` in the C runtime / backend.)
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
        qd = sym.tape.qd
        return [
            ("bias", k, sp.Add(*[sym.C[k][j] * qd[j] for j in range(n)], sym.G[k])) for k in range(n)
        ]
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
        "",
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
        out.append("  for (int l = 0; l < VXP_W; ++l) {")
        out.append("    double a, b;")
        out.append("    if (l >= lanes) { /* unused lanes repeat lane 0 (finite, results dropped) */")
        fill = [f"s{k}[l] = s{k}[0]; c{k}[l] = c{k}[0];" for k in range(n)]
        if "qd" in inputs:
            fill += [f"qd{k}[l] = qd{k}[0];" for k in range(n)]
        out.append("      " + " ".join(fill))
        out.append("      continue;")
        out.append("    }")
        for k in range(n):
            out.append(f"    sincos(q[l * VXP_N + {k}] - ({sym.q0[k]!r}), &a, &b); s{k}[l] = a; c{k}[l] = b;")
        if "qd" in inputs:
            for k in range(n):
                out.append(f"    qd{k}[l] = qd[l * VXP_N + {k}];")
        out.append("  }")
        for sy, e in kern.body:
            out.append(f"  const vd {sy} = {pr(e)};")
        stride = {o: ("NN" if kind == "mat" else "VXP_N") for o, kind in outputs}
        for arr, i, e in kern.outs:
            if e == 0:
                out.append(f"  for (int l = 0; l < lanes; ++l) {arr}[l * {stride[arr]} + {i}] = 0.0;")
            else:
                out.append(f"  {{ const vd o = {pr(e)}; for (int l = 0; l < lanes; ++l) {arr}[l * {stride[arr]} + {i}] = o[l]; }}")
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

/* h = C qd + G for one state */
static void bias1(const double *C, const double *qd, const double *G, double *h) {
  for (int i = 0; i < VXP_N; ++i) {
    double s = G[i];
    for (int j = 0; j < VXP_N; ++j) s += C[i * VXP_N + j] * qd[j];
    h[i] = s;
  }
}

/* Exported batch entry points (also used through ctypes when no Python headers exist).
   States are processed VXP_W at a time by the lane kernels. */
#define EXPORT __attribute__((visibility("default")))
#define LANES(N, i) ((N) - (i) < VXP_W ? (int)((N) - (i)) : VXP_W)
EXPORT int vxp_n(void) { return VXP_N; }
EXPORT void vxp_D(const double *q, double *D, long N) {
  for (long i = 0; i < N; i += VXP_W) kv_D(LANES(N, i), q + i * VXP_N, D + i * NN);
}
EXPORT void vxp_G(const double *q, double *G, long N) {
  for (long i = 0; i < N; i += VXP_W) kv_G(LANES(N, i), q + i * VXP_N, G + i * VXP_N);
}
EXPORT void vxp_dcg(const double *q, const double *qd, double *D, double *C, double *G, long N) {
  for (long i = 0; i < N; i += VXP_W)
    kv_dcg(LANES(N, i), q + i * VXP_N, qd + i * VXP_N, D + i * NN, C + i * NN, G + i * VXP_N);
}
EXPORT void vxp_C(const double *q, const double *qd, double *C, long N) {
  double D[VXP_W * NN], G[VXP_W * VXP_N];
  for (long i = 0; i < N; i += VXP_W)
    kv_dcg(LANES(N, i), q + i * VXP_N, qd + i * VXP_N, D, C + i * NN, G);
}
EXPORT void vxp_bias(const double *q, const double *qd, double *b, long N) {
  double D[VXP_W * NN], C[VXP_W * NN], G[VXP_W * VXP_N];
  for (long i = 0; i < N; i += VXP_W) {
    const int lanes = LANES(N, i);
    kv_dcg(lanes, q + i * VXP_N, qd + i * VXP_N, D, C, G);
    for (int l = 0; l < lanes; ++l)
      bias1(C + l * NN, qd + (i + l) * VXP_N, G + l * VXP_N, b + (i + l) * VXP_N);
  }
}
EXPORT void vxp_dbias(const double *q, const double *qd, double *D, double *b, long N) {
  double C[VXP_W * NN], G[VXP_W * VXP_N];
  for (long i = 0; i < N; i += VXP_W) {
    const int lanes = LANES(N, i);
    kv_dcg(lanes, q + i * VXP_N, qd + i * VXP_N, D + i * NN, C, G);
    for (int l = 0; l < lanes; ++l)
      bias1(C + l * NN, qd + (i + l) * VXP_N, G + l * VXP_N, b + (i + l) * VXP_N);
  }
}
EXPORT void vxp_inverse(const double *q, const double *qd, const double *qdd, double *tau, long N) {
  double D[VXP_W * NN], C[VXP_W * NN], G[VXP_W * VXP_N];
  for (long i = 0; i < N; i += VXP_W) {
    const int lanes = LANES(N, i);
    kv_dcg(lanes, q + i * VXP_N, qd + i * VXP_N, D, C, G);
    for (int l = 0; l < lanes; ++l) {
      double *t = tau + (i + l) * VXP_N;
      const double *a = qdd + (i + l) * VXP_N;
      bias1(C + l * NN, qd + (i + l) * VXP_N, G + l * VXP_N, t);
      for (int r = 0; r < VXP_N; ++r)
        for (int c = 0; c < VXP_N; ++c) t[r] += D[l * NN + r * VXP_N + c] * a[c];
    }
  }
}
EXPORT void vxp_forward(const double *q, const double *qd, const double *tau, double *qdd, long N) {
  double D[VXP_W * NN], C[VXP_W * NN], G[VXP_W * VXP_N], h[VXP_N];
  for (long i = 0; i < N; i += VXP_W) {
    const int lanes = LANES(N, i);
    kv_dcg(lanes, q + i * VXP_N, qd + i * VXP_N, D, C, G);
    for (int l = 0; l < lanes; ++l) {
      bias1(C + l * NN, qd + (i + l) * VXP_N, G + l * VXP_N, h);
      for (int r = 0; r < VXP_N; ++r) h[r] = tau[(i + l) * VXP_N + r] - h[r];
      chol_solve(D + l * NN, h, qdd + (i + l) * VXP_N);
    }
  }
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

static PyMethodDef methods[] = {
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
