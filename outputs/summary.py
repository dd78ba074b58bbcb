"""The one JSON schema that every episode runner writes (expert, evaluate, and those to come)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from .provenance import provenance
from .stats import error_stats

__all__ = ["episode_summary"]


def episode_summary(
    *,
    rows: Sequence[Mapping[str, Any]],
    stats: Mapping[str, str],
    meta: Mapping[str, Any] | None = None,
    provenance_at_start: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The runner summary of per-episode ``rows``.

    Each row needs ``"seed"`` and ``"success"`` (bool). The summary holds
    ``success_rate`` (a number in [0, 1]), ``n_episodes``, ``seeds``, one
    ``{"mean", "median", "p90", "p95", "max", "n"}`` statistic per entry of ``stats``
    (summary key -> row field; rows without the field are left out of it), ``meta``
    (e.g. env id, controller), ``provenance`` (CPU, versions, commit; pass the one taken
    when the run started, so that the commit is the code that ran) and the rows.
    """
    if not rows:
        raise ValueError("no episodes to summarize")
    out: dict[str, Any] = dict(meta or {})
    out["n_episodes"] = len(rows)
    out["seeds"] = [int(r["seed"]) for r in rows]
    out["success_rate"] = float(sum(bool(r["success"]) for r in rows)) / len(rows)
    for key, field in stats.items():
        out[key] = error_stats(r[field] for r in rows if r.get(field) is not None)
    out["provenance"] = dict(provenance_at_start) if provenance_at_start is not None else provenance()
    out["per_episode"] = [dict(r) for r in rows]
    return out
