"""Copy a run's policy into ``training/policies/`` (package data) with its command and stats.

    python -m training.ship runs/sac_state --name sac_state_servo [--which best|final]

writes ``training/policies/NAME.zip``, ``NAME.vecnormalize.pkl`` (if any) and ``NAME.json``
(algorithm, env kwargs, the exact training command, the run's wall time and env-step counts).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from training.policy_io import POLICY_DIR, atomic_write_json, read_meta, sibling


def ship(run_dir: Path, name: str, which: str = "best", dest_dir: Path = POLICY_DIR) -> Path:
    run_dir = Path(run_dir)
    src = run_dir / which / "model.zip"
    if not src.is_file():
        raise FileNotFoundError(f"no {which} policy in {run_dir} ({src} missing)")
    run = json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").is_file() else {}
    summary = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").is_file() else {}
    dest = Path(dest_dir) / f"{name}.zip"
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dest)
    vn = sibling(src, ".vecnormalize.pkl")
    if vn.is_file():
        shutil.copyfile(vn, sibling(dest, ".vecnormalize.pkl"))
    meta = read_meta(src)
    meta.update(name=name, shipped_from=f"{run_dir.name}/{which}", train_command=run.get("command"),
                run_summary=summary)
    atomic_write_json(sibling(dest, ".json"), meta)
    return dest


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m training.ship", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path)
    ap.add_argument("--name", required=True)
    ap.add_argument("--which", default="best", choices=("best", "final"))
    a = ap.parse_args(argv)
    try:
        print(ship(a.run, a.name, a.which))
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
