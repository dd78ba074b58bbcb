"""``python -m recording PATH.rrd``: print the entities a recording holds."""

from __future__ import annotations

import argparse
import sys

from .readback import read_recording


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m recording", description="List the entities, row counts and time ranges of a rerun recording."
    )
    parser.add_argument("path", help="the .rrd file")
    parser.add_argument("--under", default="/", help="only entities below this path")
    args = parser.parse_args(argv)
    try:
        rec = read_recording(args.path)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.under != "/":
        rec.entities = {p: rec.entities[p] for p in rec.entity_paths(args.under)}
    try:
        print(rec.summary())
    except BrokenPipeError:  # e.g. piped into `head`
        sys.stderr.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
