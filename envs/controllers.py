"""Low-level joint controllers behind the env's action: position servos and computed torque.

Both receive, once per env step, a new joint-position target for the six arm joints and a
finger target, and advance the physics by ``n_substeps`` MuJoCo steps.

* :class:`ServoController` writes the targets to MuJoCo's position actuators (the
  ``scene`` model) and lets MuJoCo run them (one ``mj_step`` call for all substeps).
* :class:`ComputedTorqueController` runs on the torque motors of ``scene_torque`` and, at
  every physics step, evaluates the project's own symbolic EOM (``dynamics.derive_eom``):

      tau = D(q) (qdd* + Kd (qd* - qd) + Kp (q* - q)) + C(q, qd) qd + G(q)

  with the reference ``q*`` moving linearly from the previous target to the new one over
  the env step (so ``qd*`` = increment / control period, ``qdd*`` = 0). The gains are
  per-joint ``Kp = w^2``, ``Kd = 2 w`` (critically damped error dynamics of natural
  frequency ``w`` rad/s in the ideal case). The EOM has the fingers fixed and knows
  nothing of the cup or of joint friction: the PD terms absorb them. The fingers use the
  torque model's ``gripper`` motor as a PD servo with the servo model's gain.

  The EOM has no joint friction, and for the wrist joints (tiny link inertia, so small
  ``D Kp``) the joints' viscous damping alone would make them lag by ~0.15 rad at
  0.7 rad/s. With ``friction_ff=True`` (the default) the controller therefore adds the
  model's joint friction as a feed-forward on the *reference* velocity:
  ``tau_f = b qd* + f_c tanh(qd* / 0.05 rad/s)`` (``b`` = ``dof_damping``, ``f_c`` =
  ``dof_frictionloss`` of the believed arm's MJCF).

The computed-torque controller's EOM and friction are those of the arm it *believes*
(:class:`envs.vx300s.RobotModel`, default the shipped arm); the joints it reads and the
actuators it drives are the simulated arm's (:class:`envs.vx300s.ArmHandles` of the env's model).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np

from .vx300s import ArmHandles, RobotModel

__all__ = [
    "Controller", "Tracking", "ServoController", "ComputedTorqueController", "CONTROLLERS", "CONTROLLER_NAMES",
    "make_controller", "GRIPPER_KP",
]

GRIPPER_KP = 300.0  # N/m, the servo model's gripper gain (the finger joint damping is kv)
# Natural frequency of the computed-torque error dynamics per arm joint, rad/s. The wrist
# joints have tiny link inertia and the same dry friction as bigger joints, so they get a
# faster loop (the torque stays far inside the limits; stable for w * dt << 1).
CTC_OMEGA = np.array([40.0, 40.0, 40.0, 50.0, 80.0, 80.0])


@dataclass(frozen=True)
class Tracking:
    """Joint-tracking error of the reference since the last ``reset_stats``, rad (|q* - q|
    over all physics steps and arm joints)."""

    rms_rad: float
    max_rad: float


class Controller(Protocol):
    """What the env asks of a joint controller; both controllers here implement it.

    Attributes:
        name: the name the env is given (:data:`CONTROLLER_NAMES`).
        compensates_dynamics: the controller cancels the arm's gravity and lag itself
            (computed torque): a policy that follows a joint reference then needs no model
            feed-forward of its own. Position servos do not.
    """

    name: str
    compensates_dynamics: bool

    def reset(self, data: mujoco.MjData, target: np.ndarray, finger: float) -> None:
        """Set the controls for an episode that starts at joint targets ``target`` (6,)."""

    def step(self, data: mujoco.MjData, prev_target: np.ndarray, target: np.ndarray, finger: float,
             n_substeps: int) -> None:
        """Move the joint targets from ``prev_target`` to ``target`` over ``n_substeps`` physics steps."""

    def reset_stats(self) -> None:
        """Forget the tracking statistics (the episode starts now)."""

    def tracking(self) -> Tracking | None:
        """The tracking error since :meth:`reset_stats`, or None if this controller does not
        measure it."""


class ServoController:
    """MuJoCo position servos (``scene`` model): ctrl = joint targets."""

    name = "servo"
    compensates_dynamics = False

    def __init__(self, model: mujoco.MjModel, arm: ArmHandles) -> None:
        self.model = model
        self.arm_actuators = arm.arm_actuators
        self.gripper_actuator = arm.gripper_actuator
        #: Called with ``data`` after every physics step when set (e.g. a torque observer).
        self.substep_hook = None

    def reset_stats(self) -> None:
        pass  # the servos run inside MuJoCo: no reference is tracked here

    def tracking(self) -> None:
        return None

    def reset(self, data: mujoco.MjData, target: np.ndarray, finger: float) -> None:
        data.ctrl[self.arm_actuators] = target
        data.ctrl[self.gripper_actuator] = finger

    def step(
        self,
        data: mujoco.MjData,
        prev_target: np.ndarray,
        target: np.ndarray,
        finger: float,
        n_substeps: int,
    ) -> None:
        data.ctrl[self.arm_actuators] = target
        data.ctrl[self.gripper_actuator] = finger
        if self.substep_hook is None:
            mujoco.mj_step(self.model, data, nstep=n_substeps)
            return
        for _ in range(n_substeps):  # the same steps as nstep=n_substeps, one at a time
            mujoco.mj_step(self.model, data)
            self.substep_hook(data)


class ComputedTorqueController:
    """Computed-torque control with the project's EOM on the ``scene_torque`` motors.

    Attributes:
        track_sq_sum / track_count / track_max: running joint-tracking error statistics
            (|q* - q|, rad, over all physics steps and joints since the last reset).
    """

    name = "ctc"
    compensates_dynamics = True

    def __init__(
        self,
        model: mujoco.MjModel,
        arm: ArmHandles,
        *,
        belief: RobotModel | None = None,
        friction_ff: bool = True,
    ) -> None:
        """``model`` and ``arm``: the simulated arm (read and driven); ``belief``: the arm whose
        EOM and friction the torques are computed from (default the shipped arm)."""
        self.belief = RobotModel.shipped(arm.spec) if belief is None else belief
        try:
            import dynamics  # noqa: F401
        except ImportError as exc:  # dynamics is part of this project; say what is missing
            raise RuntimeError(
                "controller='ctc' needs the project's EOM (dynamics.derive_eom), which could "
                f"not be imported: {exc}"
            ) from exc
        self.model = model
        # Blocking build: an episode must not depend on whether the compiled kernels arrived
        # mid-episode (NumPy and C differ by ~1e-15, which a contact-rich rollout amplifies),
        # so a seeded episode is the same on a cold and a warm cache.
        self.eom = self.belief.eom(background=False)
        # The simulated arm's joints: the EOM's vectors must be in their order.
        expected = tuple(model.joint(int(j)).name for j in arm.arm_joints)
        if tuple(self.eom.joint_names) != expected:
            raise RuntimeError(
                f"EOM joints {tuple(self.eom.joint_names)} differ from the arm's {expected}"
            )
        self.dofs = arm.arm_dofs
        self.qadr = arm.arm_qpos
        self.arm_actuators = arm.arm_actuators
        self.gripper_actuator = arm.gripper_actuator
        self.finger_qadr = arm.finger_qpos[0]
        self.finger_dof = arm.finger_dofs[0]
        self.kp = CTC_OMEGA**2
        self.kd = 2.0 * CTC_OMEGA
        self.friction_ff = bool(friction_ff)
        self.damping, self.frictionloss = self.belief.joint_friction()
        self.lo = model.actuator_ctrlrange[:, 0].copy()
        self.hi = model.actuator_ctrlrange[:, 1].copy()
        #: Called with ``data`` after every physics step when set (e.g. a torque observer).
        self.substep_hook = None
        self.reset_stats()

    def __getstate__(self) -> dict:
        # The EOM runs compiled kernels (an extension module), which pickle cannot carry: a
        # copy derives it again (blocking, from the cache: the same kernels, milliseconds).
        state = self.__dict__.copy()
        state["eom"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.eom = self.belief.eom(background=False)

    def reset_stats(self) -> None:
        self.track_sq_sum = 0.0
        self.track_count = 0
        self.track_max = 0.0

    def reset(self, data: mujoco.MjData, target: np.ndarray, finger: float) -> None:
        self.reset_stats()
        data.ctrl[:] = 0.0

    def torque(
        self, q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray
    ) -> np.ndarray:
        """Arm torques (6,) N·m for state (q, qd) and reference (q_ref, qd_ref), qdd_ref = 0."""
        e = q_ref - q
        ed = qd_ref - qd
        D, bias = self.eom.dbias(q, qd)  # one compiled call: D(q) and C(q, q̇)q̇ + G(q)
        tau = D @ (self.kp * e + self.kd * ed) + bias
        if self.friction_ff:
            tau += self.damping * qd_ref + self.frictionloss * np.tanh(qd_ref / 0.05)
        return tau

    def step(
        self,
        data: mujoco.MjData,
        prev_target: np.ndarray,
        target: np.ndarray,
        finger: float,
        n_substeps: int,
    ) -> None:
        m = self.model
        period = n_substeps * m.opt.timestep
        qd_ref = (target - prev_target) / period
        for k in range(n_substeps):
            s = (k + 1) / n_substeps
            q_ref = prev_target + s * (target - prev_target)
            q = data.qpos[self.qadr]
            qd = data.qvel[self.dofs]
            tau = self.torque(q, qd, q_ref, qd_ref)
            data.ctrl[self.arm_actuators] = tau
            data.ctrl[self.gripper_actuator] = GRIPPER_KP * (finger - data.qpos[self.finger_qadr])
            np.clip(data.ctrl, self.lo, self.hi, out=data.ctrl)
            mujoco.mj_step(m, data)
            if self.substep_hook is not None:
                self.substep_hook(data)
            err = np.abs(q_ref - data.qpos[self.qadr])
            self.track_sq_sum += float(err @ err)
            self.track_count += err.size
            self.track_max = max(self.track_max, float(err.max()))

    @property
    def track_rms(self) -> float:
        """RMS joint-tracking error since the last reset, rad."""
        return float(np.sqrt(self.track_sq_sum / max(self.track_count, 1)))

    def tracking(self) -> Tracking:
        return Tracking(rms_rad=self.track_rms, max_rad=float(self.track_max))


CONTROLLERS: dict[str, type[Controller]] = {"servo": ServoController, "ctc": ComputedTorqueController}
#: The controller names, in order (CLI choices and argument checks use these).
CONTROLLER_NAMES = tuple(CONTROLLERS)


def make_controller(name: str, model: mujoco.MjModel, arm: ArmHandles, *, belief: RobotModel | None = None,
                    friction_ff: bool = True) -> Controller:
    """The controller ``name`` for the simulated arm ``arm`` in ``model``; ``belief`` is the arm a
    model-based controller believes (default the shipped arm), ``friction_ff`` the
    computed-torque controller's friction feed-forward."""
    if name == "servo":
        return ServoController(model, arm)
    if name == "ctc":
        return ComputedTorqueController(model, arm, belief=belief, friction_ff=friction_ff)
    raise ValueError(f"unknown controller {name!r}; valid values: {', '.join(map(repr, CONTROLLER_NAMES))}")
