"""The simulated arm's physical parameters: copied from an arm MJCF by name, and drawn per episode.

Only the simulated model (the scene an env steps) is touched here, never a believed
:class:`envs.vx300s.RobotModel`.

**The arm's parts** (:func:`arm_parts`): the moving bodies of the arm (every body below the
first arm joint's parent: shoulder .. finger links) and every joint on them (the six arm hinges
and the two finger slides).

**From a file** (:func:`robot_file_model`, :meth:`ArmPhysics.from_file`): for each of those
bodies its mass, inertia, centre of mass and inertial frame (``body_mass``, ``body_inertia``,
``body_ipos``, ``body_iquat``), and for each of those joints its ``damping``,
``frictionloss`` and ``armature``, by name. The scene's geometry, kinematics, contacts,
actuators, cup, glass and liquid stay the env's. A file missing one of the arm's joints or
bodies is refused, naming it.

**Drawn** (:class:`RobotDraw`; ``robot_randomization=``), from the env's seeded generator:

* ``"dynamics"`` (make-log's spread, :func:`dynamics.identification.robot_log.perturbed_robot`):
  every arm body's mass and inertia × U(1 − :data:`MASS_SPREAD`, 1 + :data:`MASS_SPREAD`)
  (one factor per body), its centre of mass moved by U(−:data:`COM_SPREAD`,
  +:data:`COM_SPREAD`) m per axis, each arm hinge's damping and frictionloss ×
  U(1 − :data:`FRICTION_SPREAD`, 1 + :data:`FRICTION_SPREAD`) (a factor each).
* ``"full"``: also each arm position servo's gain ``kp`` × U(1 − :data:`SERVO_GAIN_SPREAD`,
  1 + :data:`SERVO_GAIN_SPREAD`) (``gainprm[0]`` and ``biasprm[1] = −kp`` together; servo
  controller only: the ctc motors have no gain to vary) and a tool payload of
  U(:data:`PAYLOAD_KG`) kg: a point mass at the pinch site merged into the pinch site's body
  (its mass, centre of mass and inertia recomputed), and an action latency of 0 ..
  :data:`MAX_LATENCY` s in whole physics steps (uniform over 0 .. floor(MAX_LATENCY / timestep):
  0, 1 or 2 steps of 4 ms): each env step's new command reaches the controller that many
  physics steps late, the last command held until then (:meth:`RobotDraw.step`; with the
  servo controller a pure delay of the servo targets; with ctc the reference ramp to the new
  target starts late and still ends with the env step).

Every draw starts from the nominal values (the shipped arm or ``robot=``'s file), so draws never
compound, and ends with ``mujoco.mj_setConst``.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from .vx300s import ArmHandles, arm_name_map, arm_parts

__all__ = [
    "ROBOT_RANDOMIZATIONS", "MASS_SPREAD", "COM_SPREAD", "FRICTION_SPREAD", "SERVO_GAIN_SPREAD", "PAYLOAD_KG",
    "MAX_LATENCY",
    "arm_parts", "robot_file_model", "ArmPhysics", "ArmDraw", "RobotDraw",
]

ROBOT_RANDOMIZATIONS = ("none", "dynamics", "full")
MASS_SPREAD = 0.15  # relative, body mass and inertia (make-log's mass_pct)
COM_SPREAD = 0.01  # m per axis (make-log's com_cm)
FRICTION_SPREAD = 0.30  # relative, joint damping and frictionloss (make-log's friction_pct)
SERVO_GAIN_SPREAD = 0.10  # relative, position servo kp
PAYLOAD_KG = (0.0, 0.15)  # kg, tool payload at the pinch site
MAX_LATENCY = 0.008  # s, action latency (drawn in whole physics steps)
PAYLOAD_RADIUS = 0.025  # m, the payload's inertia is a solid sphere's of this radius (as make-log's)


def robot_file_model(argument: str, path: Any, names: tuple[tuple[str, ...], tuple[str, ...]] | None = None
                     ) -> mujoco.MjModel:
    """Load ``argument``'s arm MJCF (``robot=`` or ``belief=``) and check that it has the shipped
    arm's joints and moving bodies (``names``: (joints, bodies); default the shipped arm's).

    Raises ValueError naming the argument, the file and what is missing or unreadable.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{argument}: no arm MJCF file at {str(path)!r}")
    try:
        m = mujoco.MjModel.from_xml_path(str(p))
    except Exception as exc:  # MuJoCo's own error says what in the file is wrong
        raise ValueError(f"{argument}: {str(path)!r} does not load as an MJCF: {exc}") from exc
    joints, bodies = names if names is not None else shipped_names()
    J, B = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY
    for kind, what, wanted in ((J, "joint", joints), (B, "body", bodies)):
        missing = [n for n in wanted if mujoco.mj_name2id(m, kind, n) < 0]
        if missing:
            raise ValueError(f"{argument}: {str(path)!r} is not this arm: it has no {what} "
                             f"{', '.join(map(repr, missing))} (the arm's {what} names: {', '.join(wanted)})")
    return m


@functools.lru_cache(maxsize=None)  # the shipped file does not change within a process
def shipped_names() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The shipped arm's (joint names, moving body names), what a ``robot=``/``belief=`` file must have."""
    from .vx300s import VX300S, RobotModel

    m = RobotModel.shipped(VX300S).torque_model()
    bodies, joints = arm_parts(m, ArmHandles.from_model(m, VX300S))
    return tuple(m.joint(int(j)).name for j in joints), tuple(m.body(int(b)).name for b in bodies)


@dataclass
class ArmPhysics:
    """The arm's physical parameters in one model (copies): per body (mass kg, inertia kg·m²
    principal, ipos m, iquat) and per joint dof (damping N·m·s/rad, frictionloss N·m, armature
    kg·m²), and the arm servos' ``gainprm``/``biasprm`` rows."""

    bodies: np.ndarray
    dofs: np.ndarray
    actuators: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    ipos: np.ndarray
    iquat: np.ndarray
    damping: np.ndarray
    frictionloss: np.ndarray
    armature: np.ndarray
    gainprm: np.ndarray
    biasprm: np.ndarray

    @classmethod
    def read(cls, model: mujoco.MjModel, *, bodies: np.ndarray, dofs: np.ndarray, actuators: np.ndarray
             ) -> ArmPhysics:
        return cls(bodies=bodies, dofs=dofs, actuators=actuators, mass=model.body_mass[bodies].copy(),
                   inertia=model.body_inertia[bodies].copy(), ipos=model.body_ipos[bodies].copy(),
                   iquat=model.body_iquat[bodies].copy(), damping=model.dof_damping[dofs].copy(),
                   frictionloss=model.dof_frictionloss[dofs].copy(), armature=model.dof_armature[dofs].copy(),
                   gainprm=model.actuator_gainprm[actuators].copy(), biasprm=model.actuator_biasprm[actuators].copy())

    def write(self, model: mujoco.MjModel) -> None:
        """Write these values into ``model`` (call ``mj_setConst`` after)."""
        b, d, a = self.bodies, self.dofs, self.actuators
        model.body_mass[b], model.body_inertia[b] = self.mass, self.inertia
        model.body_ipos[b], model.body_iquat[b] = self.ipos, self.iquat
        model.dof_damping[d], model.dof_frictionloss[d], model.dof_armature[d] = (
            self.damping, self.frictionloss, self.armature)
        model.actuator_gainprm[a], model.actuator_biasprm[a] = self.gainprm, self.biasprm

    def copy(self) -> ArmPhysics:
        return ArmPhysics(**{k: np.array(v, copy=True) for k, v in self.__dict__.items()})

    def from_file(self, model: mujoco.MjModel, source: mujoco.MjModel) -> ArmPhysics:
        """These parameters with the bodies' inertials and the joints' damping, frictionloss and
        armature of ``source`` (an arm MJCF checked by :func:`robot_file_model`), matched by name."""
        out = self.copy()
        sb, sd = arm_name_map(model, source, self.bodies, self.dofs)
        out.mass, out.inertia = source.body_mass[sb].copy(), source.body_inertia[sb].copy()
        out.ipos, out.iquat = source.body_ipos[sb].copy(), source.body_iquat[sb].copy()
        out.damping, out.frictionloss = source.dof_damping[sd].copy(), source.dof_frictionloss[sd].copy()
        out.armature = source.dof_armature[sd].copy()
        return out


@dataclass
class ArmDraw:
    """One drawn arm: the factors and offsets of a draw (see the module docstring)."""

    mass_scale: np.ndarray  # per arm body
    com_offset: np.ndarray  # per arm body, (3,) m
    damping_scale: np.ndarray  # per arm hinge
    frictionloss_scale: np.ndarray  # per arm hinge
    servo_gain_scale: np.ndarray | None = None  # per arm servo ("full", servo controller)
    payload_kg: float = 0.0  # ("full")
    latency_steps: int = 0  # physics steps ("full")


class RobotDraw:
    """The simulated arm's nominal parameters and the per-episode draws on them.

    ``model``: the scene an env steps; ``arm``: its arm; ``mode``: one of
    :data:`ROBOT_RANDOMIZATIONS`; ``source``: ``robot=``'s file (checked by
    :func:`robot_file_model`) or model whose arm is nominal (None: the scene's own arm).
    """

    def __init__(self, model: mujoco.MjModel, arm: ArmHandles, *, mode: str = "none",
                 source: mujoco.MjModel | str | os.PathLike | None = None) -> None:
        if source is not None and not isinstance(source, mujoco.MjModel):
            source = robot_file_model("robot", source)
        self.model, self.arm, self.mode = model, arm, mode
        self.latency_steps = 0  # of the arm in the model now (see step)
        bodies, joints = arm_parts(model, arm)
        self.body_names = tuple(model.body(int(b)).name for b in bodies)
        self.hinge_names = arm.spec.arm_joints
        # The arm servos vary only where they are position servos (kp in gainprm[0], -kp in biasprm[1]).
        self.servo = arm.servo_arm(model)
        read = ArmPhysics.read(model, bodies=bodies, dofs=model.jnt_dofadr[joints].copy(),
                               actuators=arm.arm_actuators.copy())
        self.nominal = read if source is None else read.from_file(model, source)
        self._scratch = mujoco.MjData(model)  # mj_setConst's workspace (the env's data stays as it is)
        if source is not None:
            self._write(self.nominal)
        # Where the arm hinges' dofs sit in ArmPhysics.dofs; the pinch site's body and point.
        self._hinge_rows = np.array([int(np.flatnonzero(self.nominal.dofs == d)[0]) for d in arm.arm_dofs])
        site = arm.pinch_site
        self._payload_row = int(np.flatnonzero(bodies == model.site_bodyid[site])[0])
        self._payload_pos = model.site_pos[site].copy()  # in its body's frame, m

    def draw(self, rng: np.random.Generator) -> ArmDraw | None:
        """Put the nominal arm back into the model and draw the episode's arm from ``rng`` (which
        :meth:`apply` writes); mode "none": None, nothing drawn and the model untouched."""
        if self.mode == "none":
            return None
        self._write(self.nominal)
        self.latency_steps = 0
        n, h = len(self.body_names), len(self.hinge_names)
        out = ArmDraw(mass_scale=rng.uniform(1 - MASS_SPREAD, 1 + MASS_SPREAD, n),
                      com_offset=rng.uniform(-COM_SPREAD, COM_SPREAD, (n, 3)),
                      damping_scale=rng.uniform(1 - FRICTION_SPREAD, 1 + FRICTION_SPREAD, h),
                      frictionloss_scale=rng.uniform(1 - FRICTION_SPREAD, 1 + FRICTION_SPREAD, h))
        if self.mode == "full":
            gains = rng.uniform(1 - SERVO_GAIN_SPREAD, 1 + SERVO_GAIN_SPREAD, h)
            out.servo_gain_scale = gains if self.servo else None
            out.payload_kg = float(rng.uniform(*PAYLOAD_KG))
            out.latency_steps = int(rng.integers(0, int(MAX_LATENCY / self.model.opt.timestep + 1e-9) + 1))
        return out

    def physics(self, drawn: ArmDraw | None) -> ArmPhysics:
        """The parameters of ``drawn`` (the nominal ones for None)."""
        p = self.nominal.copy()
        if drawn is None:
            return p
        p.mass *= drawn.mass_scale
        p.inertia *= drawn.mass_scale[:, None]
        p.ipos += drawn.com_offset
        p.damping[self._hinge_rows] *= drawn.damping_scale
        p.frictionloss[self._hinge_rows] *= drawn.frictionloss_scale
        if drawn.servo_gain_scale is not None:
            p.gainprm[:, 0] *= drawn.servo_gain_scale
            p.biasprm[:, 1] *= drawn.servo_gain_scale
        if drawn.payload_kg > 0:
            _add_point_mass(p, self._payload_row, drawn.payload_kg, self._payload_pos)
        return p

    def apply(self, drawn: ArmDraw | None) -> None:
        """Write ``drawn``'s arm into the model (None: leave the model as it is)."""
        if drawn is not None:
            self._write(self.physics(drawn))
            self.latency_steps = drawn.latency_steps

    def step(self, controller: Any, data: mujoco.MjData, *, prev_target: np.ndarray, target: np.ndarray,
             prev_finger: float, finger: float, n_substeps: int) -> None:
        """One env step of ``controller`` (``Controller.step``'s arguments) on this arm: with an
        action latency of k physics steps, the last command (``prev_target``, ``prev_finger``) holds
        for k steps and the new one runs the remaining ``n_substeps - k``."""
        k = min(self.latency_steps, n_substeps - 1)
        if k > 0:
            controller.step(data, prev_target, prev_target, prev_finger, k)
        controller.step(data, prev_target, target, finger, n_substeps - k)

    def info(self, drawn: ArmDraw | None) -> dict[str, Any]:
        """The reset's info entry: ``{"robot": summary}`` for a drawn arm, {} for none."""
        return {} if drawn is None else {"robot": self.summary(drawn)}

    def _write(self, physics: ArmPhysics) -> None:
        physics.write(self.model)
        # The model's derived constants (subtree masses, inverse weights the solver scales by).
        mujoco.mj_setConst(self.model, self._scratch)

    def summary(self, drawn: ArmDraw) -> dict[str, Any]:
        """``info["robot"]``: the drawn arm's numbers (per body, per hinge; SI units)."""
        p = self.physics(drawn)
        bodies = {name: {"mass_kg": float(p.mass[i]), "mass_scale": float(drawn.mass_scale[i]),
                         "com_offset_m": drawn.com_offset[i].tolist()} for i, name in enumerate(self.body_names)}
        joints = {}
        for k, name in enumerate(self.hinge_names):
            r = self._hinge_rows[k]
            joints[name] = {"damping": float(p.damping[r]), "damping_scale": float(drawn.damping_scale[k]),
                            "frictionloss": float(p.frictionloss[r]),
                            "frictionloss_scale": float(drawn.frictionloss_scale[k])}
            if drawn.servo_gain_scale is not None:
                joints[name]["servo_kp"] = float(p.gainprm[k, 0])
                joints[name]["servo_gain_scale"] = float(drawn.servo_gain_scale[k])
        return {"randomization": self.mode, "bodies": bodies, "joints": joints, "payload_kg": drawn.payload_kg,
                "latency_steps": drawn.latency_steps, "latency_s": drawn.latency_steps * float(self.model.opt.timestep)}

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_scratch"] = None  # a workspace: made afresh
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._scratch = mujoco.MjData(self.model)


def _add_point_mass(p: ArmPhysics, row: int, mass: float, pos: np.ndarray) -> None:
    """Merge a solid sphere of ``mass`` kg (radius :data:`PAYLOAD_RADIUS`) centred at ``pos`` (body
    frame, m) into body row ``row`` of ``p``: new mass, centre of mass and principal inertia."""
    m0, c0 = float(p.mass[row]), p.ipos[row].copy()
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, p.iquat[row])
    R = R.reshape(3, 3)
    M = m0 + mass
    c = (m0 * c0 + mass * pos) / M

    def shift(m: float, r: np.ndarray) -> np.ndarray:  # parallel axis term of a mass m at offset r
        return m * (float(r @ r) * np.eye(3) - np.outer(r, r))

    I = (R @ np.diag(p.inertia[row]) @ R.T + shift(m0, c0 - c)
         + 0.4 * mass * PAYLOAD_RADIUS**2 * np.eye(3) + shift(mass, pos - c))
    w, V = np.linalg.eigh(0.5 * (I + I.T))
    if np.linalg.det(V) < 0:
        V[:, 0] = -V[:, 0]
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, V.ravel())
    p.mass[row], p.ipos[row], p.inertia[row], p.iquat[row] = M, c, w, q


def write_arm_file(model: mujoco.MjModel, physics: ArmPhysics, path: str | os.PathLike,
                   *, template: str | os.PathLike) -> None:
    """Write an arm MJCF to ``path``: the bare arm of ``template`` (an ``assets`` arm file) with
    ``physics``' link inertials and joint damping, frictionloss and armature (their ids are
    ``model``'s, matched into the file by name). Actuators and kinematics stay the template's.

    Written complete or not at all; the file is refused (ValueError) before writing if MuJoCo
    would not load it."""
    from outputs import write_text_atomic

    spec = mujoco.MjSpec.from_file(str(template))
    for i, b in enumerate(physics.bodies):
        sb = spec.body(model.body(int(b)).name)
        sb.mass, sb.inertia = float(physics.mass[i]), physics.inertia[i].copy()
        sb.ipos, sb.iquat = physics.ipos[i].copy(), physics.iquat[i].copy()
        sb.fullinertia = np.full(6, np.nan)  # the principal inertia and iquat say it all
        sb.explicitinertial = True
    for i, dof in enumerate(physics.dofs):
        jt = spec.joint(model.joint(int(model.dof_jntid[dof])).name)
        jt.damping = np.concatenate([[float(physics.damping[i])], np.asarray(jt.damping)[1:]])  # [linear, ...]
        jt.frictionloss, jt.armature = float(physics.frictionloss[i]), float(physics.armature[i])
    xml = spec.to_xml()
    try:
        mujoco.MjModel.from_xml_string(xml)
    except Exception as exc:  # a drawn inertia MuJoCo refuses (it never should: every draw scales a valid one)
        raise ValueError(f"the drawn arm does not compile: {exc}") from exc
    write_text_atomic(Path(path), xml)
