"""Run every benchmark in turn (``make bench``); each prints its own table.

    python -m bench.all                 # every benchmark below (friction takes ~10 min, train ~3 min)
    python -m bench.all --only eom env
"""

from __future__ import annotations

import argparse
import importlib
import sys

BENCHES = {
    "eom": "bench.bench_eom",  # derivation, single-state and batched EOM vs MuJoCo/Pinocchio
    "env": "bench.bench_env",  # ViperXPour-v0 steps/s vs Pusher-v5
    "recording": "bench.bench_recording",  # rerun logging overhead
    "friction": "bench.bench_friction",  # identification methods × friction models
    "identify": "bench.bench_identify",  # inertial + friction identification from robot-like logs
    "perception": "bench.bench_perception",  # cup/glass localisation from the RGB-D cameras
    "train": "bench.bench_train_throughput",  # SB3 training loop (PPO, SAC) steps/s vs the bare env
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.all", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", nargs="+", choices=list(BENCHES), default=list(BENCHES))
    args = parser.parse_args(argv)
    failed = []
    for name in args.only:
        print(f"\n=== bench: {name} ({BENCHES[name]}) ===", flush=True)
        rc = importlib.import_module(BENCHES[name]).main([])
        if rc:
            failed.append(name)
    if failed:
        print(f"benchmarks failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
