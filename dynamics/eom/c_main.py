"""The fixed part of the generated C: ``kernels.c`` (the function table as an X-macro, thread
split of a batch, the exported ``vxp_*`` entry points, CPython wrappers) and the batch loops that
the segment files define beside their kernel. ``kernels.c`` needs no SymPy and no derivation, only
the joint count and the module name, so :func:`dynamics.eom.derive.derive_eom` compiles it while
the symbolic derivation runs."""

from __future__ import annotations

import hashlib
from functools import lru_cache
from importlib import resources

__all__ = ["BUILD_PLAN", "C_SOURCES", "FUNCTIONS", "KERNELS", "MAIN_OPT", "c_file", "c_functions_header",
           "c_main_source", "c_prelude", "c_sources_digest", "kernel_loops"]

#: The hand-written C (package data under ``dynamics/eom/csrc/``): ``runtime.c`` (the rest of
#: kernels.c), ``vsincos.h`` (vector sin/cos of every kernel's prologue), ``loops_<kernel>.c``
#: (the batch loops beside each kernel). Their bytes are part of the EOM cache key.
C_SOURCES = ("runtime.c", "vsincos.h", "loops_D.c", "loops_G.c", "loops_dcg.c", "loops_dbias.c")


def _csrc():
    return resources.files("dynamics.eom") / "csrc"


@lru_cache(maxsize=None)
def c_file(name: str) -> str:
    """Text of the hand-written C file ``csrc/<name>`` (read once per process)."""
    return (_csrc() / name).read_text(encoding="utf-8")


def c_sources_digest(folder=None) -> str:
    """SHA-256 (hex) over the names and bytes of :data:`C_SOURCES` in ``folder`` (default: the
    package's ``csrc/``) and of the generated :func:`c_functions_header`, so that an edited
    runtime or function table gets a new cache key, never a stale build."""
    root = _csrc() if folder is None else folder
    h = hashlib.sha256()
    parts = [(name, (root / name).read_bytes()) for name in C_SOURCES]
    parts.append(("functions.h", c_functions_header().encode()))
    for name, data in parts:
        h.update(f"{name}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()

#: kernel name -> (inputs, outputs); an output is (name, kind) with kind "mat" or "vec".
KERNELS: dict[str, tuple[tuple[str, ...], tuple[tuple[str, str], ...]]] = {
    "D": (("q",), (("D", "mat"),)),
    "G": (("q",), (("G", "vec"),)),
    # C needs nearly all of the tape anyway, so C, bias and the dynamics share this kernel.
    "dcg": (("q", "qd"), (("D", "mat"), ("C", "mat"), ("G", "vec"))),
    # D and C q̇ + G without the matrix C (see SymbolicEOM.Cqd): bias, the dynamics, control.
    "dbias": (("q", "qd"), (("D", "mat"), ("bias", "vec"))),
}


#: The numeric functions every backend offers (the EOM's methods), on top of :data:`KERNELS`:
#: Python name -> (C name: ``vxp_<name>`` in kernels.c, the kernel it runs on, inputs, outputs).
#: The backends and :class:`~dynamics.eom.derive.EOM` take their function list from here, and so
#: does the C: :func:`c_functions_header` writes this table as an X-macro that ``csrc/runtime.c``
#: expands into the entry points, CPython wrappers and method table. Adding a function means a row
#: here and its batch loop ``vxp_r_<C name>`` in ``csrc/loops_<kernel>.c``; nothing else.
FUNCTIONS: dict[str, tuple[str, str, tuple[str, ...], tuple[tuple[str, str], ...]]] = {
    "D": ("D", "D", ("q",), (("D", "mat"),)),
    "C": ("C", "dcg", ("q", "qd"), (("C", "mat"),)),
    "G": ("G", "G", ("q",), (("G", "vec"),)),
    "bias": ("bias", "dbias", ("q", "qd"), (("bias", "vec"),)),
    "dcg": ("dcg", "dcg", ("q", "qd"), (("D", "mat"), ("C", "mat"), ("G", "vec"))),
    "dbias": ("dbias", "dbias", ("q", "qd"), (("D", "mat"), ("bias", "vec"))),
    "inverse_dynamics": ("inverse", "dbias", ("q", "qd", "qdd"), (("tau", "vec"),)),
    "forward_dynamics": ("forward", "dbias", ("q", "qd", "tau"), (("qdd", "vec"),)),
}

#: How each kernel is built: (printed characters per segment file, optimisation level). Measured
#: (docs/eom.md, "Cold start"): -O3 makes D, G and dbias 10-20 % faster than -O2 and they stay
#: moderate in size, so they are split only when very long; dcg (D, C and G together, by far the
#: longest) gains nothing measurable from -O3, whose compile time grows faster than linearly with
#: the code, so it is cut into short segments built at -O2, in parallel.
BUILD_PLAN: dict[str, tuple[int, str]] = {
    "D": (80_000, "-O3"),
    "G": (80_000, "-O3"),
    "dbias": (80_000, "-O3"),
    "dcg": (40_000, "-O2"),
}
#: kernels.c (generic runtime, CPython wrappers).
MAIN_OPT = "-O2"


def _kernel_args(name: str) -> list[str]:
    inputs, outputs = KERNELS[name]
    args = ["int lanes", "const double *restrict q"]
    if "qd" in inputs:
        args.append("const double *restrict qd")
    return args + [f"double *restrict {o}" for o, _ in outputs]


#: At most this many inputs and outputs per function (runtime.c's call_function keeps them in
#: arrays of this size).
_MAX_ARGS = 3


def c_functions_header() -> str:
    """C text of ``functions.h``: :data:`FUNCTIONS` as the X-macro ``VXP_FUNCTIONS(X)``, one row
    ``X(python name, C name, (parameters), (inputs), (outputs), (input names), (output is n×n), doc)``
    per function, in table order. It is written by the build into ``kernels.c`` (before
    ``runtime.c``) and hashed into the cache key (:func:`c_sources_digest`)."""
    shape = {"mat": "(n, n)", "vec": "(n,)"}
    rows = []
    for fn, (cname, kernel, inputs, outputs) in FUNCTIONS.items():
        if kernel not in KERNELS:
            raise ValueError(f"FUNCTIONS[{fn!r}] runs on kernel {kernel!r}, which is not in KERNELS")
        if not 1 <= len(inputs) <= _MAX_ARGS or not 1 <= len(outputs) <= _MAX_ARGS:
            raise ValueError(f"FUNCTIONS[{fn!r}] has {len(inputs)} inputs and {len(outputs)} outputs; "
                             f"runtime.c takes 1 to {_MAX_ARGS} of each")
        params = [f"const double *{i}" for i in inputs] + [f"double *{o}" for o, _ in outputs]
        result = ", ".join(f"{o} {shape[kind]}" for o, kind in outputs)
        doc = (f"{fn}({', '.join(inputs)}) -> {result if len(outputs) == 1 else f'({result})'}; "
               f"inputs (N, n) give every output a leading N")
        rows.append(f"  X({fn}, {cname}, ({', '.join(params)}), ({', '.join(inputs)}), "
                    f"({', '.join(o for o, _ in outputs)}), ({', '.join(f'{chr(34)}{i}{chr(34)}' for i in inputs)}), "
                    f"({', '.join('1' if kind == 'mat' else '0' for _, kind in outputs)}), \"{doc}\")")
    return "\n".join([
        "/* functions.h: dynamics.eom.c_main.FUNCTIONS as an X-macro (written by c_main.c_functions_header;",
        "   do not edit). Row: X(python name, C name, (parameters), (inputs), (outputs), (input names),",
        "   (1 where an output is n x n, 0 where it is a vector), doc). */",
        "#define VXP_FUNCTIONS(X) \\",
        " \\\n".join(rows),
        "",
    ])


def c_prelude(n: int, module: str, joint_names, header: str = "") -> list[str]:
    """The lines every generated C file starts with (kernels.c and the segment files)."""
    return [
        f"/* Generated by dynamics.eom.codegen for joints {', '.join(joint_names)}. Do not edit. */",
        header,
        "#define _GNU_SOURCE /* sincos */",
        "#include <math.h>",
        "#include <stddef.h>",
        f"#define VXP_N {n}",
        "#ifndef VXP_W",
        "#define VXP_W 4",
        "#endif",
        "#define NN (VXP_N * VXP_N)",
        f"#define VXP_MODNAME {module}",
        f'#define VXP_MODULE "{module}"',
    ]


def c_main_source(n: int, module: str, joint_names, header: str = "") -> str:
    """``kernels.c``: exported batch loops, Cholesky solve and (under ``VXP_PYEXT``) the CPython
    extension module ``module``, calling the kernels ``kv_<name>`` defined in the segment files.
    It depends only on the joint count and the module name, so it can be compiled while the
    symbolic derivation still runs (see :func:`dynamics.eom.derive.derive_eom`)."""
    out = c_prelude(n, module, joint_names, header)
    out.append(c_functions_header())
    out.append(c_file("runtime.c"))
    return "\n".join(out)


def kernel_loops(name: str) -> str:
    """C text of the batch loops ``vxp_r_*`` over kernel ``kv_<name>`` (``csrc/loops_<name>.c``)."""
    return c_file(f"loops_{name}.c")
