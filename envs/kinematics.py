"""Inverse kinematics of the vx300s pinch site with MuJoCo's Jacobians.

:class:`ArmIK` owns a private ``MjModel``/``MjData`` of the bare arm it believes (the servo
arm of an :class:`envs.vx300s.RobotModel`, default the shipped one), so solving never touches a
simulation's state. The solver is damped least
squares on the six arm joints, with a 6-D task error (pinch position, m, and orientation
as a rotation vector from :func:`mujoco.mju_subQuat`, rad) and joint-range clamping.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .vx300s import ARM_JOINTS, ArmHandles, RobotModel

__all__ = ["ARM_JOINTS", "ArmIK", "quat_from_yaw_tilt", "rotmat"]


def quat_from_yaw_tilt(yaw: float, tilt: float = 0.0) -> np.ndarray:
    """Gripper orientation ``Rz(yaw) @ Rx(tilt)`` as a unit quaternion (w, x, y, z).

    ``yaw`` points the gripper's +x (its approach axis) horizontally; ``tilt`` rolls the
    gripper about that axis, which is how a side-grasped cup is poured.
    """
    qz = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    qx = np.array([np.cos(tilt / 2), np.sin(tilt / 2), 0.0, 0.0])
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, qz, qx)
    return out


def rotmat(quat: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a unit quaternion (w, x, y, z)."""
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=np.float64))
    return mat.reshape(3, 3)


class ArmIK:
    """Damped-least-squares IK for the ``pinch`` site (position + orientation).

    Args:
        damping: Levenberg-Marquardt damping lambda (added as lambda^2 I), unitless.
        belief: the arm whose kinematics are solved (default the shipped arm).
    """

    def __init__(self, damping: float = 1e-2, *, belief: RobotModel | None = None) -> None:
        self.belief = RobotModel.shipped() if belief is None else belief
        self.model = self.belief.servo_model()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key(self.belief.spec.home_key).id)
        self.arm = ArmHandles.from_model(self.model, self.belief.spec)
        self.site = self.arm.pinch_site
        self.qadr = self.arm.arm_qpos
        self.dadr = self.arm.arm_dofs
        self.lo = self.arm.joint_lo
        self.hi = self.arm.joint_hi
        self.damping = damping
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pinch position (3,) m and orientation quaternion (4,) for arm joints ``q`` (6,)."""
        self.data.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self.data.site_xmat[self.site])
        return self.data.site_xpos[self.site].copy(), quat

    def solve(
        self,
        pos: np.ndarray,
        quat: np.ndarray,
        q0: np.ndarray,
        iters: int = 100,
        tol: float = 1e-5,
        rot_weight: float = 0.3,
    ) -> tuple[np.ndarray, float]:
        """Arm joints (6,) that put the pinch at ``pos`` (3,) with orientation ``quat`` (4,).

        Starts from ``q0`` (6,). Returns the solution and the final weighted error norm
        (m; orientation error in rad is scaled by ``rot_weight`` m/rad).
        """
        m, d = self.model, self.data
        q = np.clip(np.asarray(q0, dtype=np.float64).copy(), self.lo, self.hi)
        cur = np.zeros(4)
        err = np.zeros(6)
        w = np.array([1, 1, 1, rot_weight, rot_weight, rot_weight])
        norm = np.inf
        for _ in range(iters):
            d.qpos[self.qadr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            err[:3] = pos - d.site_xpos[self.site]
            mujoco.mju_mat2Quat(cur, d.site_xmat[self.site])
            mujoco.mju_subQuat(err[3:], np.asarray(quat, dtype=np.float64), cur)
            # subQuat gives the rotation in the current (local) frame; Jacobians are world.
            err[3:] = d.site_xmat[self.site].reshape(3, 3) @ err[3:]
            norm = float(np.linalg.norm(w * err))
            if norm < tol:
                break
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self.site)
            jac = np.vstack([self._jacp[:, self.dadr], self._jacr[:, self.dadr]]) * w[:, None]
            dq = jac.T @ np.linalg.solve(jac @ jac.T + self.damping**2 * np.eye(6), w * err)
            # Cap the step so the linearisation stays valid far from the solution.
            step = np.max(np.abs(dq))
            if step > 0.3:
                dq *= 0.3 / step
            q = np.clip(q + dq, self.lo, self.hi)
        return q, norm
