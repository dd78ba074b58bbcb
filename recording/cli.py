"""The ``--rerun PATH.rrd`` command-line option shared by every trial-running command."""

from __future__ import annotations

import argparse
from pathlib import Path

from .paths import RecordingPathError, validate_rrd_path

__all__ = ["add_rerun_argument", "rerun_path"]


def rerun_path(value: str) -> Path:
    """argparse ``type=``: a writable ``.rrd`` path, checked before the command does any work."""
    try:
        return validate_rrd_path(value)
    except RecordingPathError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_rerun_argument(parser: argparse.ArgumentParser) -> argparse.Action:
    """Add ``--rerun PATH.rrd`` (default off) to ``parser``."""
    return parser.add_argument(
        "--rerun",
        metavar="PATH.rrd",
        type=rerun_path,
        default=None,
        help="write a rerun recording of the run to this file (headless; open it with `rerun PATH.rrd`)",
    )
