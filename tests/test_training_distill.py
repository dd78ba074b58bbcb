"""The image student (training.image_policy, training.distill): what it sees, how it is built,
that its estimator can localise, and that a run's policy loads where the state policy does."""

from __future__ import annotations

import json

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch as th

from envs.pour_env import GRASP_HEIGHT, OBS_LAYOUT, STATE_DIM
from envs.scene import CUP_HEIGHT, GLASS_HEIGHT
from training import distill
from training.imitation import demos
from training.imitation import distill_data, distill_fits, distill_labels, distill_request, distill_run
from envs.expert import PourExpert
from training.image_policy import (POUR_STATE_INDEX, AnchorLift, PinchKinematics, SpatialSoftArgmax, StateEstimator,
                                   arm_chain_of, relative_vectors, student_obs)
from training.policy_io import POLICY_DIR, load_policy
from training.env_spec import EnvSpec
from training.experts import expert_factory_for
from training.imitation.minibatch import minibatch_fit
from training.rl.vec import make_env

th.set_num_threads(1)
ENV_ID = "envs:ViperXPour-v0"


@pytest.mark.parametrize("first_image", [False, True])
def test_student_obs_is_exactly_the_rgb_observation(first_image):
    """The student is trained on observations cut from "state+rgb" rollouts; they must be the
    very arrays the "rgb" env gives the policy at run time (same seed, same actions)."""
    kw = {"controller": "servo", "image_size": 48, "time_feature": True}
    if first_image:
        kw["first_image"] = True
    teacher = make_env(ENV_ID, dict(kw, obs_mode="state+rgb"), monitor=False)
    student = make_env(ENV_ID, dict(kw, obs_mode="rgb"), monitor=False)
    keys = {"image", "proprio", "time"} | ({"first_image"} if first_image else set())
    try:
        rng = np.random.default_rng(0)
        to, _ = teacher.reset(seed=7)
        so, _ = student.reset(seed=7)
        for step in range(6):
            cut = student_obs(to)
            assert set(cut) == set(so) == keys
            if first_image:
                np.testing.assert_array_equal(cut["first_image"], so["first_image"])
            np.testing.assert_array_equal(cut["image"], so["image"])
            np.testing.assert_array_equal(cut["proprio"], so["proprio"])
            np.testing.assert_array_equal(cut["time"], so["time"])
            a = rng.uniform(-1, 1, 7).astype(np.float32)
            to, *_ = teacher.step(a)
            so, *_ = student.step(a)
        assert step == 5
    finally:
        teacher.close()
        student.close()


def test_state_index_splits_the_state_into_measured_and_estimated():
    idx = POUR_STATE_INDEX
    assert idx.dim == STATE_DIM + 1 and idx.time == STATE_DIM
    assert sorted(idx.proprio + idx.estimated) == list(range(STATE_DIM))
    # Object poses and liquid fractions are never inputs: they are what must be estimated.
    for name in ("cup_pos", "glass_pos", "cup_quat", "fractions", "pinch_to_grasp", "cup_mouth_to_glass"):
        assert set(range(OBS_LAYOUT[name].start, OBS_LAYOUT[name].stop)) <= set(idx.estimated)
    for name in ("qpos", "qvel", "gripper_gap", "target_offset", "gripper_cmd"):
        assert set(range(OBS_LAYOUT[name].start, OBS_LAYOUT[name].stop)) <= set(idx.proprio)


def test_spatial_soft_argmax_finds_a_peak():
    """A single hot pixel's expected position is that pixel's coordinate in [-1, 1]."""
    ssa = SpatialSoftArgmax(9, 11, 1)
    maps = th.full((1, 1, 9, 11), -50.0)
    maps[0, 0, 6, 2] = 50.0
    x, y = ssa(maps)[0].tolist()
    assert x == pytest.approx(-1 + 2 * 2 / 10, abs=1e-4) and y == pytest.approx(-1 + 2 * 6 / 8, abs=1e-4)


_CHAIN: list = []  # the arm chain of the last _estimator()


def _estimator(image_size: int = 32) -> StateEstimator:
    env = make_env(ENV_ID, {"obs_mode": "rgb", "image_size": image_size, "time_feature": True}, monitor=False)
    try:
        space = gym.spaces.Dict({"image": gym.spaces.Box(0, 255, (3, image_size, image_size), np.uint8),
                                 "proprio": env.observation_space["proprio"], "time": env.observation_space["time"]})
        chain = distill_labels.student_arm_chain(env)
    finally:
        env.close()
    _CHAIN[:] = [chain]
    idx = POUR_STATE_INDEX
    rng = np.random.default_rng(1)
    return StateEstimator(space, state_mean=list(rng.normal(size=idx.dim)), state_var=list(rng.uniform(0.5, 2, idx.dim)),
                          proprio=list(idx.proprio), time=idx.time, estimated=list(idx.estimated), arm_chain=chain,
                          keypoints=8)


def test_assemble_puts_each_entry_where_the_state_policy_reads_it():
    ext = _estimator()
    idx = POUR_STATE_INDEX
    rng = np.random.default_rng(2)
    teacher = rng.normal(size=(5, idx.dim)).astype(np.float32)
    obs = {"image": th.zeros(5, 3, 32, 32), "proprio": th.as_tensor(teacher[:, list(idx.proprio)]),
           "time": th.as_tensor(teacher[:, [idx.time]])}
    z_true = (th.as_tensor(teacher) - ext.mean) / ext.std
    # Fed the true privileged entries, the features are the normalised teacher vector exactly.
    feats = ext.assemble(obs, z_true[:, list(idx.estimated)])
    np.testing.assert_allclose(feats.numpy(), th.clamp(z_true, -10, 10).numpy(), rtol=1e-5, atol=1e-5)


def test_the_head_on_true_estimates_acts_as_the_state_policy():
    """--head-init copies the shipped state policy's actor: given the true privileged entries, the
    student's action equals the state policy's on the same (state-mode) observation."""
    shipped = POLICY_DIR / "sac_state_servo.zip"
    req = distill_request.DistillRequest(out=None, image_size=32, head_init=shipped, keypoints=8)
    state_policy = load_policy(shipped)
    student_env = distill_request.student_spec(req).make(monitor=False)
    try:
        model = distill_fits._build_model(req, student_env, np.zeros(POUR_STATE_INDEX.dim), np.ones(POUR_STATE_INDEX.dim),
                                     POUR_STATE_INDEX, distill_labels.camera_projection(student_env, req.camera))
    finally:
        student_env.close()
    mean, var = distill_fits._head_from_state_policy(model, shipped)
    ext = model.actor.features_extractor
    ext.mean.copy_(th.as_tensor(mean, dtype=th.float32))
    ext.std.copy_(th.as_tensor(np.sqrt(var + 1e-8), dtype=th.float32))
    env = make_env(ENV_ID, {"obs_mode": "state", "controller": "servo", "time_feature": True}, monitor=False)
    try:
        obs, _ = env.reset(seed=3)
        for _ in range(3):
            obs, *_ = env.step(env.action_space.sample())
    finally:
        env.close()
    want, _ = state_policy.predict(obs, deterministic=True)
    idx = POUR_STATE_INDEX
    o = {"image": th.zeros(1, 3, 32, 32), "proprio": th.as_tensor(obs[None, list(idx.proprio)]),
         "time": th.as_tensor(obs[None, [idx.time]])}
    z = (th.as_tensor(obs[None]) - ext.mean) / ext.std
    with th.no_grad():
        feats = ext.assemble(o, z[:, list(idx.estimated)])
        got = th.tanh(model.actor.mu(model.actor.latent_pi(feats)))[0].numpy()
    # SB3 rescales tanh outputs to the action bounds, which are [-1, 1] here.
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_the_estimator_learns_to_localise_a_bright_spot():
    """Fit on synthetic images of one bright square at a known place: the estimate of a position
    entry must follow the square (an untrained estimator does not). Turns red if the keypoint
    path or the fit is broken (e.g. gradients not reaching the CNN)."""
    ext = _estimator(32)
    idx = POUR_STATE_INDEX
    rng = np.random.default_rng(3)
    n = 600
    pos = rng.uniform(0.2, 0.8, size=(n, 2))
    images = np.zeros((n, 32, 32, 3), dtype=np.uint8)
    for k, (u, v) in enumerate(pos):
        r, c = int(v * 32), int(u * 32)
        images[k, max(r - 2, 0):r + 2, max(c - 2, 0):c + 2] = 255
    teacher = np.zeros((n, idx.dim), dtype=np.float32)
    cup = OBS_LAYOUT["cup_pos"]
    # The "cup" position (normalised units) is the square's image position.
    teacher[:, cup.start] = (pos[:, 0] - 0.5) * 4 * ext.std[cup.start].item() + ext.mean[cup.start].item()
    teacher[:, cup.start + 1] = (pos[:, 1] - 0.5) * 4 * ext.std[cup.start + 1].item() + ext.mean[cup.start + 1].item()
    # The rest as the env defines it (upright cup, its pinch the arm's at zero angles).
    teacher[:, OBS_LAYOUT["cup_quat"].start] = 1.0
    with th.no_grad():
        pinch = ext.fk(th.zeros(1, len(idx.proprio)))[0].numpy()
    teacher[:, OBS_LAYOUT["pinch_pos"]] = pinch
    up = np.array([0.0, 0.0, 1.0])
    teacher[:, OBS_LAYOUT["pinch_to_grasp"]] = teacher[:, cup] + GRASP_HEIGHT * up - pinch
    teacher[:, OBS_LAYOUT["cup_mouth_to_glass"]] = (teacher[:, OBS_LAYOUT["glass_pos"]] + GLASS_HEIGHT * up
                                                    - teacher[:, cup] - CUP_HEIGHT * up)
    ds = distill_data.Dataset(images=images, teacher=teacher, actions=np.zeros((n, 7), np.float32),
                         episode=np.arange(n) // 10)
    col = [list(idx.estimated).index(cup.start), list(idx.estimated).index(cup.start + 1)]

    def error() -> float:
        _, est = distill_fits.estimated_features(ext, ds, np.arange(500, 600), idx)
        z = distill_fits._normalised(ext, teacher[500:600])[:, list(idx.estimated)]
        return float((est[:, col] - z[:, col]).abs().mean())

    before = error()
    distill_fits.fit_estimator(ext, ds, np.arange(500), epochs=25, batch_size=50, lr=3e-3, index=idx, progress=False)
    after = error()
    assert before > 0.5 and after < 0.25 * before, (before, after)


def test_dataset_episode_ids_follow_the_time_feature_resets():
    t = demos.Transitions()
    times = [1.0, 0.75, 0.5, 1.0, 0.75]  # env 0 restarts at step 3
    for k, tm in enumerate(times):
        t.obs.append({"image": np.zeros((2, 4, 4, 3), np.uint8), "state": np.full((2, STATE_DIM), k, np.float32),
                      "time": np.array([[tm], [1.0 - 0.25 * k]], np.float32)})
        t.expert_actions.append(np.zeros((2, 7), np.float32))
    ds = distill_data._dataset(t)
    ep = ds.episode.reshape(5, 2)
    assert list(ep[:, 0]) == [0, 0, 0, 2, 2] and list(ep[:, 1]) == [1] * 5
    assert ds.teacher.shape == (10, STATE_DIM + 1) and ds.teacher[6, -1] == 1.0
    # A one-step episode: a reset right after a start (1.0 then 1.0 again) is a new episode too.
    t2 = demos.Transitions()
    for tm in (1.0, 1.0, 0.75):
        t2.obs.append({"image": np.zeros((1, 4, 4, 3), np.uint8), "state": np.zeros((1, STATE_DIM), np.float32),
                       "time": np.array([[tm]], np.float32)})
        t2.expert_actions.append(np.zeros((1, 7), np.float32))
    assert list(distill_data._dataset(t2).episode) == [0, 1, 1]


def test_dataset_first_images_are_each_episodes_first_frame():
    """The memory student's first image is looked up, not stored per step: each row's is its
    episode's first row, across interleaved envs and concatenated parts."""
    t = demos.Transitions()
    times = [1.0, 0.75, 0.5, 1.0, 0.75]  # env 0 restarts at step 3
    for k, tm in enumerate(times):
        t.obs.append({"image": np.stack([np.full((4, 4, 3), 10 * k + i, np.uint8) for i in range(2)]),
                      "state": np.zeros((2, STATE_DIM), np.float32),
                      "time": np.array([[tm], [1.0 - 0.25 * k]], np.float32)})
        t.expert_actions.append(np.zeros((2, 7), np.float32))
    ds = distill_data._dataset(t, memory=True)
    rows = np.arange(ds.steps)
    first = ds.student(rows, POUR_STATE_INDEX)["first_image"][:, 0, 0, 0].reshape(5, 2)
    # env 0: steps 0-2 from its step-0 frame (0), steps 3-4 from its step-3 frame (30); env 1: 1.
    assert first[:, 0].tolist() == [0, 0, 0, 30, 30] and first[:, 1].tolist() == [1] * 5
    both = distill_data.Dataset.concat([ds, distill_data._dataset(t, memory=True)])
    again = both.student(rows + ds.steps, POUR_STATE_INDEX)["first_image"][:, 0, 0, 0].reshape(5, 2)
    np.testing.assert_array_equal(again, first)
    assert "first_image" not in distill_data._dataset(t).student(rows, POUR_STATE_INDEX)


def test_collected_first_images_are_what_the_env_showed():
    """Collected by the expert in a 2-env vector env across an episode's end, the looked-up first
    image of every step equals the env's own first_image observation. The episodes are cut at 40
    steps (the time feature and the resets are the same at any length) and the envs are in this
    process (the lookup is the same for worker processes, which would only add their start-up)."""
    from training.rl.vec import close_vec_env, make_vec_env

    kw = {"obs_mode": "state+rgb", "image_size": 16, "time_feature": True, "first_image": True,
          "liquid_observer": False, "max_episode_steps": 40}
    venv = make_vec_env(ENV_ID, kw, 2, 0, subprocess=False)
    try:
        expert = expert_factory_for(EnvSpec(controller="servo"))
        raw = demos.collect(venv, lambda: distill_data._ExpertOnState(expert()), 3, replay=False)
    finally:
        close_vec_env(venv)
    shown = raw.flat_obs()["first_image"]
    ds = distill_data._dataset(raw, memory=True)
    assert len(np.unique(ds.episode)) >= 3
    np.testing.assert_array_equal(ds.student(np.arange(ds.steps), POUR_STATE_INDEX)["first_image"], shown)


def test_the_memory_estimator_reads_the_first_image():
    """With first_image in the observation space, the objects' estimate depends on the reset image
    (and still not on the proprioception); without it the key is ignored."""
    ext = _memory_estimator()
    idx = POUR_STATE_INDEX
    slot = {i: k for k, i in enumerate(idx.estimated)}
    cols = [slot[i] for i in range(OBS_LAYOUT["cup_pos"].start, OBS_LAYOUT["cup_pos"].stop)]
    th.manual_seed(0)
    obs = {"image": th.rand(1, 3, 32, 32), "first_image": th.rand(1, 3, 32, 32),
           "proprio": th.zeros(1, len(idx.proprio)), "time": th.ones(1, 1)}
    with th.no_grad():
        a = ext.estimate(obs)[0, cols]
        b = ext.estimate(dict(obs, first_image=th.rand(1, 3, 32, 32)))[0, cols]
        c = ext.estimate(dict(obs, proprio=th.randn(1, len(idx.proprio))))[0, cols]
        plain = _estimator()
        d = plain.estimate(obs)[0, cols]
        e = plain.estimate(dict(obs, first_image=th.rand(1, 3, 32, 32)))[0, cols]
    assert (a - b).abs().max() > 1e-4
    th.testing.assert_close(a, c, rtol=0, atol=0)
    th.testing.assert_close(d, e, rtol=0, atol=0)
    with pytest.raises(ValueError, match="first_image must have the image's shape"):
        space = dict(ext._observation_space.spaces, first_image=gym.spaces.Box(0, 255, (3, 16, 16), np.uint8))
        _memory_estimator(gym.spaces.Dict(space))


def _memory_estimator(space: gym.spaces.Dict | None = None) -> StateEstimator:
    plain = _estimator()
    if space is None:
        space = gym.spaces.Dict(dict(plain._observation_space.spaces,
                                     first_image=gym.spaces.Box(0, 255, (3, 32, 32), np.uint8)))
    idx = POUR_STATE_INDEX
    return StateEstimator(space, state_mean=plain.mean.tolist(), state_var=(plain.std ** 2).tolist(),
                          proprio=list(idx.proprio), time=idx.time, estimated=list(idx.estimated),
                          arm_chain=_CHAIN[0], keypoints=8)


@pytest.mark.parametrize("argv, message", [
    (["--camera", "ceiling"], "--camera 'ceiling'"),
    (["--controller", "pid"], "--controller 'pid': unknown controller"),
    (["--episodes", "0"], "--episodes must be >= 1"),
    (["--image-size", "8"], "--image-size must be >= 16"),
    (["--dagger-beta", "1.5"], "--dagger-beta must be in"),
    (["--layouts", "-1"], "--layouts must be >= 0"),
    (["--resume", "training/policies/sac_state_servo.zip"], "not an image student"),
    (["--layout-every", "0"], "--layout-every must be >= 1"),
    (["--layout-grasped", "1.5"], "--layout-grasped must be in"),
    (["--head-init", "training/policies/README.md"], "--head-init"),
])
def test_bad_options_are_refused_before_work(tmp_path, capsys, argv, message):
    assert distill.main(["--out", str(tmp_path / "run")] + argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "run").exists()  # nothing was started


def test_a_finished_run_is_never_overwritten(tmp_path, capsys):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "policy.zip").write_bytes(b"mine")
    assert distill.main(["--out", str(tmp_path / "run")]) == 2
    assert "exists" in capsys.readouterr().err
    assert (tmp_path / "run" / "policy.zip").read_bytes() == b"mine"


def test_a_tiny_run_writes_a_policy_that_evaluate_loads(tmp_path):
    out = tmp_path / "run"
    assert distill.main(["--out", str(out), "--episodes", "2", "--image-size", "32", "--estimator-epochs", "1",
                         "--head-epochs", "1", "--keypoints", "8", "--eval-episodes", "0", "--n-envs", "1",
                         "--layouts", "3", "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["dataset_steps"] >= 2 * 400 and summary["expert_success"] >= 0.5
    assert [s["steps"] for s in summary["stages"] if s["stage"] == "layouts"] == [3 * 4]
    for name in distill_fits.POSITION_FIELDS:
        assert np.isfinite(summary["estimator_val_mm"][name]["median"])
    policy = load_policy(out / "policy.zip")
    assert policy.meta["env_kwargs"]["obs_mode"] == "rgb" and policy.meta["train_command"].startswith(
        "python -m training.distill")
    from training import evaluate

    res = evaluate.evaluate_policy_file(out / "policy.zip", episodes=1, seed=10000, env_extra={"max_episode_steps": 40})
    assert res["n_episodes"] == 1 and res["episode_length"]["max"] == 40  # it loads and acts; 40 steps show that
    from training import estimate_check

    (row,) = estimate_check.check_policy(policy=out / "policy.zip", seeds=range(10000, 10001), max_steps=45)
    assert row.steps == [0, 40] and all(np.isfinite(row.median_mm[f]) for f in estimate_check.FIELDS)


def test_a_first_image_student_runs_in_evaluate_beside_the_expert(tmp_path, capsys):
    """A --first-image student's env keeps the reset image; evaluate runs it, and the expert beside
    it in the state mode (where the image option does not apply)."""
    out = tmp_path / "run"
    assert distill.main(["--out", str(out), "--episodes", "1", "--image-size", "32", "--estimator-epochs", "1",
                         "--head-epochs", "1", "--keypoints", "8", "--eval-episodes", "0", "--n-envs", "1",
                         "--first-image", "--no-progress"]) == 0
    policy = load_policy(out / "policy.zip")
    assert policy.meta["env_kwargs"]["first_image"] is True
    assert policy.model.actor.features_extractor.memory
    from training import evaluate

    capsys.readouterr()
    assert evaluate.main(["--policy", str(out / "policy.zip"), "--episodes", "1", "--seed", "10000",
                          "--compare", "expert", "--json", str(tmp_path / "eval.json")]) == 0
    results = json.loads((tmp_path / "eval.json").read_text())["results"]
    assert results["expert"]["success_rate"] == 1.0 and results["trained"]["n_episodes"] == 1


def test_resume_goes_on_from_a_saved_student(tmp_path, capsys):
    """--resume loads a student and fits it further with DAgger; the result records where it came
    from; a student for another image size is refused before any work, naming the field."""
    first = tmp_path / "first"
    tiny = ["--episodes", "1", "--image-size", "32", "--estimator-epochs", "1", "--head-epochs", "1",
            "--keypoints", "8", "--eval-episodes", "0", "--n-envs", "1", "--no-progress"]
    assert distill.main(["--out", str(first)] + tiny) == 0
    second = tmp_path / "second"
    assert distill.main(["--out", str(second), "--resume", str(first / "policy.zip"), "--dagger-iterations", "1",
                         "--dagger-episodes", "1", "--dagger-epochs", "1"] + tiny) == 0
    meta = load_policy(second / "policy.zip").meta
    assert meta["resumed_from"]["policy"] == str(first / "policy.zip")
    assert [s["stage"] for s in meta["stages"]] == ["expert", "bc", "dagger1"]
    before = load_policy(first / "policy.zip").model.actor.mu.weight.detach().clone()
    assert not th.equal(before, load_policy(second / "policy.zip").model.actor.mu.weight)
    capsys.readouterr()
    argv = ["--out", str(tmp_path / "third"), "--resume", str(first / "policy.zip")] + tiny
    argv[argv.index("32")] = "48"
    assert distill.main(argv) == 2
    err = capsys.readouterr().err
    assert "env_kwargs.image_size is 32" in err and not (tmp_path / "third").exists()


def test_estimate_check_refuses_a_state_policy(capsys):
    from training import estimate_check

    assert estimate_check.main(["--policy", "sac_state_servo", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "not an image student" in err and "Traceback" not in err


def test_the_pinch_kinematics_match_mujoco_on_a_stepped_arm():
    """The student's own forward kinematics against MuJoCo's pinch site on a physically driven arm
    (random actions): the same position to float precision. Turns red with a wrong chain, axis,
    anchor or proprio column."""
    env = make_env(ENV_ID, {"obs_mode": "state+rgb", "image_size": 16, "time_feature": True}, monitor=False)
    try:
        chain = distill_labels.student_arm_chain(env)
        fk = PinchKinematics(chain)
        env.action_space.seed(4)
        obs, _ = env.reset(seed=4)
        u = env.unwrapped
        scratch = mujoco.MjData(u.model)
        rows, pinch = [], []
        for _ in range(25):
            obs, *_ = env.step(env.action_space.sample())
            rows.append(student_obs(obs)["proprio"])
            # MuJoCo's kinematics at the observed joint angles (the state's pinch_pos is one physics
            # step older: mj_step computes positions before it integrates).
            scratch.qpos[:] = u.data.qpos
            scratch.qpos[u.arm_qpos] = obs["state"][OBS_LAYOUT["qpos"]]
            mujoco.mj_kinematics(u.model, scratch)
            pinch.append(scratch.site_xpos[u.pinch_id].copy())
    finally:
        env.close()
    got = fk(th.as_tensor(np.stack(rows), dtype=th.float32)).numpy()
    assert np.ptp(np.stack(pinch), axis=0).max() > 0.05  # the arm did move
    np.testing.assert_allclose(got, np.stack(pinch), atol=1e-5)  # float32


def test_the_object_estimate_reads_the_image_only():
    """The cup's and glass's estimates do not change when the proprioception does (no path for the
    arm's pose, which follows the cup in the expert's data, to stand in for the image), while the
    pinch and the relative vectors follow the joints."""
    ext = _estimator()
    idx = POUR_STATE_INDEX
    rng = np.random.default_rng(5)
    image = th.rand(1, 3, 32, 32)
    est = []
    for _ in range(2):
        prop = th.as_tensor(rng.normal(size=(1, len(idx.proprio))), dtype=th.float32)
        with th.no_grad():
            est.append(ext.estimate({"image": image, "proprio": prop, "time": th.rand(1, 1)})[0].numpy())
    slot = {i: k for k, i in enumerate(idx.estimated)}
    for field in ("cup_pos", "glass_pos", "cup_quat", "fractions"):
        cols = [slot[i] for i in range(OBS_LAYOUT[field].start, OBS_LAYOUT[field].stop)]
        np.testing.assert_array_equal(est[0][cols], est[1][cols])
    for field in ("pinch_pos", "pinch_to_grasp"):
        cols = [slot[i] for i in range(OBS_LAYOUT[field].start, OBS_LAYOUT[field].stop)]
        assert np.abs(est[0][cols] - est[1][cols]).max() > 1e-3


def test_the_pinch_kinematics_follow_hinges_with_offset_anchors():
    """A two-hinge chain whose joints sit off their bodies' origins, tilted axes and body
    rotations, against MuJoCo's kinematics at random angles. Turns red if the anchor is ignored."""
    xml = """<mujoco><worldbody><body pos="0.1 0 0.2" quat="0.9 0.1 0.3 0">
      <joint name="a" type="hinge" axis="0 1 1" pos="0.05 0 0.02"/><geom size="0.01"/>
      <body pos="0.2 0.05 0" euler="0.3 0 0.5"><joint name="b" type="hinge" axis="1 0 0" pos="0 0.04 0.03"/>
        <geom size="0.01"/><site name="pinch" pos="0.1 0.02 -0.03" quat="1 0 0 0"/></body>
    </body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    fk = PinchKinematics(arm_chain_of(m, {0: 1, 1: 0}))  # proprio column 1 drives joint a, column 0 joint b
    rng = np.random.default_rng(6)
    q = rng.uniform(-2, 2, size=(8, 2))
    want = []
    for qa, qb in q:
        d.qpos[:] = [qa, qb]
        mujoco.mj_kinematics(m, d)
        want.append(d.site_xpos[0].copy())
    got = fk(th.as_tensor(q[:, ::-1].copy(), dtype=th.float32)).numpy()
    np.testing.assert_allclose(got, np.stack(want), atol=1e-5)
    with pytest.raises(ValueError, match="not in the proprio"):
        arm_chain_of(m, {0: 0})


def test_the_relative_vectors_are_the_envs():
    """From the state's own pinch, cup pose and glass position, the env's two relative vectors, on
    the expert's steps (the cup grasped and tilted included)."""
    env = make_env(ENV_ID, {"obs_mode": "state", "controller": "servo"}, monitor=False)
    expert = PourExpert("servo")
    try:
        obs, _ = env.reset(seed=7)
        plan, states = None, []
        for t in range(400):
            a, plan = expert.predict(obs, state=plan, episode_start=np.array([t == 0]))
            obs, *_ = env.step(a)
            states.append(obs)
    finally:
        env.close()
    s = th.as_tensor(np.stack(states))
    got = relative_vectors(**{f: s[:, OBS_LAYOUT[f]] for f in ("pinch_pos", "cup_pos", "cup_quat", "glass_pos")})
    up = 1 - 2 * (s[:, OBS_LAYOUT["cup_quat"].start + 1] ** 2 + s[:, OBS_LAYOUT["cup_quat"].start + 2] ** 2)
    tilt = np.degrees(np.arccos(np.clip(up.numpy(), -1, 1)))
    assert tilt.max() > 60  # the cup was poured
    for f in ("pinch_to_grasp", "cup_mouth_to_glass"):
        # 0.1 mm: the glass, taken upright here, leans by hundredths of a mm when the cup touches it.
        np.testing.assert_allclose(got[f].numpy(), s[:, OBS_LAYOUT[f]].numpy(), atol=1e-4)


def test_layout_scenes_vary_the_objects_and_sweep_the_arm():
    """Each layout scene is a new layout (the cup elsewhere), its arm moves away from home during
    the sweep, and the grasped share follows --layout-grasped (all or none here)."""
    kw = EnvSpec(ENV_ID, obs_mode="state+rgb", env_kwargs={"image_size": 16}, time_feature=True)
    ds = distill_data.collect_layouts(kw, layouts=4, steps=10, every=5, grasped=0.0, seed=11, progress=False)
    assert ds.images.shape == (12, 16, 16, 3) and list(ds.episode) == [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3]
    cup = ds.teacher[:, OBS_LAYOUT["cup_pos"]]
    assert np.linalg.norm(cup[0] - cup[3]) > 0.01  # another scene, another cup position
    q = ds.teacher[:, OBS_LAYOUT["qpos"]]
    assert np.abs(q[2] - q[0]).max() > 0.1  # 10 steps of one random action
    gap = ds.teacher[:, OBS_LAYOUT["pinch_to_grasp"]]
    assert np.linalg.norm(gap[0::3], axis=1).min() > 0.05  # none starts in the gripper
    held = distill_data.collect_layouts(kw, layouts=2, steps=0, every=1, grasped=1.0, seed=11, progress=False)
    assert np.linalg.norm(held.teacher[:, OBS_LAYOUT["pinch_to_grasp"]], axis=1).max() < 0.02


def test_the_camera_projection_lands_on_the_rendered_objects():
    """The anchor targets against MuJoCo's own segmentation render of the overview camera: the
    projected centres of the cup and the glass fall within 2 px of their silhouettes' centroids
    (160 px image), on several layouts. Turns red with a wrong axis sign, field of view or aspect."""
    size = 160
    env = make_env(ENV_ID, {"obs_mode": "state", "image_size": size}, monitor=False)
    u = env.unwrapped
    renderer = mujoco.Renderer(u.model, size, size)
    renderer.enable_segmentation_rendering()
    try:
        proj = distill_labels.camera_projection(env, "overview")
        assert proj is not None and distill_labels.camera_projection(env, "wrist_cam") is None
        for seed in (1, 2, 3):
            obs, _ = env.reset(seed=seed)
            renderer.update_scene(u.data, camera="overview")
            seg = renderer.render()
            teacher = np.append(obs, 1.0)[None].astype(np.float32)
            want = distill_labels.anchor_targets(proj, teacher)[0]
            for k, body in enumerate((u.cup_id, u.glass_id)):
                geoms = np.flatnonzero(u.model.geom_bodyid == body)
                mask = np.isin(seg[..., 0], geoms) & (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM)
                rows, cols = np.nonzero(mask)
                assert len(rows) > 20
                centroid = np.array([(cols.mean() + 0.5) / size * 2 - 1, (rows.mean() + 0.5) / size * 2 - 1])
                assert np.abs(want[k] - centroid).max() < 2 * 2 / size, (seed, k, want[k], centroid)
    finally:
        renderer.close()
        env.close()


def test_the_anchor_loss_puts_the_first_keypoints_on_the_objects():
    """On synthetic images with two bright squares at known places, the anchor loss moves the two
    anchor keypoints onto them; with the anchor weight at 0 they stay where they start."""
    idx = POUR_STATE_INDEX
    rng = np.random.default_rng(8)
    n = 400
    pos = rng.uniform(-0.6, 0.6, size=(n, 2, 2))
    images = np.zeros((n, 32, 32, 3), dtype=np.uint8)
    for i in range(n):
        for k, colour in ((0, (255, 0, 0)), (1, (0, 255, 0))):
            c, r = ((pos[i, k] + 1) / 2 * 32).astype(int)
            images[i, max(r - 2, 0):r + 2, max(c - 2, 0):c + 2] = colour
    teacher = np.zeros((n, idx.dim), np.float32)
    teacher[:, OBS_LAYOUT["cup_quat"].start] = 1.0
    ds = distill_data.Dataset(images=images, teacher=teacher, actions=np.zeros((n, 7), np.float32),
                         episode=np.arange(n) // 10)
    anchors = pos.astype(np.float32)

    def error(ext) -> float:
        with th.no_grad():
            _, kp = ext.estimate_with_anchors(distill_fits._obs_tensor(ds, np.arange(300, 400), idx))
        return float((kp - th.from_numpy(anchors[300:400])).abs().mean())

    errs = []
    for weight in (10.0, 0.0):
        th.manual_seed(0)
        ext = _estimator(32)
        before = error(ext)
        distill_fits.fit_estimator(ext, ds, np.arange(300), epochs=30, batch_size=50, lr=3e-3, index=idx, progress=False,
                              anchors=anchors, anchor_weight=weight)
        errs.append((before, error(ext)))
    (before, after), (_, unanchored) = errs
    assert after < 0.3 * before and after < 0.1, errs
    assert unanchored > 2 * after, errs


def test_the_anchor_lift_inverts_the_camera_projection():
    """Points standing on the table, projected through the overview camera and lifted back from
    their image positions, land where they were (the two are written independently)."""
    env = make_env(ENV_ID, {"obs_mode": "state", "image_size": 84}, monitor=False)
    try:
        proj = distill_labels.camera_projection(env, "overview")
    finally:
        env.close()
    lift = AnchorLift(proj.rows())
    rng = np.random.default_rng(9)
    bottom = np.c_[rng.uniform(0.2, 0.55, 20), rng.uniform(-0.4, 0.4, 20), np.zeros(20)]
    for height in (CUP_HEIGHT / 2, GLASS_HEIGHT / 2):
        uv = proj.project(bottom + [0.0, 0.0, height])
        got = lift(th.as_tensor(uv, dtype=th.float32), height).numpy()
        np.testing.assert_allclose(got, bottom, atol=1e-5)


def test_bilinear_cells_weigh_the_four_cells_around_a_point():
    w = distill_fits._bilinear_cells(np.array([[[-1.0, -1.0], [0.0, 0.25], [1.0, 1.0]]]), (5, 5))
    assert w.shape == (1, 3, 25) and np.allclose(w.sum(-1), 1.0)
    assert w[0, 0, 0] == 1.0 and w[0, 2, 24] == 1.0  # the corners' cells
    # (0, 0.25) is the centre column, halfway between rows 2 and 3 of five: half on each.
    assert w[0, 1, 2 * 5 + 2] == pytest.approx(0.5) and w[0, 1, 3 * 5 + 2] == pytest.approx(0.5)


#: Whether the shipped image student remembers the reset image (the refusal below is of the other setting).
_SHIPPED = json.loads((POLICY_DIR / "bc_rgb_servo.json").read_text())
_SHIPPED_FIRST = bool(_SHIPPED["env_kwargs"].get("first_image", False))
#: The shipped student's held-cup options, repeated so that a resume of it gets as far as the check under test.
_SHIPPED_HELD = [flag for name, flag in (("held_cup", "--held-cup"), ("held_full", "--held-full"))
                 if _SHIPPED["distill"].get(name, False)]


@pytest.mark.parametrize("argv, message", [
    (["--keypoints", "1"], "--keypoints must be >= 2"),
    (["--anchor-weight", "-1"], "--anchor-weight must be >= 0"),
    (["--layout-every", "0"], "--layout-every must be >= 1"),
    (["--resume", "training/policies/bc_rgb_servo.zip", "--image-size", "84"], "env_kwargs.image_size is 112"),
    (["--resume", "training/policies/bc_rgb_servo.zip", "--image-size", "112"] + _SHIPPED_HELD
     + ([] if _SHIPPED_FIRST else ["--first-image"]), f"env_kwargs.first_image is {_SHIPPED_FIRST}"),
    (["--resume", "training/policies/bc_rgb_servo.zip", "--image-size", "112"]
     + ([] if _SHIPPED_HELD else ["--held-cup"]), f"distill.held_cup is {bool(_SHIPPED_HELD)}"),
    (["--resume", "training/policies/bc_rgb_servo.zip", "--image-size", "112", "--joint-sensor", "dynamixel"]
     + _SHIPPED_HELD + (["--first-image"] if _SHIPPED_FIRST else []), "env_kwargs.joint_sensor is 'exact'"),
    (["--resume", "training/policies/bc_rgb_servo.zip", "--image-size", "112", "--head-init",
      "training/policies/sac_state_servo.zip"], "contradict"),
    (["--grasp-weight", "0"], "--grasp-weight must be > 0"),
    (["--grasp-weight", "3"], "needs --estimator-fraction < 1"),
])
def test_check_request_refuses_before_any_env_starts(tmp_path, argv, message):
    """The request check alone (no env, no training), so that a broken refusal fails fast here."""
    with pytest.raises(ValueError, match=message):
        distill_request.check_request(distill.parse_args(["--out", str(tmp_path / "run")] + argv))


def test_the_grasp_moment_is_the_expert_closing_on_the_cup():
    """Frames marked as the grasp: none at home, a contiguous stretch while the pinch is at the
    cup on the table, none once the cup is lifted to pour (the expert drives, MuJoCo steps)."""
    env = gym.make(ENV_ID, obs_mode="state", controller="servo")
    expert, st = PourExpert(controller="servo"), None
    obs, _ = env.reset(seed=6000)
    rows = []
    for t in range(400):
        rows.append(obs)
        action, st = expert.predict(obs, state=st, episode_start=np.array([t == 0]))
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            break
    env.close()
    teacher = np.asarray(rows, dtype=np.float32)
    mask = distill_labels.grasp_moment(teacher)
    hits = np.flatnonzero(mask)
    assert not mask[0] and len(hits) >= 10
    assert np.all(np.diff(hits) == 1)  # one stretch
    after = teacher[hits[-1] + 1:]
    lifted = after[:, OBS_LAYOUT["cup_pos"]][:, 2] - after[:, OBS_LAYOUT["glass_pos"]][:, 2]
    assert lifted.max() > distill_labels.GRASP_LIFT  # the cup rose after the stretch
    near = np.linalg.norm(teacher[hits][:, OBS_LAYOUT["pinch_to_grasp"]], axis=1)
    assert near.max() < distill_labels.GRASP_NEAR


def test_weighted_epochs_draw_the_heavier_frames_more_often():
    drawn: list[np.ndarray] = []
    p = th.nn.Parameter(th.zeros(1))

    def loss_of(idx):
        drawn.append(idx)
        return (p ** 2).sum() + 1.0

    pool = np.arange(1000)
    weights = np.where(pool < 100, 4.0, 1.0)
    for w in (None, weights):
        drawn.clear()
        minibatch_fit([p], pool, loss_of, epochs=5, batch_size=50, lr=1e-3, fraction=0.2,
                      desc="t", progress=False, weights=w)
        got = np.concatenate(drawn)
        assert len(got) == 5 * 200 and all(len(np.unique(d)) == len(d) for d in drawn)
        share = np.mean(got < 100)
        # Uniform: a tenth; weighted 4:1, 400 of 1300 weight units (without replacement, a bit less).
        assert (0.05 < share < 0.15) if w is None else (0.24 < share < 0.34), share


def test_select_stage_takes_the_best_and_the_later_on_a_tie():
    rows = [{"stage": "expert"}, {"stage": "bc", "eval_success": 0.6}, {"stage": "dagger1", "eval_success": 0.7},
            {"stage": "dagger2", "eval_success": 0.7}]
    assert distill_run.select_stage(rows) == "dagger2"
    rows[2]["eval_success"] = 0.8
    assert distill_run.select_stage(rows) == "dagger1"
    assert distill_run.select_stage([{"stage": "bc"}]) is None


def test_dagger_stages_are_scored_and_the_best_one_is_shipped(tmp_path, monkeypatch):
    """With DAgger and an evaluation every fit stage is saved and scored; the policy is the best
    stage's student, not the last one's (scores forced here: the first stage wins)."""
    scores = iter([1.0, 0.0])
    monkeypatch.setattr(distill_run, "_evaluate", lambda model, meta, req, env: {"success_rate": next(scores)})
    out = tmp_path / "run"
    req = distill.parse_args(["--out", str(out), "--episodes", "2", "--image-size", "32", "--estimator-epochs", "1",
                              "--head-epochs", "1", "--keypoints", "8", "--eval-episodes", "1", "--n-envs", "1",
                              "--estimator-fraction", "0.5", "--grasp-weight", "3", "--dagger-iterations", "1",
                              "--dagger-episodes", "1", "--dagger-epochs", "1", "--no-progress"])
    res = distill_run.run_distill(req)
    meta = load_policy(out / "policy.zip").meta
    assert meta["selected_stage"] == "bc" and res.eval["success_rate"] == 1.0
    assert [s.get("eval_success") for s in meta["stages"]] == [None, 1.0, 0.0]
    shipped = load_policy(out / "policy.zip").model.policy.state_dict()
    for name, same in (("bc", True), ("dagger1", False)):
        stage = load_policy(out / f"stage_{name}.zip").model.policy.state_dict()
        assert all(th.equal(shipped[k], stage[k]) for k in shipped) == same, name
