"""Refuse an output path before any work starts, the same way for every command."""

from __future__ import annotations

import errno
import os
from collections.abc import Sequence
from pathlib import Path

__all__ = ["OutputPathError", "check_output_path"]


class OutputPathError(ValueError):
    """An output cannot be written where it was asked for (the message names the path)."""


def check_output_path(
    path: str | os.PathLike[str],
    *,
    what: str = "output",
    suffixes: Sequence[str] | None = None,
) -> Path:
    """Return ``path`` as an absolute :class:`Path` after checking that it can be written.

    The folder must already exist (it is never created here), the path must not be a
    folder, its suffix must be one of ``suffixes`` (case-insensitive) when given, and the
    file must really open for appending: permission bits alone are not trustworthy (root
    ignores them; read-only mounts do not show in them). A file that did not exist is
    removed again, so a refused or failed run leaves nothing behind.

    Args:
        what: the name of the output in messages, e.g. ``"--json"``.
    Raises:
        OutputPathError: with a message naming ``what`` and the path.
    """
    p = Path(os.fspath(path)).expanduser()
    if suffixes is not None and p.suffix.lower() not in {s.lower() for s in suffixes}:
        raise OutputPathError(
            f"{what} path must end in {' or '.join(suffixes)}: {str(p)!r}"
        )
    p = p.absolute()
    folder = p.parent
    if not folder.exists():
        raise OutputPathError(
            f"{what}: folder does not exist: {str(folder)!r} (create it first, or choose another path)"
        )
    if not folder.is_dir():
        raise OutputPathError(f"{what}: parent of {str(p)!r} is not a folder")
    if p.is_dir():
        raise OutputPathError(f"{what} path is a folder, not a file: {str(p)!r}")
    existed = p.exists()
    try:
        with open(p, "ab"):
            pass
    except OSError as exc:
        reason = os.strerror(exc.errno) if exc.errno else str(exc)
        if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            reason = f"not writable ({reason})"
        raise OutputPathError(f"{what}: cannot write {str(p)!r}: {reason}") from None
    if not existed:
        try:
            p.unlink()
        except OSError:
            pass
    return p
