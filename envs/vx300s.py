"""The ViperX 300 S arm: its names, home pose, gripper limits and action layout, and two views of it.

Everything the task code knows about the arm comes from here; a second arm plugs in as another
:class:`ArmSpec` (and its MJCF files in a :class:`RobotModel`).

Two models of the arm are kept apart:

* **the simulated arm**: the joints, actuators, site and fingers inside the ``MjModel`` an env
  steps (the scene). :meth:`ArmHandles.from_model` looks them up once; the env, its controllers
  and the liquid observer's joint readings use those ids.
* **the believed arm** (:class:`RobotModel`): what a controller, observer or planner thinks the
  arm is, built from MJCF files of the bare arm. The computed-torque controller's EOM and
  friction feed-forward, the liquid observer's EOM, friction and payload kinematics, and the
  expert's IK and servo feed-forward are made from it. :meth:`RobotModel.shipped` is the
  shipped arm; each model it loads is a fresh ``MjModel``, never the simulated one, even when
  the files agree.

The action (:data:`ACTION_DIM` = 7): ``a[ARM_ACTION]`` moves the six arm joint targets
(:attr:`ArmSpec.arm_joints` order), ``a[GRIPPER_ACTION]`` is the gripper command, -1 closed ..
+1 open (:meth:`ArmSpec.finger_target`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from assets import ARM_JOINTS, model_path

__all__ = [
    "ArmSpec", "ArmHandles", "RobotModel", "VX300S", "ARM_JOINTS", "HOME", "FINGER_OPEN", "FINGER_CLOSED",
    "PAD_INSET", "FINGER_JOINTS", "PAD_GEOMS", "PINCH_SITE", "ACTION_DIM", "ARM_ACTION", "GRIPPER_ACTION",
    "arm_parts", "arm_name_map", "copy_arm_physics",
]


@dataclass(frozen=True)
class ArmSpec:
    """The names and fixed numbers of one arm model (what its MJCF calls things).

    Attributes:
        name: the arm's name.
        arm_joints: the arm's hinge joints, base to tip (the action's and observation's order).
        finger_joints: the two finger slides (left, right; the right one mirrors the left).
        finger_bodies: the finger links.
        pad_geoms: the finger pads (what a grasp must touch with).
        pinch_site: the site between the pads (the IK target, the payload's point).
        arm_actuators: the arm joints' actuators, in ``arm_joints`` order.
        gripper_actuator: the left finger's actuator.
        home: the arm's home pose (6,), rad.
        home_key: the MJCF keyframe of that pose.
        finger_open / finger_closed: the left finger joint's open and closed targets, m.
        pad_inset: how far a pad's inner face lies inside its finger joint's position, m.
        servo_variant / torque_variant: the ``assets`` variants of the bare arm with its
            position servos and with joint-torque motors (the shipped believed model).
    """

    name: str = "vx300s"
    arm_joints: tuple[str, ...] = ARM_JOINTS
    finger_joints: tuple[str, str] = ("left_finger", "right_finger")
    finger_bodies: tuple[str, str] = ("left_finger_link", "right_finger_link")
    pad_geoms: tuple[str, str] = ("left_finger_pad", "right_finger_pad")
    pinch_site: str = "pinch"
    arm_actuators: tuple[str, ...] = ARM_JOINTS
    gripper_actuator: str = "gripper"
    home: tuple[float, ...] = (0.0, -0.96, 1.16, 0.0, -0.3, 0.0)
    home_key: str = "home"
    finger_open: float = 0.057
    finger_closed: float = 0.021
    pad_inset: float = 0.008
    servo_variant: str = "arm"
    torque_variant: str = "arm_torque"

    def finger_target(self, cmd: float) -> float:
        """The left finger joint's target, m, for a gripper command ``cmd`` in [-1 closed, +1 open]."""
        return self.finger_closed + 0.5 * (cmd + 1.0) * (self.finger_open - self.finger_closed)

    def pad_gap(self, finger_qpos: float) -> float:
        """The distance between the pads' inner faces, m, at left finger joint position ``finger_qpos``."""
        return 2.0 * (finger_qpos - self.pad_inset)


#: The shipped arm.
VX300S = ArmSpec()
HOME = np.array(VX300S.home)  # rad, ARM_JOINTS order
FINGER_OPEN, FINGER_CLOSED = VX300S.finger_open, VX300S.finger_closed  # left finger joint, m
PAD_INSET = VX300S.pad_inset  # m
FINGER_JOINTS = VX300S.finger_joints
PAD_GEOMS = VX300S.pad_geoms
PINCH_SITE = VX300S.pinch_site
ACTION_DIM = 7
ARM_ACTION = slice(0, 6)  # the arm joints' target increments
GRIPPER_ACTION = 6  # the gripper command


def _ids(model: mujoco.MjModel, kind: mujoco.mjtObj, names: tuple[str, ...], what: str) -> np.ndarray:
    ids = np.array([mujoco.mj_name2id(model, kind, n) for n in names], dtype=int)
    missing = [n for n, i in zip(names, ids) if i < 0]
    if missing:
        raise ValueError(f"the model has no {what} {', '.join(map(repr, missing))} (the arm's names: "
                         f"{', '.join(names)})")
    return ids


@dataclass(frozen=True, eq=False)
class ArmHandles:
    """Where one arm sits in a compiled model: ids and addresses, looked up once.

    Attributes:
        spec: the arm's names and numbers.
        arm_joints / arm_qpos / arm_dofs: the arm joints' ids, qpos and dof addresses (6,).
        joint_lo / joint_hi: their ranges (6,), rad.
        arm_actuators: the arm joints' actuator ids (6,); gripper_actuator: the finger's.
        finger_joints / finger_qpos / finger_dofs: the finger slides' ids and addresses (2,).
        finger_bodies / pad_geoms: the finger links' body ids and the pads' geom ids (2,).
        pinch_site: the pinch site's id.
    """

    spec: ArmSpec
    arm_joints: np.ndarray
    arm_qpos: np.ndarray
    arm_dofs: np.ndarray
    joint_lo: np.ndarray
    joint_hi: np.ndarray
    arm_actuators: np.ndarray
    gripper_actuator: int
    finger_joints: np.ndarray
    finger_qpos: np.ndarray
    finger_dofs: np.ndarray
    finger_bodies: np.ndarray
    pad_geoms: tuple[int, int]
    pinch_site: int

    @classmethod
    def from_model(cls, model: mujoco.MjModel, spec: ArmSpec = VX300S) -> ArmHandles:
        """The handles of ``spec``'s arm in ``model``; a missing name is refused (ValueError naming it)."""
        J, B, G, S, A = (mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_GEOM,
                         mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_ACTUATOR)
        joints = _ids(model, J, spec.arm_joints, "joint")
        fingers = _ids(model, J, spec.finger_joints, "joint")
        pads = _ids(model, G, spec.pad_geoms, "geom")
        return cls(
            spec=spec,
            arm_joints=joints,
            arm_qpos=model.jnt_qposadr[joints].copy(),
            arm_dofs=model.jnt_dofadr[joints].copy(),
            joint_lo=model.jnt_range[joints, 0].copy(),
            joint_hi=model.jnt_range[joints, 1].copy(),
            arm_actuators=_ids(model, A, spec.arm_actuators, "actuator"),
            gripper_actuator=int(_ids(model, A, (spec.gripper_actuator,), "actuator")[0]),
            finger_joints=fingers,
            finger_qpos=model.jnt_qposadr[fingers].copy(),
            finger_dofs=model.jnt_dofadr[fingers].copy(),
            finger_bodies=_ids(model, B, spec.finger_bodies, "body"),
            pad_geoms=(int(pads[0]), int(pads[1])),
            pinch_site=int(_ids(model, S, (spec.pinch_site,), "site")[0]),
        )

    def servo_arm(self, model: mujoco.MjModel) -> bool:
        """Whether ``model``'s arm actuators are position servos (affine bias: kp in gainprm[0],
        -kp in biasprm[1]) rather than torque motors."""
        return bool(np.all(model.actuator_biastype[self.arm_actuators] == mujoco.mjtBias.mjBIAS_AFFINE))


def arm_parts(model: mujoco.MjModel, arm: ArmHandles) -> tuple[np.ndarray, np.ndarray]:
    """The arm's moving bodies (every body below the first arm joint's parent: shoulder .. finger
    links) and the joints on them (the arm hinges and the finger slides) in ``model``: (body ids, joint ids)."""
    root = int(model.jnt_bodyid[arm.arm_joints[0]])
    bodies = []
    for b in range(1, model.nbody):
        a = b
        while a > 0 and a != root:
            a = int(model.body_parentid[a])
        if a == root:
            bodies.append(b)
    joints = [j for j in range(model.njnt) if int(model.jnt_bodyid[j]) in bodies]
    return np.array(bodies, dtype=int), np.array(joints, dtype=int)


def arm_name_map(model: mujoco.MjModel, source: mujoco.MjModel, bodies: np.ndarray, dofs: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The ids in ``source`` of ``model``'s ``bodies`` and of the joints of its ``dofs``, matched by
    name: (source body ids, source dof ids). A name ``source`` lacks raises ValueError naming it."""
    B, J = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT
    sb = _ids(source, B, tuple(model.body(int(b)).name for b in bodies), "body")
    sj = _ids(source, J, tuple(model.joint(int(model.dof_jntid[d])).name for d in dofs), "joint")
    return sb, source.jnt_dofadr[sj].copy()


def copy_arm_physics(model: mujoco.MjModel, source: mujoco.MjModel, spec: ArmSpec | None = None) -> None:
    """Give ``model``'s arm the physics of ``source``'s, matched by name: every moving body's mass,
    inertia, centre of mass and inertial frame, and every arm joint's damping, frictionloss and
    armature. Kinematics, actuators and contacts stay ``model``'s; its derived constants are
    recomputed (``mj_setConst``)."""
    bodies, joints = arm_parts(model, ArmHandles.from_model(model, spec or VX300S))
    dofs = model.jnt_dofadr[joints]
    sb, sd = arm_name_map(model, source, bodies, dofs)
    for name in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
        getattr(model, name)[bodies] = getattr(source, name)[sb]
    for name in ("dof_damping", "dof_frictionloss", "dof_armature"):
        getattr(model, name)[dofs] = getattr(source, name)[sd]
    mujoco.mj_setConst(model, mujoco.MjData(model))


@dataclass(frozen=True)
class RobotModel:
    """The arm a controller, observer or planner believes: MJCF files of the bare arm.

    Attributes:
        servo_path: the arm with its position servos (kinematics, servo gains and damping:
            the IK and the expert's feed-forward).
        torque_path: the same arm with joint-torque motors (the EOM, the joint friction and the
            payload kinematics of the computed-torque controller and the liquid observer).
        spec: the arm's names.
        servo_physics: None, or a file whose arm physics (:func:`copy_arm_physics`: link
            inertials, joint damping, frictionloss, armature) replace the servo file's in
            :meth:`servo_model` (a torque-motor belief: its masses under the shipped servos).
    """

    servo_path: Path
    torque_path: Path
    spec: ArmSpec = VX300S
    servo_physics: Path | None = None

    @classmethod
    def shipped(cls, spec: ArmSpec = VX300S) -> RobotModel:
        """The shipped arm's files (``assets``)."""
        return cls(servo_path=model_path(spec.servo_variant), torque_path=model_path(spec.torque_variant), spec=spec)

    @classmethod
    def from_file(cls, path: str | Path, spec: ArmSpec = VX300S) -> RobotModel:
        """The arm of one MJCF file (e.g. what ``python -m dynamics identify --write-model`` writes):
        its EOM, friction and payload kinematics, and the servo arm's too: the file itself when its
        arm actuators are position servos, else (a torque-motor file, as identify writes) the
        shipped servo arm with this file's link inertials, damping, frictionloss and armature
        (the servo gains being the shipped ones)."""
        path = Path(path)
        m = mujoco.MjModel.from_xml_path(str(path))
        arm = ArmHandles.from_model(m, spec)
        if arm.servo_arm(m):
            return cls(servo_path=path, torque_path=path, spec=spec)
        return cls(servo_path=model_path(spec.servo_variant), torque_path=path, spec=spec, servo_physics=path)

    def servo_model(self) -> mujoco.MjModel:
        """A fresh ``MjModel`` of the servo arm (with :attr:`servo_physics`' arm physics, if set)."""
        m = mujoco.MjModel.from_xml_path(str(self.servo_path))
        if self.servo_physics is not None:
            copy_arm_physics(m, mujoco.MjModel.from_xml_path(str(self.servo_physics)), self.spec)
        return m

    def torque_model(self) -> mujoco.MjModel:
        """A fresh ``MjModel`` of the torque arm."""
        return mujoco.MjModel.from_xml_path(str(self.torque_path))

    def eom(self, *, background: bool | None = None) -> Any:
        """The believed arm's equations of motion (:func:`dynamics.derive_eom` of the torque arm's
        six arm joints; ``background`` as there)."""
        from dynamics import derive_eom

        return derive_eom(self.torque_path, self.spec.arm_joints, background=background)

    def friction(self) -> tuple[Any, np.ndarray]:
        """The believed joint friction, ``(FrictionModel, params (6, 2))`` (the torque arm's MJCF
        damping and frictionloss; :func:`dynamics.observer.nominal_friction`)."""
        from dynamics.observer import nominal_friction

        return nominal_friction(self.torque_model(), joints=self.spec.arm_joints)

    def joint_friction(self) -> tuple[np.ndarray, np.ndarray]:
        """The believed arm joints' viscous damping (N·m·s/rad) and dry friction level (N·m), (6,) each."""
        m = self.torque_model()
        dofs = ArmHandles.from_model(m, self.spec).arm_dofs
        return m.dof_damping[dofs].copy(), m.dof_frictionloss[dofs].copy()

    def payload(self) -> Any:
        """A point-mass payload regressor at the believed pinch site
        (:class:`dynamics.observer.PayloadModel` of the torque arm)."""
        from dynamics.observer import PayloadModel

        s = self.spec
        return PayloadModel(self.torque_model(), site=s.pinch_site, joints=s.arm_joints, finger_joints=s.finger_joints)
