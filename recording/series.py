"""Time series for rerun: per-joint signals read from ``MjData`` and buffered scalars.

Everything is buffered per step and sent as columns (``send_columns``), one call per
entity per flush, so the per-step cost is a few small array copies.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
import rerun as rr

__all__ = ["JointSignals", "ScalarBuffer", "JOINT_QUANTITIES", "time_columns"]

#: Per-joint quantities, their entity names and units.
JOINT_QUANTITIES: dict[str, str] = {
    "q": "joint position (rad for hinges, m for slides)",
    "qd": "joint velocity (rad/s or m/s)",
    "tau_cmd": "commanded actuator torque/force, before force limits (N·m or N)",
    "tau_applied": "actuator torque/force MuJoCo applied (qfrc_actuator, after limits)",
}

_JNT = mujoco.mjtJoint


class JointSignals:
    """Reads q, q̇, commanded and applied actuator torque of chosen joints from ``MjData``.

    The commanded torque is what the actuators were asked for: for actuators with a
    joint transmission, fixed gain and affine (or no) bias and no activation dynamics
    (MuJoCo's position servos and motors), ``gear * (gain*ctrl + b0 + b1*length +
    b2*velocity)`` with ``ctrl`` clipped to its ctrlrange, *before* ``forcerange`` /
    ``actuatorfrcrange`` clamping. It equals the applied torque (``qfrc_actuator``) when
    nothing saturates. For other actuators it falls back to ``actuator_force``.

    Args:
        model: the compiled model.
        joints: joint names; default every hinge and slide joint except those of
            ``exclude_bodies`` (free/ball joints of loose objects are left out too: those
            show up as body poses in the scene).
        exclude_bodies: body ids whose joints the default leaves out (the liquid
            particles, which may sit on slide joints).

    Raises:
        ValueError: a joint name is unknown or not a hinge/slide (lists the valid ones).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        joints: Sequence[str] | None = None,
        exclude_bodies: Sequence[int] = (),
    ) -> None:
        scalar = [
            j
            for j in range(model.njnt)
            if int(model.jnt_type[j]) in (int(_JNT.mjJNT_HINGE), int(_JNT.mjJNT_SLIDE))
        ]
        valid = {model.joint(j).name or f"joint_{j}": j for j in scalar}
        if joints is None:
            excluded = {int(b) for b in exclude_bodies}
            ids = [j for j in scalar if int(model.jnt_bodyid[j]) not in excluded]
        else:
            unknown = [n for n in joints if n not in valid]
            if unknown:
                raise ValueError(
                    f"unknown or non-scalar joint(s) {unknown}; valid hinge/slide joints: {sorted(valid)}"
                )
            ids = [valid[n] for n in joints]
        self.joint_ids = np.array(ids, dtype=int)
        self.names = [model.joint(j).name or f"joint_{j}" for j in ids]
        self.qpos_adr = model.jnt_qposadr[self.joint_ids]
        self.dof_adr = model.jnt_dofadr[self.joint_ids]

        col_of_joint = {int(j): i for i, j in enumerate(self.joint_ids)}
        affine, fallback = [], []
        for a in range(model.nu):
            if int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
                continue
            col = col_of_joint.get(int(model.actuator_trnid[a, 0]))
            if col is None:
                continue
            simple = (
                int(model.actuator_dyntype[a]) == int(mujoco.mjtDyn.mjDYN_NONE)
                and int(model.actuator_gaintype[a]) == int(mujoco.mjtGain.mjGAIN_FIXED)
                and int(model.actuator_biastype[a])
                in (int(mujoco.mjtBias.mjBIAS_NONE), int(mujoco.mjtBias.mjBIAS_AFFINE))
            )
            (affine if simple else fallback).append((a, col))
        self._aff = np.array([a for a, _ in affine], dtype=int)
        self._aff_col = np.array([c for _, c in affine], dtype=int)
        self._fb = np.array([a for a, _ in fallback], dtype=int)
        self._fb_col = np.array([c for _, c in fallback], dtype=int)
        a = self._aff
        self._gear = model.actuator_gear[a, 0].copy()
        self._gain = model.actuator_gainprm[a, 0].copy()
        bias_on = model.actuator_biastype[a] == int(mujoco.mjtBias.mjBIAS_AFFINE)
        self._bias = model.actuator_biasprm[a, :3] * bias_on[:, None]
        limited = model.actuator_ctrllimited[a].astype(bool)
        rng = model.actuator_ctrlrange[a]
        self._lo = np.where(limited, rng[:, 0], -np.inf)
        self._hi = np.where(limited, rng[:, 1], np.inf)
        self._fb_gear = model.actuator_gear[self._fb, 0].copy()

    @property
    def n(self) -> int:
        return len(self.names)

    def commanded(self, data: mujoco.MjData) -> np.ndarray:
        """(n,) commanded joint torque/force now (see the class docstring)."""
        snap = self.capture(data)
        return self.rows([snap])[0, 2]

    def capture(self, data: mujoco.MjData, tau_cmd: np.ndarray | None = None) -> tuple:
        """Copy the raw signals of this step (whole-array copies; converted in :meth:`rows`)."""
        if tau_cmd is not None:
            tau_cmd = np.array(tau_cmd, dtype=float)
            if tau_cmd.shape != (self.n,):
                raise ValueError(
                    f"tau_cmd must have shape ({self.n},) for joints {self.names}, got {tau_cmd.shape}"
                )
        return (
            data.qpos.copy(),
            data.qvel.copy(),
            data.qfrc_actuator.copy(),
            data.ctrl.copy(),
            data.actuator_length.copy(),
            data.actuator_velocity.copy(),
            data.actuator_force.copy(),
            tau_cmd,
        )

    def rows(self, snaps: Sequence[tuple]) -> np.ndarray:
        """(T, 4, n) from T captures: q, qd, tau_cmd, tau_applied (:data:`JOINT_QUANTITIES` order)."""
        T = len(snaps)
        out = np.empty((T, 4, self.n))
        out[:, 0] = np.stack([s[0] for s in snaps])[:, self.qpos_adr]
        out[:, 1] = np.stack([s[1] for s in snaps])[:, self.dof_adr]
        out[:, 3] = np.stack([s[2] for s in snaps])[:, self.dof_adr]
        tau = np.zeros((T, self.n))
        if self._aff.size:
            a = self._aff
            ctrl = np.clip(np.stack([s[3] for s in snaps])[:, a], self._lo, self._hi)
            length = np.stack([s[4] for s in snaps])[:, a]
            vel = np.stack([s[5] for s in snaps])[:, a]
            force = self._gain * ctrl + self._bias[:, 0] + self._bias[:, 1] * length + self._bias[:, 2] * vel
            for k, col in enumerate(self._aff_col):
                tau[:, col] += self._gear[k] * force[:, k]
        if self._fb.size:
            fb = np.stack([s[6] for s in snaps])[:, self._fb]
            for k, col in enumerate(self._fb_col):
                tau[:, col] += self._fb_gear[k] * fb[:, k]
        given = [i for i, s in enumerate(snaps) if s[7] is not None]
        if given:
            tau[given] = np.stack([snaps[i][7] for i in given])
        out[:, 2] = tau
        return out


class ScalarBuffer:
    """Scalars keyed by entity path, each with its own (step, time) rows, sent as columns."""

    def __init__(self) -> None:
        self._rows: dict[str, tuple[list[int], list[float], list[float]]] = {}

    def add(self, entity: str, step: int, time: float, value: float) -> None:
        steps, times, values = self._rows.setdefault(entity, ([], [], []))
        steps.append(step)
        times.append(time)
        values.append(float(value))

    def __len__(self) -> int:
        return sum(len(r[0]) for r in self._rows.values())

    def send(self, rec: rr.RecordingStream, step_timeline: str, time_timeline: str) -> None:
        indexes: dict[tuple[int, ...], list[rr.TimeColumn]] = {}  # most entities share the steps
        for entity, (steps, times, values) in self._rows.items():
            n = min(len(steps), len(times), len(values))  # complete rows only (see Episode.flush)
            if not n:
                continue
            key = tuple(steps[:n])
            if key not in indexes:
                indexes[key] = time_columns(steps[:n], times[:n], step_timeline, time_timeline)
            rec.send_columns(
                entity, indexes=indexes[key], columns=rr.Scalars.columns(scalars=np.asarray(values[:n]))
            )
        self._rows.clear()


def time_columns(
    steps: Sequence[int], times: Sequence[float], step_timeline: str, time_timeline: str
) -> list[rr.TimeColumn]:
    """The two index columns; times in seconds rounded to whole nanoseconds (rerun's own
    float conversion truncates, turning 0.02 s into 19 999 999 ns)."""
    ns = np.round(np.asarray(times, dtype=float) * 1e9).astype(np.int64).astype("timedelta64[ns]")
    return [
        rr.TimeColumn(step_timeline, sequence=np.asarray(steps, dtype=np.int64)),
        rr.TimeColumn(time_timeline, duration=ns),
    ]
