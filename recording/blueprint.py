"""The default viewer layout sent with every recording (a rerun blueprint).

Without it the viewer guesses a layout from the entity tree, which for dozens of joint
series is a wall of tiny plots. Built when the recording closes, from what was logged.
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb

__all__ = ["EpisodeContents", "default_blueprint"]


class EpisodeContents:
    """What one episode / comparison subtree holds, for laying it out."""

    def __init__(
        self,
        name: str,
        *,
        joints: Sequence[str] = (),
        cameras: Sequence[str] = (),
        scalars: Sequence[str] = (),
        compare: dict[str, Sequence[str]] | None = None,
        scenes: Sequence[str] = (),
        scalars_title: str = "reward & info",
        scalar_tabs: dict[str, str] | None = None,
    ) -> None:
        self.name = name
        self.joints = list(joints)
        self.cameras = list(cameras)
        self.scalars = list(scalars)  # entity paths of reward / info series
        self.scalars_title = scalars_title  # the tab they are plotted in ...
        self.scalar_tabs = dict(scalar_tabs or {})  # ... unless an entity path here names another
        self.compare = dict(compare or {})  # quantity -> joints with "<name>/compare/<qty>/<joint>"
        self.scenes = list(scenes)  # scene roots


def _series(name: str, paths: list[str]) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(name=name, origin="/", contents=[f"+ /{p}" for p in paths] or "- /**")


def default_blueprint(episodes: Sequence[EpisodeContents]) -> rrb.Blueprint:
    """3D scene and cameras on the left; tabs of time series on the right."""
    scenes = [s for e in episodes for s in e.scenes]
    left = [rrb.Spatial3DView(name="scene", origin="/", contents=[f"+ /{s}/**" for s in scenes] or "- /**")]
    cams = sorted({c for e in episodes for c in e.cameras})
    if cams:
        left.append(
            rrb.Horizontal(
                *[
                    rrb.Spatial2DView(
                        name=cam, origin="/", contents=[f"+ /{e.name}/camera/{cam}" for e in episodes if cam in e.cameras]
                    )
                    for cam in cams
                ]
            )
        )
    tabs = []
    joint_eps = [e for e in episodes if e.joints]
    for qty, label in (("q", "q (rad, m)"), ("qd", "q̇ (rad/s, m/s)")):
        paths = [f"{e.name}/joints/{j}/{qty}" for e in joint_eps for j in e.joints]
        if paths:
            tabs.append(_series(label, paths))
    paths = [f"{e.name}/joints/{j}/{q}" for e in joint_eps for j in e.joints for q in ("tau_cmd", "tau_applied")]
    if paths:
        tabs.append(_series("torque cmd / applied", paths))
    by_tab: dict[str, list[str]] = {}  # tab title -> series, in order of first appearance
    for e in episodes:
        for p in e.scalars:
            by_tab.setdefault(e.scalar_tabs.get(p, e.scalars_title), []).append(p)
    for title, paths in by_tab.items():
        tabs.append(_series(title, paths))
    for e in episodes:
        for qty, joints in e.compare.items():
            tabs.append(
                rrb.Grid(
                    *[rrb.TimeSeriesView(name=f"{qty} {j}", origin=f"/{e.name}/compare/{qty}/{j}") for j in joints],
                    name=f"{e.name}: {qty}",
                )
            )
    right = rrb.Tabs(*tabs) if tabs else rrb.TextDocumentView(origin="/info", name="info")
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*left), right, column_shares=[3, 2]), collapse_panels=False)
