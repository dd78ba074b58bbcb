"""Weigh the liquid in the held cup from joint readings: the pour envs' ``observed_liquid_ml``.

:class:`LiquidObserver` reads, after every physics step, only what the real arm provides: the
arm's joint positions and velocities, the finger joint positions, and the torques that the
controller applies (MuJoCo's actuator forces on the arm joints, ``qfrc_actuator``). It runs
the momentum observer of :mod:`dynamics.observer` at the physics rate (4 ms) on the
project's EOM with the nominal (MJCF) joint friction, and once per env step fits the held
mass and its centre of mass at the pinch site (:func:`dynamics.observer.estimate_payload`,
the site's acceleration included). The liquid is the held mass less the empty cup's
(:data:`envs.scene.CUP_MASS`, the tare), in ml of water.

**Validity** (``observed_liquid_valid``), from joint readings only: the gripper holds something
(its motor squeezes with more than :data:`GRIP_FORCE_MIN` while the fingers stand still,
between :data:`GAP_MIN` above the closed stop and :data:`GAP_OPEN_MARGIN` below the open one)
and the pinch site, by forward kinematics of the measured angles, is at least
:data:`LIFT_MIN` above the height at which it grasps a cup standing on the table.

**Friction.** The MJCF's damping and frictionloss, with per-joint smooth-sign widths
(:data:`dynamics.observer.SOFT_FRICTION_WIDTH`) for MuJoCo's soft dry friction. A joint
slower than a few widths may be stuck anywhere in its dry-friction band, so it weighs less
in the fit
(:func:`dynamics.observer.joint_sigma`): at rest the weighing rests on the shoulder, whose
band (0.06 N·m) is worth about 15 ml.

**Robot-like readings** (``sensor``, a :class:`JointSensor`). The viscous friction is then
integrated from the encoder's positions (``b Δq``) rather than from the coarse velocity
unit, whose rounding error at slow speeds does not average out, and each joint's σ in the
fit also holds the torque noise that passes the observer's filter (:attr:`LiquidObserver.noise_sigma`).
The observer then runs slowly (K = 3 /s), and two stages follow it:

* *Lagged regressor.* The residual is the external torque low-passed, ``r = F(τ_ext)``, and
  with a constant payload ``τ_ext = A(q) θ``, so ``r = F(A) θ`` exactly: the fit uses the
  regressor through the same first-order response (:attr:`LiquidObserver.lagged_regressor`),
  and the observer and that filter restart together (``r = 0 = F(A)``) at the lift, when the
  table stops bearing part of the load. Fitting the slow residual against the present pose's
  regressor instead lags the lift and the carry by 1/K.
* *Pour filter* (:class:`dynamics.observer.PourMassFilter`). Liquid can leave the cup only
  while its mouth is tilted past the pour onset (:func:`pour_onset`, from the design fill: a
  conservative bound); the tilt of the cup's axis (the pinch frame's z) comes from forward
  kinematics of the measured angles. A Kalman filter on the held mass lets it change
  (process noise :data:`POUR_RATE`) only then and for :data:`POUR_HOLD_TAUS` observer time
  constants after; while the cup is upright it averages every reading since the lift. Its
  state holds the observer's first-order lag of the mass. ``observed_mass_kg`` (and the
  liquid) are then its estimate; outside the valid steps the per-step fit's.

What the stages assume: one rigid-enough payload whose mass changes only by pouring (nothing is
added to the cup, it is not pressed against anything once lifted), the cup held with its
axis along the pinch frame's z (the task's side grasp), and the design fill (for the onset).

**Centre of mass.** The per-step mass fit keeps the centre of mass within about
:data:`COM_PRIOR_STD` of the full cup's in the task's grasp (:func:`nominal_com`, from the
scene's design): one step's six torques, half of them stuck, cannot separate mass from lever
arm. A :class:`dynamics.observer.PayloadTracker` pools the steps of the last second
(:data:`COM_HORIZON`) across the orientations the cup passes through and estimates the full
offset, the part along gravity included; that is ``observed_com_m``.

Info keys added by :meth:`LiquidObserver.info`: ``observed_liquid_ml`` (ml; meaningful only
while valid; 0 while the gripper holds nothing: no NaN, so infos compare equal),
``observed_liquid_valid`` (bool), ``observed_mass_kg`` (kg, the whole held mass, also before
the lift; 0 while the gripper holds nothing), ``observed_com_m`` (3,) m in the pinch site's frame (the tracker's while valid), ``arm_moving``
(some arm joint faster than ``v_stick``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from dynamics.observer import (SOFT_FRICTION_WIDTH, MomentumObserver, PayloadTracker, PourMassFilter,
                               estimate_payload, joint_sigma)
from dynamics.identification.robot_log import ENCODER_TICKS, TORQUE_LSB, VELOCITY_UNIT, SensorModel, quantise

from . import scene as sc
from .vx300s import ArmHandles, RobotModel

__all__ = ["LiquidObserver", "LiquidReading", "JointSensor", "JointReader", "GAP_MIN", "GAP_OPEN_MARGIN", "LIFT_MIN", "OBSERVER_GAIN"]

OBSERVER_GAIN = 50.0  # 1/s: the residual is τ_ext low-passed with a 20 ms time constant
NOISY_GAIN = 3.0  # 1/s: with robot-like torque noise, a slower observer (0.3 s) averages it out
GAP_MIN = 0.003  # m: a finger this far above its closed stop is held apart by an object ...
GAP_OPEN_MARGIN = 0.004  # m: ... and this far below its open stop ...
GRIP_FORCE_MIN = 2.0  # N: ... while the gripper motor squeezes at least this hard ...
FINGER_STILL = 0.005  # m/s: ... and the fingers have stopped: they hold something
LIFT_MIN = 0.02  # m: the pinch this far above its grasp height over the table: lifted
#: A joint slower than this many smooth-sign widths of its dry friction
#: (:data:`dynamics.observer.SOFT_FRICTION_WIDTH`) may be stuck.
STICK_WIDTHS = 2.0
#: Uncertainty of a sliding joint's dry friction, a fraction of its level (MuJoCo's soft
#: friction sits below its level well past the width).
SLIDING_FRICTION = 0.25
V_STICK = 0.02  # rad/s: the arm counts as moving when some joint is faster
COM_PRIOR_STD = 0.01  # m: the per-step fit keeps the centre of mass this close to its prior
COM_HORIZON = 1.0  # s, the tracker's memory
#: Pour filter (robot-like readings): the held mass's random-walk intensity while the cup is
#: tilted past the pour onset, kg²/s (5.5 g/√s; tuned on seeds 0-39) ...
POUR_RATE = 3e-5
#: ... kept on this many observer time constants (1/K) after the tilt falls back below the
#: onset (the residual still carries the last of the pour: 95 % of a step after 3) ...
POUR_HOLD_TAUS = 3.0
#: ... and the lift's first reading (the residual from before the restart) counts with this std, kg
POUR_START_STD = 1.0


@dataclass(frozen=True)
class JointSensor:
    """Robot-like joint readings instead of the simulator's exact ones (the Dynamixel-like
    sensor numbers of :mod:`dynamics.identification.robot_log`), applied at every physics step.

    Attributes:
        torque_noise: σ of white torque noise, a fraction of each joint's torque limit (0.01).
        torque_lsb: torque-from-current quantum, N·m (0.005).
        encoder_ticks: position quantisation, ticks per revolution (4096).
        velocity_unit: velocity quantum, rad/s (0.229 rpm).
        seed: seed of the noise.
    """

    torque_noise: float = SensorModel.noise_frac
    torque_lsb: float = TORQUE_LSB
    encoder_ticks: int = ENCODER_TICKS
    velocity_unit: float = VELOCITY_UNIT
    seed: int = 0

    def reader(self, limits: np.ndarray) -> "JointReader":
        """A callable (q, qd, tau) -> measured (q, qd, tau) for joints with torque ``limits`` (n,) N·m."""
        return JointReader(self, np.asarray(limits, float))


class JointReader:
    """A :class:`JointSensor`'s readings of joints with torque ``limits`` (n,) N·m, its noise drawn
    from a generator of its own (seeded by ``sensor.seed``); an object, so that an env holding it
    pickles and deep-copies (the copy reads on from the same generator state)."""

    def __init__(self, sensor: JointSensor, limits: np.ndarray) -> None:
        self.rng = np.random.default_rng([int(sensor.seed), 15])
        self.sigma = sensor.torque_noise * limits
        self.tick = 2 * np.pi / sensor.encoder_ticks
        self.velocity_unit, self.torque_lsb = sensor.velocity_unit, sensor.torque_lsb

    def __call__(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Measured (angles rad, velocities rad/s, torques N·m) of the true ``q``, ``qd``, ``tau``."""
        tau_m = tau + self.sigma * self.rng.standard_normal(tau.shape)
        return quantise(q, self.tick), quantise(qd, self.velocity_unit), quantise(tau_m, self.torque_lsb)


@dataclass(frozen=True)
class LiquidReading:
    """One env step's estimate.

    Attributes:
        liquid_ml: liquid in the held cup, ml: the held mass less the cup's (0 while the
            gripper holds nothing; meaningful only while ``valid``).
        valid: the cup is held and lifted, judged from joint readings.
        mass_kg: the fitted held mass (cup and liquid), kg (0 while nothing is held).
        com_m: its centre of mass in the pinch site's frame (3,), m (0 likewise).
        moving: some arm joint moves faster than ``V_STICK``.
    """

    liquid_ml: float
    valid: bool
    mass_kg: float
    com_m: np.ndarray
    moving: bool


def nominal_com(env: Any) -> np.ndarray:
    """The full cup's centre of mass in the pinch frame for the task's side grasp (3,), m.

    From the scene's design only: the empty cup's centre of mass and the settled liquid's
    (at reset), relative to the grasp point ``GRASP_HEIGHT`` up the cup's axis (the pinch
    frame's z axis is the cup's axis in a level side grasp).
    """
    cup = env.model.body("cup").id
    m_cup = float(env.model.body_mass[cup])
    m_liq = env.params.particle_mass * env.n_particles
    z = (m_cup * env.model.body_ipos[cup][2] + m_liq * float(np.mean(env.settled_liquid[:, 2]))) / (m_cup + m_liq)
    return np.array([0.0, 0.0, z - sc.GRASP_HEIGHT])


def pour_onset(env: Any) -> float:
    """The cup's tilt from vertical (rad) below which no liquid can leave it, from the design.

    A liquid at rest in the cup, filled to the settled liquid's top (the highest particle's
    top at reset, ``h`` above the cup's floor frame), reaches the rim of a cylinder of inner
    radius ``R`` and height ``H`` at ``atan((H - h) / R)`` (its surface stays level through the
    axis); a fuller cup would spill sooner, an emptier one later. The particles are a coarse
    liquid that first leaves at a larger tilt (62-71 degrees on the tuning seeds), so this is
    a conservative bound: 29 degrees for the 100 ml task.
    """
    h = float(np.max(env.settled_liquid[:, 2])) + float(env.particle_radius)
    return float(np.arctan2(max(sc.CUP_HEIGHT - h, 0.0), sc.CUP_INNER_RADIUS))


class LiquidObserver:
    """The env-side observer: attach to a pour env's controller, read joint signals only.

    Args:
        env: the (unwrapped) pour env; its ``controller.substep_hook`` is taken, and its
            simulated arm (``env.arm``, :class:`envs.vx300s.ArmHandles`) is what is read.
        gain: observer gain, 1/s.
        friction: ``(FrictionModel, params)``, or ``None`` for the believed arm's MJCF friction.
        belief: the arm the observer believes (its EOM, friction, payload kinematics, gripper
            limits; :class:`envs.vx300s.RobotModel`); default the env's ``belief``.
    """

    def __init__(self, env: Any, *, gain: float = OBSERVER_GAIN, friction=None,
                 com_prior_std: float = COM_PRIOR_STD, com_track: bool = False,
                 com_horizon: float = COM_HORIZON, inertial: bool = True,
                 sensor: JointSensor | None = None, sliding: float = SLIDING_FRICTION,
                 lagged_regressor: bool | None = None, pour_filter: bool | None = None,
                 belief: RobotModel | None = None) -> None:
        m = env.model
        self.env = env
        self.belief = env.belief if belief is None else belief
        spec = self.belief.spec
        arm: ArmHandles = env.arm
        self.com_prior_std, self.com_track, self.inertial = float(com_prior_std), bool(com_track), bool(inertial)
        self.sliding = float(sliding)
        # Both default to on with robot-like readings (the slow, noisy observer) and off with
        # exact ones (the fast observer: its lag is 20 ms and its readings all but noise-free).
        self.lagged_regressor = sensor is not None if lagged_regressor is None else bool(lagged_regressor)
        if pour_filter is None:
            pour_filter = sensor is not None
        self.dt = float(m.opt.timestep)
        self.arm_qpos = arm.arm_qpos
        self.arm_dofs = arm.arm_dofs
        self.finger_qpos = arm.finger_qpos
        self.finger_dof = arm.finger_dofs[0]
        self.finger_lo = spec.finger_closed + GAP_MIN
        self.finger_hi = spec.finger_open - GAP_OPEN_MARGIN
        self.lift_z = sc.GRASP_HEIGHT + LIFT_MIN  # the table top is at z = 0
        if friction is None:
            fm, fp = self.belief.friction()
            friction = (fm.with_width(SOFT_FRICTION_WIDTH), fp)
        self.friction = friction
        self.v_stick = STICK_WIDTHS * np.broadcast_to(np.asarray(self.friction[0].v_eps, float), (6,))
        self.coulomb = self.friction[0].coulomb_level(self.friction[1])
        # With robot-like readings the viscous friction is integrated from the encoder's
        # positions: the coarse velocity unit's error would not average out (see MomentumObserver).
        self.observer = MomentumObserver(self.belief.eom(), gain=gain, friction=self.friction,
                                         viscous_from_positions=sensor is not None)
        self.sensor = sensor
        if sensor is not None:
            lim = m.actuator_forcerange[:6, 1] if m.actuator_forcelimited[0] else m.actuator_ctrlrange[:6, 1]
            self._torque_limits = np.array(lim, float)
            self._read = sensor.reader(lim)
            # White torque noise σ passes the observer's discrete first-order filter
            # (r ← (1 − K dt) r − K dt τ_noise + ...) with variance σ² K dt / (2 − K dt): the
            # fit weighs each joint by it too, so the noisiest joints count least.
            a = self.observer.gain * self.dt
            self.noise_sigma = sensor.torque_noise * np.asarray(lim, float) * np.sqrt(a / (2.0 - a))
        else:
            self.noise_sigma = np.zeros(6)
        self.payload = self.belief.payload()
        k = float(self.observer.gain[0])
        self.pour_onset = pour_onset(env)
        self.mass_filter = (PourMassFilter(onset=self.pour_onset, rate=POUR_RATE, hold=POUR_HOLD_TAUS / k, lag=k,
                                           start_std=POUR_START_STD) if pour_filter else None)
        self.tare_kg = sc.CUP_MASS
        self.ml_per_kg = 1e6 / sc.WATER_DENSITY
        self.com_nominal = nominal_com(env)
        full_kg = self.tare_kg + env.params.particle_mass * env.n_particles
        self.tracker = PayloadTracker(horizon=com_horizon, com_prior=self.com_nominal, mass_prior=full_kg)
        cap = 8 * env.frame_skip
        self._q = np.zeros((cap, 6))
        self._qd = np.zeros((cap, 6))
        self._tau = np.zeros((cap, 6))
        self._nbuf = 0
        self.reading: LiquidReading | None = None
        env.controller.substep_hook = self._on_substep

    def __getstate__(self) -> dict:
        # The EOM runs compiled kernels (an extension module), which pickle cannot carry: the
        # momentum observer goes without it and a copy derives it again (from the cache, ms).
        state = self.__dict__.copy()
        observer = self.observer.__dict__.copy()
        observer["eom"] = None
        state["observer"] = (type(self.observer), observer)
        return state

    def __setstate__(self, state: dict) -> None:
        cls, observer_state = state["observer"]
        observer = cls.__new__(cls)
        observer.__dict__.update(observer_state)
        observer.eom = state["belief"].eom()
        self.__dict__.update(state)
        self.observer = observer

    # ---------------------------------------------------------------- signals
    def _on_substep(self, data) -> None:
        k = self._nbuf
        if k == len(self._q):  # a long stretch without an update: fold it in now
            self._fold()
            k = 0
        q, qd = data.qpos[self.arm_qpos], data.qvel[self.arm_dofs]
        tau = data.qfrc_actuator[self.arm_dofs]  # applied during the step just taken
        if self.sensor is not None:
            q, qd, tau = self._read(q, qd, tau)
        self._q[k], self._qd[k], self._tau[k] = q, qd, tau
        self._nbuf = k + 1

    def reset(self, sensor_seed: int | None = None) -> None:
        """Start afresh at the env's current state (after its reset); ``sensor_seed`` (with a
        ``sensor``) restarts the readings' noise from that seed."""
        d = self.env.data
        if sensor_seed is not None and self.sensor is not None:
            self.sensor = replace(self.sensor, seed=int(sensor_seed))
            self._read = self.sensor.reader(self._torque_limits)
        q, qd = d.qpos[self.arm_qpos].copy(), d.qvel[self.arm_dofs].copy()
        if self.sensor is not None:
            q, qd, _ = self._read(q, qd, np.zeros(6))
        self.observer.reset(q, qd)
        self._nbuf = 0
        self._v_prev, self._w_prev = self.payload.site_rates(q, qd, d.qpos[self.finger_qpos])
        self._acc, self._alpha = np.zeros(3), np.zeros(3)
        self._FA, self._A_prev = np.zeros((6, 4)), None
        self._com = self.com_nominal.copy()
        self._q_last, self._qd_last = q, qd
        self.reading = None
        self._stale = True
        self._was_valid = False
        self._restart = False
        self.tracker.reset()

    def _fold(self) -> None:
        """Run the observer over the buffered physics steps."""
        n = self._nbuf
        if n and self._restart:
            # Nothing was held until now, so the external torque was ~0 and the residual with
            # it: starting the observer afresh (r = 0) at the first buffered reading is what the
            # running observer would have held, and spares integrating it while nothing is held.
            self.observer.reset(self._q[0], self._qd[0])
            self._restart = False
            if n > 1:
                self.observer.step_many(self._q[1:n], self._qd[1:n], self._tau[1:n], self.dt)
        elif n:
            self.observer.step_many(self._q[:n], self._qd[:n], self._tau[:n], self.dt)
            self._q_last, self._qd_last = self._q[n - 1].copy(), self._qd[n - 1].copy()
            self._stale = True
        self._nbuf = 0

    # --------------------------------------------------------------- estimate
    def update(self) -> LiquidReading:
        """Fold in the steps since the last call and fit the payload (once per env step)."""
        d = self.env.data
        fingers = d.qpos[self.finger_qpos].copy()
        squeeze = -float(d.qfrc_actuator[self.finger_dof])  # the gripper motor's closing force, N
        holding = bool(self.finger_lo < fingers[0] < self.finger_hi and squeeze > GRIP_FORCE_MIN
                       and abs(d.qvel[self.finger_dof]) < FINGER_STILL)
        if not holding:  # nothing held: nothing to weigh, and no observer or fit to pay for
            if self._nbuf:
                last = self._nbuf - 1
                self._q_last, self._qd_last = self._q[last].copy(), self._qd[last].copy()
            self._nbuf = 0
            self._restart = True
            self._was_valid = False
            self.reading = LiquidReading(liquid_ml=0.0, valid=False, mass_kg=0.0, com_m=np.zeros(3),
                                         moving=bool(np.any(np.abs(self._qd_last) >= V_STICK)))
            self._stale = False
            return self.reading
        if self._restart:  # the site-rate filter starts again too
            self._v_prev, self._w_prev = self.payload.site_rates(self._q[0], self._qd[0], fingers)
            self._acc, self._alpha = np.zeros(3), np.zeros(3)
            self._FA, self._A_prev = np.zeros((6, 4)), None  # the observer restarts at r = 0 = F(A)
        self._fold()
        if not self._stale and self.reading is not None:
            return self.reading
        q, qd = self._q_last, self._qd_last
        # The site's acceleration by a backward difference over the env step, low-passed like
        # the residual (the observer's first-order response), so both lag alike.
        v, w = self.payload.site_rates(q, qd, fingers)
        period = self.env.frame_skip * self.dt
        alpha = 1.0 - np.exp(-self.observer.gain[0] * period)
        moving = bool(np.any(np.abs(qd) >= V_STICK))
        pinch_z = self.payload.data.site_xpos[self.payload.site_id][2]  # FK of the measured q
        valid = pinch_z > self.lift_z
        if self.lagged_regressor:
            acc, ang = (v - self._v_prev) / period, (w - self._w_prev) / period
            self._v_prev, self._w_prev = v, w
            A_now = (self.payload.regressor(q, acc=acc, fingers=fingers, omega=w, alpha=ang) if self.inertial
                     else self.payload.regressor(q, fingers=fingers))
            if valid and not self._was_valid:
                # The lift: from here on the held load is the payload alone (before, the table
                # bore part of it), so the observer and its regressor's filter start afresh
                # together, r = 0 = F(A): then r = F(A) θ holds exactly for a constant θ. This
                # one step is weighed the old way, on the residual before the restart.
                A, r_fit = A_now, self.observer.r.copy()
                self.observer.reset(q, qd)
                self._FA = np.zeros_like(A_now)
            else:
                # The regressor through the observer's own first-order response (trapezoid over
                # the env step): r is τ_ext = A θ low-passed, so with a constant payload
                # r = F(A) θ and the fit has no lag bias while the arm moves.
                prev = A_now if self._A_prev is None else self._A_prev
                self._FA += alpha * (0.5 * (A_now + prev) - self._FA)
                A, r_fit = self._FA, self.observer.r
            self._A_prev = A_now
        else:
            self._acc += alpha * ((v - self._v_prev) / period - self._acc)
            self._alpha += alpha * ((w - self._w_prev) / period - self._alpha)
            self._v_prev, self._w_prev = v, w
            if self.inertial:
                A = self.payload.regressor(q, acc=self._acc, fingers=fingers, omega=w, alpha=self._alpha)
            else:
                A = self.payload.regressor(q, fingers=fingers)
            r_fit = self.observer.r
        sigma = np.hypot(joint_sigma(qd, self.coulomb, v_stick=self.v_stick, sliding=self.sliding),
                         self.noise_sigma)
        est = estimate_payload(A, r_fit, sigma=sigma, com_prior=self._com,
                               com_prior_std=self.com_prior_std)
        com, mass = est.com, est.mass
        if valid:
            if not self._was_valid:
                self.tracker.reset()
            self.tracker.add(A, r_fit, sigma, period)
            com = self.tracker.estimate().com
            if self.com_track:
                self._com = com.copy()
            if self.mass_filter is not None:
                tilt = float(np.arccos(np.clip(self.payload.data.site_xmat[self.payload.site_id][8], -1.0, 1.0)))
                mass = self.mass_filter.step(mass=est.mass, std=est.mass_std, tilt=tilt, dt=period,
                                             start=not self._was_valid)
        self._was_valid = valid
        liquid = (mass - self.tare_kg) * self.ml_per_kg
        self.reading = LiquidReading(liquid_ml=float(liquid), valid=valid, mass_kg=mass,
                                     com_m=com, moving=moving)
        self._stale = False
        return self.reading

    def settings(self) -> dict[str, Any]:
        """What this observer does, for a result file: gain (1/s), the fit's stages."""
        f = self.mass_filter
        return {
            "gain_per_s": float(self.observer.gain[0]),
            "viscous_from_positions": self.observer._b is not None,
            "lagged_regressor": self.lagged_regressor,
            "pour_filter": None if f is None else {
                "onset_deg": float(np.degrees(f.onset)), "rate_kg2_per_s": f.rate, "hold_s": f.hold,
                "lag_per_s": f.lag, "start_std_kg": f.start_std},
        }

    def info(self) -> dict[str, Any]:
        """The info keys of this step (see the module docstring)."""
        r = self.update()
        return {
            "observed_liquid_ml": r.liquid_ml,
            "observed_liquid_valid": r.valid,
            "observed_mass_kg": r.mass_kg,
            "observed_com_m": np.array(r.com_m, copy=True),
            "arm_moving": r.moving,
        }
