"""Numeric back ends for the generated EOM kernels.

* ``compiled``: the generated C file built with the system C compiler. With Python's headers
  present it is built as a CPython extension (one C call per evaluation, ~0.1-0.3 µs from
  Python); without them as a plain shared library called through ``ctypes``. Batch loops run
  in C without the GIL.
* ``numpy``: the same straight-line code as Python source; scalar floats for one state,
  NumPy-vectorised over a batch. Needs no compiler.

Every backend object has ``D(q)``, ``C(q, qd)``, ``G(q)``, ``bias(q, qd)``, ``dcg(q, qd)``, ``dbias(q, qd)``,
``inverse_dynamics(q, qd, qdd)``, ``forward_dynamics(q, qd, tau)`` taking ``(n,)`` or
``(N, n)`` inputs.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dynamics.eom.c_main import FUNCTIONS, KERNELS

__all__ = [
    "BuildFailed",
    "CompilerUnavailable",
    "GeneratedCodeRejected",
    "NumpyBackend",
    "CtypesBackend",
    "find_compiler",
    "python_headers",
    "build_key",
    "compile_c",
    "EarlyObject",
    "load_extension",
]

# -march=native: the lane kernels then use the widest vectors of this CPU (AVX2 here) and its
# fused multiply-add; the build key below includes the CPU's identity, so a cache shared between
# machines stays safe. Contracting a*b + c to an FMA changes results only at the rounding level
# (backends agree to ~1e-15, tested to 1e-12). -pthread: large batches are split over threads
# (see run_batch in the generated C). -pipe: no temporary files (none left if a build is killed).
CFLAGS = ["-pipe", "-march=native", "-fPIC", "-std=gnu99", "-fno-math-errno", "-ffp-contract=fast",
          "-fvisibility=hidden", "-pthread"]
# Optimisation level per file: dynamics.eom.c_main.BUILD_PLAN (per kernel) and MAIN_OPT (kernels.c).
LDFLAGS = ["-shared", "-pthread"]


def _cpu_id() -> str:
    """The CPU model and feature flags (Linux), else what ``platform`` knows."""
    import platform

    try:
        with open("/proc/cpuinfo") as fh:
            lines = [ln for ln in fh if ln.startswith(("model name", "flags", "Features"))]
        return "".join(sorted(set(lines)))
    except OSError:
        return platform.processor() + platform.machine()


class BuildFailed(RuntimeError):
    """The compiled backend could not be built (see the two subclasses)."""


class CompilerUnavailable(BuildFailed):
    """No working C compiler (the message says what was tried)."""


class GeneratedCodeRejected(BuildFailed):
    """The compiler works (it builds a trivial file with the same flags) but rejected the
    generated kernels: a code-generation bug, not a missing compiler."""


def find_compiler() -> str:
    """The C compiler to use: ``$CC`` if set, else the first of cc, gcc, clang on PATH."""
    env = os.environ.get("CC")
    if env:
        exe = shutil.which(env.split()[0])
        if exe is None:
            raise CompilerUnavailable(f"$CC={env!r} is not an executable on PATH")
        return exe
    for name in ("cc", "gcc", "clang"):
        exe = shutil.which(name)
        if exe:
            return exe
    raise CompilerUnavailable("no C compiler found ($CC unset; cc, gcc and clang not on PATH)")


def python_headers() -> list[str] | None:
    """Include flags for Python.h and NumPy's C API, or None when either is missing."""
    inc = sysconfig.get_paths().get("include")
    if not inc or not os.path.isfile(os.path.join(inc, "Python.h")):
        return None
    npinc = np.get_include()
    if not os.path.isfile(os.path.join(npinc, "numpy", "arrayobject.h")):
        return None
    return [f"-I{inc}", f"-I{npinc}"]


def build_key(compiler: str, pyext: bool) -> str:
    """Hash of what shapes the binary: compiler version, flags, Python ABI, NumPy version."""
    try:
        version = subprocess.run([compiler, "--version"], capture_output=True, text=True,
                                 timeout=30).stdout.splitlines()[:1]
    except (OSError, subprocess.SubprocessError) as exc:
        raise CompilerUnavailable(f"cannot run {compiler}: {exc}") from None
    from dynamics.eom.c_main import BUILD_PLAN, MAIN_OPT

    parts = [compiler, *version, *CFLAGS, repr(sorted(BUILD_PLAN.items())), MAIN_OPT, *LDFLAGS, str(pyext), sys.version, sysconfig.get_config_var("EXT_SUFFIX") or "",
             np.__version__, sys.platform, _cpu_id()]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def _build_jobs() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _run_parallel(cmds: list[list[str]], jobs: int) -> list[subprocess.CompletedProcess]:
    """Run the commands, at most ``jobs`` at a time, in the given order; results in that order."""
    results: list = [None] * len(cmds)
    running: list[tuple[int, subprocess.Popen]] = []
    todo = list(range(len(cmds)))
    deadline = time.monotonic() + 600
    try:
        while todo or running:
            while todo and len(running) < jobs:
                i = todo.pop(0)
                running.append((i, subprocess.Popen(cmds[i], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                                    text=True)))
            for entry in list(running):
                i, proc = entry
                if proc.poll() is not None:
                    out, err = proc.communicate()
                    results[i] = subprocess.CompletedProcess(cmds[i], proc.returncode, out, err)
                    running.remove(entry)
            if time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(cmds[running[0][0]], 600)
            if running:
                time.sleep(0.002)
    finally:
        for _, proc in running:
            proc.kill()
            proc.wait()
    return results


def _opt_level(src: Path, main: bool) -> str:
    from dynamics.eom.c_main import BUILD_PLAN, MAIN_OPT

    if main:
        return MAIN_OPT
    kernel = src.stem[4:].rsplit("_", 1)[0] if src.name.startswith("seg_") else None
    return BUILD_PLAN[kernel][1] if kernel in BUILD_PLAN else "-O2"


def _compile_cmd(compiler: str, src: Path, obj: Path, pyext: bool, main: bool, native: bool,
                 opt: str | None = None) -> list[str]:
    flags = [f for f in CFLAGS if native or f != "-march=native"]
    cmd = [compiler, opt or _opt_level(src, main), *flags, "-c", str(src), "-o", str(obj)]
    if pyext and main:
        cmd[1:1] = ["-DVXP_PYEXT", *python_headers()]
    return cmd


class EarlyObject:
    """One file compiled to an object in the background (a subprocess), started before the rest
    of the sources exist; :func:`compile_c` takes it through ``ready`` and waits for it."""

    def __init__(self, compiler: str, src: Path, pyext: bool):
        self.src = Path(src)
        self.obj = self.src.with_suffix(".o")
        self.cmd = _compile_cmd(compiler, self.src, self.obj, pyext, True, True)
        try:
            self.proc: subprocess.Popen | None = subprocess.Popen(
                self.cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        except OSError:
            self.proc = None

    def result(self) -> Path | None:
        """The object file, or None if the early build failed (compile_c then builds it itself)."""
        if self.proc is None:
            return None
        try:
            rc = self.proc.wait(timeout=600)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return None
        return self.obj if rc == 0 and self.obj.is_file() else None

    def cancel(self) -> None:
        """Let an unneeded build end (it takes well under a second): a compiler killed midway
        would leave its temporary files behind."""
        if self.proc is not None and self.proc.poll() is None:
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                self.proc.wait()
        try:
            self.obj.unlink()
        except OSError:
            pass


def compile_c(source_path: Path | Sequence[Path], out_path: Path, module: str, pyext: bool, compiler: str,
              *, jobs: int | None = None, ready: dict[str, EarlyObject] | None = None) -> None:
    """Build the C file(s) into the shared library ``out_path``: each file is compiled on its
    own (up to ``jobs`` at once, default the CPUs this process may use; the largest first),
    then all are linked. With ``pyext``, ``kernels.c`` is built as the CPython extension.

    Raises:
        CompilerUnavailable: the compiler failed on a trivial file too (its stderr is in the message).
        GeneratedCodeRejected: the compiler works but rejected a generated file.
    """
    sources = [Path(source_path)] if isinstance(source_path, (str, os.PathLike)) else [Path(p) for p in source_path]
    prebuilt: list[Path] = []
    for name, early in (ready or {}).items():  # built while the other sources were generated
        obj = early.result()
        if obj is not None:
            sources = [p for p in sources if p.name != name]
            prebuilt.append(obj)
    sources.sort(key=lambda p: -p.stat().st_size)  # the longest first: it bounds the wall time
    objdir = Path(out_path).parent
    objs = [objdir / f"{src.stem}.o" for src in sources]

    def commands(native: bool) -> list[list[str]]:
        single = len(sources) == 1 and not prebuilt
        out = []
        for src, obj in zip(sources, objs):
            main = src.name == "kernels.c" or single
            out.append(_compile_cmd(compiler, src, obj, pyext, main, native))
        return out

    failed = None
    try:
        cmds = commands(native=True)
        results = _run_parallel(cmds, jobs or _build_jobs())
        if any(r.returncode for r in results):  # a compiler/CPU without -march=native?
            retry = commands(native=False)
            if any(r.returncode == 0 for r in _run_parallel(retry[:1], 1)):
                cmds, results = retry, _run_parallel(retry, jobs or _build_jobs())
        failed = next((k for k, r in enumerate(results) if r.returncode), None)
        if failed is None:
            link = [compiler, *LDFLAGS, *map(str, objs + prebuilt), "-o", str(out_path), "-lm"]
            res = subprocess.run(link, capture_output=True, text=True, timeout=600)
            if res.returncode != 0:
                raise CompilerUnavailable(f"{compiler} could not link {out_path.name} (exit {res.returncode}):\n"
                                          f"{res.stderr[-2000:]}")
    except (OSError, subprocess.SubprocessError) as exc:
        raise CompilerUnavailable(f"cannot run {compiler}: {exc}") from None
    finally:
        for obj in objs:
            try:
                obj.unlink()
            except OSError:
                pass
    if failed is not None:
        res, src = results[failed], sources[failed]
        detail = f"{compiler} failed (exit {res.returncode}) on {src}:\n{res.stderr[-2000:]}"
        if _compiler_works(cmds[failed], src, objs[failed]):
            raise GeneratedCodeRejected(
                f"the C compiler works but rejected the generated EOM code (a bug in "
                f"dynamics.eom.codegen; please report it with this message): {detail}"
            )
        raise CompilerUnavailable(detail)


def _compiler_works(cmd: list[str], source_path: Path, out_path: Path) -> bool:
    """Whether ``cmd`` (a failed compile command) succeeds on a trivial C file instead."""
    probe = out_path.with_name(out_path.name + ".probe.c")
    target = Path(str(out_path) + ".probe.o")
    try:
        probe.write_text("int vxp_probe(int x) { return x + 1; }\n")
        probe_cmd = [str(probe) if a == str(source_path) else a for a in cmd]
        probe_cmd[probe_cmd.index("-o") + 1] = str(target)
        res = subprocess.run(probe_cmd, capture_output=True, text=True, timeout=120)
        return res.returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False
    finally:
        for p in (probe, target):
            try:
                p.unlink()
            except OSError:
                pass


def library_name(module: str, pyext: bool) -> str:
    """File name of the built kernels: a CPython extension (this interpreter's suffix) or a plain
    shared library for ctypes."""
    return f"{module}{sysconfig.get_config_var('EXT_SUFFIX')}" if pyext else f"lib{module}.so"


def forget_extension(module: str) -> None:
    """Drop ``module`` from the process's loaded extensions, so that the next
    :func:`load_extension` loads a rebuilt file (a corrupt entry was replaced)."""
    sys.modules.pop(module, None)


def load_extension(path: Path, module: str):
    """Import the compiled CPython extension ``module`` from ``path`` (once per process)."""
    if module in sys.modules:
        return sys.modules[module]
    spec = importlib.util.spec_from_file_location(module, str(path))
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load extension {module} from {path}")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sys.modules[module] = mod
    return mod


def as_states(x, name: str, n: int) -> tuple[np.ndarray, bool]:
    """``x`` as a C-contiguous float64 array of shape ``(n,)`` or ``(N, n)``; returns
    ``(array, batched)``. Raises a ``ValueError``/``TypeError`` naming ``name``."""
    try:
        a = np.ascontiguousarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be an array of numbers of shape ({n},) or (N, {n})") from None
    if a.ndim == 1 and a.shape[0] == n:
        return a, False
    if a.ndim == 2 and a.shape[1] == n:
        return a, True
    raise ValueError(f"{name} must have shape ({n},) or (N, {n}), got {a.shape}")


def _check_threads(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"threads must be an integer >= 1, got {n!r}")
    return int(n)


def _same(name0: str, a0: np.ndarray, others: list[tuple[str, np.ndarray]]) -> None:
    for name, a in others:
        if a.shape != a0.shape:
            raise ValueError(
                f"{name0} and {name} must have the same shape (one state or the same batch size N), "
                f"got {a0.shape} and {a.shape}"
            )


class NumpyBackend:
    """Kernels executed as generated Python/NumPy code (no compiler needed).

    The generated functions keep every tape variable alive until they return (one ``(N,)``
    array each, ~1000 for the vx300s ``dcg``), so a batch is evaluated in chunks sized to keep
    that working memory under :attr:`WORK_BYTES` whatever ``N`` is; results go straight into
    the returned arrays.
    """

    name = "numpy"
    #: Working memory (beyond the inputs and the returned arrays) one call may use, bytes.
    WORK_BYTES = 16 * 2**20
    _MIN_CHUNK = 64  # below this, Python overhead per chunk dominates

    def __init__(self, source: str, filename: str = "<eom numpy kernels>"):
        ns: dict = {}
        exec(compile(source, filename, "exec"), ns)
        self.n: int = ns["N_JOINTS"]
        self._q0 = np.array(ns["Q0"], dtype=np.float64)
        self._k = ns
        # States per chunk, per kernel: its local variables (tape entries) plus the sin, cos
        # and velocity columns, plus the solve's D and right-hand side (dynamics), in float64.
        self._chunk = {}
        for name in KERNELS:
            per_state = 8 * (ns[f"k_{name}"].__code__.co_nlocals + 8 * self.n + 2 * self.n * self.n)
            self._chunk[name] = max(self._MIN_CHUNK, self.WORK_BYTES // per_state)

    def _sc(self, q: np.ndarray, batched: bool):
        ang = q - self._q0
        s, c = np.sin(ang), np.cos(ang)
        if batched:  # rows of the transposed copy: contiguous (N,) columns
            return list(np.ascontiguousarray(s.T)), list(np.ascontiguousarray(c.T))
        return s.tolist(), c.tolist()

    def _qd(self, qd: np.ndarray | None, batched: bool):
        if qd is None:
            return [0.0] * self.n
        return list(np.ascontiguousarray(qd.T)) if batched else qd.tolist()

    def _shape(self, batched: bool, N: int, mat: bool):
        n = self.n
        return ((N,) if batched else ()) + ((n, n) if mat else (n,))

    def _spans(self, kernel: str, batched: bool, N: int):
        """Slices of the batch to evaluate one after another (one for a single state)."""
        if not batched:
            return [slice(None)]
        step = self._chunk[kernel]
        return [slice(lo, min(N, lo + step)) for lo in range(0, N, step)]

    def _run(self, kernel: str, q: np.ndarray, qd: np.ndarray | None, b: bool, outs: list[np.ndarray]):
        """Evaluate ``k_<kernel>`` chunk by chunk into the pre-zeroed arrays ``outs``."""
        fn = self._k[f"k_{kernel}"]
        for sl in self._spans(kernel, b, len(q)):
            s, c = self._sc(q[sl], b)
            fn(s, c, None if qd is None else self._qd(qd[sl], b), *(o[sl] for o in outs))

    def D(self, q):
        q, b = as_states(q, "q", self.n)
        out = np.zeros(self._shape(b, len(q), True))
        self._run("D", q, None, b, [out])
        return out

    def G(self, q):
        q, b = as_states(q, "q", self.n)
        out = np.zeros(self._shape(b, len(q), False))
        self._run("G", q, None, b, [out])
        return out

    def _two(self, q, qd):
        q, b = as_states(q, "q", self.n)
        qd, _ = as_states(qd, "qd", self.n)
        _same("q", q, [("qd", qd)])
        return q, qd, b

    def _dcg(self, q, qd):
        q, qd, b = self._two(q, qd)
        D = np.zeros(self._shape(b, len(q), True))
        C = np.zeros(self._shape(b, len(q), True))
        G = np.zeros(self._shape(b, len(q), False))
        self._run("dcg", q, qd, b, [D, C, G])
        return D, C, G

    def C(self, q, qd):
        return self._dcg(q, qd)[1]

    def dcg(self, q, qd):
        return self._dcg(q, qd)

    def _dbias(self, q, qd):
        q, qd, b = self._two(q, qd)
        D = np.zeros(self._shape(b, len(q), True))
        h = np.zeros(self._shape(b, len(q), False))
        self._run("dbias", q, qd, b, [D, h])
        return D, h

    def bias(self, q, qd):
        return self._dbias(q, qd)[1]

    def dbias(self, q, qd):
        return self._dbias(q, qd)

    threads = 1

    def set_threads(self, n: int) -> None:
        """Accepted for symmetry with the compiled backend; NumPy code runs on one thread."""
        _check_threads(n)

    def _dynamics(self, q, qd, x, name: str, finish):
        """``finish(D, h, x)`` per chunk, D and h never held for the whole batch."""
        q, qd, b = self._two(q, qd)
        x, _ = as_states(x, name, self.n)
        _same("qd", qd, [(name, x)])
        out = np.empty(self._shape(b, len(q), False))
        fn = self._k["k_dbias"]
        for sl in self._spans("dbias", b, len(q)):
            m = len(q[sl]) if b else 0
            D = np.zeros(self._shape(b, m, True))
            h = np.zeros(self._shape(b, m, False))
            s, c = self._sc(q[sl], b)
            fn(s, c, self._qd(qd[sl], b), D, h)
            out[sl] = finish(D, h, x[sl])
        return out

    def inverse_dynamics(self, q, qd, qdd):
        return self._dynamics(q, qd, qdd, "qdd", lambda D, h, a: np.einsum("...ij,...j->...i", D, a) + h)

    def forward_dynamics(self, q, qd, tau):
        return self._dynamics(q, qd, tau, "tau", lambda D, h, t: np.linalg.solve(D, (t - h)[..., None])[..., 0])


class CtypesBackend:
    """The compiled kernels through ``ctypes`` (when Python's headers are not installed). Its
    methods, one per :data:`~dynamics.eom.c_main.FUNCTIONS` entry, call ``vxp_<name>``."""

    name = "compiled"

    def __init__(self, path: Path):
        lib = ctypes.CDLL(str(path))
        P, L = ctypes.c_void_p, ctypes.c_long
        for cname, _, inputs, outputs in FUNCTIONS.values():
            f = getattr(lib, f"vxp_{cname}")
            f.argtypes = [P] * (len(inputs) + len(outputs)) + [L]
            f.restype = None
        lib.vxp_n.restype = ctypes.c_int
        lib.vxp_get_threads.restype = ctypes.c_int
        lib.vxp_set_threads.argtypes = [ctypes.c_int]
        lib.vxp_set_threads.restype = None
        self._lib = lib
        self.n = int(lib.vxp_n())
        for fn, (cname, _, inputs, outputs) in FUNCTIONS.items():
            setattr(self, fn, self._function(fn, getattr(lib, f"vxp_{cname}"), inputs, outputs))

    @property
    def threads(self) -> int:
        return int(self._lib.vxp_get_threads())

    def set_threads(self, n: int) -> None:
        self._lib.vxp_set_threads(_check_threads(n))

    def _out(self, batched, N, mat):
        n = self.n
        return np.empty(((N,) if batched else ()) + ((n, n) if mat else (n,)))

    def _args(self, names, arrays):
        conv = [as_states(a, nm, self.n) for nm, a in zip(names, arrays)]
        _same(names[0], conv[0][0], [(nm, c[0]) for nm, c in zip(names[1:], conv[1:])])
        q = conv[0][0]
        b = conv[0][1]
        return [c[0] for c in conv], b, (len(q) if b else 1)

    def _function(self, fn: str, cfunc, inputs: tuple[str, ...], outputs: tuple[tuple[str, str], ...]):
        """``fn(*inputs)`` -> its output array (or a tuple of them) through ``cfunc``."""
        def call(*arrays):
            if len(arrays) != len(inputs):
                raise TypeError(f"{fn}() takes {len(inputs)} arguments ({', '.join(inputs)}), got {len(arrays)}")
            ins, b, N = self._args(inputs, arrays)
            outs = [self._out(b, N, kind == "mat") for _, kind in outputs]
            cfunc(*(a.ctypes.data for a in ins), *(o.ctypes.data for o in outs), N)
            return outs[0] if len(outs) == 1 else tuple(outs)

        call.__name__ = fn
        return call


class ExtensionBackend:
    """The compiled kernels as a CPython extension module: its functions are used directly."""

    name = "compiled"

    def __init__(self, module):
        self.module = module
        self.n = None
        for fn in FUNCTIONS:
            setattr(self, fn, getattr(module, fn))

    @property
    def threads(self) -> int:
        return int(self.module.get_threads())

    def set_threads(self, n: int) -> None:
        self.module.set_threads(_check_threads(n))
