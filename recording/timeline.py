"""The recording's shared timeline cursor: where the next episode or comparison starts."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Timeline", "STEP", "SIM_TIME"]

STEP = "step"  #: sequence timeline: control steps, continuing across episodes
SIM_TIME = "sim_time"  #: duration timeline: simulation seconds, continuing across episodes


@dataclass
class Timeline:
    """The first free point of the two timelines of one recording.

    Every episode and comparison starts at ``(next_step, next_time)`` and, when it is done,
    moves the cursor past its end with :meth:`advance`, so the next one follows it.

    Attributes:
        next_step: first free control step.
        next_time: first free simulation time, s.
    """

    next_step: int = 0
    next_time: float = 0.0

    def advance(self, end_step: int, end_time: float) -> None:
        """Move the cursor to ``(end_step, end_time)`` unless it is already past it."""
        self.next_step = max(self.next_step, int(end_step))
        self.next_time = max(self.next_time, float(end_time))
