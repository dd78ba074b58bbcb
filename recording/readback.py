"""Reading a recording back (``rerun.chunk.RrdReader``): entity summary and values.

Used by the tests and by ``python -m recording PATH.rrd``, which prints what a file holds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

__all__ = ["EntityInfo", "Recording", "read_recording"]


@dataclass
class EntityInfo:
    """What one entity holds: temporal rows, static rows, components, time ranges."""

    rows: int = 0
    static_rows: int = 0
    components: set[str] = field(default_factory=set)
    static_components: set[str] = field(default_factory=set)
    #: timeline -> (first, last) value: an int for ``step``, seconds for ``sim_time``.
    time_range: dict[str, tuple[float, float]] = field(default_factory=dict)


def _time_values(col: pa.Array) -> np.ndarray:
    if pa.types.is_duration(col.type):
        return col.cast(pa.int64()).to_numpy(zero_copy_only=False) * 1e-9  # ns -> s
    return col.cast(pa.int64()).to_numpy(zero_copy_only=False)


class Recording:
    """All chunks of an ``.rrd`` file's first recording, indexed by entity path."""

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no rerun recording at {str(path)!r}")
        self.path = path
        if path.stat().st_size == 0:
            raise ValueError(f"{str(path)!r} is empty, not a rerun recording")
        try:
            self._read(path)
        except (RuntimeError, OSError) as exc:  # rerun's reader raises RuntimeError on bad bytes
            raise ValueError(f"{str(path)!r} is not a readable rerun recording (.rrd): {exc}") from None

    def _read(self, path: Path) -> None:
        reader = RrdReader(path)
        stores = reader.recordings()
        if not stores:
            raise ValueError(f"{str(path)!r} holds no rerun recording")
        self.application_id = stores[0].application_id
        self._batches: dict[str, list[pa.RecordBatch]] = {}
        self._static: dict[str, list[pa.RecordBatch]] = {}
        self.entities: dict[str, EntityInfo] = {}
        for chunk in reader.stream():
            rb = chunk.to_record_batch()
            info = self.entities.setdefault(chunk.entity_path, EntityInfo())
            comps = {n for n in rb.schema.names if ":" in n}
            if chunk.is_static:
                info.static_rows += chunk.num_rows
                info.static_components |= comps
                self._static.setdefault(chunk.entity_path, []).append(rb)
                continue
            info.rows += chunk.num_rows
            info.components |= comps
            for tl in chunk.timeline_names:
                v = _time_values(rb.column(tl))
                lo, hi = float(v.min()), float(v.max())
                if tl in info.time_range:
                    lo, hi = min(lo, info.time_range[tl][0]), max(hi, info.time_range[tl][1])
                info.time_range[tl] = (lo, hi)
            self._batches.setdefault(chunk.entity_path, []).append(rb)

    def entity_paths(self, under: str = "/") -> list[str]:
        """Sorted entity paths at or below ``under``."""
        under = "/" + under.strip("/")
        return sorted(
            p for p in self.entities if under == "/" or p == under or p.startswith(under + "/")
        )

    def column(
        self, entity: str, component: str, timeline: str = "step"
    ) -> tuple[np.ndarray, list]:
        """Temporal values of one component, sorted by ``timeline``.

        Returns:
            (times, values): times as in :class:`EntityInfo`, values one Python list per
            row (each row is the logged batch, e.g. ``[x]`` for a scalar, the N points).
            Rows where the component is absent (e.g. a Clear) are dropped.
        """
        entity = "/" + entity.strip("/")
        if entity not in self.entities:
            raise KeyError(f"no entity {entity!r} in {str(self.path)!r}")
        times, values = [], []
        for rb in self._batches.get(entity, []):
            if component not in rb.schema.names:
                continue
            col = rb.column(component)
            t = _time_values(rb.column(timeline))
            for ti, v in zip(t, col.to_pylist()):
                if v is not None:
                    times.append(ti)
                    values.append(v)
        order = np.argsort(times, kind="stable")
        return np.asarray(times)[order], [values[i] for i in order]

    def static(self, entity: str, component: str) -> list:
        """The static value of one component (the last one logged), as a Python list."""
        entity = "/" + entity.strip("/")
        values = [
            v
            for rb in self._static.get(entity, [])
            if component in rb.schema.names
            for v in rb.column(component).to_pylist()
            if v is not None
        ]
        if not values:
            raise KeyError(f"no static {component!r} at {entity!r} in {str(self.path)!r}")
        return values[-1]

    def scalars(self, entity: str, timeline: str = "step") -> tuple[np.ndarray, np.ndarray]:
        """(times, values) of a ``Scalars`` entity with one scalar per row."""
        t, v = self.column(entity, "Scalars:scalars", timeline)
        return t, np.array([row[0] for row in v], dtype=float)

    def summary(self) -> str:
        """A plain-text table: entity, rows, components, step and sim_time ranges."""
        lines = [f"{self.path}  (application {self.application_id})"]
        lines.append(f"{'entity':60s} {'rows':>6s}  {'steps':>13s}  {'sim_time s':>15s}  components")
        for p in self.entity_paths():
            e = self.entities[p]
            st = e.time_range.get("step")
            tt = e.time_range.get("sim_time")
            steps = f"{int(st[0])}..{int(st[1])}" if st else "static"
            secs = f"{tt[0]:.3f}..{tt[1]:.3f}" if tt else ""
            comps = sorted(c.split(":", 1)[0] for c in e.components | e.static_components)
            lines.append(f"{p:60s} {e.rows:6d}  {steps:>13s}  {secs:>15s}  {','.join(sorted(set(comps)))}")
        return "\n".join(lines)


def read_recording(path: str | Path) -> Recording:
    """Read an ``.rrd`` file written by :class:`recording.Recorder`."""
    return Recording(path)
