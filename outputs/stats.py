"""The one schema for an error statistic that every runner writes."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

__all__ = ["ERROR_STAT_KEYS", "error_stats", "paired_success_difference"]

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


def paired_success_difference(a_rows: list[dict], b_rows: list[dict], level: float = 0.95) -> dict[str, object]:
    """Success of policy A minus policy B on the *same* seeds (per-episode rows with ``seed`` and
    ``success``): ``{"n", "a_rate", "b_rate", "difference", "ci", "level", "a_only", "b_only"}``.

    The interval is the paired t-interval of the per-seed differences (each -1, 0 or +1), clipped
    to [-1, 1]: it uses that both policies met the same scenes, so a scene hard for both costs
    neither, which makes it narrower than comparing two independent rates. It is a large-sample
    interval: with few seeds, or when no seed (or every seed) differs the same way, its width says
    little (zero when all differences are equal); ``a_only``/``b_only`` (the seeds only A, only B
    solved) show what it rests on. Raises ``ValueError`` when the two row lists are not over the
    same seeds or ``level`` is not in (0, 1).
    """
    from scipy import stats

    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    a = {int(r["seed"]): bool(r["success"]) for r in a_rows}
    b = {int(r["seed"]): bool(r["success"]) for r in b_rows}
    if set(a) != set(b) or len(a) != len(a_rows) or len(b) != len(b_rows):
        raise ValueError(f"a paired comparison needs the same seeds once each: {len(a_rows)} rows over "
                         f"{len(a)} seeds against {len(b_rows)} over {len(b)}, {len(set(a) ^ set(b))} not shared")
    seeds = sorted(a)
    d = np.array([int(a[s]) - int(b[s]) for s in seeds], dtype=np.float64)
    n = d.size
    mean = float(d.mean()) if n else 0.0
    half = 0.0
    if n > 1:
        half = float(stats.t.ppf(0.5 + level / 2, n - 1) * d.std(ddof=1) / np.sqrt(n))
    return {"n": n, "a_rate": float(np.mean([a[s] for s in seeds])) if n else None,
            "b_rate": float(np.mean([b[s] for s in seeds])) if n else None, "difference": mean,
            "ci": [max(-1.0, mean - half), min(1.0, mean + half)], "level": level,
            "a_only": [s for s in seeds if a[s] and not b[s]], "b_only": [s for s in seeds if b[s] and not a[s]]}
