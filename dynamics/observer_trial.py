"""The payload check: a known mass welded at the gripper of the torque model, weighed by the observer.

:func:`payload_model` adds a body of known mass (a small sphere that touches nothing) rigidly
at an offset from the ``pinch`` site of the ``arm_torque`` model; the arm's EOM knows nothing
of it. :func:`payload_trial` drives the arm with computed torque on the *bare* EOM (so the
payload is an unmodelled load the PD terms carry), runs :class:`dynamics.observer.MomentumObserver`
at the physics rate on the motors' torques, and weighs the payload twice:

* ``hold``: the arm holds a pose; the mass from the last ``fit_window`` s of residuals. Dry
  friction is then stuck somewhere in its band, which is what limits this estimate.
* ``move``: the wrist and elbow swing slowly through orientations (a dither); a
  :class:`dynamics.observer.PayloadTracker` pools the moving samples, which also makes the
  centre of mass observable in all three axes.

Truth: the welded mass and offset. Units: kg, m, s, N·m.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from dynamics.observer import (SOFT_FRICTION_WIDTH, MomentumObserver, PayloadModel, PayloadTracker,
                               estimate_payload, joint_sigma, nominal_friction)

__all__ = ["payload_model", "PayloadTrialResult", "payload_trial", "HOLD_POSE", "TRIAL_WIDTH"]

#: The pose held (and swung about): the gripper forward at mid height, rad.
HOLD_POSE = np.array([0.0, -0.3, 0.4, 0.0, 0.5, 0.0])
TRIAL_WIDTH = SOFT_FRICTION_WIDTH  # the observer's dry-friction widths on this arm, rad/s
_OMEGA = np.array([30.0, 30.0, 30.0, 40.0, 60.0, 60.0])  # PD bandwidths, rad/s


def payload_model(mass: float, offset: np.ndarray = (0.0, 0.0, 0.0), *,
                  frictionloss: bool = True) -> mujoco.MjModel:
    """The ``arm_torque`` model with a sphere of ``mass`` kg welded at ``offset`` (3,) m from
    the pinch site (site frame). ``mass`` 0 gives the bare arm; ``frictionloss=False`` zeroes
    the joints' dry friction (a check of the observer without friction's dead band)."""
    import assets

    spec = mujoco.MjSpec.from_file(str(assets.model_path("arm_torque")))
    if not frictionloss:
        for j in spec.joints:
            j.frictionloss = 0.0
    if mass > 0:
        probe = spec.compile()
        sid = probe.site("pinch").id
        parent = spec.body(probe.body(probe.site_bodyid[sid]).name)
        site = spec.site("pinch")
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, np.asarray(site.quat, float))
        pos = np.asarray(site.pos, float) + rot.reshape(3, 3) @ np.asarray(offset, float)
        body = parent.add_body(name="payload", pos=pos)
        r = 0.01
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0, 0], mass=float(mass),
                      contype=0, conaffinity=0)
    return spec.compile()


@dataclass(frozen=True)
class PayloadTrialResult:
    """One payload trial.

    Attributes:
        mass: the welded mass, kg; ``offset``: its offset from the pinch site (3,), m.
        hold_mass: the estimate while holding still, kg.
        move_mass: the estimate from the slow swing, kg; ``move_com``: its centre of mass (3,), m.
        hold_error / move_error: estimate − truth, kg; ``com_error``: |move_com − offset|, m.
    """

    mass: float
    offset: np.ndarray
    hold_mass: float
    move_mass: float
    move_com: np.ndarray
    hold_error: float = field(init=False)
    move_error: float = field(init=False)
    com_error: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "hold_error", self.hold_mass - self.mass)
        object.__setattr__(self, "move_error", self.move_mass - self.mass)
        object.__setattr__(self, "com_error", float(np.linalg.norm(self.move_com - self.offset)))


def payload_trial(mass: float, offset: np.ndarray = (0.0, 0.0, -0.02), *, eom=None,
                  hold: float = 1.0, move: float = 3.0, fit_window: float = 0.5,
                  frictionloss: bool = True, gain: float = 100.0, seed: int = 0) -> PayloadTrialResult:
    """Weigh ``mass`` kg welded at ``offset`` from the pinch: ``hold`` s still, then ``move`` s
    swinging (see the module docstring). ``seed`` varies the swing's phases."""
    from dynamics import derive_eom

    offset = np.asarray(offset, float)
    # Refused up front: NaN would fail deep in a solve, and a huge duration would never end.
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise ValueError(f"offset must be 3 finite numbers, m, got {offset.tolist()}")
    if not (np.isfinite(mass) and mass >= 0):
        raise ValueError(f"mass must be a finite number >= 0 kg, got {mass!r}")
    for name, v in (("hold", hold), ("move", move)):
        if not (np.isfinite(v) and 0 < v <= 3600.0):
            raise ValueError(f"{name} must be a finite number in (0, 3600] s, got {v!r}")
    eom = derive_eom() if eom is None else eom
    m = payload_model(mass, offset, frictionloss=frictionloss)
    d = mujoco.MjData(m)
    joints = eom.joint_names
    qadr = np.array([m.joint(j).qposadr[0] for j in joints])
    dofs = np.array([m.joint(j).dofadr[0] for j in joints])
    fingers = np.array([m.joint(j).qposadr[0] for j in ("left_finger", "right_finger")])
    dt = float(m.opt.timestep)
    fm, fp = nominal_friction(m, joints)
    fm = fm.with_width(TRIAL_WIDTH)
    friction = (fm, fp if frictionloss else fp * np.array([1.0, 0.0]))
    coulomb = friction[1][:, 1]
    kp, kd = _OMEGA**2, 2 * _OMEGA
    lo, hi = m.actuator_ctrlrange[:6, 0], m.actuator_ctrlrange[:6, 1]

    rng = np.random.default_rng(seed)
    amp = np.array([0.3, 0.15, 0.2, 0.8, 0.5, 1.2])
    freq = np.array([0.3, 0.25, 0.35, 0.4, 0.45, 0.5]) * 2 * np.pi
    phase = rng.uniform(0, 2 * np.pi, 6)

    def reference(t: float) -> tuple[np.ndarray, np.ndarray]:
        if t < hold:
            return HOLD_POSE.copy(), np.zeros(6)
        s = t - hold
        ramp = min(s / 0.5, 1.0)  # ease the swing in
        return (HOLD_POSE + ramp * amp * (np.sin(freq * s + phase) - np.sin(phase)),
                ramp * amp * freq * np.cos(freq * s + phase))

    d.qpos[qadr] = HOLD_POSE
    d.qpos[fingers] = [0.039, -0.039]  # where the EOM freezes them
    mujoco.mj_forward(m, d)
    obs = MomentumObserver(eom, gain=gain, friction=friction)
    obs.reset(d.qpos[qadr].copy(), d.qvel[dofs].copy())
    pm = PayloadModel(m)
    tracker = PayloadTracker(horizon=move + 1.0, com_prior_std=0.1)
    hold_r: list[np.ndarray] = []
    steps = int(round((hold + move) / dt))
    v_prev = w_prev = None
    acc, alpha = np.zeros(3), np.zeros(3)
    for k in range(steps):
        t = k * dt
        q, qd = d.qpos[qadr].copy(), d.qvel[dofs].copy()
        q_ref, qd_ref = reference(t + dt)
        D, bias = eom.dbias(q, qd)
        tau = D @ (kp * (q_ref - q) + kd * (qd_ref - qd)) + bias + fm.torque(qd_ref, friction[1])
        d.ctrl[:6] = np.clip(tau, lo, hi)
        d.ctrl[6] = 300.0 * (0.039 - d.qpos[fingers[0]])  # the fingers held where the EOM has them
        mujoco.mj_step(m, d)
        q, qd = d.qpos[qadr].copy(), d.qvel[dofs].copy()
        r = obs.step(q, qd, d.qfrc_actuator[dofs], dt)
        t = (k + 1) * dt
        if hold - fit_window <= t < hold:
            hold_r.append(r.copy())
        # The site's acceleration, low-passed like the residual.
        v, w = pm.site_rates(q, qd, d.qpos[fingers])
        if v_prev is not None:
            acc += min(gain * dt, 1.0) * ((v - v_prev) / dt - acc)
            alpha += min(gain * dt, 1.0) * ((w - w_prev) / dt - alpha)
        v_prev, w_prev = v, w
        if t >= hold + 0.5 and k % 5 == 0:  # the swing, once eased in (every 10 ms)
            A = pm.regressor(q, acc=acc, fingers=d.qpos[fingers], omega=w, alpha=alpha)
            tracker.add(A, r, joint_sigma(qd, coulomb, v_stick=2 * TRIAL_WIDTH), 5 * dt)
    A_hold = pm.regressor(HOLD_POSE, fingers=np.array([0.039, -0.039]))
    sig = joint_sigma(np.zeros(6), coulomb, v_stick=2 * TRIAL_WIDTH)
    hold_est = estimate_payload(A_hold, np.mean(hold_r, axis=0), sigma=sig,
                                com_prior=np.zeros(3), com_prior_std=0.05)
    mv = tracker.estimate()
    return PayloadTrialResult(mass=float(mass), offset=offset, hold_mass=hold_est.mass,
                              move_mass=mv.mass, move_com=mv.com)
