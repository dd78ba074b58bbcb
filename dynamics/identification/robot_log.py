"""Robot-like logs: a seeded "robot" that differs from its model file, measured like a real arm.

:func:`make_log` builds the robot, excites it and writes what a real ViperX log would hold:

* **The robot** (:func:`perturbed_robot`): the nominal MJCF with every moving body's mass
  scaled by ``U(1 − 0.15, 1 + 0.15)`` (its rotational inertia with it), its centre of mass
  moved by ``U(−1, 1)`` cm per axis, a payload of ``U(0, 0.3)`` kg at the gripper's pinch
  point, and each joint's damping and frictionloss scaled by ``U(0.7, 1.3)``. Fingers
  welded, contacts off (as :func:`dynamics.identification.trials.trial_model`).
* **The excitation** (:func:`fourier_excitation`): band-limited Fourier series (Swevers),
  harmonics ``1..H`` of ``f0`` Hz, kept inside a box around the home pose within the joint
  limits, under a speed limit, within 90 % of the torque limits (nominal model), clear of the
  table and of the arm itself (checked with
  MuJoCo's collision detection on the shipped scene, 2 cm margin), and chosen among
  ``candidates`` random draws for the smallest predicted relative standard deviation of the
  worst-determined friction parameter under the documented torque noise
  (:class:`dynamics.identification.inertial_id.ExcitationScore`, on the nominal file: a
  random search, the cheapest optimiser that still buys a better-posed fit).
* **The motion**: a computed-torque PD loop on the robot's own model (it knows nothing
  of friction) tracks the reference in MuJoCo (RK4, 1 ms).
* **The sensors** (:func:`measure`): samples at ``rate`` Hz (100–500) with Gaussian jitter
  of ``jitter`` × the period; positions quantised to 4096 ticks/rev; velocities to the
  Dynamixel's 0.229 rpm unit; torque from motor current: ``gain ⊙ τ(t − delay)`` plus white
  noise of σ = 1 % of each joint's torque limit, quantised to 5 mN·m; beside it the commanded
  torque ``tau_cmd = gain ⊙ τ(t)`` (what a Dynamixel log holds as the goal current: no
  current noise, no delay), quantised alike.

The log (``t, q, qd, tau, tau_cmd, joint_names``) and the truth (a JSON file and the robot's MJCF)
are separate files; identification reads only the log.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from .trials import Excitation, TrialError, _actuator_matrix, _limits, joint_names, trial_spec

__all__ = ["RobotTruth", "SensorModel", "perturbed_robot", "fourier_excitation", "track",
           "measure", "make_log", "LogResult", "ENCODER_TICKS", "VELOCITY_UNIT", "TORQUE_LSB", "quantise"]

ENCODER_TICKS = 4096  # per revolution
VELOCITY_UNIT = 0.229 * 2 * np.pi / 60  # rad/s (0.229 rpm, the Dynamixel velocity unit)
TORQUE_LSB = 0.005  # N·m, torque-from-current quantisation


def quantise(x: np.ndarray, step: float) -> np.ndarray:
    """``x`` as a sensor of resolution ``step`` reads it: the nearest multiple of ``step``."""
    return np.round(np.asarray(x, float) / step) * step


SIM_DT = 0.001  # s, MuJoCo step of the robot
SCORE_DT = 0.02  # s, sampling of one excitation period when scoring a candidate
#: Home pose (rad) the excitation box is centred on; half-widths of that box (rad).
HOME = np.array([0.0, -0.96, 1.16, 0.0, -0.3, 0.0])
HALF_BOX = np.array([1.2, 0.55, 0.55, 1.2, 0.9, 1.5])


@dataclass
class RobotTruth:
    """What the robot really is (never read by identification)."""

    seed: int
    bodies: dict  # body -> {"mass", "com", "mass_scale", "com_offset"} (robot values)
    payload_kg: float
    damping: np.ndarray  # (n,)
    frictionloss: np.ndarray  # (n,)
    joint_names: list[str]

    def to_json(self) -> dict:
        return {"seed": self.seed, "bodies": self.bodies, "payload_kg": self.payload_kg,
                "damping": self.damping.tolist(), "frictionloss": self.frictionloss.tolist(),
                "joint_names": self.joint_names}


def perturbed_robot(model: str | Path | None, seed: int, *, mass_pct: float = 15.0,
                    com_cm: float = 1.0, payload_kg: tuple[float, float] = (0.0, 0.3),
                    friction_pct: float = 30.0) -> tuple[mujoco.MjSpec, RobotTruth]:
    """The seeded robot as an editable spec (fingers welded, contacts off) and its truth."""
    rng = np.random.default_rng([int(seed), 14])
    spec, _ = trial_spec(model, dt=SIM_DT)
    bodies = {}
    for b in spec.bodies:
        if b.name in ("world", "base_link") or b.mass <= 0:
            continue
        s = rng.uniform(1 - mass_pct / 100, 1 + mass_pct / 100)
        off = rng.uniform(-com_cm / 100, com_cm / 100, 3)
        b.mass = float(b.mass * s)
        b.inertia = np.asarray(b.inertia) * s
        if np.any(np.asarray(b.fullinertia) != 0):
            b.fullinertia = np.asarray(b.fullinertia) * s
        b.ipos = np.asarray(b.ipos) + off
        b.explicitinertial = True
        bodies[b.name] = {"mass": float(b.mass), "com": np.asarray(b.ipos).tolist(),
                          "mass_scale": float(s), "com_offset": off.tolist()}
    mp = float(rng.uniform(*payload_kg))
    grip = spec.body("gripper_link")
    if grip is None:
        raise TrialError("the model has no 'gripper_link' body to hold the payload")
    if mp > 0:
        r = 0.025
        pb = grip.add_body()  # (add_body's keyword arguments do not set the inertial)
        pb.name, pb.pos, pb.ipos = "payload", [0.1, 0.0, 0.0], [0.0, 0.0, 0.0]  # NaN ipos: not written
        pb.mass, pb.inertia, pb.explicitinertial = mp, [0.4 * mp * r * r] * 3, True
    m = spec.compile()
    n = m.njnt
    damping = m.dof_damping * rng.uniform(1 - friction_pct / 100, 1 + friction_pct / 100, n)
    frictionloss = m.dof_frictionloss * rng.uniform(1 - friction_pct / 100, 1 + friction_pct / 100, n)
    for j, name in enumerate(joint_names(m)):
        jt = spec.joint(name)
        jt.damping = np.concatenate([[damping[j]], np.asarray(jt.damping)[1:]])  # [linear, ...]
        spec.joint(name).frictionloss = float(frictionloss[j])
    return spec, RobotTruth(int(seed), bodies, mp, damping, frictionloss, joint_names(m))


# --------------------------------------------------------------------------------------
# Excitation
# --------------------------------------------------------------------------------------

class _CollisionCheck:
    """Contacts of the arm with the table or itself, within ``margin`` m (shipped scene)."""

    def __init__(self, margin: float = 0.02):
        from assets import model_path

        self.m = mujoco.MjModel.from_xml_path(str(model_path("scene_torque")))
        self.m.geom_margin[:] = margin
        self.d = mujoco.MjData(self.m)
        if self.m.nkey:
            self.d.qpos[:] = self.m.key_qpos[0]
        self.hinges = [j for j in range(self.m.njnt) if self.m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]

    def clear(self, q: np.ndarray) -> bool:
        """True if no configuration of ``q`` (N, n) brings two geoms within the margin."""
        adr = self.m.jnt_qposadr[self.hinges]
        for row in q:
            self.d.qpos[adr] = row
            mujoco.mj_kinematics(self.m, self.d)
            mujoco.mj_collision(self.m, self.d)
            if self.d.ncon:
                return False
        return True


def fourier_excitation(lower: np.ndarray, upper: np.ndarray, seed: int, *, f0: float = 0.1,
                       harmonics: int = 8, max_speed: float = 2.0, candidates: int = 12,
                       score=None, ramp: float = 1.0, decay: float = 0.7) -> tuple[Excitation, dict]:
    """Seeded band-limited Fourier excitation (harmonics 1..H of ``f0`` Hz), see the module doc.

    ``score(q, qd, qdd) -> float`` (lower is better; e.g. an
    :class:`~dynamics.identification.inertial_id.ExcitationScore`) picks among ``candidates``
    safe draws; without it the first safe draw is used. Returns the excitation and
    ``{"score": ..., "tried": ..., "rejected": ...}`` (with the score's ``metrics`` of the
    chosen draw when it has them: ``cond``, ``rel_std_1s``).
    """
    n = len(lower)
    rng = np.random.default_rng([int(seed), 41])
    lo = np.maximum(HOME[:n] - HALF_BOX[:n], np.where(np.isfinite(lower), lower, -np.pi) + 0.15)
    hi = np.minimum(HOME[:n] + HALF_BOX[:n], np.where(np.isfinite(upper), upper, np.pi) - 0.15)
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    freqs = f0 * np.arange(1, harmonics + 1)
    t = np.arange(0, 1 / f0, SCORE_DT)
    check = _CollisionCheck()
    best, best_s, tried, rejected = None, np.inf, 0, 0
    while tried < candidates and tried + rejected < 20 * candidates:
        amps = rng.normal(size=(n, harmonics)) / np.arange(1, harmonics + 1) ** decay
        phases = rng.uniform(0, 2 * np.pi, (n, harmonics))
        exc = Excitation(np.zeros(n), amps, freqs, phases, ramp=0.0)
        q, qd, _ = exc.reference(t)
        # Centre each joint's motion and scale it to 90 % of its box half-width and the speed limit.
        mid = 0.5 * (q.max(0) + q.min(0))
        scale = np.minimum(0.9 * half / (0.5 * (q.max(0) - q.min(0))), max_speed / np.abs(qd).max(0))
        exc = Excitation(centre - mid * scale, amps * scale[:, None], freqs, phases, ramp=ramp)
        q, qd, qdd = exc.reference(t + 1.0)
        if not check.clear(q[::2]):
            rejected += 1
            continue
        s = 0.0 if score is None else float(score(q, qd, qdd))
        if not np.isfinite(s):  # beyond the torque limits
            rejected += 1
            continue
        tried += 1
        if s < best_s or best is None:
            best, best_s = exc, s
        if score is None:
            break
    if best is None:
        raise TrialError(f"no collision-free excitation in {rejected} draws (seed {seed})")
    extra = {}
    if hasattr(score, "metrics"):
        mt = score.metrics(*best.reference(t + 1.0))
        extra = {"cond": mt["cond"], "rel_std_1s": mt["rel_std_1s"].tolist(),
                 "score_rule": "max relative std of the friction parameters (b, F) for 1 s of log"}
    return best, {"score": best_s if score is not None else None, **extra, "tried": tried, "rejected": rejected,
                  "f0_hz": f0, "harmonics": harmonics, "max_freq_hz": float(freqs[-1]),
                  "box_lower": lo.tolist(), "box_upper": hi.tolist(), "max_speed": max_speed}


def track(m: mujoco.MjModel, exc: Excitation, duration: float, *, bandwidth_hz: float = 5.0,
          min_stiffness: float = 20.0) -> dict[str, np.ndarray]:
    """Computed-torque PD tracking of ``exc`` on the robot ``m``; dense arrays at ``m.opt.timestep``.

    Returns ``t (S,)``, ``q, qd, qdd, tau (S, n)`` (``tau`` applied over ``[t_k, t_k+1)``).
    """
    dt = m.opt.timestep
    S = int(round(duration / dt)) + 1
    tt = np.arange(S) * dt
    qr, qdr, qddr = exc.reference(tt)
    idx, gear, trange = _actuator_matrix(m)
    wn = 2 * np.pi * bandwidth_hz
    kp, kd = wn**2, 2 * 0.8 * wn
    M = np.zeros((m.nv, m.nv))
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qr[0], qdr[0]
    out = {k: np.empty((S, m.nv)) for k in ("q", "qd", "qdd", "tau")}
    for k in range(S):
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        e = qr[k] - d.qpos
        floor = np.maximum(min_stiffness - kp * np.diag(M), 0.0)
        cmd = M @ (qddr[k] + kp * e + kd * (qdr[k] - d.qvel)) + d.qfrc_bias + floor * e
        d.ctrl[idx] = np.clip(cmd, trange[:, 0], trange[:, 1]) / gear
        mujoco.mj_forward(m, d)
        out["q"][k], out["qd"][k], out["qdd"][k] = d.qpos, d.qvel, d.qacc
        out["tau"][k] = d.qfrc_actuator
        mujoco.mj_step(m, d)
    if not np.all(np.isfinite(out["q"])):
        raise TrialError("the robot's simulation diverged")
    lower, upper = _limits(m)
    if np.any(out["q"] < lower) or np.any(out["q"] > upper):
        raise TrialError("the tracked motion left a joint limit")
    out["t"] = tt
    return out


@dataclass
class SensorModel:
    """How the log measures the robot (see the module docstring). Units: Hz, s, fractions."""

    rate: float = 200.0
    jitter: float = 0.05  # σ of the sample-time jitter, fraction of the period
    delay: float = 0.0  # s, torque reading lags the positions by this
    noise_frac: float = 0.01  # σ of the torque noise, fraction of each joint's torque limit
    gain_pct: float = 0.0  # per-joint torque gain error drawn from U(−gain_pct, gain_pct) %
    seed: int = 0

    def check(self) -> None:
        if not 100 <= self.rate <= 500:
            raise TrialError(f"--rate must be within 100..500 Hz, got {self.rate:g}")
        if not 0 <= self.jitter < 0.3:
            raise TrialError(f"--jitter must be within [0, 0.3) of the period, got {self.jitter:g}")
        if not 0 <= self.delay <= 0.05:
            raise TrialError(f"--delay must be within 0..0.05 s, got {self.delay:g}")
        if not 0 <= self.gain_pct <= 20:
            raise TrialError(f"--gain-error must be within 0..20 %, got {self.gain_pct:g}")


def measure(dense: dict[str, np.ndarray], limits: np.ndarray, sensor: SensorModel
            ) -> tuple[dict[str, np.ndarray], dict]:
    """Sample and quantise the dense motion like the robot's sensors; (log arrays, sensor truth).

    ``limits`` (n,) torque limits, N·m. Positions come from cubic Hermite interpolation of the
    1 ms simulation (exact to ~1e-10 rad at these speeds); torque is the zero-order-held
    command of the step the (delayed) sample time falls in.
    """
    sensor.check()
    rng = np.random.default_rng([int(sensor.seed), 7])
    tt, q, qd, tau = dense["t"], dense["q"], dense["qd"], dense["tau"]
    dt = tt[1] - tt[0]
    T = 1.0 / sensor.rate
    t_end = tt[-1] - 2 * dt - sensor.delay
    nom = np.arange(0.0, t_end, T)
    t = nom + np.clip(rng.normal(0, sensor.jitter * T, nom.size), -0.45 * T, 0.45 * T)
    t = np.clip(t, 0.0, t_end)
    t = np.maximum.accumulate(t)
    keep = np.concatenate([[True], np.diff(t) > 1e-6])
    t = t[keep]
    from scipy.interpolate import CubicHermiteSpline

    qs = CubicHermiteSpline(tt, q, qd, axis=0)(t)
    qds = CubicHermiteSpline(tt, qd, dense["qdd"], axis=0)(t)
    k = np.clip(np.floor((t - sensor.delay) / dt + 1e-9).astype(int), 0, len(tt) - 1)
    n = q.shape[1]
    gain = 1 + rng.uniform(-sensor.gain_pct, sensor.gain_pct, n) / 100
    sigma = sensor.noise_frac * np.asarray(limits, float)
    tau_true = tau[np.clip(np.floor(t / dt + 1e-9).astype(int), 0, len(tt) - 1)]
    tau_m = gain * tau[k] + rng.normal(size=(t.size, n)) * sigma
    log = {"t": t, "q": quantise(qs, 2 * np.pi / ENCODER_TICKS), "qd": quantise(qds, VELOCITY_UNIT),
           "tau": quantise(tau_m, TORQUE_LSB),
           # The command (goal current × torque constant) the controller sent for the step the
           # sample falls in: no current noise, no transport delay; a torque-constant error
           # scales it like the measurement.
           "tau_cmd": quantise(gain * tau_true, TORQUE_LSB)}
    truth = {"gain": gain.tolist(), "delay_s": sensor.delay, "torque_sigma": sigma.tolist(),
             "rate_hz": sensor.rate, "jitter": sensor.jitter,
             "arrays": {"q": qs, "qd": qds, "tau": tau_true}}
    return log, truth


@dataclass
class LogResult:
    log: dict[str, np.ndarray]  # t, q, qd, tau, tau_cmd, joint_names
    truth: dict  # JSON-able: robot, sensor, excitation
    truth_arrays: dict[str, np.ndarray]  # noise-free q, qd, tau at the log times
    robot_xml: str  # the robot's MJCF (fingers welded, contacts off)
    info: dict = field(default_factory=dict)


def make_log(*, robot_seed: int, model: str | Path | None = None, excitation_seed: int | None = None,
             duration: float = 60.0, sensor: SensorModel | None = None, candidates: int = 24,
             f0: float = 0.1, harmonics: int = 8, max_speed: float = 2.0,
             unperturbed: bool = False) -> LogResult:
    """One robot-like log of robot ``robot_seed`` (see the module docstring).

    ``excitation_seed`` (default: ``robot_seed``) picks the excitation, so a held-out log of
    the same robot is ``make_log(robot_seed=R, excitation_seed=other)``. ``unperturbed``: the
    robot is the model file's own arm (no mass, centre-of-mass, payload or friction change),
    measured by the same sensors: a log of the arm the pour envs simulate.
    """
    import time

    t0 = time.perf_counter()
    sensor = sensor or SensorModel()
    sensor.check()
    spec, truth = (perturbed_robot(model, robot_seed, mass_pct=0.0, com_cm=0.0, payload_kg=(0.0, 0.0),
                                   friction_pct=0.0) if unperturbed else perturbed_robot(model, robot_seed))
    m = spec.compile()
    names = joint_names(m)
    lower, upper = _limits(m)
    # Score candidates on the nominal file (what a user has), not on the robot's truth.
    from .inertial_id import excitation_score
    from .trials import trial_model

    score = excitation_score(trial_model(model), noise_frac=sensor.noise_frac, rate=sensor.rate)
    exc_seed = robot_seed if excitation_seed is None else excitation_seed
    exc, exc_info = fourier_excitation(lower, upper, exc_seed, f0=f0, harmonics=harmonics,
                                       max_speed=max_speed, candidates=candidates, score=score)
    if "rel_std_1s" in exc_info:  # what the log should pin down: std falls as 1/√duration
        exc_info["predicted_rel_std"] = (np.array(exc_info["rel_std_1s"]) / np.sqrt(duration)).tolist()
    dense = track(m, exc, duration)
    limits = np.abs(_actuator_matrix(m)[2]).max(1)
    sensor.seed = int(exc_seed) * 1000 + int(robot_seed)
    log, sensor_truth = measure(dense, limits, sensor)
    arrays = sensor_truth.pop("arrays")
    log["joint_names"] = np.array(names)
    doc = {"robot": truth.to_json(), "unperturbed": bool(unperturbed), "sensor": sensor_truth, "excitation_seed": int(exc_seed),
           "excitation": exc_info, "duration_s": duration,
           "nominal_model": str(model or "arm_torque"),
           "note": "simulated robot (MuJoCo); noise and quantisation as documented in dynamics/identification/robot_log.py"}
    return LogResult(log, doc, arrays, spec.to_xml(), {"wall_s": time.perf_counter() - t0})
