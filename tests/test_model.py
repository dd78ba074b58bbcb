"""The compiled vx300s MJCF against the published parameter table and hand-computed kinematics."""

from __future__ import annotations

import subprocess
import sys

import mujoco
import numpy as np
import pytest

import assets
from assets import load_model, model_path
from tests.model_table import ACTUATORS, ARM_JOINTS, BODIES, JOINTS, PINCH_OFFSET

JOINT_TYPES = {"hinge": mujoco.mjtJoint.mjJNT_HINGE, "slide": mujoco.mjtJoint.mjJNT_SLIDE}


def _inertia_tensor(quat, diag) -> np.ndarray:
    """3x3 inertia about the COM in the body frame from principal axes (quat wxyz) and moments."""
    q = np.asarray(quat, float)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q / np.linalg.norm(q))
    R = R.reshape(3, 3)
    return R @ np.diag(diag) @ R.T


@pytest.fixture(scope="module", params=["arm", "arm_torque", "scene", "scene_torque"])
def model(request) -> mujoco.MjModel:
    return load_model(request.param)


def test_bodies_match_table(model):
    for name, (parent, pos, mass, com, quat, diag) in BODIES.items():
        body = model.body(name)
        assert model.body(body.parentid[0]).name == parent, name
        np.testing.assert_allclose(body.pos, pos, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(body.quat, [1, 0, 0, 0], atol=1e-12, err_msg=name)
        assert body.mass[0] == pytest.approx(mass, rel=1e-9), name
        np.testing.assert_allclose(body.ipos, com, atol=1e-12, err_msg=name)
        got = _inertia_tensor(body.iquat, body.inertia)
        want = _inertia_tensor(quat, diag)
        # Published quaternions are unit length to ~5e-7 only, hence the tolerance.
        np.testing.assert_allclose(got, want, atol=1e-9, rtol=1e-5, err_msg=name)


def test_joints_match_table(model):
    assert model.njnt == len(JOINTS)
    for name, (body, jtype, axis, rng, damping, frictionloss, armature) in JOINTS.items():
        j = model.joint(name)
        assert model.body(j.bodyid[0]).name == body, name
        assert j.type[0] == JOINT_TYPES[jtype], name
        np.testing.assert_allclose(j.axis, axis, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(j.range, rng, atol=1e-12, err_msg=name)
        assert j.limited[0] if hasattr(j, "limited") else model.jnt_limited[j.id], name
        dof = j.dofadr[0]
        assert model.dof_damping[dof] == pytest.approx(damping), name
        assert model.dof_frictionloss[dof] == pytest.approx(frictionloss), name
        assert model.dof_armature[dof] == pytest.approx(armature), name


def test_every_arm_joint_dissipates():
    """The friction identification needs a viscous and a dry term on each arm joint."""
    m = load_model("arm_torque")
    for name in ARM_JOINTS:
        dof = m.joint(name).dofadr[0]
        assert m.dof_damping[dof] > 0 and m.dof_frictionloss[dof] > 0, name


def test_fingers_mirror():
    m = load_model("arm")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    d.ctrl[m.actuator("gripper").id] = 0.03
    for _ in range(1000):
        mujoco.mj_step(m, d)
    left, right = d.joint("left_finger").qpos[0], d.joint("right_finger").qpos[0]
    assert left == pytest.approx(0.03, abs=2e-3)
    assert right == pytest.approx(-left, abs=1e-4)


def test_servo_actuators_match_table():
    m = load_model("arm")
    for name, (limit, kp) in ACTUATORS.items():
        a = m.actuator(name)
        joint = "left_finger" if name == "gripper" else name
        assert m.joint(a.trnid[0]).name == joint
        assert a.gainprm[0] == pytest.approx(kp) and a.biasprm[1] == pytest.approx(-kp), name
        np.testing.assert_allclose(a.forcerange, [-limit, limit], err_msg=name)
        # The servo accepts any target inside the joint's range.
        np.testing.assert_allclose(a.ctrlrange, m.joint(joint).range, err_msg=name)


def test_torque_actuators_match_table():
    m = load_model("arm_torque")
    for name, (limit, _) in ACTUATORS.items():
        a = m.actuator(name)
        assert a.gear[0] == 1 and a.gainprm[0] == 1 and not a.biasprm.any(), name
        np.testing.assert_allclose(a.ctrlrange, [-limit, limit], err_msg=name)


# ---------------------------------------------------------------- forward kinematics


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def _hand_fk(q) -> tuple[np.ndarray, np.ndarray]:
    """Pinch position and gripper orientation: product of the link offsets and joint rotations."""
    chain = [  # (offset of the joint's body in its parent, joint axis)
        ((0, 0, 0.079), "z"), ((0, 0, 0.04805), "y"), ((0.05955, 0, 0.3), "y"),
        ((0.2, 0, 0), "x"), ((0.1, 0, 0), "y"), ((0.069744, 0, 0), "x"),
    ]
    R, p = np.eye(3), np.zeros(3)
    for (offset, axis), angle in zip(chain, q):
        p = p + R @ np.asarray(offset, float)
        R = R @ _rot(axis, angle)
    return p + R @ np.array([PINCH_OFFSET, 0, 0]), R


def _mujoco_fk(m, q):
    d = mujoco.MjData(m)
    for name, value in zip(ARM_JOINTS, q):
        d.joint(name).qpos = value
    mujoco.mj_kinematics(m, d)
    return d.site("pinch").xpos.copy(), d.body("gripper_link").xmat.reshape(3, 3).copy()


def test_pinch_at_zero_pose():
    pos, R = _mujoco_fk(load_model("arm"), np.zeros(6))
    want = [0.05955 + 0.2 + 0.1 + 0.069744 + 0.1, 0.0, 0.079 + 0.04805 + 0.3]
    np.testing.assert_allclose(pos, want, atol=1e-12)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)


@pytest.mark.parametrize(
    "q",
    [
        (0.5, 0, 0, 0, 0, 0),
        (0, -0.6, 0.9, 0, 0.4, 0),
        (1.2, -0.3, 0.5, 1.0, -0.7, 2.0),
        (-2.5, 1.0, -1.5, -2.0, 2.0, -3.0),
    ],
)
def test_pinch_matches_hand_fk(q):
    pos, R = _mujoco_fk(load_model("arm"), np.asarray(q))
    want_pos, want_R = _hand_fk(q)
    np.testing.assert_allclose(pos, want_pos, atol=1e-12)
    np.testing.assert_allclose(R, want_R, atol=1e-12)


# ---------------------------------------------------------------- actuation


def test_servos_reach_and_hold_targets():
    """P servos settle where kp (target - q) balances gravity, up to the joint's dry friction.

    Stated tolerance: within 0.05 rad of the target on every arm joint, and the static
    balance kp·e = G(q) holds within each joint's frictionloss (+1e-3 N·m).
    """
    m = load_model("scene")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    target = np.array([0.6, -0.4, 0.5, 0.8, 0.6, -1.0])
    arm_act = [m.actuator(n).id for n in ARM_JOINTS]
    d.ctrl[arm_act] = target
    for _ in range(int(4.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    dofs = [m.joint(n).dofadr[0] for n in ARM_JOINTS]
    qpos = np.array([d.joint(n).qpos[0] for n in ARM_JOINTS])
    np.testing.assert_allclose(qpos, target, atol=0.05)
    # MuJoCo's dry friction is a soft constraint: a joint inside its friction band creeps at
    # a few mrad/s at most instead of stopping dead.
    assert np.abs(d.qvel[dofs]).max() < 5e-3
    kp = np.array([ACTUATORS[n][1] for n in ARM_JOINTS])
    gravity = d.qfrc_bias[dofs]  # at rest: the bias force is gravity alone
    imbalance = kp * (target - qpos) - gravity
    assert np.all(np.abs(imbalance) <= m.dof_frictionloss[dofs] + 1e-3), imbalance
    # ...and it holds there.
    for _ in range(int(1.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    qpos_later = np.array([d.joint(n).qpos[0] for n in ARM_JOINTS])
    np.testing.assert_allclose(qpos_later, qpos, atol=5e-3)


def test_torque_model_falls_without_torque():
    m = load_model("scene_torque")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    d.qpos[:6] = [0, 0.4, -0.6, 0, 0, 0]  # leaning forward: gravity has a long lever
    mujoco.mj_forward(m, d)
    z0 = d.site("pinch").xpos[2]
    q0 = d.qpos[:6].copy()
    for _ in range(int(0.5 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    assert not d.ctrl.any()
    # Gravity folds the arm down: the shoulder and elbow move, the pinch drops.
    assert abs(d.joint("shoulder").qpos[0] - q0[1]) > 0.2
    assert d.site("pinch").xpos[2] < z0 - 0.2


def test_servo_model_is_held():
    """Contrast: the same pose on the servo model stays up (the arm is held by its servos)."""
    m = load_model("scene")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    d.qpos[:6] = d.ctrl[:6] = [0, 0.4, -0.6, 0, 0, 0]
    mujoco.mj_forward(m, d)
    z0 = d.site("pinch").xpos[2]
    for _ in range(int(0.5 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    # A P servo sags by G/kp (about 7 cm here); the unheld arm drops about 34 cm.
    assert abs(d.site("pinch").xpos[2] - z0) < 0.1


# ---------------------------------------------------------------- files and bad input


def test_unknown_variant_is_refused():
    with pytest.raises(ValueError, match=r"unknown model variant 'ur5'.*arm_torque"):
        model_path("ur5")


def test_missing_file_is_reported(monkeypatch):
    monkeypatch.setitem(assets.VARIANTS, "arm", "no_such_file.xml")
    with pytest.raises(FileNotFoundError, match="no_such_file.xml"):
        model_path("arm")


def test_paths_do_not_depend_on_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for variant in assets.VARIANTS:
        path = model_path(variant)
        assert path.is_absolute() and path.is_file()
        mujoco.MjModel.from_xml_path(str(path))


def test_installed_package_ships_models(tmp_path):
    """`pip install .` (as the Makefile does) must carry the MJCF files as package data."""
    probe = (
        "import importlib.util, sys\n"
        "spec = importlib.util.find_spec('assets')\n"
        "if spec is None: sys.exit(3)\n"
        "import assets, mujoco\n"
        "for v in assets.VARIANTS: mujoco.MjModel.from_xml_path(str(assets.model_path(v)))\n"
        "print(assets.model_path('scene'))\n"
    )
    # -I: ignore the current directory and PYTHONPATH, so only the installed copy is seen.
    res = subprocess.run([sys.executable, "-I", "-c", probe], cwd=tmp_path, capture_output=True, text=True)
    if res.returncode == 3:
        pytest.skip("viperx-pour is not installed in this interpreter (run `make test`)")
    assert res.returncode == 0, res.stderr
    assert "site-packages" in res.stdout
