"""Forward simulation of the EOM against MuJoCo (independent truth) and against physics."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dynamics import derive_eom
from dynamics.identification.friction import get_model
from dynamics.identification.simulate import (SimulationError, min_inertia, resolve_width, simulate_fixed,
                               simulate_ivp)
from dynamics.identification.trials import excitation_trial, torque_limits, torque_trial, trial_model

N_JOINTS = 6


@pytest.fixture(scope="module")
def frictionless():
    """Trial model with damping and frictionloss set to zero (RK4, dt = 1 ms)."""
    return trial_model(damping=np.zeros(N_JOINTS), frictionloss=np.zeros(N_JOINTS))


@pytest.fixture(scope="module")
def eom(frictionless):
    return derive_eom(frictionless)


def test_zero_friction_matches_mujoco_rk4_closed_loop(frictionless, eom):
    """5 s of excitation with gravity: EOM + RK4 and MuJoCo's RK4 agree to 1e-6 rad.

    Both run the same digital PD law around the recorded excitation on top of its
    torques: open-loop, the raised arm is an unstable pendulum that amplifies round-off
    by ~e^(5/s · 5 s), which would test the pose, not the dynamics.
    """
    ex, _ = excitation_trial(frictionless, seed=3, duration=5.0)
    kp = np.array([60.0, 120.0, 60.0, 10.0, 5.0, 1.0])
    kd = np.array([2.0, 4.0, 2.0, 0.3, 0.1, 0.02])

    def pd(k, q, qd):
        return kp * (ex.q[k] - q) + kd * (ex.qd[k] - qd)

    # Start off the recorded path so the feedback is actually working.
    q0 = ex.q[0] + np.array([0.02, -0.02, 0.03, -0.03, 0.02, 0.05])
    mj = torque_trial(frictionless, ex.tau, q0, ex.qd[0], feedback=pd)
    sim = simulate_fixed(eom, ex.tau, q0, ex.qd[0], mj.dt, feedback=pd,
                         torque_limits=torque_limits(frictionless))
    assert np.max(np.abs(mj.q - ex.q)) > 1e-3  # the two runs differ from the recording
    assert len(sim.t) == len(mj.t) and np.isclose(sim.t[-1], 5.0)
    err = np.max(np.abs(sim.q - mj.q))
    assert err <= 1e-6, f"max |Δq| = {err:.2e} rad"
    assert np.max(np.abs(sim.qd - mj.qd)) <= 1e-5


def test_zero_friction_matches_mujoco_rk4_open_loop_no_gravity(frictionless, eom):
    """Open-loop torques, gravity off (no unstable pose): agreement to 1e-6 rad over 5 s."""
    m = frictionless.__copy__()
    m.opt.gravity[:] = 0.0
    e = derive_eom(m)
    ex, _ = excitation_trial(m, seed=4, duration=5.0)
    mj = torque_trial(m, ex.tau, ex.q[0], ex.qd[0])
    sim = simulate_fixed(e, mj.tau, mj.q[0], mj.qd[0], mj.dt)
    err = np.max(np.abs(sim.q - mj.q))
    assert err <= 1e-6, f"max |Δq| = {err:.2e} rad"
    # The EOM's accelerations equal MuJoCo's along the whole trajectory.
    assert np.max(np.abs(sim.qdd - mj.qdd)) <= 1e-4


def _energy(m: mujoco.MjModel, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Total mechanical energy (J) per sample, computed by MuJoCo (independent of the EOM)."""
    m = m.__copy__()
    m.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    d = mujoco.MjData(m)
    out = np.empty(len(q))
    for k in range(len(q)):
        d.qpos[:], d.qvel[:] = q[k], qd[k]
        mujoco.mj_forward(m, d)
        out[k] = d.energy[0] + d.energy[1]
    return out


def test_energy_conserved_without_torque_and_friction(frictionless, eom):
    q0 = np.array([0.3, -0.5, 0.4, 0.2, -0.3, 0.1])
    qd0 = np.array([1.0, -0.8, 1.2, 2.0, -1.5, 3.0])
    n = 2001  # 2 s at 1 ms
    tau = np.zeros((n, N_JOINTS))
    rk4 = simulate_fixed(eom, tau, q0, qd0, 1e-3)
    e_rk4 = _energy(frictionless, rk4.q, rk4.qd)
    ivp = simulate_ivp(eom, lambda t: np.zeros(N_JOINTS), q0, qd0, np.linspace(0, 2, 201),
                       method="DOP853", rtol=1e-11, atol=1e-12)
    e_ivp = _energy(frictionless, ivp.q, ivp.qd)
    scale = np.ptp(_energy(frictionless, rk4.q, np.zeros_like(rk4.qd)))  # potential swing, J
    assert scale > 0.5  # the arm really moves through the gravity field
    assert np.max(np.abs(e_rk4 - e_rk4[0])) < 1e-7 * scale  # measured 3.6e-9
    assert np.max(np.abs(e_ivp - e_ivp[0])) < 1e-10 * scale  # measured 2.4e-12
    # ... and with damping the energy must fall: the check can fail.
    damped = simulate_fixed(eom, tau, q0, qd0, 1e-3, get_model("coulomb-viscous"),
                            np.tile([0.05, 0.0], (N_JOINTS, 1)))
    e_d = _energy(frictionless, damped.q, damped.qd)
    assert e_d[-1] < e_d[0] - 0.01


def test_ivp_agrees_with_rk4_under_friction_and_handles_reversals(eom):
    m = trial_model()
    ex, _ = excitation_trial(m, seed=5, duration=0.6)
    model = get_model("coulomb-viscous")
    p = model.from_truth(m.dof_damping, m.dof_frictionloss)
    # The per-joint width RK4 at 1 ms resolves (a sharper tanh would make RK4 chatter).
    model = resolve_width(model, p, "auto", d_min=min_inertia(eom, ex.q), dt=ex.dt)
    assert np.all(model.v_eps > 0) and model.v_eps.shape == (N_JOINTS,)
    rk4 = simulate_fixed(eom, ex.tau, ex.q[0], ex.qd[0], ex.dt, model, p)
    ivp = simulate_ivp(eom, ex.tau, ex.q[0], ex.qd[0], ex.t, model, p, rtol=1e-9, atol=1e-11)
    assert ivp.info["events"] > 0  # velocity reversals were stepped onto, not across
    assert np.max(np.abs(ivp.q - rk4.q)) < 1e-5


def test_simulate_bad_inputs(eom):
    q0 = np.zeros(N_JOINTS)
    with pytest.raises(SimulationError, match=r"tau must have shape \(N, 6\)"):
        simulate_fixed(eom, np.zeros((10, 5)), q0, q0, 1e-3)
    bad = np.zeros((10, N_JOINTS))
    bad[4, 2] = np.nan
    with pytest.raises(SimulationError, match="NaN/inf at sample 4"):
        simulate_fixed(eom, bad, q0, q0, 1e-3)
    with pytest.raises(SimulationError, match="q0 has shape"):
        simulate_fixed(eom, np.zeros((10, N_JOINTS)), q0, np.zeros(5), 1e-3)
    with pytest.raises(SimulationError, match="dt must be a positive"):
        simulate_fixed(eom, np.zeros((10, N_JOINTS)), q0, q0, 0.0)
    with pytest.raises(SimulationError, match="mismatched lengths"):
        simulate_ivp(eom, np.zeros((10, N_JOINTS)), q0, q0, np.linspace(0, 1, 11))
    with pytest.raises(ValueError, match=r"coulomb-viscous friction parameters must have shape \(6, 2\)"):
        simulate_fixed(eom, np.zeros((10, N_JOINTS)), q0, q0, 1e-3, get_model("coulomb-viscous"),
                       np.zeros((6, 3)))
    # A slope far beyond RK4's stability limit at this step diverges with a clear message.
    with pytest.raises(SimulationError, match="diverged"):
        simulate_fixed(eom, np.zeros((400, N_JOINTS)), q0, np.ones(N_JOINTS), 1e-3,
                       get_model("coulomb-viscous"), np.tile([50.0, 0.0], (N_JOINTS, 1)))
