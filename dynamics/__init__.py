"""Dynamics of serial hinge chains from MJCF: symbolic Lagrangian EOM checked against MuJoCo.

Public API::

    from dynamics import derive_eom
    eom = derive_eom()                      # the vx300s arm, fingers frozen at ±0.039 m (mid-range)
    eom = derive_eom("model.xml", joints=["j1", "j2"], backend="auto")
    eom.n, eom.joint_names
    eom.D(q); eom.C(q, qd); eom.G(q); eom.bias(q, qd)
    eom.inverse_dynamics(q, qd, qdd); eom.forward_dynamics(q, qd, tau)

Every numeric function takes one state (shape ``(n,)``) or a batch (``(N, n)``).
"""

from __future__ import annotations

from dynamics.eom.derive import EOM, EOMError, derive_eom

__all__ = ["EOM", "EOMError", "derive_eom"]
