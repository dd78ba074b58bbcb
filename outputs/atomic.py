"""Writing an output file so that it is either complete or absent: a temporary file beside
the target, renamed over it once everything is written.

A reader never sees half a file, a full disk or a killed process leaves no 0-byte or
truncated output (an existing file of that name stays as it was), and a failure is one
:class:`OutputWriteError` naming the target, never a traceback from deep inside a writer.

* :class:`AtomicOutput`: the temporary path and its ``commit`` / ``discard``, for writers
  that want a path and live longer than one block (a rerun recording).
* :func:`atomic_write`: a context manager yielding an open file object.
* :func:`write_text_atomic`, :func:`write_bytes_atomic`, :func:`save_npz_atomic`,
  :func:`copy_atomic`: the common cases in one call.
"""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np

from .paths import OutputPathError

__all__ = ["AtomicOutput", "OutputWriteError", "atomic_write", "copy_atomic", "save_npz_atomic",
           "write_bytes_atomic", "write_text_atomic"]


class OutputWriteError(OutputPathError, OSError):
    """An output could not be written (disk full, folder gone, ...); ``str()`` is
    ``cannot write PATH: REASON``, one line for the user. Both a :class:`ValueError` (like
    :class:`OutputPathError`, the other "cannot write here" error) and an :class:`OSError`
    (what callers of plain ``open`` already catch); ``errno`` is the cause's, when known."""

    def __init__(self, path: str | os.PathLike[str], reason: str, errno: int | None = None) -> None:
        super().__init__(f"cannot write {os.fspath(path)}: {reason}")
        self.path = Path(os.fspath(path))
        self.reason = reason
        self.errno = errno

    @classmethod
    def from_os_error(cls, path: str | os.PathLike[str], exc: OSError) -> OutputWriteError:
        """The error for ``path`` caused by ``exc`` (its strerror, not the temporary file's name)."""
        if isinstance(exc, OutputWriteError):
            return cls(path, exc.reason, exc.errno)
        reason = os.strerror(exc.errno) if exc.errno else (str(exc) or type(exc).__name__)
        return cls(path, reason, exc.errno)


def _default_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


class AtomicOutput:
    """A temporary file ``tmp`` beside ``path`` (same folder, so the rename is atomic).

    Write ``tmp`` by any means, then :meth:`commit` renames it over ``path``; :meth:`discard`
    removes it. As a context manager: commit on a clean exit, discard on an exception (an
    ``OSError`` becomes :class:`OutputWriteError`). The temporary name keeps the target's
    suffix (``.fit.npz.k3j2x.tmp.npz``) so writers that pick a format by suffix still do.

    Raises:
        OutputWriteError: the temporary file cannot be created (folder missing or read-only).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(os.fspath(path)).expanduser().absolute()
        # A symlinked target is written where it points (as open() would), not replaced by a file.
        self._dest = Path(os.path.realpath(self.path))
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{self._dest.name}.", suffix=f".tmp{self._dest.suffix}",
                                       dir=self._dest.parent)
        except OSError as exc:
            raise OutputWriteError.from_os_error(self.path, exc) from None
        os.close(fd)
        self.tmp = Path(tmp)
        self.done = False

    def commit(self) -> Path:
        """Rename the temporary file over ``path``; return ``path``.

        The data are flushed to the disk first (``fsync``), so a crash right after the rename
        cannot leave an empty file (filesystems may otherwise order the rename first).
        """
        try:
            fd = os.open(self.tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            # mkstemp makes files private: an output gets the mode the file had, or an ordinary one.
            mode = stat.S_IMODE(self._dest.stat().st_mode) if self._dest.exists() else _default_mode()
            os.chmod(self.tmp, mode)
            os.replace(self.tmp, self._dest)
        except OSError as exc:
            self.discard()
            raise OutputWriteError.from_os_error(self.path, exc) from None
        self.done = True
        return self.path

    def discard(self) -> None:
        """Remove the temporary file (nothing is left behind); safe to call twice."""
        self.done = True
        try:
            os.unlink(self.tmp)
        except OSError:
            pass

    def __enter__(self) -> AtomicOutput:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc is not None:
            self.discard()
            if isinstance(exc, OSError):
                raise OutputWriteError.from_os_error(self.path, exc) from None
            return
        self.commit()


@contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "wb", **open_kwargs: Any) -> Iterator[IO]:
    """``with atomic_write(path, "w") as f: f.write(...)``: ``path`` appears, complete, when the
    block ends; an exception leaves no file (and the old one, if any, untouched).

    Raises:
        OutputWriteError: the file could not be written (the message names ``path``).
    """
    if not mode.startswith("w"):
        raise ValueError(f"atomic_write writes a whole new file: mode must start with 'w', got {mode!r}")
    out = AtomicOutput(path)
    with out, open(out.tmp, mode, **open_kwargs) as f:  # AtomicOutput commits, or discards on an error
        yield f


def write_text_atomic(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` (see :func:`atomic_write`); return the path."""
    with atomic_write(path, "w", encoding=encoding) as f:
        f.write(text)
    return Path(os.fspath(path))


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` (see :func:`atomic_write`); return the path."""
    with atomic_write(path, "wb") as f:
        f.write(data)
    return Path(os.fspath(path))


def save_npz_atomic(path: str | os.PathLike[str], **arrays: Any) -> Path:
    """``np.savez(path, **arrays)``, atomically; the file is exactly ``path`` (no ``.npz`` added)."""
    with atomic_write(path, "wb") as f:
        np.savez(f, **arrays)
    return Path(os.fspath(path))


def copy_atomic(src: str | os.PathLike[str], path: str | os.PathLike[str]) -> Path:
    """Copy the file ``src`` to ``path`` atomically (for outputs made in a scratch folder first)."""
    with atomic_write(path, "wb") as f, open(src, "rb") as g:
        shutil.copyfileobj(g, f)
    return Path(os.fspath(path))
