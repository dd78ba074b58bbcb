"""Holding back Ctrl-C (SIGINT) while buffered rows are being sent to a recording.

A KeyboardInterrupt raised half-way through sending an episode's columns would leave
some entities sent and their buffers not yet cleared, so the close that follows would
send those rows a second time; one raised inside the final flush would cut the file
short. Inside :func:`sigint_deferred` a SIGINT is only noted, and delivered (normally
as KeyboardInterrupt) once the section is done.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["sigint_deferred"]


@contextmanager
def sigint_deferred() -> Iterator[None]:
    """Run the ``with`` body with SIGINT held back, then deliver one that arrived.

    Only the main thread can change signal handlers; elsewhere, and when SIGINT is
    ignored or left to the OS default (e.g. a process started with SIGINT ignored, as
    background jobs of a non-interactive shell are), the body runs unchanged.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    if not callable(previous):  # SIG_IGN / SIG_DFL / None (set outside Python): leave it
        yield
        return
    pending: list[tuple[int, FrameType | None]] = []

    def note(signum: int, frame: FrameType | None) -> None:
        pending.append((signum, frame))

    signal.signal(signal.SIGINT, note)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if pending:
            previous(*pending[0])  # default_int_handler raises KeyboardInterrupt here
