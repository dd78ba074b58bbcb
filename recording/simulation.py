"""Logging a ``python -m dynamics simulate`` result: EOM prediction vs MuJoCo."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from .recorder import NullRecorder, Recorder

__all__ = ["log_simulation"]


def _trial_model(info: Mapping[str, Any]) -> mujoco.MjModel | None:
    """The fingers-welded trial model the simulation ran on, for drawing it in 3D."""
    try:
        from dynamics.trials import trial_model
    except ImportError:  # recording is usable without the dynamics package
        return None
    name = str(info.get("model", "arm_torque"))
    try:
        return trial_model(None if name == "arm_torque" else name)
    except Exception:  # e.g. a recorded log without a model file: plot without 3D robots
        return None


def log_simulation(
    recorder: Recorder | NullRecorder | None,
    out: dict,
    *,
    model: mujoco.MjModel | None = None,
    name: str = "simulate",
) -> dict:
    """Log one EOM-vs-MuJoCo simulation and return ``out`` unchanged (so it chains).

    Args:
        recorder: from :func:`recording.open_recording` (``None`` or a
            :class:`NullRecorder`: recording is off, nothing happens).
        out: the dict of ``dynamics.cli_friction.run_simulate``: ``t`` (T,),
            ``joint_names`` (n), ``mujoco`` and ``eom`` (quantity -> (T, n) arrays, e.g.
            ``q, qd, qdd`` and MuJoCo's ``tau``), optional ``info``.
        model: the model to draw both robots with (default: the trial model rebuilt from
            ``out["info"]["model"]``).
        name: entity subtree.

    Entities: ``simulate/compare/<q|qd|qdd|tau>/<joint>/{mujoco,eom}``,
    ``simulate/error/<q|qd|qdd>/<joint>`` (EOM minus MuJoCo), ``simulate/scene_mujoco``
    and ``simulate/scene_eom`` (the two robots, the EOM one translucent orange).
    """
    if recorder is None or not recorder.enabled:
        return out
    t = np.asarray(out["t"], dtype=float)
    names = list(out["joint_names"])
    trajectories = {}
    for src in ("mujoco", "eom"):
        trajectories[src] = {
            k: np.asarray(v)
            for k, v in out[src].items()
            if np.ndim(v) == 2 and np.shape(v) == (t.size, len(names))
        }
    info = out.get("info", {})
    if model is None:
        model = _trial_model(info)
    meta = {k: info[k] for k in ("model", "seed", "friction", "eom_wall_s") if k in info}
    if "errors" in out:
        meta.update(
            {f"{k} per joint": np.array2string(np.asarray(v), precision=3) for k, v in out["errors"].items()}
        )
    recorder.log_comparison(t, trajectories, joint_names=names, name=name, model=model, meta=meta)
    return out
