"""argparse ``type`` helpers shared by the ``python -m dynamics`` commands.

Every numeric flag goes through one of these, so ``nan``, ``inf`` and values out of the
documented range are refused while the command line is parsed (exit 2, one line naming the
flag and the value), before any work starts.
"""

from __future__ import annotations

import argparse
import math
from typing import Callable

__all__ = ["auto_or_number", "bounded_int", "finite_number"]


def auto_or_number(option: str, unit: str, low: float = 0.0,
                   high: float | None = None) -> Callable[[str], "str | float"]:
    """An argparse ``type`` for ``option``: the word ``auto`` (returned as is) or a finite number
    in ``[low, high]`` (``high=None``: no upper bound), ``unit`` named in the messages."""

    def parse(text: str) -> str | float:
        if text == "auto":
            return text
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} must be 'auto' or a number ({unit}), got {text!r}") from None
        if not (math.isfinite(v) and v >= low and (high is None or v <= high)):
            bound = f"within {low:g}..{high:g} {unit}" if high is not None else f"at least {low:g} {unit}"
            raise argparse.ArgumentTypeError(f"{option} must be {bound}, got {v}")
        return v

    return parse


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
