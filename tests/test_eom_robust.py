"""The EOM under hostile conditions: read-only caches, damaged metadata, constant kernels,
huge NumPy batches and frozen joints outside their range (issue 11, defects 1, 2, 7, 8, 9)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tracemalloc
from pathlib import Path

import mujoco
import numpy as np
import pytest

import assets
from dynamics import EOMError, derive_eom
from dynamics.eom import backends as bk

MODELS = Path(__file__).parent / "models"
SLIDE = MODELS / "bad_slide.xml"  # two hinges: the quickest chain to derive
ROOT = Path(__file__).resolve().parent.parent


def _as_unprivileged(cmd: list[str]) -> list[str]:
    """``cmd`` run so that permission bits apply even to root (CI and this machine run as root)."""
    if os.geteuid() != 0:
        return cmd
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: permission bits cannot be made to apply")
    return ["setpriv", "--bounding-set", "-dac_override,-dac_read_search", *cmd]


def _source_entry(root: Path) -> Path:
    return next(e for e in (root / "eom").iterdir() if "-build-" not in e.name and not e.name.startswith("."))


# ---------------------------------------------------------------- defect 1: read-only cache
def test_read_only_cache_without_this_machines_build(tmp_path):
    """A shared cache holding the derivation but not this machine's build: build elsewhere, warn once."""
    root = tmp_path / "cache"
    derive_eom(SLIDE, joints=["h0", "h1"], cache_root=root, backend="compiled")
    for e in (root / "eom").iterdir():
        if "-build-" in e.name:
            shutil.rmtree(e)  # another machine's cache: no build of ours in it
    for p in [root, *root.rglob("*")]:
        p.chmod(p.stat().st_mode & ~0o222)
    code = (
        "import warnings; warnings.simplefilter('always')\n"
        "from dynamics import derive_eom\n"
        f"for _ in range(2):\n"
        f"    e = derive_eom({str(SLIDE)!r}, joints=['h0', 'h1'], cache_root={str(root)!r})\n"
        "print('backend', e.wait_compiled(300) and e.backend, e.D([0.3, -0.2])[0, 0])\n"
    )
    try:
        res = subprocess.run(_as_unprivileged([sys.executable, "-c", code]), cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
    finally:
        for p in [root, *root.rglob("*")]:
            p.chmod(p.stat().st_mode | 0o200)
    assert res.returncode == 0, res.stderr
    assert "backend compiled" in res.stdout
    assert res.stderr.count("cannot write the EOM cache") == 1, res.stderr
    assert "temporary folder" in res.stderr
    assert not any("-build-" in e.name for e in (root / "eom").iterdir())  # nothing was written


# ---------------------------------------------------------------- defect 2: constant outputs
def test_constant_kernel_outputs_compile(tmp_path):
    """One joint: D[0, 0] is a constant, which the C printer must broadcast to a vector."""
    eom = derive_eom(joints=["waist"], backend="compiled", cache_root=tmp_path)
    assert eom.backend == "compiled"
    m = assets.load_model("arm_torque")
    d = mujoco.MjData(m)
    for name, value in eom.chain.fixed.items():
        d.qpos[m.jnt_qposadr[m.joint(name).id]] = value
    d.qpos[m.jnt_qposadr[m.joint("waist").id]] = 0.7
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    v = m.jnt_dofadr[m.joint("waist").id]
    q = np.full((5, 1), 0.7)  # a batch (several lanes) and one state
    np.testing.assert_allclose(eom.D(q)[:, 0, 0], M[v, v], atol=1e-12)
    np.testing.assert_allclose(eom.dcg(q[0], q[0])[0], [[M[v, v]]], atol=1e-12)
    np.testing.assert_allclose(eom.G(q)[:, 0], 0.0, atol=1e-12)  # vertical axis: no gravity torque


def test_rejected_generated_code_is_not_called_a_missing_compiler(tmp_path):
    src = tmp_path / "bad.c"
    src.write_text("typedef double vd __attribute__((vector_size(32)));\nvoid f(void) { const vd o = 0.5; (void)o; }\n")
    compiler = bk.find_compiler()
    with pytest.raises(bk.GeneratedCodeRejected, match=r"compiler works but rejected the generated EOM code"):
        bk.compile_c(src, tmp_path / "bad.so", "bad", False, compiler)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.c"]  # the probe cleaned up


# ---------------------------------------------------------------- defect 7: damaged metadata
def _set(field, value):
    def edit(meta):
        meta[field] = value
    return edit


def _drop(field):
    def edit(meta):
        del meta[field]
    return edit


@pytest.mark.parametrize("edit", [
    _set("files", None),
    _drop("selftest"),
    _set("files", ["kernels.c"]),
    _set("selftest", {"q": [[0.0]], "qd": [], "D": [], "C": [], "G": []}),
    _set("module", None),
    lambda meta: meta["selftest"].pop("D"),
    lambda meta: meta.clear(),
], ids=["files-null", "no-selftest", "files-list", "selftest-shapes", "module-null", "selftest-no-D", "empty"])
def test_malformed_metadata_is_rebuilt(tmp_path, edit):
    good = derive_eom(SLIDE, joints=["h0", "h1"], cache_root=tmp_path, backend="numpy")
    meta_path = _source_entry(tmp_path) / "meta.json"
    meta = json.loads(meta_path.read_text())
    edit(meta)
    meta_path.write_text(json.dumps(meta))
    with pytest.warns(UserWarning, match=r"corrupt"):
        again = derive_eom(SLIDE, joints=["h0", "h1"], cache_root=tmp_path, backend="numpy")
    assert not again.from_cache
    q = np.array([0.3, -0.2])
    np.testing.assert_allclose(again.D(q), good.D(q), atol=1e-14)
    assert derive_eom(SLIDE, joints=["h0", "h1"], cache_root=tmp_path, backend="numpy").from_cache


def test_malformed_build_metadata_is_rebuilt(tmp_path):
    derive_eom(SLIDE, joints=["h0", "h1"], cache_root=tmp_path, backend="compiled")
    build = next(e for e in (tmp_path / "eom").iterdir() if "-build-" in e.name)
    meta = json.loads((build / "meta.json").read_text())
    meta["files"] = None  # hand-damaged: AttributeError before issue 11
    (build / "meta.json").write_text(json.dumps(meta))
    with pytest.warns(UserWarning, match=r"corrupt"):
        again = derive_eom(SLIDE, joints=["h0", "h1"], cache_root=tmp_path, backend="compiled")
    assert again.backend == "compiled"


# ---------------------------------------------------------------- defect 8: NumPy batch memory
def test_numpy_backend_working_memory_is_bounded(tmp_path):
    """Working memory beyond inputs and results stays under 64 MB (unchunked: ~8 KB a state)."""
    eom = derive_eom(backend="numpy", cache_root=tmp_path)
    N = 12_000  # unchunked this needs ~100 MB of temporaries
    rng = np.random.default_rng(0)
    q, qd = rng.uniform(-2, 2, (N, 6)), rng.uniform(-2, 2, (N, 6))
    ref = [a[:7] for a in eom.dcg(q[:7], qd[:7])]
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        D, C, G = eom.dcg(q, qd)
        peak = tracemalloc.get_traced_memory()[1] - base
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        qdd = eom.forward_dynamics(q, qd, qd)
        peak_fd = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    returned = D.nbytes + C.nbytes + G.nbytes
    assert returned == 624 * N
    assert peak - returned < 64 * 2**20, f"dcg used {(peak - returned) / 2**20:.0f} MB beyond its results"
    assert peak_fd - qdd.nbytes < 64 * 2**20, f"forward_dynamics used {(peak_fd - qdd.nbytes) / 2**20:.0f} MB"
    for x, y in zip((D[:7], C[:7], G[:7]), ref):  # chunk boundaries change nothing
        np.testing.assert_array_equal(x, y)
    np.testing.assert_allclose(eom.inverse_dynamics(q, qd, qdd), qd, atol=1e-8)


# ---------------------------------------------------------------- defect 9: frozen joints' range
@pytest.mark.parametrize("fixed, match", [
    ({"left_finger": 40, "right_finger": -40}, r"value 40 for 'left_finger' lies outside the joint's range \[0.021, 0.057\] m"),
    ({"right_finger": 0.03}, r"value 0.03 for 'right_finger' lies outside the joint's range \[-0.057, -0.021\] m"),
])
def test_fixed_outside_the_range_is_refused(tmp_path, fixed, match):
    with pytest.raises(EOMError, match=match):
        derive_eom(fixed=fixed, cache_root=tmp_path)


def test_default_freezes_the_fingers_inside_their_range():
    from dynamics.eom.chain import extract_chain

    m = assets.load_model("arm_torque")
    chain = extract_chain(m, ["waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate"])
    for name in ("left_finger", "right_finger"):
        lo, hi = m.jnt_range[m.joint(name).id]
        assert lo <= chain.fixed[name] <= hi, (name, chain.fixed[name])
    # the range's ends are accepted as given
    edge = extract_chain(m, ["waist"], fixed={"left_finger": 0.057, "right_finger": -0.021})
    assert edge.fixed["left_finger"] == 0.057 and edge.fixed["right_finger"] == -0.021


# ---------------------------------------------------------------- cold start: segments, background build
SKEW = MODELS / "skew_chain.xml"
ARM7 = ROOT / "bench" / "models" / "arm7_oblique.xml"


def test_kernels_split_into_many_segments_give_the_same_numbers(tmp_path, monkeypatch):
    from dynamics.eom import codegen

    monkeypatch.setattr(codegen, "SEGMENT_CHARS", 1500)  # every kernel in several files
    eom = derive_eom(SKEW, backend="compiled", cache_root=tmp_path)
    segs = sorted(p.name for p in eom.cache_path.glob("seg_*.c"))
    assert sum(name.startswith("seg_dcg_") for name in segs) >= 3, segs
    ref = derive_eom(SKEW, backend="numpy", cache_root=tmp_path)
    rng = np.random.default_rng(5)
    q, qd = rng.uniform(-2, 2, (37, 4)), rng.uniform(-3, 3, (37, 4))  # not a multiple of the lanes
    for x, y in zip(eom.dcg(q, qd), ref.dcg(q, qd)):
        np.testing.assert_allclose(x, y, atol=1e-12)
    for x, y in zip(eom.dbias(q[0], qd[0]), ref.dbias(q[0], qd[0])):
        np.testing.assert_allclose(x, y, atol=1e-12)
    np.testing.assert_allclose(eom.forward_dynamics(q, qd, qd), ref.forward_dynamics(q, qd, qd), atol=1e-9)


def test_background_build_serves_numpy_then_switches(tmp_path):
    eom = derive_eom(SKEW, cache_root=tmp_path, background=True)
    q, qd = np.full(4, 0.3), np.full(4, -0.5)
    first = eom.dcg(q, qd)  # usable at once, whichever backend runs
    eom.set_threads(1)  # kept for the compiled kernels when they arrive
    assert eom.wait_compiled(timeout=300) and eom.backend == "compiled"
    assert eom.threads == 1
    for x, y in zip(first, eom.dcg(q, qd)):
        np.testing.assert_allclose(x, y, atol=1e-12)
    assert "compiled_ready" in eom.timings and eom.timings["compiled_ready"] >= eom.timings["total"]
    again = derive_eom(SKEW, cache_root=tmp_path, background=True)  # built now: no background work
    assert again.backend == "compiled" and again.wait_compiled(timeout=0)
    with pytest.raises(EOMError, match=r"background=True needs backend='auto'"):
        derive_eom(SKEW, cache_root=tmp_path, background=True, backend="compiled")


def test_background_build_without_a_compiler_stays_on_numpy(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.warns(RuntimeWarning, match=r"using the NumPy backend"):
        eom = derive_eom(SLIDE, joints=["h0", "h1"], cache_root=tmp_path, background=True)
    assert not eom.wait_compiled(timeout=60) and eom.backend == "numpy"


def test_seven_joint_bench_model_matches_mujoco(tmp_path):
    """The cold-start benchmark's 7-joint arm (oblique axes, full inertia tensors) is a valid EOM case."""
    from dynamics.eom.check import compare

    m = mujoco.MjModel.from_xml_path(str(ARM7))
    assert m.njnt == 7 and np.abs(m.body_iquat[1:] - [1, 0, 0, 0]).max() > 0.1  # principal axes rotated
    eom = derive_eom(ARM7, backend="numpy", cache_root=tmp_path)
    res = compare(ARM7, eom, count=200)
    assert res.d_vs_mujoco <= 1e-9 and res.bias_vs_mujoco <= 1e-9, res


# ---------------------------------------------------------------- background build (the default)
def _gated_compiler(tmp_path: Path, fail_segments: bool = False) -> tuple[Path, Path, Path]:
    """A ``$CC`` that logs every compile and holds it until the file ``gate`` exists (so a test
    decides when a background build may finish, with no timing assumptions); with
    ``fail_segments`` it rejects the generated kernel files. Returns (cc, gate, log)."""
    gate, log, cc = tmp_path / "gate", tmp_path / "cc.log", tmp_path / "cc"
    real = bk.find_compiler()
    fail = 'case "$*" in *seg_*) exit 1;; esac\n' if fail_segments else ""
    cc.write_text("#!/bin/sh\n"
                  'case " $* " in *" -c "*)\n'
                  f'  while [ ! -e "{gate}" ]; do sleep 0.02; done\n'
                  f'  echo "$*" >> "{log}"\n'
                  f"  {fail}"
                  ";; esac\n"
                  f'exec "{real}" "$@"\n')
    cc.chmod(0o755)
    return cc, gate, log


@pytest.fixture
def gated_cc(tmp_path, monkeypatch):
    """``$CC`` set to :func:`_gated_compiler`; the gate is opened at teardown whatever happened,
    so that no build thread is left waiting at it (the process would not exit)."""
    cc, gate, log = _gated_compiler(tmp_path)
    monkeypatch.setenv("CC", str(cc))
    yield gate, log
    gate.touch()


def test_background_is_the_default_and_calls_share_one_build(tmp_path, gated_cc):
    gate, log = gated_cc
    ref = derive_eom(SKEW, backend="numpy", cache_root=tmp_path / "ref")
    eom = derive_eom(SKEW, cache_root=tmp_path / "c")  # backend="auto": background by default
    assert eom.backend == "numpy"  # the compiler is held at the gate: nothing can be loaded yet
    q, qd = np.full(4, 0.4), np.full(4, -0.6)
    np.testing.assert_array_equal(eom.dbias(q, qd)[1], ref.dbias(q, qd)[1])  # the NumPy kernels serve
    second = derive_eom(SKEW, cache_root=tmp_path / "c")  # same model while the build runs
    assert second.backend == "numpy"
    gate.touch()
    assert eom.wait_compiled(timeout=300) and second.wait_compiled(timeout=300)
    assert eom.backend == second.backend == "compiled"
    for x, y in zip(eom.dcg(q, qd), ref.dcg(q, qd)):
        np.testing.assert_allclose(x, y, atol=1e-12)
    compiles = log.read_text().splitlines()
    assert sum("seg_D_0.c" in line for line in compiles) == 1, compiles  # one build for both
    assert derive_eom(SKEW, cache_root=tmp_path / "c", background=False).backend == "compiled"


def test_blocking_call_waits_for_a_running_background_build(tmp_path, gated_cc):
    gate, log = gated_cc
    first = derive_eom(SLIDE, joints=["h0", "h1"], cache_root=tmp_path)
    assert first.backend == "numpy"
    import threading

    threading.Timer(0.3, gate.touch).start()
    blocking = derive_eom(SLIDE, joints=["h0", "h1"], cache_root=tmp_path, background=False)
    assert blocking.backend == "compiled" and first.wait_compiled(timeout=300)
    compiles = log.read_text().splitlines()
    assert sum("seg_D_0.c" in line for line in compiles) == 1, compiles  # not built twice


def test_failed_background_build_warns_and_numpy_keeps_serving(tmp_path, monkeypatch):
    cc, gate, _ = _gated_compiler(tmp_path, fail_segments=True)
    gate.touch()
    monkeypatch.setenv("CC", str(cc))
    ref = derive_eom(SLIDE, joints=["h0", "h1"], cache_root=tmp_path / "ref", backend="numpy")
    with pytest.warns(RuntimeWarning, match=r"(?s)background build of the compiled EOM backend failed .*staying on the NumPy"):
        eom = derive_eom(SLIDE, joints=["h0", "h1"], cache_root=tmp_path / "c")
        assert not eom.wait_compiled(timeout=300)
    assert eom.backend == "numpy"
    q = np.array([[0.3, -0.2], [1.0, 0.5]])
    np.testing.assert_array_equal(eom.D(q), ref.D(q))
    assert not any("-build-" in e.name for e in (tmp_path / "c" / "eom").iterdir())  # no build cached


def test_fork_waits_for_the_background_build(tmp_path, gated_cc):
    """A child forked while the build runs (SubprocVecEnv's default on Linux) gets the compiled
    kernels: a fork does not copy the build thread, so without waiting it would stay on NumPy."""
    import multiprocessing as mp
    import threading

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("no fork on this platform")
    gate, _ = gated_cc
    eom = derive_eom(SLIDE, joints=["h0", "h1"], cache_root=tmp_path)
    assert eom.backend == "numpy"
    threading.Timer(0.3, gate.touch).start()  # the fork below must wait for this
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_report_backend, args=(eom, child))
    proc.start()
    got = parent.recv()
    proc.join(60)
    assert got == "compiled" and eom.backend == "compiled"


def _report_backend(eom, conn) -> None:
    conn.send(eom.backend)
    conn.close()


# ---------------------------------------------------------------- hand-written C: package data, cache key
def test_hand_written_c_is_shipped_and_in_the_cache_key(tmp_path, monkeypatch):
    """Every hand-written C file is package data, and editing one changes the cache key (so an
    edited runtime is built afresh instead of meeting a stale cached build)."""
    import fnmatch
    import tomllib

    from dynamics.eom import c_main
    from dynamics.eom.chain import extract_chain
    from dynamics.eom.derive import VX300S_ARM_JOINTS, cache_key

    repo = Path(__file__).resolve().parents[1]
    globs = tomllib.loads((repo / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["dynamics.eom"]
    for name in c_main.C_SOURCES:
        assert any(fnmatch.fnmatch(f"csrc/{name}", g) for g in globs), f"csrc/{name} is not package data"
        assert (repo / "dynamics" / "eom" / "csrc" / name).is_file()

    chain = extract_chain(assets.model_path("arm_torque"), VX300S_ARM_JOINTS)
    key = cache_key(chain)
    copy = tmp_path / "csrc"
    shutil.copytree(repo / "dynamics" / "eom" / "csrc", copy)
    monkeypatch.setattr(c_main, "_csrc", lambda: copy)
    assert cache_key(chain) == key  # same bytes, same key
    runtime = copy / "runtime.c"
    runtime.write_text(runtime.read_text().replace("VXP_MIN_PER_THREAD 2048", "VXP_MIN_PER_THREAD 1024"))
    edited = cache_key(chain)
    assert edited != key
    # The function table is written into kernels.c (functions.h), so it is part of the key too.
    monkeypatch.setattr(c_main, "FUNCTIONS", dict(reversed(list(c_main.FUNCTIONS.items()))))
    assert cache_key(chain) != edited


def test_the_c_runtime_follows_the_function_table(tmp_path):
    """The generated kernels.c, as the compiler sees it, exports ``vxp_<c name>`` with one
    pointer per input and output, and its CPython method table names the same functions, in the
    order of ``c_main.FUNCTIONS``; the hand-written runtime.c names none of them (the table, written
    into kernels.c as an X-macro, drives it)."""
    import re

    from dynamics.eom import c_main

    try:
        compiler = bk.find_compiler()
    except bk.BuildFailed as exc:
        pytest.skip(str(exc))
    # Preprocess only (cc -E), with empty stand-ins for Python.h and NumPy's header so that the
    # CPython part expands too and METH_VARARGS stays readable.
    (tmp_path / "numpy").mkdir()
    (tmp_path / "Python.h").write_text("")
    (tmp_path / "numpy" / "arrayobject.h").write_text("")
    src = tmp_path / "kernels.c"
    src.write_text(c_main.c_main_source(3, "_eom_probe", ["a", "b", "c"]))
    text = subprocess.run([compiler, "-E", "-P", "-DVXP_PYEXT", f"-I{tmp_path}", str(src)], capture_output=True,
                          text=True, check=True).stdout
    exports = {m.group(1): m.group(2).count("double *") for m in re.finditer(r"void vxp_(\w+)\(([^)]*)\)", text)
               if "visibility" in text[max(0, m.start() - 60):m.start()]}
    methods = re.findall(r'\{"(\w+)", py_\w+, METH_VARARGS', text)
    assert methods == list(c_main.FUNCTIONS)
    runtime = c_main.c_file("runtime.c")
    for cname, kernel, inputs, outputs in c_main.FUNCTIONS.values():
        assert kernel in c_main.KERNELS
        assert exports.get(cname) == len(inputs) + len(outputs), cname
        assert f"vxp_{cname}(" not in runtime and f"py_{cname}" not in runtime, cname
