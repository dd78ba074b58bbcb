"""Checking a ``--rerun PATH.rrd`` output path before any trial work starts."""

from __future__ import annotations

import errno
import os
from pathlib import Path

__all__ = ["RecordingPathError", "validate_rrd_path"]


class RecordingPathError(ValueError):
    """The recording cannot be written to the requested path (the message names it)."""


def validate_rrd_path(path: str | os.PathLike[str]) -> Path:
    """Return ``path`` as an absolute :class:`Path` after checking it can be written.

    The check really opens the file for appending (and removes it again if it did not
    exist), because permission bits alone are not trustworthy: root ignores them, and
    read-only mounts are not visible in the mode bits.

    Raises:
        RecordingPathError: the name does not end in ``.rrd``, the folder does not exist
            (or is not a folder), the path is a folder, or the file cannot be written.
    """
    p = Path(os.fspath(path)).expanduser()
    if p.suffix != ".rrd":
        raise RecordingPathError(f"rerun recording path must end in .rrd: {str(p)!r}")
    p = p.absolute()
    folder = p.parent
    if not folder.exists():
        raise RecordingPathError(
            f"folder for the rerun recording does not exist: {str(folder)!r} "
            f"(create it first, or choose another path than {str(p)!r})"
        )
    if not folder.is_dir():
        raise RecordingPathError(
            f"parent of the rerun recording path is not a folder: {str(folder)!r}"
        )
    if p.is_dir():
        raise RecordingPathError(f"rerun recording path is a folder, not a file: {str(p)!r}")
    existed = p.exists()
    try:
        with open(p, "ab"):
            pass
    except OSError as exc:
        reason = os.strerror(exc.errno) if exc.errno else str(exc)
        if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            reason = f"not writable ({reason})"
        raise RecordingPathError(f"cannot write the rerun recording {str(p)!r}: {reason}") from None
    if not existed:
        # Leave no empty file behind if the trial later fails before the recording opens.
        try:
            p.unlink()
        except OSError:
            pass
    return p
