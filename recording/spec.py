"""What a task asks a recording of its episodes to show: recording itself knows no task."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

__all__ = ["EpisodePlot"]


@dataclass(frozen=True)
class EpisodePlot:
    """The task-specific part of an episode's recording, handed in by whoever runs the task.

    Attributes:
        info_series: ``info`` key -> series path under the episode, e.g.
            ``{"is_success": "is_success"}``; each present key is logged at every state as a
            float (booleans as 0/1).
        particle_prefix: geoms whose names start with this are drawn as one point cloud
            (``""``: none).
        particle_entity: the point cloud's entity under the scene root.
        obs_images: observation-dict key -> camera name: an image the observation already
            carries is logged as ``camera/<name>`` instead of rendering one.
        series_title: the layout's tab for the reward and the ``info`` series.
        series_tabs: series path (a value of ``info_series``) -> the tab it is plotted in
            instead of ``series_title``, e.g. an estimate and its truth on a tab of their own.
    """

    info_series: Mapping[str, str] = field(default_factory=dict)
    particle_prefix: str = ""
    particle_entity: str = "particles"
    obs_images: Mapping[str, str] = field(default_factory=dict)
    series_title: str = "reward & info"
    series_tabs: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.series_tabs) - set(self.info_series.values()))
        if unknown:
            raise ValueError(f"EpisodePlot.series_tabs names series that info_series does not log: {unknown}")
