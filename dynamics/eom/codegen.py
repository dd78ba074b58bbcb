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
from sympy.core.add import _addsort
from sympy.core.mul import _mulsort

from dynamics.eom.c_main import KERNELS, _kernel_args, c_file, c_main_source, c_prelude, kernel_loops  # noqa: F401
from dynamics.eom.symbolic import SymbolicEOM

__all__ = ["KERNELS", "Kernel", "build_kernels", "c_main_source", "c_sources", "numpy_source", "count_ops",
           "velocity_jacobian"]

S = sp.S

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


def velocity_jacobian(tape, exprs: list[sp.Expr]) -> list[list[sp.Expr]]:
    """``J[k][j] = ∂exprs[k]/∂q̇_j`` by forward-mode differentiation over the tape (sum, product
    and integer-power rules; ``q`` and everything that depends on it alone held fixed). Each new
    derivative is hash-consed onto ``tape``, so a derivative that already exists there is reused.
    Tape entries are visited in tape order, so no recursion runs through the tape."""
    n = len(tape.qd)
    index = {s: j for j, s in enumerate(tape.qd)}
    value = tape.value
    mask: dict[sp.Symbol, int] = {}  # bit j: depends on q̇_j

    def m(e: sp.Expr) -> int:
        if e.is_Number:
            return 0
        if e.is_Symbol:
            if e in index:
                return 1 << index[e]
            hit = mask.get(e)
            if hit is None:  # a leaf (s_k, c_k), or an entry put while differentiating
                hit = mask[e] = m(value[e]) if e in value else 0
            return hit
        out = 0
        for a in e.args:
            out |= m(a)
        return out

    memo: dict[tuple[sp.Symbol, int], sp.Expr] = {}

    def d(e: sp.Expr, j: int) -> sp.Expr:
        if not (m(e) >> j) & 1:
            return S.Zero
        if e.is_Symbol:
            return S.One if index.get(e) == j else memo[(e, j)]
        # Sums and products are built unevaluated (SymPy's flattening and its assumption
        # queries cost ~2/3 of the time here, and these short expressions need neither): zero
        # terms and unit factors are dropped by hand.
        if e.is_Add:
            return _add_terms([d(a, j) for a in e.args])
        if e.is_Mul:
            args = e.args
            return _add_terms([_mul_factors([*args[:i], da, *args[i + 1:]]) for i, a in enumerate(args)
                               if (da := d(a, j)) is not S.Zero])
        if e.is_Pow and e.exp.is_Integer:
            return _mul_factors([e.exp, e.base ** (e.exp - 1), d(e.base, j)])
        raise TypeError(f"velocity_jacobian cannot differentiate {sp.srepr(e)[:200]}")

    need = [s for s, _ in _closure_of(tape, exprs)]
    for s in need:  # tape order: every entry's arguments are done before it
        bits = m(s)
        for j in range(n):
            if (bits >> j) & 1:
                memo[(s, j)] = tape.put(d(value[s], j))
    return [[d(e, j) for j in range(n)] for e in exprs]


def _add_terms(terms: list[sp.Expr]) -> sp.Expr:
    """The sum, nested sums flattened and zeros dropped (like terms are not collected)."""
    terms = [u for t in terms for u in (t.args if t.is_Add else (t,)) if u is not S.Zero]
    if not terms:
        return S.Zero
    if len(terms) == 1:
        return terms[0]
    _addsort(terms)
    return sp.Add._from_args(terms)


def _mul_factors(factors: list[sp.Expr]) -> sp.Expr:
    """The product, nested products flattened and the numbers multiplied into one leading
    coefficient (as SymPy's own flattening would, without its other work)."""
    coef, rest = S.One, []
    for f in factors:
        for g in (f.args if f.is_Mul else (f,)):
            if g.is_Number:
                coef = coef * g
            else:
                rest.append(g)
    if coef is S.Zero or coef == 0:
        return S.Zero
    if coef != 1:
        rest.insert(0, coef)
    if not rest:
        return coef
    if len(rest) == 1:
        return rest[0]
    _mulsort(rest)  # SymPy's canonical order, so that equal products hash alike on the tape
    return sp.Mul._from_args(rest)


def _outputs(sym: SymbolicEOM, kind: str) -> list[tuple[str, int, sp.Expr]]:
    n = sym.n
    if kind in ("C", "bias") and not (sym.bias or sym.C):
        raise ValueError("code generation needs the momentum-form bias or the Christoffel C: derive with "
                         "dynamics.eom.symbolic.derive_symbolic (not a benchmark variant without both)")
    if kind == "D":
        return [("D", i * n + j, sym.D[i][j]) for i in range(n) for j in range(n)]
    if kind == "C":
        if sym.bias:
            # C_kj = ½ ∂(C q̇ + G)_k/∂q̇_j: C q̇ = Σ_ij c_ijk q̇_i q̇_j with Christoffel symbols
            # symmetric in i, j, so its velocity Jacobian is 2 Σ_i c_ijk q̇_i = 2 C_kj. The O(n)
            # momentum-form bias differentiated n times is far less code than ∂D/∂q (n³ entries).
            J = velocity_jacobian(sym.tape, sym.bias)
            half = sp.Rational(1, 2)
            return [("C", k * n + j, sym.tape.put(half * J[k][j])) for k in range(n) for j in range(n)]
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
    return _closure_of(sym.tape, exprs)


def _closure_of(tape, exprs: list[sp.Expr]) -> list[tuple[sp.Symbol, sp.Expr]]:
    value = tape.value
    need: set[sp.Symbol] = set()
    stack = [s for e in exprs for s in e.free_symbols if s in value]
    while stack:
        s = stack.pop()
        if s in need:
            continue
        need.add(s)
        stack.extend(t for t in value[s].free_symbols if t in value and t not in need)
    return [(s, e) for s, e in tape.defs if s in need]


def build_kernels(sym: SymbolicEOM, cse: bool = False) -> dict[str, Kernel]:
    """Every kernel of :data:`KERNELS` as straight-line code (optionally SymPy-``cse``'d)."""
    kernels = {}
    for name, (_, outputs) in KERNELS.items():
        outs: list[tuple[str, int, sp.Expr]] = []
        for out_name, _kind in outputs:
            outs.extend(_outputs(sym, out_name))
        body = _closure(sym, [e for _, _, e in outs])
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


#: If set, overrides the segment size of every kernel (printed characters per C function; see
#: :data:`dynamics.eom.c_main.BUILD_PLAN` for the defaults and docs/eom.md, "Cold start").
SEGMENT_CHARS: int | None = None


def _preamble(sym: SymbolicEOM, module: str, header: str) -> list[str]:
    return c_prelude(sym.n, module, sym.joint_names, header) + [
        "#if !defined(__GLIBC__) /* sincos is a GNU extension */",
        "#define sincos(x, s, c) (*(s) = sin(x), *(c) = cos(x))",
        "#endif",
        "#define LANES(N, i) ((N) - (i) < VXP_W ? (int)((N) - (i)) : VXP_W)",
        "typedef double vd __attribute__((vector_size(VXP_W * sizeof(double))));",
    ]


def _segments(kern: Kernel, pr: "_Printer", leaves: list[sp.Symbol], limit: int):
    """Split a kernel's straight-line code into consecutive segments of about ``limit`` printed
    characters. Returns ``[(lines, outs)]``: each segment's ``(symbol, C expression)`` lines and
    the outputs ``(array, index, C expression or None for 0)`` written there (as early as all
    their inputs exist), plus, per segment, the symbols it takes from and gives to later ones."""
    lines = [(sy, _vec(e, pr)) for sy, e in kern.body]
    where: dict[sp.Symbol, int] = {leaf: 0 for leaf in leaves}
    seg, size = 0, 0
    seg_of_line = []
    for sy, text in lines:
        if size > limit:
            seg, size = seg + 1, 0
        seg_of_line.append(seg)
        where[sy] = seg
        size += len(text) + 16
    nseg = seg + 1
    segs = [{"lines": [], "outs": [], "uses": set()} for _ in range(nseg)]
    for (sy, text), m in zip(lines, seg_of_line):
        segs[m]["lines"].append((sy, text))
    body_expr = {sy: e for sy, e in kern.body}
    for (sy, _), m in zip(lines, seg_of_line):
        segs[m]["uses"] |= {f for f in body_expr[sy].free_symbols if f in where}
    for arr, i, e in kern.outs:
        deps = [f for f in e.free_symbols if f in where]
        m = max((where[f] for f in deps), default=0)
        segs[m]["outs"].append((arr, i, None if e == 0 else _vec(e, pr)))
        segs[m]["uses"] |= set(deps)
    for m, sg in enumerate(segs):
        sg["imports"] = sorted((f for f in sg["uses"] if where[f] < m), key=str)
    exported = {f for sg in segs for f in sg["imports"]}
    for m, sg in enumerate(segs):
        sg["exports"] = sorted((f for f in exported if where[f] == m), key=str)
    return segs


def c_sources(sym: SymbolicEOM, kernels: dict[str, Kernel], module: str, header: str = "",
              segment_chars: int | None = None) -> dict[str, str]:
    """C sources ``{file name: text}``: ``kernels.c`` (:func:`c_main_source`) and one
    ``seg_<kernel>_<m>.c`` per segment of a kernel's straight-line code (the last one also
    defines the kernel ``kv_<kernel>``, which calls its segments in order). Each file is
    compiled on its own (in parallel) and all are linked into one shared library.

    Each kernel ``kv_<name>(lanes, q, [qd,] outs...)`` evaluates ``lanes`` (1..VXP_W) consecutive
    states at once: every tape variable is a GCC/Clang vector of VXP_W doubles, so the same
    straight-line code runs VXP_W states per instruction (AVX2: 4). One state uses lane 0. A
    value one segment computes and a later one needs passes through a small on-stack array of
    vectors. ``segment_chars`` (default :data:`SEGMENT_CHARS`, read at call time, else the
    kernel's entry in :data:`dynamics.eom.c_main.BUILD_PLAN`) sets the segment size.
    """
    from dynamics.eom.c_main import BUILD_PLAN

    n = sym.n
    override = SEGMENT_CHARS if segment_chars is None else segment_chars
    pr = _Printer()
    pre = _preamble(sym, module, header)
    files: dict[str, str] = {"kernels.c": c_main_source(n, module, sym.joint_names, header)}
    for name, kern in kernels.items():
        inputs, outputs = KERNELS[name]
        leaves = list(_leaf_symbols(kern, n, "qd" in inputs))
        segs = _segments(kern, pr, leaves, override or BUILD_PLAN[name][0])
        slot = {f: i for i, f in enumerate(sorted({f for sg in segs for f in sg["exports"]}, key=str))}
        args = _kernel_args(name)
        seg_args = ", ".join(args + ["vd *restrict w"])
        call_args = ", ".join(["lanes", "q"] + (["qd"] if "qd" in inputs else []) + [o for o, _ in outputs] + ["w"])
        stride = {o: ("NN" if kind == "mat" else "VXP_N") for o, kind in outputs}
        for m, sg in enumerate(segs):
            fn = f"vxp_seg_{name}_{m}"
            last = m == len(segs) - 1
            out = [*pre]
            if m == 0:
                out.append(c_file("vsincos.h"))
            out.append(f"{'static ' if last else ''}void {fn}({seg_args}) {{")
            if m == 0:
                out.append("  vd " + ", ".join(f"s{k}, c{k}" for k in range(n)) + ";")
                if "qd" in inputs:
                    out.append("  vd " + ", ".join(f"qd{k}" for k in range(n)) + ";")
                # Angles of the used lanes (unused lanes repeat lane 0: finite, results dropped),
                # then sin/cos of all lanes at once (vsincos: polynomial, ~1 ulp; far cheaper than libm).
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
            else:
                out.append("  (void)q;" + (" (void)qd;" if "qd" in inputs else ""))
            for f in sg["imports"]:
                out.append(f"  const vd {f} = w[{slot[f]}];")
            for sy, text in sg["lines"]:
                out.append(f"  const vd {sy} = {text};")
            for arr, i, text in sg["outs"]:
                if text is None:
                    out.append(f"  for (int l = 0; l < lanes; ++l) {arr}[l * {stride[arr]} + {i}] = 0.0;")
                else:
                    out.append(f"  {{ const vd o = {text}; for (int l = 0; l < lanes; ++l) {arr}[l * {stride[arr]} + {i}] = o[l]; }}")
            for f in sg["exports"]:
                out.append(f"  w[{slot[f]}] = {f};")
            out.append("  (void)w;")
            out.append("}")
            if last:  # the kernel itself (its segments in order), then the batch loops over it
                for k in range(len(segs) - 1):
                    out.append(f"void vxp_seg_{name}_{k}({seg_args});")
                out.append(f"static void kv_{name}({', '.join(args)}) {{")
                out.append(f"  vd w[{max(len(slot), 1)}];")
                for k in range(len(segs)):
                    out.append(f"  vxp_seg_{name}_{k}({call_args});")
                out.append("}")
                out.append(kernel_loops(name))
            files[f"seg_{name}_{m}.c"] = "\n".join(out) + "\n"
    return files


def _leaf_symbols(kern: Kernel, n: int, with_qd: bool):
    """The symbols the prologue of a kernel's first segment defines (sin, cos, velocities)."""
    names = [f"s{k}" for k in range(n)] + [f"c{k}" for k in range(n)] + ([f"qd{k}" for k in range(n)] if with_qd else [])
    used = {f.name: f for _, e in kern.body for f in e.free_symbols}
    used.update({f.name: f for _, _, e in kern.outs for f in e.free_symbols})
    return [used[nm] for nm in names if nm in used]


def numpy_source(sym: SymbolicEOM, kernels: dict[str, Kernel]) -> str:
    """Python source of the kernels: each works on floats (one state) or on ``(N,)`` arrays
    (a batch, vectorised by NumPy). Signature ``k_<name>(s, c, qd, *outs)``; outputs are
    pre-zeroed arrays of shape ``(n, n)``/``(n,)`` or ``(N, n, n)``/``(N, n)``."""
    n = sym.n
    pr = _Printer()
    out = [
        f'"""Generated by dynamics.eom.codegen for joints {", ".join(sym.joint_names)}. Do not edit."""',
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
