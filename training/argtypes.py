"""Checked command-line values shared by the training CLIs: seeds and finite floats.

Each check exists twice over one rule: ``check_*`` raises ``ValueError`` naming the option (for
the request dataclasses used from Python), and the argparse ``type=`` wrapper turns that into
argparse's own error, which names the flag, prints the usage and exits with code 2 before any
work starts.
"""

from __future__ import annotations

import argparse
import math

#: Seeds are below 2**31 so that the offsets the tools add (a session's 1000, distill's 200 000 for
#: head episodes, fine-tuning's 50 000) stay inside NumPy's 32-bit seed range.
SEED_LIMIT = 2**31


def check_seed(value: object, name: str) -> int:
    """``value`` as a seed: an integer in ``0 .. SEED_LIMIT - 1``, else ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < SEED_LIMIT:
        raise ValueError(f"{name} must be an integer in 0..{SEED_LIMIT - 1}, got {value!r}")
    return value


def check_finite(value: object, name: str) -> float:
    """``value`` as a finite float, else ``ValueError`` naming ``name`` (NaN compares false with
    every bound, so a range check alone lets it through)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def seed(text: str) -> int:
    """argparse type: a non-negative integer seed (see :func:`check_seed`)."""
    try:
        return check_seed(int(text), "a seed")
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer in 0..{SEED_LIMIT - 1}, got {text!r}") from None


def finite_float(text: str) -> float:
    """argparse type: a finite float (``nan``, ``inf`` refused)."""
    try:
        return check_finite(float(text), "a number")
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}") from None
