"""argparse ``type`` helpers of the ``python -m dynamics`` commands that no other command shares.

The general ones (seeds, finite and bounded numbers) live in :mod:`outputs.argtypes`, the one
home every command's numeric flags go through.
"""

from __future__ import annotations

import argparse
import math
from typing import Callable

__all__ = ["auto_or_number"]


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
