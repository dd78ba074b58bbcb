"""``python -m dynamics derive`` and ``python -m dynamics check`` (the EOM subcommands)."""

from __future__ import annotations

import argparse
import sys
import time

from dynamics.eom.derive import BACKENDS


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", default=None,
                   help="MJCF path (default: the vx300s arm, assets variant arm_torque)")
    p.add_argument("--joints", nargs="+", default=None, metavar="JOINT",
                   help="hinge joints of the chain (default: the vx300s arm joints / every hinge)")
    p.add_argument("--fixed", nargs="+", default=[], metavar="JOINT=VALUE",
                   help="freeze a joint outside the chain at VALUE, e.g. left_finger=0.04")
    p.add_argument("--backend", default="auto", choices=list(BACKENDS))
    p.add_argument("--cache-dir", default=None, help="cache root (default $VIPERX_POUR_CACHE or ~/.cache/viperx-pour)")


def _fixed(items: list[str]) -> dict[str, float]:
    from dynamics.eom.errors import EOMError

    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            out[name] = float(value)
        except ValueError:
            raise EOMError(f"--fixed expects JOINT=VALUE with a number, got {item!r}") from None
        if not sep or not name:
            raise EOMError(f"--fixed expects JOINT=VALUE, got {item!r}")
    return out


def add_parser(sub) -> None:
    p = sub.add_parser("derive", help="derive the EOM (timing each stage) and cache it")
    _common(p)
    p.add_argument("--no-cache", action="store_true", help="derive from scratch, do not read or write the cache")
    p.add_argument("--json", default=None, help="also write the timings to this JSON file (.json; its folder must exist)")
    p.set_defaults(func=run_derive)

    p = sub.add_parser("check", help="largest errors against MuJoCo over random states")
    _common(p)
    p.add_argument("--states", type=int, default=1000, help="number of random states (default 1000)")
    p.add_argument("--vmax", type=float, default=3.0, help="joint speed bound, rad/s (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tol", type=float, default=1e-9, help="pass/fail tolerance for the MuJoCo errors")
    p.set_defaults(func=run_check)


def print_derive(eom, wall: float) -> None:
    """Print each stage's seconds of a ``derive_eom`` call, its backend and cache entry, and
    the call's ``wall`` time, s."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"EOM of {len(eom.joint_names)} joints: {', '.join(eom.joint_names)}")
    table.add_column("stage")
    table.add_column("seconds", justify="right")
    for stage, sec in eom.timings.items():
        table.add_row(stage, f"{sec:.4f}")
    Console().print(table)
    print(f"backend: {eom.backend}; from cache: {eom.from_cache}; cache entry: {eom.cache_path}; "
          f"wall time {wall:.3f} s")


def run_derive(args) -> int:
    from dynamics import derive_eom
    from outputs import OutputPathError, check_output_path, write_json

    if args.json:
        try:  # before the derivation, which can take seconds
            args.json = check_output_path(args.json, what="--json", suffixes=(".json",))
        except OutputPathError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    t = time.perf_counter()
    eom = derive_eom(args.model, args.joints, backend=args.backend, fixed=_fixed(args.fixed),
                     cache=not args.no_cache, cache_root=args.cache_dir, progress=True)
    eom.wait_compiled()  # time every stage, the C build included (it runs in the background)
    wall = time.perf_counter() - t
    print_derive(eom, wall)
    if args.json:
        write_json(args.json, {"joints": list(eom.joint_names), "backend": eom.backend,
                               "from_cache": eom.from_cache, "timings": eom.timings, "wall": wall})
    return 0


def run_check(args) -> int:
    import assets
    from dynamics import derive_eom
    from dynamics.eom.check import compare

    model = args.model or assets.model_path("arm_torque")
    if args.states < 1:
        from dynamics.eom.errors import EOMError

        raise EOMError(f"--states must be at least 1, got {args.states}")
    eom = derive_eom(args.model, args.joints, backend=args.backend, fixed=_fixed(args.fixed),
                     cache_root=args.cache_dir)
    eom.wait_compiled()  # check the compiled kernels, not the NumPy ones serving while they build
    res = compare(model, eom, args.states, args.vmax, args.seed)
    return 0 if print_check(res, eom.backend, args.vmax, args.tol) else 1


#: How :func:`print_check` labels each field of a :class:`dynamics.eom.check.CheckResult`.
CHECK_LABELS = {
    "d_vs_mujoco": "D vs mj_fullM",
    "bias_vs_mujoco": "C qd + G vs qfrc_bias",
    "bias_kernel_vs_mujoco": "bias() vs qfrc_bias",
    "symmetry": "D - D^T",
    "min_eig_d": "min eig D",
    "skew": "Ddot - 2C skew: |N + N^T|",
    "inverse_roundtrip": "inverse(forward(tau)) - tau",
}


def print_check(res, backend: str, vmax: float, tol: float = 1e-9) -> bool:
    """Print a :class:`dynamics.eom.check.CheckResult` as a table and a PASS/FAIL line; returns the verdict."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"EOM ({backend}) vs MuJoCo over {res.states} random states, |q̇| ≤ {vmax} rad/s "
                        "(max-abs norm over all states and entries)")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for field, label in CHECK_LABELS.items():
        table.add_row(label, f"{getattr(res, field):.3e}")
    Console().print(table)
    ok = res.passes(tol)
    print(("PASS" if ok else "FAIL") + f": MuJoCo errors {'≤' if ok else '>'} {tol:g}")
    return ok
