"""Checked command-line values shared by every command: seeds, finite and bounded numbers.

Each argparse ``type=`` here refuses ``nan``, ``inf`` and values outside the documented range
while the command line is parsed: argparse prefixes the message with the flag
(``argument --hold: must be ...``), prints the usage and exits with code 2 before any work
starts. The ``check_*`` functions apply the same rules to values given from Python
(request dataclasses, configs) and raise ``ValueError`` naming the option.
"""

from __future__ import annotations

import argparse
import math
from typing import Callable

__all__ = ["SEED_LIMIT", "bounded_int", "check_finite", "check_seed", "finite_float", "finite_number", "seed"]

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
    """argparse type: any finite float (``nan``, ``inf`` refused)."""
    try:
        return check_finite(float(text), "a number")
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}") from None


def _interval(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    lo = "(-inf" if low is None else f"{'(' if low_open else '['}{low:g}"
    hi = "inf)" if high is None else f"{high:g}{')' if high_open else ']'}"
    return f"{lo}, {hi}"


def finite_number(unit: str, *, low: float | None = None, high: float | None = None,
                  low_open: bool = False, high_open: bool = False,
                  why: str | None = None) -> Callable[[str], float]:
    """An argparse ``type``: a finite float within ``low..high`` (``None``: no bound on that side;
    ``*_open``: the bound itself excluded). ``unit`` and ``why`` (the reason for the range) go
    into the message, which argparse prefixes with the flag: ``argument --hold: must be ...``."""
    rng = _interval(low, high, low_open, high_open)
    reason = f" ({why})" if why else ""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number ({unit}), got {text!r}") from None
        ok = math.isfinite(v)
        ok = ok and (low is None or (v > low if low_open else v >= low))
        ok = ok and (high is None or (v < high if high_open else v <= high))
        if not ok:
            raise argparse.ArgumentTypeError(f"must be a finite number in {rng} {unit}{reason}, got {text!r}")
        return v

    return parse


def bounded_int(*, low: int, high: int | None = None, what: str = "",
                why: str | None = None) -> Callable[[str], int]:
    """An argparse ``type``: a whole number within ``low..high`` (``high=None``: no upper bound);
    ``what`` names the count in the message (e.g. ``"excitations"``), ``why`` gives the reason."""
    rng = f"within {low}..{high}" if high is not None else f"at least {low}"
    noun = f" of {what}" if what else ""
    reason = f" ({why})" if why else ""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number{noun}, got {text!r}") from None
        if v < low or (high is not None and v > high):
            raise argparse.ArgumentTypeError(f"must be a whole number{noun} {rng}{reason}, got {text!r}")
        return v

    return parse
