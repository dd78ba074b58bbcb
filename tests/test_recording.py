"""Recordings written by ``recording`` and read back with ``rerun.chunk.RrdReader``.

Ground truth is MuJoCo itself: the same simulation is stepped here and its poses,
joint signals and forces are compared with what the file holds.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import assets
from recording import (
    CameraRenderer,
    EpisodePlot,
    JointSignals,
    NullRecorder,
    RecordingPathError,
    add_rerun_argument,
    open_recording,
    read_recording,
    validate_rrd_path,
)
from recording.interrupts import sigint_deferred

REPO = Path(__file__).resolve().parents[1]
N_PARTICLES = 7
N_STEPS = 12  # control steps per test episode
SUBSTEPS = 10  # physics steps per control step (0.02 s)
ARM_JOINTS = ["waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate"]
#: What this test's "task" asks the recording to plot (recording knows no task of its own).
PLOT = EpisodePlot(
    info_series={k: f"liquid/{k}" for k in ("fraction_in_glass", "fraction_in_container", "fraction_spilled")}
    | {"is_success": "is_success"},
    particle_prefix="liquid_", particle_entity="liquid",
)


def scene_with_particles(n: int = N_PARTICLES) -> mujoco.MjModel:
    """The servo arm on its table plus ``n`` free spheres named like the env's liquid."""
    spec = mujoco.MjSpec.from_file(str(assets.model_path("scene")))
    for i in range(n):
        body = spec.worldbody.add_body(name=f"drop_{i}", pos=[0.35 + 0.015 * i, -0.1, 0.03])
        body.add_freejoint()
        body.add_geom(
            name=f"liquid_{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.006, 0, 0], rgba=[0.2, 0.4, 1, 1]
        )
    return spec.compile()


def home(model: mujoco.MjModel, servo: bool = True) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home"))
    if servo:
        data.ctrl[:7] = data.qpos[:7]  # hold the home pose (the gripper ctrl is the left finger)
    mujoco.mj_forward(model, data)
    return data


def run_episode(ep, model, data, steps=N_STEPS, cam=None, truth=None):
    """Drive the waist sinusoidally, log every control step, keep MuJoCo's own values."""
    truth = truth if truth is not None else {"qpos": [], "xpos": [], "liquid": [], "qfrc": [], "time": []}
    liquid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"liquid_{i}") for i in range(N_PARTICLES)]

    truth_data = data

    def keep():
        truth["qpos"].append(data.qpos.copy())
        truth["xpos"].append(truth_data.xpos.copy())
        truth["liquid"].append(truth_data.geom_xpos[liquid].copy())
        truth["qfrc"].append(data.qfrc_actuator.copy())
        truth["time"].append(data.time)

    images = cam.render(data) if cam else None
    ep.log_step(data, info={"fraction_in_container": 1.0}, images=images)
    keep()
    for k in range(steps):
        data.ctrl[0] = 0.4 * np.sin(0.5 * k)
        for _ in range(SUBSTEPS):
            mujoco.mj_step(model, data)
        # Only for the truth kept here: mj_step leaves xpos from before its integration;
        # the recorder does its own kinematics and must match this without it.
        truth_data = mujoco.MjData(model)
        truth_data.qpos[:] = data.qpos
        mujoco.mj_forward(model, truth_data)
        images = cam.render(data) if cam else None
        ep.log_step(
            data,
            reward=float(k),
            info={"fraction_in_glass": 0.01 * k, "fraction_spilled": 0.0, "is_success": k > 5},
            images=images,
        )
        keep()
    return truth


@pytest.fixture(scope="module")
def scene_recording(tmp_path_factory):
    """Two episodes of the arm + particles with an overview camera, and MuJoCo's truth."""
    model = scene_with_particles()
    path = tmp_path_factory.mktemp("rec") / "scene.rrd"
    truths = []
    with CameraRenderer(model, ["overview"], height=48, width=64) as cam:
        with open_recording(path, "viperx-pour-test", meta={"purpose": "test"}) as rec:
            for e in range(2):
                data = home(model)
                with rec.episode(model, plot=PLOT, meta={"seed": e}) as ep:
                    truths.append(run_episode(ep, model, data, cam=cam))
    return model, path, read_recording(path), truths


# -- path checks ---------------------------------------------------------------------


def test_missing_folder_is_refused_naming_it(tmp_path):
    target = tmp_path / "nope" / "run.rrd"
    with pytest.raises(RecordingPathError, match="does not exist") as err:
        validate_rrd_path(target)
    assert str(tmp_path / "nope") in str(err.value)
    with pytest.raises(RecordingPathError, match="does not exist"):
        open_recording(target)


def test_unwritable_paths_are_refused(tmp_path):
    # /sys refuses file creation even to root; a chmod'ed folder only stops non-root users.
    with pytest.raises(RecordingPathError, match="not writable") as err:
        validate_rrd_path("/sys/viperx_pour_test.rrd")
    assert "/sys/viperx_pour_test.rrd" in str(err.value)
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        try:
            with pytest.raises(RecordingPathError, match="not writable"):
                validate_rrd_path(locked / "run.rrd")
        finally:
            locked.chmod(0o700)


def test_other_bad_paths_and_no_leftover_file(tmp_path):
    with pytest.raises(RecordingPathError, match=r"end in \.rrd"):
        validate_rrd_path(tmp_path / "run.txt")
    (tmp_path / "dir.rrd").mkdir()
    with pytest.raises(RecordingPathError, match="is a folder"):
        validate_rrd_path(tmp_path / "dir.rrd")
    (tmp_path / "file").write_text("x")
    with pytest.raises(RecordingPathError, match="not a folder"):
        validate_rrd_path(tmp_path / "file" / "run.rrd")
    ok = validate_rrd_path(tmp_path / "ok.rrd")
    assert ok == (tmp_path / "ok.rrd").absolute() and not ok.exists()  # the probe is removed


def test_cli_option_rejects_bad_path_before_work(tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="trial")
    add_rerun_argument(parser)
    assert parser.parse_args([]).rerun is None  # off by default
    assert parser.parse_args(["--rerun", str(tmp_path / "a.rrd")]).rerun == tmp_path / "a.rrd"
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args(["--rerun", str(tmp_path / "missing" / "a.rrd")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--rerun" in err and str(tmp_path / "missing") in err and "Traceback" not in err


def test_off_by_default_writes_nothing(tmp_path):
    rec = open_recording(None)
    assert isinstance(rec, NullRecorder) and not rec.enabled
    model = scene_with_particles(1)
    with rec, rec.episode(model) as ep:
        ep.log_step(home(model), reward=1.0, images={"x": "not even an image"})
        rec.log_comparison([0.0], {}, joint_names=[])
    assert list(tmp_path.iterdir()) == []


# -- scene episode -------------------------------------------------------------------


def test_documented_entities_exist(scene_recording):
    model, path, rec, _ = scene_recording
    joints = JointSignals(model).names
    assert joints == ARM_JOINTS + ["left_finger", "right_finger"]
    for ep in ("episode_000", "episode_001"):
        expected = [f"/{ep}/scene/liquid", f"/{ep}/camera/overview", f"/{ep}/reward", f"/{ep}/is_success"]
        expected += [f"/{ep}/liquid/{k}" for k in ("fraction_in_glass", "fraction_in_container", "fraction_spilled")]
        expected += [f"/{ep}/joints/{j}/{q}" for j in joints for q in ("q", "qd", "tau_cmd", "tau_applied")]
        expected += [f"/{ep}/scene/{b}" for b in ("gripper_link", "upper_arm_link", "table", "base_link")]
        missing = [p for p in expected if p not in rec.entities]
        assert not missing, f"missing entities: {missing}"
        assert f"/{ep}/meta" in rec.entities
    # the particles are the one point cloud, not bodies
    assert not any("drop_" in p for p in rec.entities)
    assert rec.application_id == "viperx-pour-test"


def test_timelines_span_each_episode(scene_recording):
    _, _, rec, truths = scene_recording
    dt = SUBSTEPS * 0.002
    for e, ep in enumerate(("episode_000", "episode_001")):
        info = rec.entities[f"/{ep}/joints/waist/q"]
        assert info.rows == N_STEPS + 1  # the reset state + one row per control step
        first = e * (N_STEPS + 1)
        assert info.time_range["step"] == (first, first + N_STEPS)
        t0, t1 = info.time_range["sim_time"]
        assert t0 == pytest.approx(first * dt, abs=1e-9)
        assert t1 - t0 == pytest.approx(truths[e]["time"][-1] - truths[e]["time"][0], abs=1e-9)
        assert rec.entities[f"/{ep}/reward"].rows == N_STEPS
        assert rec.entities[f"/{ep}/camera/overview"].time_range["step"] == (first, first + N_STEPS + 1)


def test_joint_series_match_mujoco(scene_recording):
    model, _, rec, truths = scene_recording
    joints = JointSignals(model)
    qpos = np.array(truths[1]["qpos"])
    qfrc = np.array(truths[1]["qfrc"])
    for j, name in enumerate(joints.names):
        _, q = rec.scalars(f"episode_001/joints/{name}/q")
        np.testing.assert_allclose(q, qpos[:, joints.qpos_adr[j]], atol=1e-12)
        _, tau = rec.scalars(f"episode_001/joints/{name}/tau_applied")
        np.testing.assert_allclose(tau, qfrc[:, joints.dof_adr[j]], atol=1e-9)
    # the waist really moved, so the comparison above is not of constants
    _, q_waist = rec.scalars("episode_001/joints/waist/q")
    assert np.ptp(q_waist) > 0.05
    steps, success = rec.scalars("episode_001/is_success")
    assert set(success) == {0.0, 1.0} and steps[0] == N_STEPS + 2


def test_particles_and_body_poses_match_mujoco(scene_recording):
    model, _, rec, truths = scene_recording
    _, rows = rec.column("episode_000/scene/liquid", "Points3D:positions")
    assert len(rows) == N_STEPS + 1 and all(len(r) == N_PARTICLES for r in rows)
    np.testing.assert_allclose(np.array(rows), np.array(truths[0]["liquid"]), atol=1e-6)  # float32
    _, radii = rec.column("episode_000/scene/liquid", "Points3D:radii")
    np.testing.assert_allclose(radii[0], [0.006] * N_PARTICLES, rtol=1e-6)
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "gripper_link")
    _, trans = rec.column("episode_000/scene/gripper_link", "Transform3D:translation")
    np.testing.assert_allclose(np.array(trans)[:, 0], np.array(truths[0]["xpos"])[:, g], atol=1e-6)


def _pose(rec, entity, step):
    """World-from-entity pose of one logged Transform3D row (latest at or before ``step``)."""
    t, tr = rec.column(entity, "Transform3D:translation")
    _, qu = rec.column(entity, "Transform3D:quaternion")
    i = np.searchsorted(t, step, side="right") - 1
    return np.array(tr[i][0]), Rotation.from_quat(qu[i][0])  # rerun and scipy: (x, y, z, w)


def test_shapes_compose_to_mujoco_geom_poses(scene_recording):
    """Body transform ∘ geom transform ∘ shape placement = MuJoCo's geom pose, for each type."""
    model, _, rec, truths = scene_recording
    data = home(model)
    data.qpos[:] = truths[0]["qpos"][-1]
    mujoco.mj_kinematics(model, data)
    last = N_STEPS
    checked = set()
    for g in range(model.ngeom):
        name = model.geom(g).name
        body = model.body(model.geom_bodyid[g]).name
        entity = f"episode_000/scene/{body}/{name}"
        if f"/{entity}" not in rec.entities:
            continue
        bp, br = _pose(rec, f"episode_000/scene/{body}", last)
        gp, gr = _pose(rec, entity, last)
        pos, rot = bp + br.apply(gp), br * gr
        size = model.geom_size[g]
        gtype = int(model.geom_type[g])
        if gtype == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
            _, lengths = rec.column(entity, "Capsules3D:lengths")
            _, offs = rec.column(entity, "Capsules3D:translations")
            start = pos + rot.apply(offs[0][0])  # rerun capsules start here and run along +z
            end = start + rot.apply([0, 0, lengths[0][0]])
            axis = data.geom_xmat[g].reshape(3, 3)[:, 2]
            np.testing.assert_allclose(start, data.geom_xpos[g] - size[1] * axis, atol=1e-5)
            np.testing.assert_allclose(end, data.geom_xpos[g] + size[1] * axis, atol=1e-5)
            checked.add("capsule")
            continue
        np.testing.assert_allclose(pos, data.geom_xpos[g], atol=1e-5, err_msg=name)
        np.testing.assert_allclose(rot.as_matrix(), data.geom_xmat[g].reshape(3, 3), atol=1e-5, err_msg=name)
        if gtype == int(mujoco.mjtGeom.mjGEOM_BOX):
            _, hs = rec.column(entity, "Boxes3D:half_sizes")
            np.testing.assert_allclose(hs[0][0], size, rtol=1e-6)
            checked.add("box")
        elif gtype == int(mujoco.mjtGeom.mjGEOM_CYLINDER):
            _, radii = rec.column(entity, "Cylinders3D:radii")
            np.testing.assert_allclose(radii[0][0], size[0], rtol=1e-6)
            checked.add("cylinder")
    assert checked == {"box", "capsule", "cylinder"}


def test_commanded_vs_applied_torque_saturation():
    """Below the force limits commanded == applied; beyond them MuJoCo clamps, we don't."""
    model = assets.load_model("scene")
    data = home(model)
    signals = JointSignals(model, ARM_JOINTS)
    np.testing.assert_allclose(signals.commanded(data), data.qfrc_actuator[:6], atol=1e-9)
    data.ctrl[1] = data.qpos[1] + 1.5  # shoulder: kp 76 N·m/rad * 1.5 rad = 114 > forcerange 57
    mujoco.mj_forward(model, data)
    cmd = signals.commanded(data)
    assert cmd[1] == pytest.approx(76 * 1.5, rel=1e-6)
    assert data.qfrc_actuator[1] == pytest.approx(57.0, rel=1e-9)
    np.testing.assert_allclose(cmd[[0, 2, 3, 4, 5]], data.qfrc_actuator[[0, 2, 3, 4, 5]], atol=1e-9)


def test_episode_scene_is_cleared_when_it_ends(scene_recording):
    _, _, rec, _ = scene_recording
    t, clear = rec.column("episode_000/scene", "Clear:is_recursive")
    assert list(t) == [N_STEPS + 1] and clear[0] == [True]  # where episode_001 begins
    _, images = rec.column("episode_000/camera/overview", "Image:buffer")
    assert len(images) == N_STEPS + 1 and len(images[0][0]) == 48 * 64 * 3


def test_camera_images_are_the_rendered_frames(scene_recording):
    model, _, rec, truths = scene_recording
    data = home(model)
    data.qpos[:] = truths[1]["qpos"][-1]
    data.time = truths[1]["time"][-1]
    mujoco.mj_forward(model, data)
    with CameraRenderer(model, ["overview"], height=48, width=64) as cam:
        frame = cam.render(data)["overview"]
    _, images = rec.column("episode_001/camera/overview", "Image:buffer")
    logged = np.array(images[-1][0], dtype=np.uint8).reshape(48, 64, 3)
    # the liquid may have moved by one physics step's worth; the arm fills most pixels
    assert np.mean(np.abs(logged.astype(int) - frame.astype(int)) < 8) > 0.98
    assert frame.std() > 5  # not a blank frame


# -- bad input -----------------------------------------------------------------------


def test_bad_inputs_name_the_problem(tmp_path):
    model = scene_with_particles(1)
    data = home(model)
    with pytest.raises(ValueError, match="unknown or non-scalar joint.*nope.*valid"):
        JointSignals(model, ["waist", "nope"])
    with pytest.raises(ValueError, match=r"unknown camera.*top.*overview"):
        CameraRenderer(model, ["top"])
    with open_recording(tmp_path / "bad.rrd") as rec:
        ep = rec.episode(model)
        with pytest.raises(ValueError, match="camera 'overview'.*uint8"):
            ep.log_step(data, images={"overview": np.zeros((4, 4, 3))})
        with pytest.raises(ValueError, match=r"tau_cmd must have shape \(8,\)"):
            ep.log_step(data, tau_cmd=np.zeros(3))
        with pytest.raises(ValueError, match=r"'eom' 'q' must have shape \(5, 6\)"):
            rec.log_comparison(np.arange(5.0), {"eom": {"q": np.zeros((4, 6))}}, joint_names=ARM_JOINTS)
        with pytest.raises(ValueError, match="already used"):
            rec.episode(model, name="episode_000")
        other = assets.load_model("arm")
        with pytest.raises(ValueError, match=r"does not belong to the episode's model \(nq 8 vs 15"):
            rec.episode(model).log_step(mujoco.MjData(other))


# -- interruption --------------------------------------------------------------------


def test_exception_leaves_readable_recording(tmp_path):
    model = scene_with_particles(2)
    data = home(model)
    path = tmp_path / "crash.rrd"
    with pytest.raises(RuntimeError, match="boom"):
        with open_recording(path, chunk_steps=1000) as rec:
            ep = rec.episode(model)
            for k in range(5):
                mujoco.mj_step(model, data)
                ep.log_step(data, reward=1.0)
            raise RuntimeError("boom")
    back = read_recording(path)
    assert back.entities["/episode_000/joints/elbow/q"].rows == 5
    assert back.entities["/episode_000/reward"].rows == 5
    _, msg = back.column("info/interrupted", "TextLog:text")
    assert "RuntimeError: boom" in msg[0][0]


def test_ctrl_c_leaves_readable_recording(tmp_path):
    """A real SIGINT to a process in the middle of a long trial."""
    path = tmp_path / "sigint.rrd"
    # The child restores Python's Ctrl-C handler: a process started with SIGINT ignored
    # (as background jobs of a non-interactive shell, e.g. some CI runners, are) inherits
    # that, never sees the signal and would loop forever. If it still hangs, faulthandler
    # prints where, and the child exits, well before the parent's own timeout.
    script = textwrap.dedent(
        f"""
        import faulthandler, signal, sys, mujoco, assets
        from recording import open_recording
        signal.signal(signal.SIGINT, signal.default_int_handler)
        m = assets.load_model("scene"); d = mujoco.MjData(m)
        n = 0
        try:
            with open_recording({str(path)!r}, chunk_steps=10_000) as rec:
                ep = rec.episode(m)
                while True:
                    mujoco.mj_step(m, d)
                    ep.log_step(d, reward=1.0)
                    n += 1
                    if n == 50:
                        faulthandler.dump_traceback_later(90, exit=True)
                        print("ready", flush=True)
        except KeyboardInterrupt:
            print(n, flush=True)
        """
    )
    env = dict(os.environ, PYTHONPATH=str(REPO), MUJOCO_GL="egl")
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    try:
        assert proc.stdout.readline().strip() == "ready"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 0, f"child exited with {proc.returncode} after SIGINT:\n{err[-4000:]}"
    n = int(out.strip())  # log_step calls that returned
    assert n >= 50
    back = read_recording(path)
    # the interrupted call may or may not have completed its row
    rows = back.entities["/episode_000/joints/waist/q"].rows
    assert rows in (n, n + 1)
    assert back.entities["/episode_000/joints/waist/q"].time_range["step"] == (0, rows - 1)
    assert back.entities["/episode_000/reward"].rows in (rows - 1, rows)


@pytest.fixture
def python_ctrl_c():
    """Python's own SIGINT handler for the test, whatever the runner inherited (a runner
    started with SIGINT ignored passes that on, and then no KeyboardInterrupt comes)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_sigint_is_held_back_until_the_section_ends(python_ctrl_c):
    ran_to_end = False
    with pytest.raises(KeyboardInterrupt):
        with sigint_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):  # plenty of bytecodes at which Python runs handlers
                pass
            ran_to_end = True
    assert ran_to_end
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:  # an ignored SIGINT stays ignored (and nothing is raised)
        with sigint_deferred():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
    finally:
        signal.signal(signal.SIGINT, previous)


def test_ctrl_c_during_a_flush_sends_each_row_once(tmp_path, python_ctrl_c):
    """SIGINT arriving between two entities' columns: the flush completes, then the
    KeyboardInterrupt comes, and closing sends no row a second time. Truth: the same
    episode recorded without interruption."""
    model = scene_with_particles(2)
    n = 20

    def record(path, interrupt):
        data = home(model)
        with open_recording(path, chunk_steps=1000) as rec:
            ep = rec.episode(model)
            for _ in range(n):
                mujoco.mj_step(model, data)
                ep.log_step(data, reward=1.0)
            send = rec.stream.send_columns
            calls = []

            def send_then_ctrl_c(*args, **kwargs):  # the user's Ctrl-C after the first entity
                send(*args, **kwargs)
                calls.append(args[0])
                if interrupt and len(calls) == 1:
                    os.kill(os.getpid(), signal.SIGINT)

            rec.stream.send_columns = send_then_ctrl_c
            ep.flush()
            return calls

    ref_calls = record(tmp_path / "ref.rrd", interrupt=False)
    with pytest.raises(KeyboardInterrupt):
        record(tmp_path / "flush.rrd", interrupt=True)
    ref = read_recording(tmp_path / "ref.rrd")
    back = read_recording(tmp_path / "flush.rrd")
    assert len(ref_calls) > 10 and "/episode_000/joints/waist/q" in back.entities
    differ = {
        e: (info.rows, back.entities[e].rows if e in back.entities else None)
        for e, info in ref.entities.items()
        if e not in back.entities or back.entities[e].rows != info.rows
    }
    assert not differ, f"rows (uninterrupted, interrupted) that differ: {differ}"
    _, msg = back.column("info/interrupted", "TextLog:text")
    assert "KeyboardInterrupt" in msg[0][0]


# -- dynamics comparison -------------------------------------------------------------


def test_comparison_plots_sources_together(tmp_path):
    """MuJoCo's free fall of the torque arm against a perturbed copy standing in for the EOM."""
    model = assets.load_model("arm_torque")
    data = home(model, servo=False)
    adr = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in ARM_JOINTS]
    t, q = [], []
    for _ in range(40):
        t.append(data.time)
        q.append(data.qpos[adr].copy())
        for _ in range(5):
            mujoco.mj_step(model, data)
    t, q = np.array(t), np.array(q)
    other = q + 1e-3 * np.arange(6)
    path = tmp_path / "cmp.rrd"
    with open_recording(path, "viperx-pour-dynamics") as rec:
        name = rec.log_comparison(
            t, {"mujoco": {"q": q}, "eom": {"q": other}}, joint_names=ARM_JOINTS, model=model
        )
    assert name == "comparison_000"
    back = read_recording(path)
    for j, joint in enumerate(ARM_JOINTS):
        parent = f"comparison_000/compare/q/{joint}"
        _, mj = back.scalars(f"{parent}/mujoco")
        _, eom = back.scalars(f"{parent}/eom")
        np.testing.assert_allclose(mj, q[:, j])
        np.testing.assert_allclose(eom, other[:, j])
        _, err = back.scalars(f"comparison_000/error/q/{joint}")
        np.testing.assert_allclose(err, 1e-3 * j, atol=1e-12)
    assert back.entities["/comparison_000/compare/q/shoulder/mujoco"].time_range["sim_time"] == pytest.approx(
        (0.0, t[-1] - t[0]), abs=1e-9
    )
    # both robots drawn; the MuJoCo one follows MuJoCo's own forward kinematics
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "gripper_link")
    _, trans = back.column("comparison_000/scene_mujoco/gripper_link", "Transform3D:translation")
    assert len(trans) == len(t)
    fk = home(model, servo=False)
    fk.qpos[adr] = q[-1]
    mujoco.mj_kinematics(model, fk)
    np.testing.assert_allclose(trans[-1][0], fk.xpos[g], atol=1e-6)
    assert "/comparison_000/scene_eom/gripper_link" in back.entities
    assert np.ptp(q[:, 1]) > 0.02  # the arm really fell


def test_summary_cli(scene_recording):
    _, path, _, _ = scene_recording
    out = subprocess.run(
        [sys.executable, "-m", "recording", str(path), "--under", "episode_000/joints/waist"],
        capture_output=True, text=True, cwd="/", env=dict(os.environ, PYTHONPATH=str(REPO)), check=True,
    ).stdout
    assert "/episode_000/joints/waist/q" in out and f"{N_STEPS + 1:6d}" in out
    bad = subprocess.run(
        [sys.executable, "-m", "recording", "/nonexistent.rrd"],
        capture_output=True, text=True, cwd="/", env=dict(os.environ, PYTHONPATH=str(REPO)),
    )
    assert bad.returncode == 2 and "no rerun recording at '/nonexistent.rrd'" in bad.stderr


def _blueprint_queries(path) -> list[list[str]]:
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    assert len(reader.blueprints()) == 1
    out = []
    for chunk in reader.stream(store=reader.blueprints()[0]):
        rb = chunk.to_record_batch()
        if "ViewContents:query" in rb.schema.names:
            out += [q for q in rb.column("ViewContents:query").to_pylist() if q]
    return out


def test_default_layout_names_logged_entities(scene_recording):
    _, path, rec, _ = scene_recording
    queries = _blueprint_queries(path)
    assert ["+ /episode_000/scene/**", "+ /episode_001/scene/**"] in queries
    assert "ViewCoordinates:xyz" in rec.entities["/"].static_components  # z up at the 3D view's origin
    q_view = next(q for q in queries if "+ /episode_000/joints/waist/q" in q)
    assert len(q_view) == 2 * 8  # both episodes, every joint
    referenced = {p[2:] for q in queries for p in q if not p.endswith("/**")}
    assert referenced <= set(rec.entities)  # the layout points only at entities that exist


def test_one_file_can_collect_several_runs(tmp_path):
    """An open recorder passed where a path is expected is used, not closed (the tour's case)."""
    model = scene_with_particles(2)
    path = tmp_path / "tour.rrd"
    with open_recording(path, "viperx-pour-tour") as rec:
        for prefix in ("expert", "policy"):
            with open_recording(rec) as same:  # what a command does with its --rerun value
                assert same is rec
                data = home(model)
                with same.episode(model, prefix=prefix) as ep:
                    for _ in range(3):
                        mujoco.mj_step(model, data)
                        ep.log_step(data, reward=1.0)
        rec.log_comparison(np.arange(4) * 0.1, {"mujoco": {"q": np.zeros((4, 1))}}, joint_names=["waist"])
    back = read_recording(path)
    assert back.entities["/expert_000/reward"].time_range["step"] == (0, 2)
    assert back.entities["/policy_000/reward"].time_range["step"] == (3, 5)
    assert back.entities["/comparison_000/compare/q/waist/mujoco"].time_range["step"] == (6, 9)


def test_series_tabs_put_named_series_on_a_tab_of_their_own(tmp_path):
    """A task can move some of its info series off the shared tab: the layout then has a view
    holding exactly those, and the shared view no longer lists them."""
    model = scene_with_particles()
    path = tmp_path / "tabs.rrd"
    glass = "liquid/fraction_in_glass"
    plot = EpisodePlot(info_series=PLOT.info_series, series_tabs={glass: "glass only"})
    with open_recording(path, "viperx-pour-test") as rec:
        with rec.episode(model, plot=plot) as ep:
            run_episode(ep, model, home(model), steps=3)
    queries = _blueprint_queries(path)
    assert [f"+ /episode_000/{glass}"] in queries
    shared = next(q for q in queries if "+ /episode_000/reward" in q)
    assert f"+ /episode_000/{glass}" not in shared
    assert "+ /episode_000/is_success" in shared
    with pytest.raises(ValueError, match="nope"):
        EpisodePlot(info_series={"a": "a"}, series_tabs={"nope": "tab"})
