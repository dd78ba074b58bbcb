"""Argument types shared by the command lines (``argparse`` ``type=`` callables).

A type refuses a bad value at parse time, so argparse prints one line naming the flag
(``error: argument --seed: ...``) before any work starts.
"""

from __future__ import annotations

import argparse

__all__ = ["seed_arg"]


def seed_arg(text: str) -> int:
    """A seed: a non-negative integer (what numpy's ``SeedSequence``, and so Gymnasium's
    ``reset(seed=...)``, accepts). Use as ``add_argument("--seed", type=seed_arg)``."""
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(
            f"must be a non-negative integer (numpy's SeedSequence takes no negative seeds), got {value}"
        )
    return value
