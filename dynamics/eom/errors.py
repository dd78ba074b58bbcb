"""Exceptions of the dynamics package."""

from __future__ import annotations


class EOMError(ValueError):
    """A request the EOM code cannot honour (bad model, joint set, backend or input)."""
