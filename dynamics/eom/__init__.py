"""The equations of motion: chain extraction, symbolic derivation, code generation, backends, cache.

:func:`derive_eom` (in :mod:`dynamics.eom.derive`) is the entry point; ``from dynamics import
derive_eom`` is the same function.
"""

from __future__ import annotations

from dynamics.eom.derive import BACKENDS, EOM, EOMError, derive_eom

__all__ = ["BACKENDS", "EOM", "EOMError", "derive_eom"]
