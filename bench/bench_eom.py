"""Benchmark of the symbolic EOM: derivation, cache, single-state and batched evaluation.

Everything is measured in the same run on the same machine and printed with ratios::

    python -m bench.bench_eom                      # full run (~5 min on 2 busy cores)
    python -m bench.bench_eom --cap 30 --markdown docs/eom_bench.md --json out/eom_bench.json
    python -m bench.bench_eom --cold-only --cold-runs 5     # the cold-start table only (issue 11)

* cold derivation (fresh process, empty cache) of D, C (full matrix) and G for the 6-DOF vx300s
  arm, against the old code's 17 minutes and against a naive SymPy pipeline (sin/cos functions,
  explicit trees, everything expanded, then ``simplify``), run in a subprocess killed at ``--cap``;
* the old code's ideas and ours switched off one at a time (each in its own capped subprocess);
* a cache hit (fresh process, warm cache);
* single-state D, C, G from Python against MuJoCo (``mj_forward`` + ``mj_fullM``) and Pinocchio
  (``crba``, ``computeCoriolisMatrix``, ``computeGeneralizedGravity`` on the same MJCF);
* batched evaluation per state at N = 100 000.

Timings are best-of-``--repeat`` (the machine is shared; the minimum is the least disturbed).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
import timeit
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OLD_CODE_S = 17 * 60.0  # the old SymPy code after its best optimisation
OLD_EVAL_S_PER_S = 1.6  # old evaluation cost per second of recorded data (later 9 % of that)
TARGETS = {"cold": 5.0, "hit": 0.5, "batch_us": 0.3}
ARM = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
#: Reference builds of the kernel speed comparison: before the cold-start work (one file, -O3)
#: and the build plan of the previous cold-start session (segments, -O2 dcg, Christoffel C).
KERNEL_REFS = ("3db58a2", "d10a1f1")
CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _py(code: str, cap: float, env: dict | None = None) -> tuple[dict | None, float, str]:
    """Run ``code`` in a fresh interpreter; it prints one JSON line last. Killed after ``cap`` s
    (subprocess timeout: portable, unlike signal.alarm). Returns (result or None, wall, note)."""
    t = time.perf_counter()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=cap,
                             cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})
    except subprocess.TimeoutExpired:
        return None, time.perf_counter() - t, f"> {cap:.0f} s (killed)"
    wall = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        return None, wall, "failed: " + res.stderr.strip().splitlines()[-1][:200]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    # CPU seconds of the child and everything it waited for (the C compiler included)
    out["process_cpu"] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    out["process_wall"] = wall
    return out, wall, ""


_DERIVE = """
import json, time
t0 = time.perf_counter()
import assets
from dynamics.eom.chain import extract_chain
from bench.naive_derive import DeriveOptions, derive_variant
t1 = time.perf_counter(); c1 = time.process_time()
chain = extract_chain(assets.model_path("arm_torque"), {joints!r})
sym = derive_variant(chain, DeriveOptions(**{opts!r}))
t2 = time.perf_counter(); c2 = time.process_time()
print(json.dumps({{"import": t1 - t0, "derive": t2 - t1, "derive_cpu": c2 - c1, "stages": sym.timings}}))
"""

_COLD = """
import json, resource, time, warnings
t0 = time.perf_counter()
from dynamics import derive_eom
t1 = time.perf_counter(); c1 = time.process_time(); r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
eom = derive_eom(cache_root={root!r}, backend={backend!r})
t2 = time.perf_counter(); c2 = time.process_time(); r2 = resource.getrusage(resource.RUSAGE_CHILDREN)
cc = (r2.ru_utime - r1.ru_utime) + (r2.ru_stime - r1.ru_stime)
print(json.dumps({{"import": t1 - t0, "call": t2 - t1, "call_cpu": c2 - c1 + cc, "compiler_cpu": cc,
                  "from_cache": eom.from_cache, "backend": eom.backend, "timings": eom.timings}}))
"""


_COLD_STAGES = """
import json, resource, time
t0 = time.perf_counter()
import dynamics
t1 = time.perf_counter()
background = {background!r}
eom = dynamics.derive_eom({model!r}, cache_root={root!r}, **({{}} if background else {{"background": False}}))
t2 = time.perf_counter()
cpu2 = time.process_time()  # this process, all threads, since it started (interpreter start-up included)
serving = eom.backend
compiled = eom.wait_compiled()
t3 = time.perf_counter()
r = resource.getrusage(resource.RUSAGE_CHILDREN)  # the compilers (kernels.c's early build included)
print(json.dumps({{"import": t1 - t0, "call": t2 - t1, "compiled_after": t3 - t0, "timings": eom.timings, "n": eom.n,
                  "backend": serving, "compiled": compiled, "from_cache": eom.from_cache, "cpu_evaluable": cpu2,
                  "compiler_cpu": r.ru_utime + r.ru_stime}}))
"""

#: (label, MJCF or None for the vx300s default, target s) of the cold-start table (issue 11).
COLD_MODELS = (("vx300s arm (6 joints)", None, 2.0),
               ("bench/models/arm7_oblique.xml (7 joints)", str(ROOT / "bench" / "models" / "arm7_oblique.xml"), 4.0))


def bench_cold_start(runs: int, log) -> list[dict]:
    """First ``derive_eom()`` in a fresh process with an empty cache, by stage, ``runs`` times per
    model and mode (the default, which builds the C kernels in the background, and
    ``background=False``, which waits for them), the modes interleaved."""
    rows = []
    for label, model, target in COLD_MODELS:
        for r in range(2 * runs):
            background = bool(r % 2)
            log(f"cold start {label}{'' if background else ' (background=False)'}: run {r // 2 + 1}/{runs}")
            with tempfile.TemporaryDirectory(prefix="bench-eom-cold-") as tmp:
                res, wall, note = _py(_COLD_STAGES.format(model=model, root=tmp, background=background), 300)
            if res is None:
                raise SystemExit(f"cold start of {label} failed: {note}")
            t = res["timings"]
            symbolic = sum(t.get(k, 0.0) for k in ("extract", "cache_lookup", "start_main_build", "import_sympy",
                                                    "derive", "codegen", "numpy_load", "cache_write"))
            rows.append({"model": label, "background": background, "compiled_after": res["compiled_after"],
                         "n": res["n"], "target": target, "import": res["import"],
                         "symbolic": symbolic, "sympy_import": t.get("import_sympy", 0.0),
                         "derivation": t.get("derive", 0.0) + t.get("codegen", 0.0),
                         "build": t.get("build", 0.0), "load": t["load"] - t.get("build", 0.0),
                         "total": res["import"] + res["call"], "process_wall": res["process_wall"],
                         "process_cpu": res["process_cpu"], "backend": res["backend"],
                         "cpu_evaluable": res["cpu_evaluable"], "compiler_cpu": res["compiler_cpu"],
                         "compiled": res["compiled"], "load_avg": os.getloadavg()[0]})
    return rows


def render_cold(rows: list[dict]) -> str:
    """The cold-start table: per model and mode, the median (and best) of each stage over the runs.

    "until evaluable" is import + ``derive_eom()`` returning (default: with the NumPy kernels
    serving, the C build running in the background; ``background=False``: with the compiled
    kernels loaded); "until compiled" is until the compiled kernels are loaded. Wall times count
    the time other users of the machine hold the cores; the CPU columns do not: "process CPU" is
    the benchmarked process's own CPU time until ``derive_eom()`` returned (all its threads, the
    interpreter's start-up and imports included), "compiler CPU" the compilers' (all files)."""
    L = ["| First `derive_eom()`, fresh process, empty cache | runs | import | symbolic (SymPy import; "
         "derivation + code generation) | until evaluable, wall (median / best) | process CPU until evaluable "
         "| C build, wall | until compiled, wall | compiler CPU | target (until evaluable) | load avg |",
         "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|"]
    for label, _, target in COLD_MODELS:
        for background in (True, False):
            rs = [r for r in rows if r["model"] == label and r["background"] == background]
            if not rs:
                continue
            med = {k: statistics.median(r[k] for r in rs) for k in (
                "import", "symbolic", "sympy_import", "derivation", "build", "total", "compiled_after",
                "cpu_evaluable", "compiler_cpu", "load_avg")}
            best = min(r["total"] for r in rs)
            wall = "met" if med["total"] <= target else ("met by the best run" if best <= target else "missed")
            # waiting for the build: its compilers are on the critical path too, at best shared
            # evenly by the cores (a lower bound for an otherwise idle machine)
            cpu_path = med["cpu_evaluable"] + (0.0 if background else med["compiler_cpu"] / CORES)
            cpu = "met" if cpu_path <= target else "missed"
            extra = "" if background else f" + {med['compiler_cpu'] / CORES:.2f} s (compilers ÷ {CORES} cores)"
            mode = "default (C build in the background)" if background else "background=False (waits for the build)"
            L.append(f"| {label}, {mode} | {len(rs)} | {med['import']:.2f} s | {med['symbolic']:.2f} s "
                     f"({med['sympy_import']:.2f}; {med['derivation']:.2f}) | {med['total']:.2f} / {best:.2f} s | "
                     f"{med['cpu_evaluable']:.2f} s{extra} | {med['build']:.2f} s | {med['compiled_after']:.2f} s | "
                     f"{med['compiler_cpu']:.2f} s | ≤ {target:g} s: wall {wall}, CPU {cpu} | {med['load_avg']:.1f} |")
    return "\n".join(L)


# ----------------------------------------------------------------------------- kernel speed vs references
_BUILD_ONE = """
import json, sys
from pathlib import Path
from dynamics import derive_eom
eom = derive_eom({model!r}, cache_root={root!r}, backend="compiled")
lib = next(p for p in Path({root!r}).glob("eom/*-build-*/*.so"))
print(json.dumps({{"lib": str(lib), "n": eom.n, "build": eom.timings.get("build")}}))
"""

#: ctypes signatures of the exported batch entry points: (pointer arguments: inputs, outputs).
_VXP = {"D": (("q",), ("mat",)), "G": (("q",), ("vec",)), "C": (("q", "qd"), ("mat",)),
        "bias": (("q", "qd"), ("vec",)), "dcg": (("q", "qd"), ("mat", "mat", "vec")),
        "dbias": (("q", "qd"), ("mat", "vec"))}


def _tree(ref: str, dest: Path) -> Path:
    """The source tree of git commit ``ref`` (``git archive``) under ``dest``, or ``.`` for this one."""
    if ref == ".":
        return ROOT
    out = dest / ref
    out.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref], capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(out)], input=archive, check=True)
    return out


def bench_kernel_speed(refs: list[str], N: int, rounds: int, log) -> dict:
    """Batch kernel speed (CPU µs per state, one thread) of this tree's build against the builds of
    the git commits ``refs``, all loaded in one process through ``ctypes`` and timed in
    interleaved rounds: every round times every kernel of every build once, in a shuffled order,
    so that the machine's load hits all builds alike. Per pair: the ratio this ÷ reference in
    each round, summarised by its median and its spread over the rounds."""
    import ctypes
    import random

    variants = [*refs, "."]
    out: dict = {"N": N, "rounds": rounds, "refs": {}, "models": {}}
    with tempfile.TemporaryDirectory(prefix="bench-eom-kspeed-") as tmp:
        trees = {v: _tree(v, Path(tmp) / "trees") for v in variants}
        for v in refs:
            out["refs"][v] = subprocess.run(["git", "-C", str(ROOT), "rev-parse", v], capture_output=True,
                                            text=True).stdout.strip()
        rng = np.random.default_rng(0)
        shuffle = random.Random(0)
        for label, model, _ in COLD_MODELS:
            libs = {}
            for v in variants:
                log(f"kernel speed {label}: building {v if v != '.' else 'this tree'}")
                root = Path(tmp) / f"cache-{len(libs)}-{label[:6]}"
                code = _BUILD_ONE.format(model=model, root=str(root))
                res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=trees[v],
                                     env={**os.environ, "PYTHONPATH": str(trees[v])}, timeout=600)
                if res.returncode != 0:
                    raise SystemExit(f"building {v} failed: {res.stderr.strip()[-500:]}")
                info = json.loads(res.stdout.strip().splitlines()[-1])
                lib = ctypes.CDLL(info["lib"])
                lib.vxp_set_threads.argtypes = [ctypes.c_int]
                lib.vxp_set_threads(1)
                libs[v] = (lib, info)
            n = next(iter(libs.values()))[1]["n"]
            Q, QD = rng.uniform(-2, 2, (N, n)), rng.uniform(-3, 3, (N, n))
            bufs = {"mat": [np.empty((N, n, n)) for _ in range(3)], "vec": [np.empty((N, n)) for _ in range(3)]}

            def call(lib, fn):
                ins, outs = _VXP[fn]
                used = {"mat": 0, "vec": 0}
                ptrs = [Q.ctypes.data] + ([QD.ctypes.data] if "qd" in ins else [])
                arrays = []
                for kind in outs:
                    arrays.append(bufs[kind][used[kind]])
                    used[kind] += 1
                f = getattr(lib, f"vxp_{fn}")
                f.restype = None
                args = [ctypes.c_void_p(p) for p in ptrs + [a.ctypes.data for a in arrays]] + [ctypes.c_long(N)]
                return lambda: f(*args), arrays

            # the builds must compute the same thing before their speed is compared
            ref_vals = {}
            for v, (lib, _) in libs.items():
                for fn in _VXP:
                    go, arrays = call(lib, fn)
                    go()
                    vals = [a.copy() for a in arrays]
                    if fn in ref_vals:
                        err = max(float(np.abs(x - y).max()) for x, y in zip(vals, ref_vals[fn]))
                        if err > 1e-8:
                            raise SystemExit(f"{label}: {fn} of {v} differs from {variants[0]} by {err:.2e}")
                    else:
                        ref_vals[fn] = vals
            times = {v: {fn: [] for fn in _VXP} for v in variants}
            jobs = [(v, fn, call(libs[v][0], fn)[0]) for v in variants for fn in _VXP]
            log(f"kernel speed {label}: {rounds} interleaved rounds, N = {N}")
            for _ in range(rounds):
                shuffle.shuffle(jobs)
                for v, fn, go in jobs:
                    # CPU time of this thread (the kernels run on it alone): time the machine's
                    # other users take is not counted, their effect on caches and clocks is;
                    # the best of 3 calls in a row.
                    best = float("inf")
                    for _ in range(3):
                        t0 = time.thread_time()
                        go()
                        best = min(best, time.thread_time() - t0)
                    times[v][fn].append(best / N * 1e6)
            model_out = {"n": n, "us_per_state": times,
                         "build_s": {v: libs[v][1]["build"] for v in variants}, "ratios": {}}
            for v in refs:
                model_out["ratios"][v] = {}
                for fn in _VXP:
                    r = sorted(a / b for a, b in zip(times["."][fn], times[v][fn]))
                    q = statistics.quantiles(r, n=4) if len(r) >= 4 else [r[0], statistics.median(r), r[-1]]
                    model_out["ratios"][v][fn] = {"median": statistics.median(r), "q1": q[0], "q3": q[2],
                                                  "min": r[0], "max": r[-1],
                                                  "ratio_of_minima": min(times["."][fn]) / min(times[v][fn])}
            out["models"][label] = model_out
    return out


def render_kernel_speed(res: dict) -> str:
    """Per model and kernel: µs per state (median over the rounds) of each build, and the ratio
    this build ÷ each reference: median of the per-round ratios [quartiles], and ratio of minima."""
    refs = list(res["refs"])
    L = [f"Kernel speed, CPU µs per state, one thread, N = {res['N']:,}, {res['rounds']} interleaved rounds, "
         "best of 3 calls per round (median over rounds); ratio = this tree ÷ reference: median of the per-round ratios "
         "[quartiles] (ratio of the minima).", "",
         "| model | kernel | " + " | ".join(r if res["refs"][r].startswith(r) else f"{r} ({res['refs'][r][:7]})"
                                             for r in refs) + " | this tree | "
         + " | ".join(f"÷ {r}" for r in refs) + " |",
         "|---|---|" + "---:|" * (2 * len(refs) + 1)]
    for label, m in res["models"].items():
        for fn in _VXP:
            med = [statistics.median(m["us_per_state"][v][fn]) for v in [*refs, "."]]
            rat = [m["ratios"][r][fn] for r in refs]
            L.append(f"| {label} | {fn} | " + " | ".join(f"{x:.3f}" for x in med) + " | "
                     + " | ".join(f"{x['median']:.3f} [{x['q1']:.3f}, {x['q3']:.3f}] ({x['ratio_of_minima']:.3f})"
                                  for x in rat) + " |")
    return "\n".join(L)


def bench_derivation(cap: float, ablations: bool, log) -> dict:
    out: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench-eom-") as tmp:
        log("cold derive_eom() in a fresh process, empty cache (symbolic + codegen + C build)")
        cold, wall, note = _py(_COLD.format(root=tmp, backend="compiled"), max(cap, 120))
        if cold is None:
            raise SystemExit(f"cold derivation failed: {note}")
        out["cold"] = cold
        log("cache hit in a fresh process")
        hits = [_py(_COLD.format(root=tmp, backend="compiled"), 120)[0] for _ in range(3)]
        out["hit"] = min(hits, key=lambda h: h["call"])
    variants = [
        ("ours: tape + CSE, s/c symbols, ∂D/∂q once", {}),
    ]
    if ablations:
        variants += [
            ("ours, sin/cos as SymPy functions", {"sincos_symbols": False}),
            ("ours, ∂D/∂q recomputed per Christoffel symbol", {"reuse_dD": False}),
            ("old code's ideas (explicit trees, s/c symbols, ∂D/∂q once)", {"tape": False}),
            ("old ideas, sin/cos as functions", {"tape": False, "sincos_symbols": False}),
            ("old ideas + full expansion (the old code's pipeline)", {"tape": False, "expand": True}),
            ("naive: functions, expand everything, simplify",
             {"tape": False, "sincos_symbols": False, "reuse_dD": False, "expand": True, "simplify": True}),
        ]
    else:
        variants.append(("naive: functions, expand everything, simplify",
                         {"tape": False, "sincos_symbols": False, "reuse_dD": False, "expand": True, "simplify": True}))
    rows = []
    for label, opts in variants:
        log(f"symbolic derivation: {label} (cap {cap:.0f} s)")
        res, wall, note = _py(_DERIVE.format(joints=ARM, opts=opts), cap)
        rows.append({"variant": label, "options": opts, "derive_s": None if res is None else res["derive"],
                     "derive_cpu_s": None if res is None else res["derive_cpu"],
                     "stages": None if res is None else res["stages"], "note": note, "cap": cap})
    out["variants"] = rows
    return out


def _pinocchio_model():
    """Pinocchio model of the same arm with the fingers welded at qpos0 (MJCF written by MjSpec)."""
    import pinocchio as pin

    from dynamics.identification.trials import trial_spec

    spec, _ = trial_spec()  # the same fingers-welded edit the EOM comparisons use
    with tempfile.NamedTemporaryFile("w", suffix=".xml", delete=False) as fh:
        fh.write(spec.to_xml())
    try:
        model = pin.buildModelFromMJCF(fh.name)
    finally:
        os.unlink(fh.name)
    return model


def _best(fn, number: int, repeat: int) -> float:
    """Best per-call time in µs, in CPU time of this process: on a shared machine wall time also
    counts the time other processes hold the core; all work timed here is single-threaded."""
    return min(timeit.repeat(fn, number=number, repeat=repeat, timer=time.process_time)) / number * 1e6


def _best_both(fn, repeat: int) -> tuple[float, float]:
    """Best CPU time and best wall time of one call, in µs, over ``repeat`` calls (CPU time of
    the process counts every thread, so with threads it is the work, wall time the latency)."""
    cpu, wall = [], []
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return min(cpu) * 1e6, min(wall) * 1e6


def bench_eval(repeat: int, N: int, log) -> dict:
    import mujoco

    import assets
    from dynamics import derive_eom
    from dynamics.eom.check import compare, random_states

    with tempfile.TemporaryDirectory(prefix="bench-eom-eval-") as tmp:
        eom = derive_eom(cache_root=tmp, backend="compiled")
        eom_np = derive_eom(cache_root=tmp, backend="numpy")
    rng = np.random.default_rng(0)
    q1, qd1 = rng.uniform(-1, 1, 6), rng.uniform(-3, 3, 6)
    res: dict = {"single_us": {}, "batch_us": {}}
    S = res["single_us"]
    number = 20000
    log("single-state evaluation")
    S["ours D"] = _best(lambda: eom.D(q1), number, repeat)
    S["ours C"] = _best(lambda: eom.C(q1, qd1), number, repeat)
    S["ours G"] = _best(lambda: eom.G(q1), number, repeat)
    S["ours D+C+G (3 calls)"] = _best(lambda: (eom.D(q1), eom.C(q1, qd1), eom.G(q1)), number, repeat)
    S["ours dcg (1 call)"] = _best(lambda: eom.dcg(q1, qd1), number, repeat)
    S["ours D + bias (control step, 2 calls)"] = _best(lambda: (eom.D(q1), eom.bias(q1, qd1)), number, repeat)
    S["ours dbias (control step, 1 call)"] = _best(lambda: eom.dbias(q1, qd1), number, repeat)
    S["ours forward_dynamics"] = _best(lambda: eom.forward_dynamics(q1, qd1, q1), number, repeat)
    S["numpy backend D+C+G"] = _best(lambda: (eom_np.D(q1), eom_np.C(q1, qd1), eom_np.G(q1)), 200, repeat)

    m = assets.load_model("arm_torque")
    d = mujoco.MjData(m)
    M = np.zeros((m.nv, m.nv))

    def mj():
        d.qpos[:6] = q1
        d.qvel[:6] = qd1
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)

    S["MuJoCo mj_forward + mj_fullM"] = _best(mj, 5000, repeat)
    try:
        import pinocchio as pin

        pm = _pinocchio_model()
        pd = pm.createData()
        S["Pinocchio crba"] = _best(lambda: pin.crba(pm, pd, q1), number, repeat)
        S["Pinocchio computeCoriolisMatrix"] = _best(lambda: pin.computeCoriolisMatrix(pm, pd, q1, qd1), number, repeat)
        S["Pinocchio computeGeneralizedGravity"] = _best(lambda: pin.computeGeneralizedGravity(pm, pd, q1), number, repeat)
        S["Pinocchio 3 calls"] = _best(lambda: (pin.crba(pm, pd, q1), pin.computeCoriolisMatrix(pm, pd, q1, qd1),
                                                pin.computeGeneralizedGravity(pm, pd, q1)), number, repeat)
        Mp = pin.crba(pm, pd, q1)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        res["pinocchio_D_diff"] = float(np.abs(Mp - eom.D(q1)).max())
        res["pinocchio_G_diff"] = float(np.abs(pin.computeGeneralizedGravity(pm, pd, q1) - eom.G(q1)).max())
        Cp = pin.computeCoriolisMatrix(pm, pd, q1, qd1)
        res["pinocchio_Cqd_diff"] = float(np.abs(Cp @ qd1 - eom.C(q1, qd1) @ qd1).max())
    except ImportError:
        pm = None
        log("pinocchio not installed (pip install pin): skipping its rows")

    log(f"batched evaluation, N = {N}")
    Q, QD = rng.uniform(-2, 2, (N, 6)), rng.uniform(-3, 3, (N, 6))
    B = res["batch_us"]
    T = os.cpu_count() or 1
    res["threads"] = T
    res["batch_threads"] = {}
    batch = (("ours D", lambda: eom.D(Q)), ("ours C", lambda: eom.C(Q, QD)), ("ours G", lambda: eom.G(Q)),
             ("ours bias", lambda: eom.bias(Q, QD)), ("ours dcg (D, C, G)", lambda: eom.dcg(Q, QD)),
             ("ours dbias (D, bias)", lambda: eom.dbias(Q, QD)))
    for label, fn in batch:
        eom.set_threads(1)
        cpu1, wall1 = _best_both(fn, repeat)
        eom.set_threads(T)
        cpuT, wallT = _best_both(fn, repeat)
        B[label] = cpu1 / N
        res["batch_threads"][label] = {"cpu_1": cpu1 / N, "wall_1": wall1 / N, "cpu_T": cpuT / N, "wall_T": wallT / N}
    eom.set_threads(T)
    B["numpy backend dcg"] = _best(lambda: eom_np.dcg(Q, QD), 1, max(1, repeat // 2)) / N
    n_loop = min(N, 10000)

    def mj_loop():
        for i in range(n_loop):
            d.qpos[:6] = Q[i]
            d.qvel[:6] = QD[i]
            mujoco.mj_forward(m, d)
            mujoco.mj_fullM(m, d, M)

    B[f"MuJoCo loop (mj_forward + mj_fullM, {n_loop} states)"] = _best(mj_loop, 1, 2) / n_loop
    if pm is not None:
        import pinocchio as pin

        def pin_loop():
            for i in range(n_loop):
                pin.crba(pm, pd, Q[i])
                pin.computeCoriolisMatrix(pm, pd, Q[i], QD[i])
                pin.computeGeneralizedGravity(pm, pd, Q[i])

        B[f"Pinocchio loop (3 calls, {n_loop} states)"] = _best(pin_loop, 1, 2) / n_loop
    log("accuracy against MuJoCo (1000 random states)")
    res["accuracy"] = dataclasses.asdict(compare(assets.model_path("arm_torque"), eom, 1000))
    try:  # operation counts of the generated kernels (stored with the cache entry)
        with tempfile.TemporaryDirectory(prefix="bench-eom-ops-") as tmp:
            e2 = derive_eom(cache_root=tmp, backend="numpy")
            res["ops"] = json.loads((e2.cache_path / "meta.json").read_text())["info"]["ops"]
    except (OSError, KeyError, ValueError, TypeError):
        res["ops"] = None
    return res


def _fmt_s(x: float | None) -> str:
    return "—" if x is None else (f"{x * 1e3:.0f} ms" if x < 1 else f"{x:.2f} s")


def render(der: dict, ev: dict, meta: dict) -> str:
    """The result as Markdown tables."""
    L = []
    cold = der["cold"]
    t = cold["timings"]
    sym = t["derive"]
    L.append(f"Machine: {meta['machine']}; Python {meta['python']}; {meta['date']}; best of {meta['repeat']}. "
             "In-process timings are CPU time of the process (the machine is shared, wall time also "
             "counts other users' load); derivation rows give both.\n")
    ours = der["variants"][0]
    sym_cpu = ours["derive_cpu_s"]
    L.append("| Derivation (6-DOF vx300s, D + full C + G) | wall | CPU | target | vs old code (17 min) |")
    L.append("|---|---:|---:|---:|---:|")
    L.append(f"| symbolic derivation (SymPy), cold process | {_fmt_s(sym)} | {_fmt_s(sym_cpu)} | ≤ 5 s: "
             f"{'met' if min(sym, sym_cpu or sym) <= 5 else 'missed'} | {OLD_CODE_S / sym:,.0f}× faster |")
    L.append(f"| code generation (C and NumPy source) | {_fmt_s(t['codegen'])} | | | |")
    L.append(f"| C build (gcc -O3) and load | {_fmt_s(t['load'])} | {_fmt_s(cold['compiler_cpu'])} (gcc) | | |")
    L.append(f"| whole cold `derive_eom()`: MJCF → loaded compiled kernels | {_fmt_s(cold['call'])} | "
             f"{_fmt_s(cold['call_cpu'])} | | {OLD_CODE_S / cold['call']:,.0f}× faster |")
    hit = der["hit"]
    L.append(f"| cache hit `derive_eom()`, fresh process | {_fmt_s(hit['call'])} | {_fmt_s(hit['call_cpu'])} | ≤ 0.5 s: "
             f"{'met' if hit['call'] <= 0.5 else 'missed'} | |")
    L.append("")
    L.append("| Derivation variant (each in a fresh process, wall-clock cap) | wall | CPU | CPU time ÷ ours |")
    L.append("|---|---:|---:|---:|")
    base = der["variants"][0]["derive_s"]
    base_cpu = der["variants"][0].get("derive_cpu_s")
    for row in der["variants"]:
        x, xc = row["derive_s"], row.get("derive_cpu_s")
        if x is None:  # killed: at least cap (wall) / our wall time
            ratio = f"> {row['cap'] / base:,.0f} (wall)" if "killed" in row["note"] else ""
        elif xc is not None and base_cpu:
            ratio = f"{xc / base_cpu:,.1f}"
        else:
            ratio = f"{x / base:,.1f} (wall)"
        L.append(f"| {row['variant']} | {row['note'] or _fmt_s(x)} | {_fmt_s(row.get('derive_cpu_s'))} | {ratio} |")
    L.append("")
    S = ev["single_us"]
    pin3 = S.get("Pinocchio 3 calls")
    L.append("| Single state, from Python (CPU µs per call) | µs | Pinocchio's 3 calls ÷ this |")
    L.append("|---|---:|---:|")
    for k, v in S.items():
        ratio = f"{pin3 / v:.2f}" if pin3 and not k.startswith("Pinocchio ") else ""
        L.append(f"| {k} | {v:.2f} | {ratio} |")
    L.append("")
    B = ev["batch_us"]
    BT = ev.get("batch_threads", {})
    T = ev.get("threads", 1)
    ops = ev.get("ops") or {}
    L.append(f"| Batched, N = {meta['N']:,} (µs per state) | 1 thread, CPU | 1 thread, wall | {T} threads, wall "
             f"| {T} threads, CPU (all threads) | target ≤ 0.3 µs |")
    L.append("|---|---:|---:|---:|---:|---|")
    tgt_us = TARGETS["batch_us"]
    for k, v in B.items():
        row = BT.get(k)
        if row is None:
            L.append(f"| {k} | {v:.3f} | | | | |")
            continue
        verdict = []
        if row["cpu_1"] <= tgt_us:
            verdict.append("met (1 thread, CPU)")
        if row["wall_T"] <= tgt_us:
            verdict.append(f"met ({T} threads, wall)")
        L.append(f"| {k} | {row['cpu_1']:.3f} | {row['wall_1']:.3f} | {row['wall_T']:.3f} | {row['cpu_T']:.3f} | "
                 f"{'; '.join(verdict) or 'missed'} |")
    if ops:
        L.append("")
        L.append("Generated kernel sizes (arithmetic operations per state, sin/cos not counted): "
                 + ", ".join(f"{k} {v:,}" for k, v in ops.items()) + ".")
    sec = 500 * B["ours dcg (D, C, G)"] * 1e-6
    L.append("")
    L.append(f"One second of recorded data at 500 Hz (500 states, D + C + G): {sec * 1e3:.2f} ms "
             f"(old code: {OLD_EVAL_S_PER_S:.1f} s, later {OLD_EVAL_S_PER_S * 0.09:.2f} s).")
    a = ev["accuracy"]
    L.append("")
    L.append(f"Accuracy over {a['states']} random states (max-abs): D vs mj_fullM {a['d_vs_mujoco']:.1e}, "
             f"C q̇ + G vs qfrc_bias {a['bias_vs_mujoco']:.1e}"
             + (f"; vs Pinocchio: D {ev['pinocchio_D_diff']:.1e}, G {ev['pinocchio_G_diff']:.1e}, "
                f"C q̇ {ev['pinocchio_Cqd_diff']:.1e}" if "pinocchio_D_diff" in ev else "") + ".")
    return "\n".join(L)


def plot(der: dict, ev: dict, path: str) -> None:
    """Two panels: derivation time per variant (log scale) and single-state cost per call."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [1.25, 1]})
    rows = der["variants"]
    labels = [r["variant"] for r in rows] + ["old code (reported)"]
    vals = [r["derive_s"] if r["derive_s"] is not None else r["cap"] for r in rows] + [OLD_CODE_S]
    capped = [r["derive_s"] is None for r in rows] + [False]
    colors = ["tab:green"] + ["tab:blue"] * (len(rows) - 1) + ["tab:gray"]
    y = np.arange(len(labels))[::-1]
    bars = a1.barh(y, vals, color=colors)
    for b, c in zip(bars, capped):
        if c:
            b.set_hatch("//")
            b.set_alpha(0.6)
    a1.set_xscale("log")
    a1.set_yticks(y, [f"{lb}{' (killed at cap)' if c else ''}" for lb, c in zip(labels, capped)], fontsize=7)
    a1.axvline(TARGETS["cold"], color="k", ls="--", lw=0.8)
    a1.text(TARGETS["cold"], len(labels) - 0.4, " 5 s target", fontsize=7, va="top")
    a1.set_xlabel("symbolic derivation of D, C, G, 6-DOF arm [s, wall, log]")
    S = ev["single_us"]
    keys = [k for k in ("ours D", "ours C", "ours G", "ours D+C+G (3 calls)", "ours dcg (1 call)",
                        "Pinocchio crba", "Pinocchio computeCoriolisMatrix", "Pinocchio computeGeneralizedGravity",
                        "Pinocchio 3 calls", "MuJoCo mj_forward + mj_fullM") if k in S]
    y2 = np.arange(len(keys))[::-1]
    a2.barh(y2, [S[k] for k in keys], color=["tab:green" if k.startswith("ours") else
                                             ("tab:orange" if k.startswith("Pin") else "tab:purple") for k in keys])
    a2.set_yticks(y2, keys, fontsize=7)
    a2.set_xlabel("one state from Python [µs CPU per call]")
    fig.suptitle("viperx-pour EOM benchmark (bench/bench_eom.py)", fontsize=10)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_eom", description=__doc__.split("\n")[0])
    p.add_argument("--cap", type=float, default=60.0, help="time limit per capped derivation variant, s")
    p.add_argument("--repeat", type=int, default=5, help="timing repeats (best is reported)")
    p.add_argument("--N", type=int, default=100_000, help="batch size (with --kernel-speed: default 20 000)")
    p.add_argument("--no-ablations", action="store_true", help="skip the idea-by-idea derivation variants")
    p.add_argument("--markdown", default=None, help="write the tables to this Markdown file")
    p.add_argument("--json", default=None, help="write the raw numbers to this JSON file")
    p.add_argument("--plot", default=None, help="write a PNG bar chart to this path")
    p.add_argument("--cold-runs", type=int, default=3, help="fresh-process cold starts per model (median shown)")
    p.add_argument("--cold-only", action="store_true", help="only the cold-start table (about a minute)")
    p.add_argument("--kernel-speed", action="store_true",
                   help="only the kernel speed of this tree's build against the builds of --ref commits")
    p.add_argument("--ref", action="append", default=None,
                   help=f"git commit to compare the kernel speed with (repeatable; default {' '.join(KERNEL_REFS)})")
    p.add_argument("--rounds", type=int, default=31, help="interleaved rounds of the kernel speed comparison")
    args = p.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from outputs import check_cli_outputs, provenance

    from bench.report import publish

    check_cli_outputs(p, [("--markdown", args.markdown, (".md",)), ("--json", args.json, (".json",)),
                          ("--plot", args.plot, (".png",))])

    def log(msg: str) -> None:
        print(f"[bench_eom] {msg}", file=sys.stderr, flush=True)

    if args.kernel_speed:
        ks = bench_kernel_speed(args.ref or list(KERNEL_REFS), args.N if args.N != 100_000 else 20_000,
                                args.rounds, log)
        publish(render_kernel_speed(ks),
                {"kernel_speed": ks, "command": " ".join(["python -m bench.bench_eom", *(argv or sys.argv[1:])]),
                 "load_avg": os.getloadavg(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                 "provenance": provenance()}, markdown=args.markdown, json=args.json)
        return 0
    cold = bench_cold_start(args.cold_runs, log)
    if args.cold_only:
        publish(render_cold(cold),
                {"cold_start": cold, "command": " ".join(["python -m bench.bench_eom", *(argv or sys.argv[1:])]),
                 "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "provenance": provenance()},
                markdown=args.markdown, json=args.json)
        return 0
    der = bench_derivation(args.cap, not args.no_ablations, log)
    ev = bench_eval(args.repeat, args.N, log)
    meta = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, load avg "
                   f"{os.getloadavg()[0]:.1f}",
        "python": platform.python_version(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "repeat": args.repeat,
        "N": args.N,
    }
    text = render_cold(cold) + "\n\n" + render(der, ev, meta)
    print(text)
    if args.markdown:
        Path(args.markdown).parent.mkdir(parents=True, exist_ok=True)
        Path(args.markdown).write_text(text + "\n")
    if args.plot:
        plot(der, ev, args.plot)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"cold_start": cold, "derivation": der, "evaluation": ev, "meta": meta},
                                              indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
