"""Refuse an output path before any work starts, the same way for every command."""

from __future__ import annotations

import errno
import os
from collections.abc import Sequence
from pathlib import Path

__all__ = ["check_cli_outputs", "OutputPathError", "check_output_dir", "check_output_path", "VIDEO_SUFFIXES"]

#: The video formats every command writes (imageio picks the writer by suffix).
VIDEO_SUFFIXES = (".mp4", ".gif")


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


def check_output_dir(
    path: str | os.PathLike[str],
    *,
    what: str = "output folder",
    create_parents: bool = False,
) -> Path:
    """Return the output folder ``path`` (absolute) after making sure files can be written in it.

    The folder is created if missing; its parent must already exist unless ``create_parents``
    (for a command's documented default such as ``./out/friction``). Writability is tried with
    a uniquely named probe file, removed again, so no file of the user's is ever touched.

    Raises:
        OutputPathError: the path is a file, its parent is missing, or it is not writable.
    """
    p = Path(os.fspath(path)).expanduser().absolute()
    if p.exists() and not p.is_dir():
        raise OutputPathError(f"{what} is a file, not a folder: {str(p)!r}")
    if not p.exists():
        if not create_parents and not p.parent.is_dir():
            raise OutputPathError(
                f"{what}: parent folder does not exist: {str(p.parent)!r} (create it first, or choose another path)"
            )
        try:
            p.mkdir(parents=create_parents, exist_ok=True)
        except OSError as exc:
            raise OutputPathError(f"{what}: cannot create {str(p)!r}: {os.strerror(exc.errno) if exc.errno else exc}") from None
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(prefix=".write-probe-", dir=p)
    except OSError as exc:
        reason = os.strerror(exc.errno) if exc.errno else str(exc)
        raise OutputPathError(f"{what}: cannot write in {str(p)!r}: not writable ({reason})") from None
    os.close(fd)
    os.unlink(probe)
    return p


def check_cli_outputs(parser, outputs) -> None:
    """For a command line: check each ``(flag, path, suffixes)`` of ``outputs`` whose path is
    given (:func:`check_output_path`), and end with ``parser.error`` (exit 2, the message
    naming the flag and the path) at the first that cannot be written."""
    for flag, path, suffixes in outputs:
        if path is None:
            continue
        try:
            check_output_path(path, what=flag, suffixes=suffixes)
        except OutputPathError as exc:
            parser.error(str(exc))
