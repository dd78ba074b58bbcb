"""Robot-like joint readings for the pour envs: the ``joint_sensor`` argument.

``"exact"`` (the default): the observation holds the simulator's joint angles and velocities and
the liquid observer reads exact joint signals, as always.

``"dynamixel"``: the arm's joints are read as its Dynamixel servos report them
(:mod:`dynamics.identification.robot_log`'s sensor numbers):

* in the observation, the six arm joint angles (``qpos``) are rounded to the encoder's
  :data:`ENCODER_TICKS` ticks a revolution (2π/4096 rad) and the velocities (``qvel``) to the
  servo's velocity unit (:data:`VELOCITY_UNIT`, 0.229 rpm); ``target_offset`` is the joint
  targets minus those read angles (what a controller on the real arm computes). The pad gap
  stays exact: the fingers are slides (m) that the gripper servo drives through a linkage whose
  angle per metre the model does not hold. Every other field (object poses, the liquid, the
  commands) is unchanged, and so are the physics, the rewards and success: only the reading is
  rounded.
* the liquid observer (:class:`envs.liquid_observer.LiquidObserver`) reads through a
  :class:`envs.liquid_observer.JointSensor` with its default torque noise, at
  :data:`envs.liquid_observer.NOISY_GAIN`; the noise restarts at each reset from a seed drawn
  from the episode's (:meth:`JointReadings.noise_seed`), so a seed gives the same readings every
  time and two seeds give different ones.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dynamics.identification.robot_log import ENCODER_TICKS, VELOCITY_UNIT, quantise

from .liquid_observer import NOISY_GAIN, JointSensor, LiquidObserver

__all__ = ["JOINT_SENSORS", "TICK", "JointReadings", "quantise_angles", "quantise_velocities"]

#: The ``joint_sensor`` argument's values.
JOINT_SENSORS = ("exact", "dynamixel")
#: One encoder tick, rad.
TICK = 2 * np.pi / ENCODER_TICKS


def quantise_angles(q: np.ndarray) -> np.ndarray:
    """Joint angles ``q`` (rad) as the encoder reads them: the nearest multiple of :data:`TICK`."""
    return quantise(q, TICK)


def quantise_velocities(qd: np.ndarray) -> np.ndarray:
    """Joint velocities ``qd`` (rad/s) as the servo reports them: the nearest multiple of
    :data:`VELOCITY_UNIT` (0.229 rpm)."""
    return quantise(qd, VELOCITY_UNIT)


class JointReadings:
    """An env's joint readings of ``mode`` (:data:`JOINT_SENSORS`): the observation's and the
    liquid observer's (see the module docstring)."""

    def __init__(self, mode: str) -> None:
        self.mode = mode
        self.robot_like = mode == "dynamixel"
        self._episode = 0  # episodes since the last seeded reset

    def read(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The observed (angles rad, velocities rad/s) of the arm's true ``q``, ``qd``."""
        if not self.robot_like:
            return q, qd
        return quantise_angles(q), quantise_velocities(qd)

    def observer(self, env: Any) -> LiquidObserver:
        """The liquid observer of ``env`` with these readings."""
        if not self.robot_like:
            return LiquidObserver(env)
        return LiquidObserver(env, sensor=JointSensor(), gain=NOISY_GAIN)

    def noise_seed(self, seed: int | None, env_seed: int) -> int | None:
        """The seed of an episode's torque noise, at ``reset(seed=seed)`` of an env whose generator
        was last seeded with ``env_seed``: from ``env_seed`` and the count of episodes since (so
        ``reset(seed=s)`` repeats its readings, and the unseeded resets after it differ). None
        with exact readings (no noise)."""
        self._episode = 0 if seed is not None else self._episode + 1
        if not self.robot_like:
            return None
        words = [int(env_seed) % 2**63, self._episode, 0x4A53]  # 0x4A53: these readings' own stream
        return int(np.random.SeedSequence(words).generate_state(1, np.uint64)[0] % 2**63)
