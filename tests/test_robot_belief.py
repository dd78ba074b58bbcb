"""The simulated arm and the believed arm are kept apart: robot=, belief= and robot_randomization=."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from assets import model_path
from envs.pour_env import ViperXPourEnv
from envs.robot_draw import COM_SPREAD, FRICTION_SPREAD, MASS_SPREAD, arm_parts
from envs.vx300s import ARM_JOINTS

ARM_BODIES = ("shoulder_link", "upper_arm_link", "upper_forearm_link", "lower_forearm_link", "wrist_link",
              "gripper_link")


def _env(**kw) -> ViperXPourEnv:
    return ViperXPourEnv(obs_mode="state", liquid_observer=False, **kw)


def _write_arm(tmp_path: Path, name: str, *, mass_scale: float = 1.0, rename: tuple[str, str] | None = None,
               variant: str = "arm_torque") -> Path:
    """A copy of the shipped arm (its masses scaled, a joint or body renamed) written to ``tmp_path``."""
    spec = mujoco.MjSpec.from_file(str(model_path(variant)))
    for b in spec.bodies:
        if b.mass > 0:
            b.mass = b.mass * mass_scale
            b.inertia = np.asarray(b.inertia) * mass_scale
            b.explicitinertial = True
    if rename is not None:
        old, new = rename
        part = spec.joint(old) or spec.body(old)
        part.name = new
        for a in spec.actuators:  # the actuator follows its joint
            if a.target == old:
                a.target = new
        for ex in spec.excludes:  # and a contact exclusion its body
            ex.bodyname1, ex.bodyname2 = (new if n == old else n for n in (ex.bodyname1, ex.bodyname2))
    out = tmp_path / name
    out.write_text(spec.to_xml())
    mujoco.MjModel.from_xml_path(str(out))  # the copy loads
    return out


def _arm_physics(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mass of ARM_BODIES, damping and frictionloss of ARM_JOINTS) in ``m``."""
    bodies = [m.body(n).id for n in ARM_BODIES]
    dofs = [m.jnt_dofadr[m.joint(n).id] for n in ARM_JOINTS]
    return m.body_mass[bodies].copy(), m.dof_damping[dofs].copy(), m.dof_frictionloss[dofs].copy()


def _rollout(env: ViperXPourEnv, seed: int, n: int = 8) -> tuple[np.ndarray, list[np.ndarray], dict]:
    obs, info = env.reset(seed=seed)
    actions = np.random.default_rng(0).uniform(-1, 1, (n, 7))
    return obs, [env.step(a)[0] for a in actions], info


def test_the_belief_is_never_the_randomised_arm():
    env = _env(robot_randomization="dynamics")
    shipped = _arm_physics(mujoco.MjModel.from_xml_path(str(model_path("arm_torque"))))
    before = _arm_physics(env.model)
    env.reset(seed=3)
    drawn = _arm_physics(env.model)
    for nominal, now in zip(before, drawn):
        assert not np.allclose(nominal, now)  # the simulated arm is drawn
    for believed in (env.belief.torque_model(), env.belief.servo_model()):
        assert believed is not env.model
        for want, got in zip(shipped, _arm_physics(believed)):
            np.testing.assert_array_equal(got, want)  # the belief stays the shipped file


def test_a_draw_changes_the_physics_and_nothing_in_the_observation():
    off, on = _env(), _env(robot_randomization="dynamics")
    obs_off, traj_off, info_off = _rollout(off, seed=11)
    obs_on, traj_on, info_on = _rollout(on, seed=11)
    np.testing.assert_array_equal(obs_on, obs_off)  # the same first observation
    assert not np.array_equal(np.array(traj_on), np.array(traj_off))  # another arm moves otherwise
    assert "robot" not in info_off
    r = info_on["robot"]
    assert r["randomization"] == "dynamics" and set(r["joints"]) == set(ARM_JOINTS)
    assert set(ARM_BODIES) <= set(r["bodies"])
    m = on.model
    assert r["bodies"]["upper_arm_link"]["mass_kg"] == m.body_mass[m.body("upper_arm_link").id]
    assert r["joints"]["elbow"]["damping"] == m.dof_damping[m.jnt_dofadr[m.joint("elbow").id]]


def test_full_draws_servo_gains_and_a_payload():
    env = _env(robot_randomization="full")
    nominal_kp = env.model.actuator_gainprm[env.arm.arm_actuators, 0].copy()
    grip = env.model.body("gripper_link").id
    nominal_grip = env.model.body_mass[grip]
    _, info = env.reset(seed=4)
    m, r = env.model, info["robot"]
    kp = m.actuator_gainprm[env.arm.arm_actuators, 0]
    np.testing.assert_array_equal(m.actuator_biasprm[env.arm.arm_actuators, 1], -kp)  # kp in both, consistently
    assert np.all(np.abs(kp / nominal_kp - 1) <= 0.1) and not np.allclose(kp, nominal_kp)
    assert 0.0 <= r["payload_kg"] <= 0.15
    assert r["latency_steps"] in (0, 1, 2) and r["latency_s"] == pytest.approx(0.004 * r["latency_steps"])
    assert {_env(robot_randomization="full").reset(seed=s)[1]["robot"]["latency_steps"] for s in range(12)} == {0, 1, 2}
    scale = r["bodies"]["gripper_link"]["mass_scale"]
    assert m.body_mass[grip] == pytest.approx(nominal_grip * scale + r["payload_kg"])


def test_the_same_seed_gives_the_same_arm_and_draws_do_not_compound():
    a, b = _env(robot_randomization="dynamics"), _env(robot_randomization="dynamics")
    bodies, _ = arm_parts(a.model, a.arm)
    nominal_mass = a.model.body_mass[bodies].copy()
    nominal_damping = a.model.dof_damping[a.arm.arm_dofs].copy()
    nominal_com = a.model.body_ipos[bodies].copy()
    obs5, _ = a.reset(seed=5)
    b.reset(seed=5)
    for x, y in zip(_arm_physics(a.model), _arm_physics(b.model)):
        np.testing.assert_array_equal(x, y)
    first = _arm_physics(a.model)
    a.reset(seed=6)
    assert not np.array_equal(first[0], _arm_physics(a.model)[0])
    for seed in range(7, 27):  # many draws on one env: each within the spread of the nominal arm
        a.reset(seed=seed)
        ratio = a.model.body_mass[bodies] / nominal_mass
        assert np.all(np.abs(ratio - 1) <= MASS_SPREAD + 1e-12), seed
        ratio = a.model.dof_damping[a.arm.arm_dofs] / nominal_damping
        assert np.all(np.abs(ratio - 1) <= FRICTION_SPREAD + 1e-12), seed
        assert np.all(np.abs(a.model.body_ipos[bodies] - nominal_com) <= COM_SPREAD + 1e-12), seed
    # A randomised env back on seed 5 draws seed 5's arm again, and starts as it did (from the nominal arm).
    again, _ = a.reset(seed=5)
    np.testing.assert_array_equal(again, obs5)
    for x, y in zip(_arm_physics(a.model), first):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("part", ["elbow", "wrist_link"])
def test_robot_of_another_arm_is_refused_naming_what_is_missing(tmp_path, part):
    wrong = _write_arm(tmp_path, "wrong.xml", rename=(part, part + "_2"))
    with pytest.raises(ValueError, match=rf"robot: .*has no (joint|body) '{part}'"):
        _env(robot=str(wrong))
    with pytest.raises(ValueError, match=rf"belief: .*has no (joint|body) '{part}'"):
        _env(belief=str(wrong))


def test_robot_and_belief_values_are_checked():
    with pytest.raises(ValueError, match="robot_randomization"):
        _env(robot_randomization="yes")
    with pytest.raises(ValueError, match="robot: no arm MJCF file at"):
        _env(robot="/nonexistent/arm.xml")
    with pytest.raises(ValueError, match="belief must be None or the path"):
        _env(belief=3)


def test_robot_file_with_scaled_masses_is_simulated(tmp_path):
    heavy = _write_arm(tmp_path, "heavy.xml", mass_scale=1.2)
    env = _env(robot=str(heavy))
    shipped = _arm_physics(mujoco.MjModel.from_xml_path(str(model_path("arm_torque"))))
    mass, damping, _ = _arm_physics(env.model)
    np.testing.assert_array_equal(mass, _arm_physics(mujoco.MjModel.from_xml_path(str(heavy)))[0])  # the file's
    np.testing.assert_allclose(mass, 1.2 * shipped[0], rtol=1e-5)  # (the file keeps 6 digits)
    np.testing.assert_array_equal(damping, shipped[1])
    np.testing.assert_array_equal(_arm_physics(env.belief.torque_model())[0], shipped[0])  # not believed
    # The file's arm is what is simulated: the same seed and actions move otherwise.
    _, traj_file, _ = _rollout(env, seed=2)
    _, traj_shipped, _ = _rollout(_env(), seed=2)
    assert not np.array_equal(np.array(traj_file), np.array(traj_shipped))


def test_belief_changes_what_the_ctc_controller_believes_and_not_the_simulation(tmp_path):
    heavy = _write_arm(tmp_path, "heavy_belief.xml", mass_scale=1.2)
    shipped, believed = _env(controller="ctc"), _env(controller="ctc", belief=str(heavy))
    q = np.array([0.1, -0.5, 0.8, 0.2, -0.3, 0.1])
    D0, D1 = shipped.controller.eom.D(q), believed.controller.eom.D(q)
    assert not np.allclose(D0, D1)
    assert np.all(np.diag(D1) > np.diag(D0))  # a heavier arm believed: more inertia at every joint
    for x, y in zip(_arm_physics(shipped.model), _arm_physics(believed.model)):
        np.testing.assert_array_equal(x, y)  # the simulated arm is the shipped one either way


def test_a_copied_env_keeps_its_drawn_arm_and_draws_on_its_own_model():
    import copy

    env = _env(robot_randomization="dynamics")
    env.reset(seed=8)
    twin = copy.deepcopy(env)
    assert twin.robot.model is twin.model  # the copy's draws go into the copy's model
    for x, y in zip(_arm_physics(env.model), _arm_physics(twin.model)):
        np.testing.assert_array_equal(x, y)
    a = np.full(7, 0.5)
    np.testing.assert_array_equal(env.step(a)[0], twin.step(a)[0])
    twin.reset(seed=9)
    assert not np.array_equal(_arm_physics(env.model)[0], _arm_physics(twin.model)[0])


class _Recorder:
    """A controller that records its step calls."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def step(self, data, prev_target, target, finger, n_substeps) -> None:
        self.calls.append((prev_target.tolist(), target.tolist(), finger, n_substeps))


def test_latency_holds_the_last_command_for_the_drawn_physics_steps():
    env = _env(robot_randomization="full")
    prev, new = np.zeros(6), np.ones(6)
    for k in (0, 2):
        env.robot.latency_steps = k
        rec = _Recorder()
        env.robot.step(rec, env.data, prev_target=prev, target=new, prev_finger=0.05, finger=0.02, n_substeps=10)
        held = [([0.0] * 6, [0.0] * 6, 0.05, k)] if k else []
        assert rec.calls == held + [([0.0] * 6, [1.0] * 6, 0.02, 10 - k)]
    # The env steps through it: a drawn latency changes the motion of the same arm and actions.
    a, b = _env(robot_randomization="full"), _env(robot_randomization="full")
    a.reset(seed=1)
    b.reset(seed=1)
    a.robot.latency_steps, b.robot.latency_steps = 0, 2
    act = np.full(7, 0.8)
    assert not np.array_equal(a.step(act)[0], b.step(act)[0])


def test_an_expert_described_by_id_believes_the_same_arm_as_one_made_from_the_env(tmp_path):
    """Vector-env workers build the expert from the env id and make kwargs: a belief= there
    must reach its IK as it does for an expert made from the env itself."""
    from envs.expert import expert_for

    heavy = str(_write_arm(tmp_path, "heavy_belief.xml", mass_scale=1.2))
    made = expert_for(_env(belief=heavy))
    described = expert_for(env_id="ViperXPour-v0", env_kwargs={"belief": heavy, "controller": "servo"})
    shipped = expert_for(env_id="ViperXPour-v0", env_kwargs={"controller": "servo"})
    assert described.ik.belief == made.ik.belief != shipped.ik.belief
    assert described.ik.belief.torque_path == Path(heavy)


def test_a_torque_motor_belief_gives_the_expert_its_masses_under_the_shipped_servos(tmp_path):
    """identify writes a torque-motor file: the expert's servo feed-forward must hold that arm's
    gravity, G(q) / kp, with G from MuJoCo on the belief file itself (an independent truth)."""
    from envs.expert import expert_for

    heavy = _write_arm(tmp_path, "heavy_torque.xml", mass_scale=1.3)
    believed = expert_for(_env(belief=str(heavy)))
    shipped = expert_for(_env())
    servo = believed.ik.model
    np.testing.assert_allclose(_arm_physics(servo)[0], _arm_physics(mujoco.MjModel.from_xml_path(str(heavy)))[0])
    shipped_servo = mujoco.MjModel.from_xml_path(str(model_path("arm")))
    arm = [servo.actuator(n).id for n in ARM_JOINTS]
    np.testing.assert_array_equal(servo.actuator_gainprm[arm, 0], shipped_servo.actuator_gainprm[arm, 0])
    q = np.array([0.3, -0.5, 0.7, 0.2, -0.4, 0.1])
    m = mujoco.MjModel.from_xml_path(str(heavy))
    d = mujoco.MjData(m)
    d.qpos[[m.jnt_qposadr[m.joint(n).id] for n in ARM_JOINTS]] = q
    mujoco.mj_forward(m, d)
    dofs = [m.jnt_dofadr[m.joint(n).id] for n in ARM_JOINTS]
    gravity = d.qfrc_bias[dofs]
    kp = shipped_servo.actuator_gainprm[arm, 0]
    np.testing.assert_allclose(believed._feedforward(q, np.zeros(6)), gravity / kp, rtol=1e-6, atol=1e-9)
    assert not np.allclose(shipped._feedforward(q, np.zeros(6)), gravity / kp, rtol=0.05)


def test_a_drawn_arm_file_is_the_draw_and_the_env_simulates_it(tmp_path):
    from envs.draw_arm import draw_arm, main

    a = draw_arm(seed=3, out=tmp_path / "a.xml")
    again = draw_arm(seed=3, out=tmp_path / "again.xml")
    other = draw_arm(seed=4, out=tmp_path / "other.xml")
    assert (tmp_path / "a.xml").read_text() == (tmp_path / "again.xml").read_text()  # the same seed, the same arm
    assert (tmp_path / "a.xml").read_text() != (tmp_path / "other.xml").read_text()
    nominal = mujoco.MjModel.from_xml_path(str(model_path("arm_torque")))
    written = mujoco.MjModel.from_xml_path(str(a.path))
    for name in ARM_BODIES:
        b = a.summary["bodies"][name]
        assert written.body(name).mass[0] == pytest.approx(nominal.body(name).mass[0] * b["mass_scale"], rel=1e-5)
        np.testing.assert_allclose(written.body(name).ipos, nominal.body(name).ipos + b["com_offset_m"], atol=1e-6)
    for name in ARM_JOINTS:
        j = a.summary["joints"][name]
        dof = nominal.jnt_dofadr[nominal.joint(name).id]
        assert written.dof_damping[dof] == pytest.approx(nominal.dof_damping[dof] * j["damping_scale"], rel=1e-5)
        assert written.dof_frictionloss[dof] == pytest.approx(nominal.dof_frictionloss[dof] * j["frictionloss_scale"],
                                                            rel=1e-5)
    assert other.summary != a.summary
    env = _env(robot=str(a.path))
    for x, y in zip(_arm_physics(env.model), _arm_physics(written)):
        np.testing.assert_allclose(x, y)
    with pytest.raises(SystemExit) as e:  # a missing folder is refused before drawing
        main(["--seed", "1", "--out", str(tmp_path / "no" / "arm.xml")])
    assert e.value.code == 2


def test_observer_eval_refuses_another_arm_and_joint_sensor_before_any_episode(tmp_path, capsys):
    from envs.observer_eval import main

    wrong = _write_arm(tmp_path, "wrong.xml", rename=("elbow", "elbow_2"))
    for argv, said in ((["--belief", str(wrong)], "--belief: .*has no joint 'elbow'"),
                       (["--robot", str(tmp_path / "none.xml")], "--robot: no arm MJCF file"),
                       (["--joint-sensor", "dynamixel"], "--joint-sensor dynamixel: .*--sensor")):
        with pytest.raises(SystemExit) as e:
            main([*argv, "--episodes", "1", "--json", str(tmp_path / "out.json")])
        assert e.value.code == 2
        import re

        assert re.search(said, capsys.readouterr().err)
    assert not (tmp_path / "out.json").exists()


def test_evaluation_rows_carry_the_drawn_arm_and_nominal_rows_are_unchanged():
    from envs.rollout import RandomPolicy, run_episode, summarize

    drawn = _env(robot_randomization="full")
    nominal = _env()
    res = [run_episode(drawn, RandomPolicy(drawn.action_space), s, max_steps=2) for s in (5, 6)]
    rows = summarize(res)["per_episode"]
    assert [r["robot"] for r in rows] == [drawn.reset(seed=s)[1]["robot"] for s in (5, 6)]
    assert rows[0]["robot"] != rows[1]["robot"] and rows[0]["robot"]["randomization"] == "full"
    plain = summarize([run_episode(nominal, RandomPolicy(nominal.action_space), 5, max_steps=2)])["per_episode"][0]
    assert "robot" not in plain


def test_expert_and_evaluate_name_the_robot_flag_before_any_work(tmp_path, capsys):
    from envs.expert_runner import main as expert_main
    from training.evaluate import main as evaluate_main

    wrong = _write_arm(tmp_path, "wrong.xml", rename=("elbow", "elbow_2"))
    with pytest.raises(SystemExit) as e:
        expert_main(["--episodes", "1", "--robot", str(wrong), "--json", str(tmp_path / "e.json")])
    assert e.value.code == 2 and "--robot: " in capsys.readouterr().err
    assert evaluate_main(["--policy", "sac_state_servo", "--belief", str(wrong),
                          "--json", str(tmp_path / "v.json")]) == 2
    assert "--belief: " in capsys.readouterr().err
    assert not (tmp_path / "e.json").exists() and not (tmp_path / "v.json").exists()
