"""``derive_eom``: model -> chain -> symbolic EOM -> generated code -> cached numeric functions."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import threading
import time
import warnings
from pathlib import Path
from typing import Mapping, Sequence

import mujoco
import numpy as np

from dynamics.eom import backends as bk
from dynamics.eom.c_main import FUNCTIONS, c_sources_digest
from dynamics.eom.cache import CODE_VERSION, CacheWarning, cache_dir, digest, read_entry, remove_entry, write_entry
from dynamics.eom.chain import Chain, extract_chain
from dynamics.eom.errors import EOMError

__all__ = ["EOM", "EOMError", "derive_eom", "VX300S_ARM_JOINTS", "BACKENDS"]

#: The six arm joints of the vx300s, base to tip (the default joint set).
from assets import ARM_JOINTS as VX300S_ARM_JOINTS  # noqa: E402  (one home: assets)
BACKENDS = ("auto", "compiled", "numpy")

# Fixed test states whose D, C, G are stored with the entry: a loaded binary must reproduce them.
_N_SELFTEST = 3


def _selftest_states(n: int) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(_N_SELFTEST * n, dtype=np.float64).reshape(_N_SELFTEST, n)
    return np.sin(1.3 * k + 0.4) * 2.0, np.cos(0.7 * k + 0.1) * 2.5


class EOM:
    """Numeric equations of motion ``D(q) q̈ + C(q, q̇) q̇ + G(q) = τ`` of a hinge chain.

    Every function accepts one state (arrays of shape ``(n,)``) or a batch (``(N, n)``) and
    returns float64 arrays: ``(n, n)``/``(N, n, n)`` for matrices, ``(n,)``/``(N, n)`` for
    vectors. Units: rad, rad/s, rad/s², N·m, kg·m². Friction and damping are *not* included
    (MuJoCo keeps them in ``qfrc_passive``); ``bias`` matches MuJoCo's ``qfrc_bias``.

    Attributes:
        n: number of joints.
        joint_names: the chain's joints, base to tip (the order of every vector).
        backend: ``"compiled"`` or ``"numpy"`` (the one that runs now: while a background
            build runs (see ``derive_eom``'s ``background``) ``"numpy"``, then ``"compiled"``).
        chain: the extracted :class:`~dynamics.eom.chain.Chain` (masses, frames, armature).
        timings: seconds per stage of this call (``extract``, ``cache``, ``derive``, ...).
        from_cache: whether the kernels came from the on-disk cache.
    """

    def __init__(self, chain: Chain, impl, backend: str, key: str, timings: dict, from_cache: bool,
                 cache_path: Path | None):
        self.chain = chain
        self.n = chain.n
        self.joint_names = chain.joint_names
        self.backend = backend
        self.key = key
        self.timings = timings
        self.from_cache = from_cache
        self.cache_path = cache_path
        self._threads_wanted: int | None = None
        self._build: _BackgroundBuild | None = None
        self._t0 = time.perf_counter()
        # Bind the backend's functions as instance attributes: for the compiled extension the
        # call goes straight to C, with no Python frame in between (matters per control step).
        self._bind(impl, backend)

    def _bind(self, impl, backend: str) -> None:
        self._impl = impl
        for fn in FUNCTIONS:
            setattr(self, fn, getattr(impl, fn))
        self.backend = backend

    def _switch(self, impl, build_timings: dict) -> None:
        """Start using the compiled kernels a background build loaded (called under ``_LOCK``)."""
        self.timings.update(build_timings)
        if self._threads_wanted is not None:
            impl.set_threads(self._threads_wanted)  # set_threads() was called meanwhile
        self._bind(impl, "compiled")  # attribute stores: each caller sees one backend or the other
        self.timings["compiled_ready"] = time.perf_counter() - self._t0

    def wait_compiled(self, timeout: float | None = None) -> bool:
        """Wait (at most ``timeout`` s) for a background build; True if the compiled kernels run
        now. Returns at once when no build runs for this EOM."""
        build = self._build
        if build is not None:
            build.thread.join(timeout)
        return self.backend == "compiled"

    @property
    def threads(self) -> int:
        """Threads a large batch (≥ 4096 states) is split over (compiled backend; default
        ``os.cpu_count()``). Single states and small batches always run on the calling thread."""
        return self._impl.threads

    def set_threads(self, n: int | None = None) -> None:
        """Use ``n`` threads (``None``: ``os.cpu_count()``) for large batches. The setting
        belongs to the loaded kernel library, so it is shared by every EOM of the same model."""
        with _LOCK:  # not between a background build's check of _threads_wanted and its switch
            self._impl.set_threads((os.cpu_count() or 1) if n is None else n)
            self._threads_wanted = n  # for kernels a background build loads later

    # Documented signatures; __init__ replaces them per instance with the backend's functions.
    def D(self, q):  # noqa: D401
        """Mass matrix ``D(q)`` (armature on the diagonal): ``(n, n)`` or ``(N, n, n)``."""
        return self._impl.D(q)

    def C(self, q, qd):
        """Coriolis/centrifugal matrix from the Christoffel symbols: ``(n, n)`` or ``(N, n, n)``."""
        return self._impl.C(q, qd)

    def G(self, q):
        """Gravity torques ``∂P/∂q``: ``(n,)`` or ``(N, n)``."""
        return self._impl.G(q)

    def bias(self, q, qd):
        """``C(q, q̇) q̇ + G(q)`` (MuJoCo's ``qfrc_bias``): ``(n,)`` or ``(N, n)``."""
        return self._impl.bias(q, qd)

    def dcg(self, q, qd):
        """``(D, C, G)`` in one call (shares the kinematics between the three)."""
        return self._impl.dcg(q, qd)

    def dbias(self, q, qd):
        """``(D, C q̇ + G)`` in one call: what a computed-torque controller needs per step."""
        return self._impl.dbias(q, qd)

    def inverse_dynamics(self, q, qd, qdd):
        """Joint torques ``τ = D q̈ + C q̇ + G``: ``(n,)`` or ``(N, n)``."""
        return self._impl.inverse_dynamics(q, qd, qdd)

    def forward_dynamics(self, q, qd, tau):
        """Joint accelerations ``q̈`` solving ``D q̈ = τ − C q̇ − G`` (Cholesky, no inverse)."""
        return self._impl.forward_dynamics(q, qd, tau)

    def symbolic(self):
        """Re-derive and return the :class:`~dynamics.eom.symbolic.SymbolicEOM` (SymPy objects)."""
        from dynamics.eom.symbolic import derive_symbolic

        return derive_symbolic(self.chain)

    def __repr__(self) -> str:
        return f"EOM(n={self.n}, joints={list(self.joint_names)}, backend={self.backend!r})"


def _derive_sources(chain: Chain, module: str, progress: bool, timings: dict) -> tuple[dict, str, dict]:
    """Derive symbolically and generate the C and NumPy sources; returns ({C file: text}, py, info)."""
    t = time.perf_counter()
    # SymPy is imported only here: a cache hit never pays for it.
    from dynamics.eom.codegen import build_kernels, c_sources, numpy_source
    from dynamics.eom.symbolic import derive_symbolic

    timings["import_sympy"] = time.perf_counter() - t

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=6, desc="deriving EOM", unit="stage", leave=False)

    def say(stage: str) -> None:
        if bar is not None:
            bar.set_postfix_str(stage)
            bar.update(1)

    t = time.perf_counter()
    # No ∂D/∂q: the kernels take C from the velocity Jacobian of the momentum-form bias
    # (dynamics.eom.codegen.velocity_jacobian), far less code to derive, print and compile.
    sym = derive_symbolic(chain, christoffel=False, progress=say)
    timings["derive"] = time.perf_counter() - t
    timings.update({f"derive.{k}": v for k, v in sym.timings.items()})
    t = time.perf_counter()
    kernels = build_kernels(sym)
    c_src = c_sources(sym, kernels, module)
    py_src = numpy_source(sym, kernels)
    timings["codegen"] = time.perf_counter() - t
    if bar is not None:
        bar.update(1)
        bar.close()
    info = {
        "tape_size": len(sym.tape.defs),
        "ops": {name: k.ops() for name, k in kernels.items()},
    }
    return c_src, py_src, info


def _scratch_dir(prefix: str) -> Path:
    """A temporary directory for ``cache=False`` builds, removed when the process exits
    (a loaded shared library stays usable after its file is gone)."""
    path = Path(tempfile.mkdtemp(prefix=prefix))
    atexit.register(shutil.rmtree, path, True)
    return path


def _source_meta_validator(n: int):
    """A ``read_entry`` check of a source entry's own fields (see :func:`dynamics.eom.cache.read_entry`)."""

    def check(meta: dict) -> None:
        for fname in ("kernels.c", "kernels_numpy.py"):
            if fname not in meta["files"]:
                raise ValueError(f"meta.json does not list {fname}")
        if not isinstance(meta.get("module"), str) or not meta["module"].isidentifier():
            raise ValueError(f"meta.json field 'module' is not a module name: {meta.get('module')!r:.60}")
        ref = meta.get("selftest")
        if not isinstance(ref, dict):
            raise ValueError("meta.json has no 'selftest' object")
        shapes = {"q": (_N_SELFTEST, n), "qd": (_N_SELFTEST, n), "D": (_N_SELFTEST, n, n),
                  "C": (_N_SELFTEST, n, n), "G": (_N_SELFTEST, n)}
        for field, shape in shapes.items():
            try:
                a = np.array(ref[field], dtype=np.float64)
            except (KeyError, TypeError, ValueError):
                raise ValueError(f"meta.json field 'selftest.{field}' is missing or not numeric") from None
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise ValueError(f"meta.json field 'selftest.{field}' has shape {a.shape}, expected {shape}")

    return check


def _selftest(impl, ref: dict) -> str | None:
    """None if ``impl`` reproduces the stored reference values, else what differs."""
    q, qd = np.array(ref["q"]), np.array(ref["qd"])
    D, C, G = impl.dcg(q, qd)
    for name, got in (("D", D), ("C", C), ("G", G)):
        want = np.array(ref[name])
        if got.shape != want.shape or not np.allclose(got, want, rtol=1e-9, atol=1e-9):
            return f"{name} at the self-test states differs from the derivation's values"
    return None


def derive_eom(
    model: "mujoco.MjModel | str | os.PathLike | None" = None,
    joints: Sequence[str] | None = None,
    *,
    backend: str = "auto",
    qpos_ref: Sequence[float] | None = None,
    fixed: Mapping[str, float] | None = None,
    cache: bool = True,
    cache_root: str | os.PathLike | None = None,
    progress: bool = False,
    background: bool | None = None,
) -> EOM:
    """Derive (or load from the cache) the EOM of a serial hinge chain.

    Args:
        model: ``MjModel`` or MJCF path; default the vx300s arm (``assets`` variant
            ``"arm_torque"``) with ``joints`` defaulting to its six arm joints.
        joints: the chain's hinge joints; default every hinge joint of ``model``.
        backend: ``"compiled"`` (generated C; error if it cannot be built), ``"numpy"`` (no
            compiler), or ``"auto"`` (compiled, else NumPy with a warning saying why).
        qpos_ref: full ``(nq,)`` configuration at which joints outside the chain are frozen
            (default the model's ``qpos0``, with a limited joint whose ``qpos0`` lies outside
            its range at the middle of its range instead: for the vx300s that puts the
            fingers at ±0.039 m, inside [0.021, 0.057]).
        fixed: ``{joint: qpos}`` overrides of single frozen joints, e.g.
            ``{"left_finger": 0.04, "right_finger": -0.04}`` (gripper opening, m); values
            outside a limited joint's range are refused.
        cache: use the on-disk cache (see :mod:`dynamics.eom.cache`).
        cache_root: cache directory (default ``$VIPERX_POUR_CACHE`` or ``~/.cache/viperx-pour``).
        progress: show a progress bar while deriving.
        background: when the C kernels still have to be built, return as soon as the NumPy
            kernels work and build the C kernels in a background thread; the EOM switches to
            them when they are loaded (``eom.backend`` says which runs now;
            :meth:`EOM.wait_compiled` waits). ``None`` (default): on with ``backend="auto"``,
            off otherwise. The two backends agree to ~1e-15, not bit for bit, so a run that
            evaluates the EOM while the build runs is not bitwise reproducible: pass
            ``background=False`` (wait for the build) where it must be. Several calls for the
            same model share one build; a failed build leaves the NumPy kernels serving, with a
            ``RuntimeWarning``. The process waits for a running build before it forks (a
            child then has the compiled kernels) and at exit (so the build lands in the cache).

    Raises:
        EOMError: bad model/joints/options (the message names the problem), or
            ``backend="compiled"`` without a working compiler.
    """
    if backend not in BACKENDS:
        raise EOMError(f"backend must be one of {', '.join(BACKENDS)}; got {backend!r}")
    if background and backend != "auto":
        raise EOMError(f"background=True needs backend='auto' (got {backend!r}): only 'auto' may "
                       "serve the NumPy kernels while the C kernels build")
    if background is None:
        background = backend == "auto"
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if model is None:
        import assets

        model = assets.model_path("arm_torque")
        if joints is None:
            joints = VX300S_ARM_JOINTS
    chain = extract_chain(model, joints, qpos_ref=qpos_ref, fixed=fixed)
    timings["extract"] = time.perf_counter() - t0

    key = cache_key(chain)
    module = f"_eom_{key[:16]}"
    root = cache_dir(cache_root)
    t = time.perf_counter()
    entry = read_entry(root, key, _source_meta_validator(chain.n)) if cache else None
    timings["cache_lookup"] = time.perf_counter() - t
    from_cache = entry is not None
    early = None
    if entry is None and backend in ("auto", "compiled"):
        early = _start_main_build(chain, module, timings, root if cache else None, key)
    handed_over = []
    try:
        return _derive_rest(chain, entry, early, key, module, root, backend, cache, progress, timings, t0,
                            background, handed_over)
    finally:
        if early is not None and not handed_over:  # else the background build cleans up
            _discard_early(early)


def cache_key(chain: Chain) -> str:
    """The cache entry name of ``chain``'s kernels: its fingerprint, :data:`CODE_VERSION` and the
    bytes of the hand-written C (:func:`~dynamics.eom.c_main.c_sources_digest`)."""
    return digest({"chain": chain.fingerprint(), "version": CODE_VERSION, "c_sources": c_sources_digest()})[:24]


def _discard_early(early) -> None:
    early[1].cancel()
    shutil.rmtree(early[0], ignore_errors=True)


def _start_main_build(chain: Chain, module: str, timings: dict, root: Path | None, key: str):
    """Start compiling ``kernels.c`` (which needs no derivation) in a subprocess, so that it
    overlaps the symbolic derivation; ``(folder, EarlyObject, text)``, or None without a
    compiler or when this machine's build is already cached (only the sources were missing)."""
    from dynamics.eom.c_main import c_main_source

    t = time.perf_counter()
    try:
        compiler = bk.find_compiler()
        if root is not None:
            pyext = bk.python_headers() is not None
            if (root / "eom" / f"{key}-build-{bk.build_key(compiler, pyext)}").is_dir():
                return None
    except bk.BuildFailed:
        return None
    folder = Path(tempfile.mkdtemp(prefix="viperx-eom-main-"))
    text = c_main_source(chain.n, module, chain.joint_names)
    (folder / "kernels.c").write_text(text)
    started = (folder, bk.EarlyObject(compiler, folder / "kernels.c", bk.python_headers() is not None), text)
    timings["start_main_build"] = time.perf_counter() - t
    return started


def _derive_rest(chain, entry, early, key, module, root, backend, cache, progress, timings, t0,
                 background=False, handed_over=None) -> "EOM":
    from_cache = entry is not None
    if entry is None:
        c_src, py_src, info = _derive_sources(chain, module, progress, timings)
        t = time.perf_counter()
        numpy_impl = bk.NumpyBackend(py_src)
        q, qd = _selftest_states(chain.n)
        D, C, G = numpy_impl.dcg(q, qd)  # reference values every later load must reproduce
        timings["numpy_load"] = time.perf_counter() - t
        meta = {
            "key": key,
            "joint_names": list(chain.joint_names),
            "source": chain.source,
            "module": module,
            "info": info,
            "timings": {k: v for k, v in timings.items()},
            "selftest": {"q": q.tolist(), "qd": qd.tolist(), "D": D.tolist(), "C": C.tolist(), "G": G.tolist()},
        }
        files = {**c_src, "kernels_numpy.py": py_src}
        t = time.perf_counter()
        if cache:
            try:
                path = write_entry(root, key, files, meta)
            except OSError as exc:
                warnings.warn(f"cannot write the EOM cache under {root} ({exc}); continuing without it",
                              CacheWarning, stacklevel=3)
                cache = False
        if not cache:
            path = _scratch_dir("viperx-eom-")
            for fname, content in files.items():
                (path / fname).write_text(content)
        timings["cache_write"] = time.perf_counter() - t
    else:
        path, meta = entry
        numpy_impl = None

    t = time.perf_counter()
    impl, used = None, "numpy"
    later = None  # the background build's arguments
    flight = _INFLIGHT.get((key, str(root) if cache else None))
    if flight is not None and backend in ("auto", "compiled"):
        if background:  # this model is being built in the background already: share that build
            later = flight
        else:  # wait for it instead of compiling the same kernels a second time
            flight.thread.join()
            impl = flight.impl  # None if it failed: then try here, to raise or warn as usual
            if impl is not None:
                used = "compiled"
    if backend in ("auto", "compiled") and impl is None and later is None:
        try:
            ready = {"kernels.c": early[1]} if early is not None and (path / "kernels.c").read_text() == early[2] else None
            try:
                impl = _compiled(path, meta, root if cache else None, key, timings, ready, build=not background)
                used = "compiled"
            except _BuildNeeded:
                later = (path, meta, root if cache else None, key, ready)
        except bk.BuildFailed as exc:
            if backend == "compiled":
                raise EOMError(f"compiled backend unavailable: {exc}") from None
            why = ("the generated C code did not compile" if isinstance(exc, bk.GeneratedCodeRejected)
                   else "compiled EOM backend unavailable")
            warnings.warn(f"dynamics: {why} ({exc}); using the NumPy "
                          "backend instead (same results, slower)", RuntimeWarning, stacklevel=3)
    if impl is None:
        impl = numpy_impl or bk.NumpyBackend((path / "kernels_numpy.py").read_text(),
                                             str(path / "kernels_numpy.py"))
        problem = _selftest(impl, meta["selftest"])
        if problem:  # the hashes matched, so this means a code bug, not a corrupt file
            raise EOMError(f"NumPy kernels in {path} fail their self-test: {problem}")
    timings["load"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    eom = EOM(chain, impl, used, key, timings, from_cache, path if cache else None)
    eom._t0 = t0
    if isinstance(later, _BackgroundBuild):
        later.attach(eom)
    elif later is not None:
        if handed_over is not None and early is not None:
            handed_over.append(True)
        _BackgroundBuild((key, str(root) if cache else None), later, early).attach(eom)
    return eom


class _BackgroundBuild:
    """One background build of a model's C kernels (``derive_eom(background=True)``, the default
    with ``backend="auto"``), shared by every EOM of that model asking while it runs. When the
    kernels are loaded, every attached EOM switches to them; if the build fails, they stay on
    the NumPy kernels and one ``RuntimeWarning`` says why."""

    def __init__(self, flight_key: tuple, args: tuple, early):
        self.flight_key = flight_key
        self.impl = None
        self.failed: str | None = None
        self.timings: dict[str, float] = {}  # the build's stages ("build": compiler wall time)
        self._eoms: list[EOM] = []
        self._args, self._early = args, early
        # Not a daemon: the interpreter joins it before any atexit hook runs (an atexit join
        # would come too late: weakref finalizers registered after it, such as the build's
        # TemporaryDirectory, run first and delete the folder the compiler writes to).
        self.thread = threading.Thread(target=self._run, name=f"eom-build-{flight_key[0][:8]}", daemon=False)
        with _LOCK:
            _INFLIGHT[flight_key] = self
        self.thread.start()

    def attach(self, eom: EOM) -> None:
        with _LOCK:
            eom._build = self
            if self.impl is not None:
                eom._switch(self.impl, self.timings)
            elif self.failed is None:
                self._eoms.append(eom)

    def _run(self) -> None:
        impl, failed = None, None
        try:
            impl = _compiled(*self._args[:4], self.timings, self._args[4])
        except Exception as exc:  # noqa: BLE001 - whatever went wrong, the NumPy kernels keep serving
            failed = f"{type(exc).__name__}: {exc}"
        finally:
            if self._early is not None:
                _discard_early(self._early)
        with _LOCK:
            self.impl, self.failed = impl, failed
            for eom in self._eoms:
                if impl is not None:
                    eom._switch(impl, self.timings)
            self._eoms.clear()
            _INFLIGHT.pop(self.flight_key, None)
        if failed is not None:
            warnings.warn(f"dynamics: the background build of the compiled EOM backend failed ({failed}); "
                          "staying on the NumPy backend (same results, slower)", RuntimeWarning, stacklevel=2)


#: Serialises switching an EOM to its compiled kernels with set_threads() and with attaching.
_LOCK = threading.Lock()
#: Background builds running now, by (model key, cache root or None for cache=False).
_INFLIGHT: dict[tuple, _BackgroundBuild] = {}


_UNWRITABLE_WARNED: set[str] = set()


def _join_background_builds(timeout: float = 600) -> None:
    """Let running background builds finish before a fork, so that a child process (e.g. a
    vectorised environment) starts with the compiled kernels instead of a copy of an EOM whose
    build thread did not come along. (At exit the interpreter joins them: they are not daemons.)"""
    for build in list(_INFLIGHT.values()):
        if build.thread is not threading.current_thread():
            build.thread.join(timeout)


def _before_fork() -> None:
    _join_background_builds()
    _LOCK.acquire()  # so that no thread holds it mid-update when the child's copy is made


def _after_fork() -> None:
    _LOCK.release()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(before=_before_fork, after_in_parent=_after_fork, after_in_child=_after_fork)


def _warn_unwritable(root: Path, exc: OSError) -> None:
    """Warn (once per cache root and process) that a build cannot be stored in the cache."""
    if str(root) in _UNWRITABLE_WARNED:
        return
    _UNWRITABLE_WARNED.add(str(root))
    warnings.warn(f"cannot write the EOM cache under {root} ({exc}); the compiled kernels are built "
                  "in a temporary folder for this process only", CacheWarning, stacklevel=5)


class _BuildNeeded(Exception):
    """``_compiled(..., build=False)``: the kernels are not built for this machine yet."""


def _compiled(src_dir: Path, meta: dict, root: Path | None, key: str, timings: dict | None = None,
              ready: dict | None = None, build: bool = True):
    """Load (building if needed) the compiled kernels for the entry in ``src_dir``; with
    ``build=False`` raise :class:`_BuildNeeded` instead of building."""
    compiler = bk.find_compiler()
    headers = bk.python_headers()
    pyext = headers is not None
    bkey = bk.build_key(compiler, pyext)
    name = f"{key}-build-{bkey}"
    module = meta["module"]
    libname = bk.library_name(module, pyext)

    def load(path: Path):
        impl = bk.ExtensionBackend(bk.load_extension(path, module)) if pyext else bk.CtypesBackend(path)
        impl.set_threads(os.cpu_count() or 1)
        return impl

    def has_library(build_meta: dict) -> None:
        if libname not in build_meta["files"]:
            raise ValueError(f"meta.json does not list {libname}")

    for attempt in range(2):
        entry = read_entry(root, name, has_library) if root is not None else None
        if entry is None and not build:
            raise _BuildNeeded()
        if entry is None:
            with tempfile.TemporaryDirectory(prefix="viperx-eom-build-") as tmp:
                out = Path(tmp) / libname
                t0 = time.perf_counter()
                bk.compile_c(sorted(src_dir.glob("*.c")), out, module, pyext, compiler,
                             ready=ready if attempt == 0 else None)
                if timings is not None:
                    timings["build"] = time.perf_counter() - t0
                lib_dir = None
                if root is not None:
                    try:
                        lib_dir = write_entry(root, name, {libname: out}, {"compiler": compiler, "pyext": pyext})
                    except OSError as exc:  # a read-only or shared cache without this machine's build
                        _warn_unwritable(root, exc)
                        root = None
                if lib_dir is None:
                    lib_dir = _scratch_dir("viperx-eom-lib-")
                    shutil.copyfile(out, lib_dir / libname)
        else:
            lib_dir = entry[0]
        impl = load(lib_dir / libname)
        problem = _selftest(impl, meta["selftest"])
        if problem is None:
            return impl
        if root is None or attempt == 1:
            raise EOMError(f"compiled kernels in {lib_dir} fail their self-test: {problem}")
        warnings.warn(f"EOM cache entry {lib_dir} is corrupt ({problem}); rebuilding", CacheWarning, stacklevel=4)
        bk.forget_extension(module)
        remove_entry(root, name)
    raise AssertionError("unreachable")
