"""Checking a ``--rerun PATH.rrd`` output path before any trial work starts."""

from __future__ import annotations

import os
from pathlib import Path

from outputs import OutputPathError, check_output_path

__all__ = ["RecordingPathError", "validate_rrd_path"]


class RecordingPathError(ValueError):
    """The recording cannot be written to the requested path (the message names it)."""


def validate_rrd_path(path: str | os.PathLike[str]) -> Path:
    """Return ``path`` as an absolute :class:`Path` after checking it can be written.

    The project's one output-path check (:func:`outputs.check_output_path`) with the
    ``.rrd`` suffix: the folder must exist, the path must not be a folder, and the file
    must really open for appending (a file that did not exist is removed again).

    Raises:
        RecordingPathError: with the message naming the path.
    """
    try:
        return check_output_path(path, what="rerun recording", suffixes=(".rrd",))
    except OutputPathError as exc:
        raise RecordingPathError(str(exc)) from None
