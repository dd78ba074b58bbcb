"""JSON that other tools can read: no NaN or Infinity, written atomically."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["to_jsonable", "write_json"]


def to_jsonable(obj: Any) -> Any:
    """A copy of ``obj`` made of JSON types; NaN and +-Infinity become ``None``.

    NumPy scalars and arrays become Python numbers and lists; tuples become lists;
    dataclass-like objects are not converted (pass dicts).
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | os.PathLike[str], obj: Any, indent: int = 2) -> Path:
    """Write ``obj`` (through :func:`to_jsonable`) to ``path`` atomically; return the path.

    The file is written beside the target and renamed over it (:func:`outputs.atomic.atomic_write`),
    so a reader never sees half a file and an interrupted write leaves the old file (if any) intact.

    Raises:
        OutputWriteError: the file could not be written (an ``OSError`` too; names ``path``).
    """
    from .atomic import atomic_write

    p = Path(path)
    text = json.dumps(to_jsonable(obj), indent=indent, allow_nan=False)
    with atomic_write(p, "w") as f:
        f.write(text + "\n")
    return p
