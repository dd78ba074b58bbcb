"""The momentum observer and the payload fit, built physically: known masses welded at the
gripper of the torque model, MuJoCo's own inverse dynamics as the truth; and the pour envs'
``observed_liquid_ml`` against the simulator's count of the liquid in the held cup."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers the envs)
from dynamics import derive_eom
from dynamics.identification.friction import CoulombViscous
from dynamics.observer import MomentumObserver, PayloadModel, estimate_payload, nominal_friction
from dynamics.observer_trial import HOLD_POSE, payload_model, payload_trial


@pytest.fixture(scope="module")
def eom():
    return derive_eom()


#: Physics step of the exactness checks, s. MuJoCo's semi-implicit Euler and the observer's
#: trapezoid differ by O(dt) (a few 0.01 N·m at the model's 2 ms in this fast swing).
FINE_DT = 0.0005


def _fine(m: mujoco.MjModel) -> mujoco.MjModel:
    m.opt.timestep = FINE_DT
    return m


def _swing(m: mujoco.MjModel, eom, seconds: float, amp: float = 1.0):
    """Drive model ``m`` with computed torque on the bare EOM along a fast multi-joint swing.

    Yields, for each physics step: the state after it (q, qd), the torque applied during it,
    and the state it started from with MuJoCo's acceleration over it (q0, qd0, qacc).
    """
    d = mujoco.MjData(m)
    qadr = np.array([m.joint(j).qposadr[0] for j in eom.joint_names])
    dofs = np.array([m.joint(j).dofadr[0] for j in eom.joint_names])
    fingers = [m.joint(j).qposadr[0] for j in ("left_finger", "right_finger")]
    d.qpos[qadr] = HOLD_POSE
    d.qpos[fingers] = [0.039, -0.039]
    mujoco.mj_forward(m, d)
    w = np.array([30.0, 30.0, 30.0, 40.0, 60.0, 60.0])
    a = amp * np.array([0.5, 0.3, 0.4, 1.0, 0.8, 1.5])
    f = np.array([0.5, 0.4, 0.6, 0.7, 0.8, 0.9]) * 2 * np.pi
    dt = m.opt.timestep
    for k in range(int(seconds / dt)):
        t = (k + 1) * dt
        q, qd = d.qpos[qadr].copy(), d.qvel[dofs].copy()
        q_ref, qd_ref = HOLD_POSE + a * np.sin(f * t) * min(t, 1.0), a * f * np.cos(f * t) * min(t, 1.0)
        D, bias = eom.dbias(q, qd)
        d.ctrl[:6] = D @ (w**2 * (q_ref - q) + 2 * w * (qd_ref - qd)) + bias + m.dof_damping[dofs] * qd_ref
        d.ctrl[6] = 300.0 * (0.039 - d.qpos[fingers[0]])  # fingers held where the EOM has them
        mujoco.mj_step(m, d)
        yield (d.qpos[qadr].copy(), d.qvel[dofs].copy(), d.qfrc_actuator[dofs].copy(),
               (q, qd, d.qacc[dofs].copy()))


class _PayloadTorque:
    """The welded payload's joint torque on the arm: MuJoCo's inverse dynamics of the bare arm
    minus that of the arm with the payload, at the same motion (what the motors must add)."""

    def __init__(self, bare: mujoco.MjModel, full: mujoco.MjModel, joints) -> None:
        self.parts = []
        for model in (bare, full):
            d = mujoco.MjData(model)
            fq = [model.joint(j).qposadr[0] for j in ("left_finger", "right_finger")]
            d.qpos[fq] = [0.039, -0.039]
            self.parts.append((model, d, [model.joint(j).qposadr[0] for j in joints],
                               [model.joint(j).dofadr[0] for j in joints]))

    def __call__(self, q, qd, qacc) -> np.ndarray:
        out = []
        for model, d, qadr, dofs in self.parts:
            d.qpos[qadr], d.qvel[dofs], d.qacc[dofs] = q, qd, qacc
            mujoco.mj_inverse(model, d)
            out.append(d.qfrc_inverse[dofs].copy())
        return out[0] - out[1]


def test_observer_finds_a_welded_payloads_torque_while_swinging(eom):
    """No dry friction (its stuck band is tested below): the residual follows the payload's
    joint torque from MuJoCo's inverse dynamics, low-passed by the observer's first order."""
    full = _fine(payload_model(0.3, (0.01, 0.0, -0.02), frictionloss=False))
    bare = _fine(payload_model(0.0, frictionloss=False))
    fm = CoulombViscous()
    dofs = [full.joint(j).dofadr[0] for j in eom.joint_names]
    friction = (fm, fm.from_truth(full.dof_damping[dofs], np.zeros(6)))
    K, dt = 100.0, full.opt.timestep
    obs = MomentumObserver(eom, gain=K, friction=friction)
    payload_torque = _PayloadTorque(bare, full, eom.joint_names)
    truth_f = np.zeros(6)
    errs, sizes, ctq = [], [], []
    first = True
    for q, qd, tau, start in _swing(full, eom, 1.2):
        if first:
            obs.reset(q, qd)
            first = False
            continue
        r = obs.step(q, qd, tau, dt)
        truth = payload_torque(*start)
        truth_f += K * dt * (truth - truth_f)  # the same first-order response as the observer
        errs.append(np.abs(r - truth_f))
        sizes.append(np.abs(truth))
        ctq.append(np.abs(np.einsum("ji,j->i", eom.C(q, qd), qd)))
    n0 = int(0.2 / dt)
    errs, sizes, ctq = np.array(errs)[n0:], np.array(sizes)[n0:], np.array(ctq)[n0:]
    assert sizes[:, 1].max() > 0.5  # a real load on the shoulder ...
    assert ctq.max() > 0.3  # ... and a real Coriolis term (a wrong sign of Cᵀq̇ shows)
    # Within 0.05 N·m + 3 % of the payload torque at every step after the start (the error
    # left is the O(dt) discretisation; see FINE_DT).
    assert np.all(errs < 0.05 + 0.03 * sizes.max(axis=0)), errs.max(axis=0)


def test_observer_stays_quiet_on_the_bare_arm(eom):
    """With nothing attached the residual stays near zero through a fast swing, though the
    Coriolis and inertial terms are large: a sign error in Cᵀq̇ or G would show at once."""
    bare = _fine(payload_model(0.0, frictionloss=False))
    fm = CoulombViscous()
    dofs = [bare.joint(j).dofadr[0] for j in eom.joint_names]
    obs = MomentumObserver(eom, gain=100.0, friction=(fm, fm.from_truth(bare.dof_damping[dofs], np.zeros(6))))
    rs, ctq = [], []
    for i, (q, qd, tau, _) in enumerate(_swing(bare, eom, 1.2, amp=1.3)):
        if i == 0:
            obs.reset(q, qd)
            continue
        rs.append(np.abs(obs.step(q, qd, tau, bare.opt.timestep)))
        ctq.append(np.abs(np.einsum("ji,j->i", eom.C(q, qd), qd)))
    assert np.max(ctq) > 0.3
    n0 = int(0.2 / FINE_DT)
    assert np.max(rs[n0:]) < 0.05, np.max(rs[n0:], axis=0)


def test_viscous_friction_from_positions_beats_a_coarse_velocity(eom):
    """On the bare, damped arm in a slow swing the residual should be zero. Read exactly, both
    ways of integrating the viscous friction stay quiet (a wrong sign of b Δq would not); read
    through the Dynamixel's 0.229 rpm velocity unit and 4096-tick encoder, integrating ``b q̇``
    from the velocities leaves a slow error (the joints move at about the velocity unit, so
    its rounding hardly changes) that integrating ``b Δq`` from the positions does not."""
    from dynamics.identification.robot_log import ENCODER_TICKS, VELOCITY_UNIT

    bare = payload_model(0.0, frictionloss=False)
    fm = CoulombViscous()
    dofs = [bare.joint(j).dofadr[0] for j in eom.joint_names]
    friction = (fm, fm.from_truth(bare.dof_damping[dofs], np.zeros(6)))
    tick = 2 * np.pi / ENCODER_TICKS
    rms = {}
    for read in ("exact", "coarse"):
        for from_q in (False, True):
            obs = MomentumObserver(eom, gain=3.0, friction=friction, viscous_from_positions=from_q)
            rs = []
            for i, (q, qd, tau, _) in enumerate(_swing(bare, eom, 4.0, amp=0.03)):
                if read == "coarse":
                    q, qd = np.round(q / tick) * tick, np.round(qd / VELOCITY_UNIT) * VELOCITY_UNIT
                if i == 0:
                    obs.reset(q, qd)
                    continue
                rs.append(obs.step(q, qd, tau, bare.opt.timestep))
            # The slow part of the error (0.5 s means), which no later averaging removes: the
            # encoder's step-to-step error (K b tick / √12, white) is averaged out of it.
            rs = np.array(rs[int(1.0 / bare.opt.timestep):])
            w = int(0.5 / bare.opt.timestep)
            rms[read, from_q] = np.sqrt(np.mean(np.square(rs[: len(rs) // w * w].reshape(-1, w, 6).mean(1)), axis=0))
    assert np.all(rms["exact", False] < 0.01) and np.all(rms["exact", True] < 0.01), rms
    # The shoulder and elbow (the largest b) gain most; no joint gets worse beyond noise.
    assert np.all(rms["coarse", True][1:3] < 0.5 * rms["coarse", False][1:3]), rms
    assert np.all(rms["coarse", True] < rms["coarse", False] + 0.003), rms
    with pytest.raises(ValueError, match="one viscous slope"):
        from dynamics.identification.friction import get_model

        am = get_model("asymmetric")
        MomentumObserver(eom, friction=(am, am.from_truth(np.ones(6), np.ones(6))), viscous_from_positions=True)


def test_payload_regressor_matches_mujoco_gravity():
    """A(q) (m, m c) equals the gravity torque of a welded sphere (MuJoCo's qfrc_bias with
    and without it) at random poses: the moment arm's sign and frame are MuJoCo's."""
    mass, off = 0.25, np.array([0.02, -0.01, -0.03])
    full, bare = payload_model(mass, off), payload_model(0.0)
    pm = PayloadModel(bare)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = HOLD_POSE + rng.uniform(-0.8, 0.8, 6)
        g = []
        for model in (full, bare):
            d = mujoco.MjData(model)
            d.qpos[pm.qadr] = q
            d.qpos[pm.finger_qadr] = [0.039, -0.039]
            mujoco.mj_forward(model, d)
            g.append(d.qfrc_bias[pm.dofs].copy())
        tau_ext = -(g[0] - g[1])  # the payload pulls: the arm feels minus its gravity torque
        A = pm.regressor(q, fingers=np.array([0.039, -0.039]))
        np.testing.assert_allclose(A @ np.r_[mass, mass * off], tau_ext, atol=1e-9)
        est = estimate_payload(A, tau_ext, sigma=0.01)
        assert est.mass == pytest.approx(mass, rel=1e-6)


@pytest.mark.parametrize("mass", [0.1, 0.4])
def test_payload_trial_weighs_known_masses(mass, eom):
    """The trial on the full model (MJCF friction): held still, stuck dry friction allows a
    few per cent; swinging through orientations, within 1 % (+3 g) and the offset too."""
    r = payload_trial(mass, (0.0, 0.0, -0.02), eom=eom, hold=0.6, move=2.5, fit_window=0.3)
    assert abs(r.hold_error) < 0.012 + 0.03 * mass
    assert abs(r.move_error) < 0.003 + 0.01 * mass
    # The offset resolves to about 0.015 N·m of torque over the payload's weight.
    assert r.com_error < 0.005 + 0.015 / (mass * 9.81)


def test_nominal_friction_is_the_mjcf():
    fm, p = nominal_friction()
    np.testing.assert_allclose(p[:, 1], [0.5, 0.06, 1.74, 0.3, 0.2, 0.1])  # frictionloss
    np.testing.assert_allclose(p[:, 0], [2.86, 6.25, 8.15, 3.07, 1.18, 0.78])  # damping


def _identify_doc(damping, frictionloss) -> dict:
    """The joints table of `python -m dynamics identify --json` (coulomb-viscous)."""
    from dynamics.eom.derive import VX300S_ARM_JOINTS

    return {"friction_model": "coulomb-viscous",
            "joints": {j: {"damping": float(b), "frictionloss": float(f), "b": float(b), "F": float(f)}
                       for j, b, f in zip(VX300S_ARM_JOINTS, damping, frictionloss)}}


def test_identified_friction_reads_identify_json(tmp_path):
    """identify's per-joint damping and frictionloss become the observer's friction: the MJCF's
    own values (read from MuJoCo) give the nominal friction, changed ones change its torque."""
    import json

    import assets
    from dynamics.eom.derive import VX300S_ARM_JOINTS
    from dynamics.observer import FrictionFileError, identified_friction

    m = mujoco.MjModel.from_xml_path(str(assets.model_path("arm_torque")))
    dofs = [m.joint(j).dofadr[0] for j in VX300S_ARM_JOINTS]
    path = tmp_path / "id.json"
    path.write_text(json.dumps(_identify_doc(m.dof_damping[dofs], m.dof_frictionloss[dofs])))
    fm, p = identified_friction(path)
    np.testing.assert_allclose(p, nominal_friction()[1])
    shoulder_f = m.dof_frictionloss[dofs].copy()
    shoulder_f[1] *= 2.0
    path.write_text(json.dumps(_identify_doc(m.dof_damping[dofs], shoulder_f)))
    fm, p = identified_friction(path)
    qd = np.full(6, 1.0)  # well past every smooth-sign width: friction = b qd + F
    np.testing.assert_allclose(fm.torque(qd, p), m.dof_damping[dofs] + shoulder_f, rtol=1e-3)
    bad = _identify_doc(m.dof_damping[dofs], m.dof_frictionloss[dofs])
    bad["joints"]["elbow"]["frictionloss"] = -0.1
    path.write_text(json.dumps(bad))
    with pytest.raises(FrictionFileError, match="joints.elbow.frictionloss"):
        identified_friction(path)
    del bad["joints"]["elbow"]
    path.write_text(json.dumps(bad))
    with pytest.raises(FrictionFileError, match="joints.elbow.damping"):
        identified_friction(path)
    path.write_text("not json")
    with pytest.raises(FrictionFileError, match=str(path)):
        identified_friction(path)


def test_observer_eval_refuses_a_bad_friction_file_before_work(tmp_path, capsys):
    from envs.observer_eval import main

    bad = tmp_path / "id.json"
    bad.write_text('{"joints": {}}')
    out = tmp_path / "r.json"
    with pytest.raises(SystemExit) as err:
        main(["--episodes", "1", "--friction", str(bad), "--json", str(out)])
    assert err.value.code == 2
    assert "joints.waist.damping" in capsys.readouterr().err
    assert not out.exists()


def test_fit_weighs_joints_by_the_torque_noise_the_observer_leaves(eom):
    """With robot-like readings the env observer adds, per joint, the torque noise that passes
    its filter to the fit's σ: the std of the residual of an observer fed that white noise on
    an arm at rest (torque = gravity + noise)."""
    from envs.liquid_observer import JointSensor, LiquidObserver

    env = gym.make("ViperXPourAmount-v0", controller="ctc")
    lo = LiquidObserver(env.unwrapped, sensor=JointSensor(), gain=3.0)
    env.close()
    lim = env.unwrapped.model.actuator_ctrlrange[:6, 1]  # the ctc's motors: torque commands, N·m
    rng = np.random.default_rng(1)
    obs = MomentumObserver(eom, gain=3.0, friction=False)
    q, qd = np.array(HOLD_POSE, float), np.zeros(6)
    n = 20000
    tau = eom.G(q) + 0.01 * lim * rng.standard_normal((n, 6))
    r = np.empty((n, 6))
    obs.reset(q, qd)
    for k in range(n):
        r[k] = obs.step(q, qd, tau[k], lo.dt)
    np.testing.assert_allclose(r[2000:].std(0), lo.noise_sigma, rtol=0.1)
    assert np.all(LiquidObserver(env.unwrapped).noise_sigma == 0)  # exact readings: no noise term


@pytest.mark.parametrize("argv", [["--torque", "command"], ["--torque", "command", "--sensor", "noisy"],
                                  ["--torque", "command", "--controller", "ctc"]])
def test_observer_eval_refuses_commanded_torque_where_there_is_none(argv, tmp_path, capsys):
    """Only the ctc's motors take a torque command (and only robot-like readings have a
    measured torque to replace): anything else is refused before work."""
    from envs.observer_eval import main

    out = tmp_path / "r.json"
    with pytest.raises(SystemExit) as err:
        main(["--episodes", "1", "--json", str(out), *argv])
    assert err.value.code == 2 and "--torque command needs" in capsys.readouterr().err
    assert not out.exists()


def test_unperturbed_log_is_the_model_files_own_arm():
    """make-log --unperturbed: the logged robot's masses, centres of mass and joint friction are
    the model file's (compiled by MuJoCo), where a seeded robot's differ."""
    from dynamics.identification.robot_log import make_log
    from dynamics.identification.trials import trial_model

    nominal = trial_model()
    for unperturbed in (True, False):
        r = make_log(robot_seed=3, duration=10.0, candidates=1, unperturbed=unperturbed)
        robot = mujoco.MjModel.from_xml_string(r.robot_xml)
        nb = nominal.nbody  # a seeded robot may carry a payload body after these
        same = [np.allclose(robot.body_mass[:nb], nominal.body_mass),
                np.allclose(robot.body_ipos[:nb], nominal.body_ipos),
                np.allclose(robot.dof_damping, nominal.dof_damping),
                np.allclose(robot.dof_frictionloss, nominal.dof_frictionloss)]
        assert robot.nbody == nominal.nbody or not unperturbed  # no payload body on the own arm
        assert all(same) if unperturbed else not any(same), same
        assert r.truth["unperturbed"] is unperturbed


# ----------------------------------------------------------------- the pour envs
def _held_env(controller: str, liquid_ml: float = 100.0):
    env = gym.make("ViperXPourAmount-v0", controller=controller, start_grasped_prob=1.0, liquid_ml=liquid_ml)
    return env, env.unwrapped


@pytest.mark.parametrize("controller", ["servo", "ctc"])
def test_observed_liquid_in_a_held_cup(controller):
    """A cup held up in the gripper (the curriculum start), first still, then raised and
    lowered by the shoulder and elbow: the estimate is valid, within 15 ml of the simulator's
    count while still (stuck dry friction) and 10 ml (median) while moving; with 40 ml less
    liquid it reads about 40 ml less."""
    readings = {}
    for liquid in (100.0, 60.0):
        env, u = _held_env(controller, liquid)
        obs, info = env.reset(seed=4)
        assert info["start_grasped"]
        still, moving = [], []
        for k in range(45):
            a = np.zeros(7)
            a[6] = -1.0
            if k >= 20:
                a[1] = -0.2 * np.sin(2 * np.pi * (k - 20) / 25)  # shoulder and elbow swing
                a[2] = 0.2 * np.sin(2 * np.pi * (k - 20) / 25)
            obs, _, term, trunc, info = env.step(a)
            assert not (term or trunc)
            assert info["observed_liquid_valid"]
            assert info["cup_ml"] == liquid  # nothing spilled: the truth is the fill
            err = info["observed_liquid_ml"] - info["cup_ml"]
            if 5 <= k < 20:
                still.append(err)
            elif k >= 22:
                moving.append(err)
            if k == 19:
                readings[liquid] = info["observed_liquid_ml"]
        env.close()
        assert np.max(np.abs(still)) < 15.0, still
        assert np.median(np.abs(moving)) < 10.0, moving
    assert readings[100.0] - readings[60.0] == pytest.approx(40.0, abs=12.0)


def test_observed_liquid_invalid_before_the_lift():
    """Cup on the table, gripper open: flagged invalid, from the joint readings."""
    env = gym.make("ViperXPourAmount-v0")
    obs, info = env.reset(seed=0)
    assert not info["observed_liquid_valid"] and info["observed_liquid_ml"] == 0.0
    for _ in range(5):
        obs, _, _, _, info = env.step(np.zeros(7))
        assert not info["observed_liquid_valid"]
    env.close()


def test_observed_liquid_invalid_while_the_held_cup_is_still_on_the_table():
    """Gripper closed on the cup but not yet lifted: held (a mass is fitted) yet invalid; valid
    once the expert has lifted it. The cup's height comes from the simulator, as the truth."""
    from envs.expert import expert_for

    env = gym.make("ViperXPourAmount-v0")
    u = env.unwrapped
    obs, info = env.reset(seed=1)
    expert = expert_for(env)
    z0 = float(u.data.xpos[u.cup_id][2])
    held_on_table = valid_lifted = 0
    state, start = None, True
    for _ in range(250):
        action, state = expert.predict(obs, state, episode_start=start)
        start = False
        obs, _, term, trunc, info = env.step(action)
        on_table = float(u.data.xpos[u.cup_id][2]) - z0 < 0.005
        if info["observed_mass_kg"] != 0.0 and on_table:
            held_on_table += 1
            assert not info["observed_liquid_valid"]
        if info["observed_liquid_valid"] and not on_table:
            valid_lifted += 1
        if term or trunc:
            break
    env.close()
    assert held_on_table > 0 and valid_lifted > 0


def test_substep_hook_leaves_the_servo_physics_unchanged():
    """The observer's per-step hook runs the servo's steps one at a time: bit-identical states."""
    states = []
    for hook in (True, False):
        env = gym.make("ViperXPour-v0")
        u = env.unwrapped
        env.reset(seed=2)
        if not hook:
            u.controller.substep_hook = None
        rng = np.random.default_rng(0)
        for _ in range(15):
            env.step(rng.uniform(-1, 1, 7))
        states.append(u.data.qpos.copy())
        env.close()
    np.testing.assert_array_equal(states[0], states[1])


def test_observe_cli_writes_the_table(tmp_path, capsys):
    from dynamics.cli import main

    out = tmp_path / "observe.json"
    assert main(["observe", "--masses", "0.2", "--hold", "0.5", "--move", "1.5", "--json", str(out)]) == 0
    import json

    data = json.loads(out.read_text())
    (row,) = data["rows"]
    assert row["mass_kg"] == 0.2 and abs(row["move_error_g"]) < 5.0
    assert "git_commit" in json.dumps(data["provenance"]) or data["provenance"]
    with pytest.raises(SystemExit) as exc:  # refused before any trial runs
        main(["observe", "--json", str(tmp_path / "missing" / "x.json")])
    assert exc.value.code == 2
    assert "--json" in capsys.readouterr().err


# ------------------------------------------------------- the expert on the observer
def _actions_with_random_fractions(estimator: str, steps: int = 230):
    """Drive the amount task with the expert; at every step also ask a copy of its plan for
    the action with the observation's liquid fractions replaced by random values. Returns
    (largest action difference, phases seen)."""
    import copy

    from envs.expert import expert_for

    env = gym.make("ViperXPourAmount-v0", start_grasped_prob=1.0)
    u = env.unwrapped
    expert = expert_for(env, estimator=estimator)
    rng = np.random.default_rng(0)
    sl = u.obs_layout["fractions"]
    obs, _ = env.reset(seed=5)
    state, start, diff, phases = None, True, 0.0, set()
    for _ in range(steps):
        shadow = copy.deepcopy(state)
        fake = obs.copy()
        fake[sl] = rng.random(3).astype(np.float32)
        action, state = expert.predict(obs, state, episode_start=start)
        other, _ = expert.predict(fake, shadow, episode_start=start)
        start = False
        diff = max(diff, float(np.max(np.abs(action - other))))
        phases.add(state[0].phase)
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            break
    env.close()
    return diff, phases


def test_torque_expert_ignores_the_liquid_fractions():
    """The torque-estimator expert's actions are the same when the fractions in its
    observation are random, through the metered pour; the privileged one's are not (so
    the check can fail)."""
    diff, phases = _actions_with_random_fractions("torque")
    assert "meter" in phases
    assert diff == 0.0
    diff_priv, phases = _actions_with_random_fractions("privileged", steps=120)
    assert "meter" in phases and diff_priv > 0.0


def test_torque_estimator_is_refused_where_it_cannot_work(capsys):
    from envs.expert import PourExpert
    from envs.expert_runner import main

    with pytest.raises(ValueError, match="liquid_source"):
        PourExpert("servo", task="amount", estimator="torque")
    with pytest.raises(ValueError, match="estimator"):
        PourExpert("servo", task="amount", estimator="camera")
    with pytest.raises(SystemExit) as e:
        main(["--env", "ViperXPour-v0", "--estimator", "torque", "--episodes", "1"])
    assert e.value.code == 2  # the task table says which tasks meter an amount
    assert "for a task that meters an amount (ViperXPourAmount-v0), not ViperXPour-v0" in capsys.readouterr().err


def test_recording_plots_observed_vs_counted_liquid(tmp_path):
    """A recorded episode carries the liquid in ml, the simulator's count and the observer's
    estimate (the env's recording plot), close to each other for a held cup."""
    from recording import open_recording, read_recording, trial_logger

    env, u = _held_env("servo")
    path = tmp_path / "liquid.rrd"
    with open_recording(path, "observer-test") as rec:
        log = trial_logger(rec, env, plot=u.recording_plot())
        obs, info = env.reset(seed=4)
        log.reset(obs, info)
        for _ in range(15):
            a = np.zeros(7)
            a[6] = -1.0
            obs, r, _, _, info = env.step(a)
            log.step(obs, a, r, info)
        log.close()
    env.close()
    rd = read_recording(path)
    paths = rd.entity_paths()
    count = [p for p in paths if p.endswith("/liquid_ml/in_cup")]
    observed = [p for p in paths if p.endswith("/liquid_ml/observed")]
    assert count and observed
    _, v_count = rd.scalars(count[0])
    _, v_obs = rd.scalars(observed[0])
    assert len(v_count) == 16 and len(v_obs) == 16
    assert np.all(np.abs(v_obs[-5:] - 100.0) < 15.0)
    valid = [p for p in paths if p.endswith("/liquid_ml/observed_valid")]
    assert valid and set(rd.scalars(valid[0])[1]) <= {0.0, 1.0}
    # The observer has a tab of its own: estimate, count and validity, and nothing else.
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    queries = []
    for chunk in reader.stream(store=reader.blueprints()[0]):
        rb = chunk.to_record_batch()
        if "ViewContents:query" in rb.schema.names:
            queries += [q for q in rb.column("ViewContents:query").to_pylist() if q]
    ep = count[0].rsplit("/liquid_ml/", 1)[0]
    mine = {f"+ {ep}/liquid_ml/{k}" for k in ("in_cup", "observed", "observed_valid")}
    assert any(set(q) == mine for q in queries)
    shared = next(q for q in queries if f"+ {ep}/liquid/fraction_in_glass" in q)
    assert not mine & set(shared)


def test_env_without_the_observer_steps_the_same():
    """liquid_observer=False: no observer, its info keys left out, and the same observations,
    rewards and remaining info as with it (it only reads the physics), step for step, on a
    held cup (where the observer works at every step) with the torque controller."""
    from envs.expert import expert_for

    keys = {"observed_liquid_ml", "observed_liquid_valid", "observed_mass_kg", "observed_com_m", "arm_moving"}
    runs = {}
    for with_obs in (True, False):
        env = gym.make("ViperXPourAmount-v0", controller="ctc", start_grasped_prob=1.0, liquid_observer=with_obs)
        assert (env.unwrapped.liquid_observer is not None) is with_obs
        obs, info = env.reset(seed=4)
        rows = [(obs, 0.0, info)]
        for k in range(12):
            a = np.zeros(7, np.float32)
            a[6] = -1.0
            a[1] = -0.2 * np.sin(2 * np.pi * k / 12)
            obs, r, _, _, info = env.step(a)
            rows.append((obs, r, info))
        if not with_obs:
            with pytest.raises(ValueError, match="liquid_observer=False"):
                expert_for(env, estimator="torque")
        env.close()
        runs[with_obs] = rows
    assert runs[True][-1][2]["observed_liquid_valid"]  # the observer did work
    for (o1, r1, i1), (o0, r0, i0) in zip(runs[True], runs[False]):
        np.testing.assert_array_equal(o1, o0)
        assert r1 == r0
        assert keys <= set(i1) and not keys & set(i0)
        assert set(i1) - keys == set(i0)
        for k in i0:
            if k not in ("reward_terms",):
                np.testing.assert_array_equal(np.asarray(i1[k], dtype=object), np.asarray(i0[k], dtype=object), err_msg=k)
        assert i1["reward_terms"] == i0["reward_terms"]
