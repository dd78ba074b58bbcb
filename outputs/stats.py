"""The one schema for an error statistic that every runner writes."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

__all__ = ["ERROR_STAT_KEYS", "error_stats"]

ERROR_STAT_KEYS = ("mean", "median", "p90", "p95", "max", "n")


def error_stats(values: Iterable[float]) -> dict[str, float | int | None]:
    """``{"mean", "median", "p90", "p95", "max", "n"}`` of the finite ``values``.

    Non-finite values are left out of the statistics (``n`` counts only the finite ones);
    with no finite value every statistic is ``None`` (JSON null), never NaN.
    """
    v = np.asarray(list(values), dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": None, "median": None, "p90": None, "p95": None, "max": None, "n": 0}
    return {
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "p90": float(np.percentile(v, 90)),
        "p95": float(np.percentile(v, 95)),
        "max": float(v.max()),
        "n": int(v.size),
    }
