"""On-disk cache of derived EOM kernels, verified on every load.

An entry is a directory ``<cache>/eom/<name>/`` holding its files and a ``meta.json`` that lists
each file's SHA-256. Entries are written to a temporary directory and renamed into place, so a
reader never sees half an entry (several processes may derive at once, e.g. vectorised
environments). On load every hash is checked; an entry with a missing, truncated or altered file
(or an unreadable ``meta.json``) is reported with a :class:`CacheWarning`, deleted, and rebuilt.

The cache root is ``$VIPERX_POUR_CACHE`` if set, else ``$XDG_CACHE_HOME/viperx-pour``, else
``~/.cache/viperx-pour``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import warnings
from pathlib import Path
from typing import Callable

__all__ = ["CacheWarning", "cache_dir", "digest", "read_entry", "write_entry", "remove_entry"]

#: Bump when the derivation or generated code changes in a way the key does not capture.
CODE_VERSION = "eom-10"


class CacheWarning(UserWarning):
    """A cache entry was unusable (corrupt, truncated) and is being rebuilt."""


def cache_dir(override: str | os.PathLike | None = None) -> Path:
    """The cache root directory (created on demand)."""
    if override is not None:
        root = Path(override)
    elif os.environ.get("VIPERX_POUR_CACHE"):
        root = Path(os.environ["VIPERX_POUR_CACHE"])
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        root = Path(base) / "viperx-pour"
    return root


def digest(data: object) -> str:
    """SHA-256 (hex) of JSON-able ``data`` in a canonical form."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _entry_dir(root: Path, name: str) -> Path:
    return root / "eom" / name


def remove_entry(root: Path, name: str) -> None:
    shutil.rmtree(_entry_dir(root, name), ignore_errors=True)


def _check_meta(meta: object) -> dict:
    """``meta`` if it has the shape every entry's ``meta.json`` has, else ValueError."""
    if not isinstance(meta, dict):
        raise ValueError(f"meta.json holds a {type(meta).__name__}, not an object")
    files = meta.get("files")
    if not isinstance(files, dict) or not files:
        raise ValueError(f"meta.json field 'files' must be a non-empty object, got {files!r:.60}")
    for fname, sha in files.items():
        if not isinstance(sha, str) or Path(fname).name != fname or fname in ("", ".", "..", "meta.json"):
            raise ValueError(f"meta.json field 'files' has a bad entry {fname!r}: {sha!r:.60}")
    return meta


def read_entry(
    root: Path, name: str, validate: Callable[[dict], None] | None = None
) -> tuple[Path, dict] | None:
    """``(directory, meta)`` of a verified entry, or None (absent, or corrupt: then warned
    about and deleted).

    Any malformed entry counts as corrupt: unreadable or non-JSON ``meta.json``, a ``files``
    field that is not a ``{name: sha256}`` object, a missing or altered file, or whatever
    ``validate(meta)`` rejects by raising ``ValueError``/``KeyError``/``TypeError`` (the
    caller's own fields, e.g. the EOM's self-test values).
    """
    path = _entry_dir(root, name)
    if not path.is_dir():
        return None
    try:
        meta = _check_meta(json.loads((path / "meta.json").read_text()))
        if validate is not None:
            validate(meta)
        for fname, sha in meta["files"].items():
            fpath = path / fname
            if not fpath.is_file():
                raise ValueError(f"file {fname} is missing")
            if _sha(fpath) != sha:
                raise ValueError(f"file {fname} does not match its recorded SHA-256 (truncated or altered)")
    except (OSError, ValueError, KeyError, TypeError, AttributeError, IndexError) as exc:
        # JSONDecodeError is a ValueError
        warnings.warn(f"EOM cache entry {path} is corrupt ({exc}); deleting it and re-deriving",
                      CacheWarning, stacklevel=3)
        remove_entry(root, name)
        return None
    return path, meta


def write_entry(root: Path, name: str, files: dict[str, bytes | str | Path], meta: dict) -> Path:
    """Atomically create entry ``name`` from ``files`` (contents, or paths to copy) and ``meta``.

    If another process created the same entry meanwhile, theirs is kept (same key, same content).
    """
    final = _entry_dir(root, name)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.", dir=final.parent))
    try:
        hashes = {}
        for fname, content in files.items():
            fpath = tmp / fname
            if isinstance(content, Path):
                shutil.copyfile(content, fpath)
            elif isinstance(content, str):
                fpath.write_text(content)
            else:
                fpath.write_bytes(content)
            hashes[fname] = _sha(fpath)
        meta = dict(meta, files=hashes)
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1, sort_keys=True))
        try:
            os.rename(tmp, final)
        except OSError:
            if not final.is_dir():
                raise
            shutil.rmtree(tmp, ignore_errors=True)  # lost the race: the other copy is identical
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final
