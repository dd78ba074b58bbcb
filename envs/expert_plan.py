"""The scripted expert's plan: joint-space segments and the per-episode state (:class:`envs.expert.PourExpert`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["_Segment", "_Plan"]


@dataclass
class _Segment:
    q: np.ndarray  # (6,) joint waypoint at the end of the segment
    gripper: float  # gripper command during the segment
    steps: int  # duration, env steps (>= 1)
    name: str
    settle: bool = False  # at the end, wait (up to SETTLE_MAX steps) until the joints arrive


@dataclass
class _Plan:
    segments: list[_Segment] = field(default_factory=list)
    index: int = 0
    k: int = 0
    start_q: np.ndarray | None = None
    integral: np.ndarray = field(default_factory=lambda: np.zeros(6))
    replanned: bool = False
    glass: np.ndarray | None = None
    upright: np.ndarray | None = None  # (6,) the carry pose over the glass, cup upright
    stopped: bool = False  # amount task: the pour was cut short at the target
    prev_left: float = 0.0  # amount task: liquid out of the cup at the last step, ml
    tilt_table: np.ndarray | None = None  # (len(tilts), 6) joint waypoints of the tilt
    theta: float = 0.0  # amount task: the tilt reference while metering, rad
    # perception="camera" only:
    cup: np.ndarray | None = None  # (3,) the cup's estimated bottom centre before the grasp, m
    locate_tries: int = 0  # overview captures so far that missed an object
    locating: bool = False  # an object was missed: look again at the next step
    #: Why the expert gave up (an object missed LOCATE_TRIES times; it then stands still), or None.
    perception_failed: str | None = None
    in_hand: tuple[np.ndarray, np.ndarray] | None = None  # cup bottom and axis, gripper frame
    located: dict[str, np.ndarray] = field(default_factory=dict)  # "camera/object" -> (3,) estimate
    weighed: list = field(default_factory=list)  # torque estimator: readings, ml (carry, then pour)
    full_ml: float | None = None  # torque estimator: the cup's liquid weighed during the carry, ml
    left_hist: list = field(default_factory=list)  # torque/camera/fused: liquid out of the cup per step, ml
    seen: list = field(default_factory=list)  # camera/fused estimator: the camera's glass estimates, ml

    @property
    def phase(self) -> str:
        if self.index >= len(self.segments):
            return "done"
        return self.segments[self.index].name
