"""The image student's held cup (``StateEstimator(held_cup=...)``, ``distill --held-cup``): the grasp
measured on the expert's episodes, the gate from the gripper's proprioception, and the cup placed by
the pinch's kinematics, each against MuJoCo's own cup pose on physically stepped arms."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from envs.expert import PourExpert
from envs.pour_env import GRASP_HEIGHT, OBS_LAYOUT, PROPRIO_LAYOUT
from training import distill
from training.imitation import distill_data, distill_fits, distill_labels, distill_request, distill_run
from training.image_policy import (HELD_GAP, POUR_STATE_INDEX, PinchKinematics, StateEstimator, held_gate, quat_z_axis,
                                   student_obs, swing_quaternion)
from training.rl.vec import make_env

th.set_num_threads(1)
ENV_ID = "envs:ViperXPour-v0"
IMAGE = 16
FULL_BELOW = 0.6  # rad: a tilt the held-cup episode below passes


def _expert_episode(seed: int) -> tuple[np.ndarray, np.ndarray, list[list[float]]]:
    """One expert episode in ``"state+rgb"`` with the time feature: the teacher vectors (N, D), the
    env's own ``grasped`` flag per step (N,), and the student's arm chain."""
    env = make_env(ENV_ID, {"obs_mode": "state+rgb", "image_size": IMAGE, "time_feature": True}, monitor=False)
    expert, plan = PourExpert("servo"), None
    try:
        chain = distill_labels.student_arm_chain(env)
        obs, _ = env.reset(seed=seed)
        teacher, grasped = [], []
        for t in range(400):
            a, plan = expert.predict(obs["state"], state=plan, episode_start=np.array([t == 0]))
            obs, _, term, trunc, info = env.step(a)
            teacher.append(np.concatenate([obs["state"], obs["time"]]))
            grasped.append(bool(info["grasped"]))
            if term or trunc:
                break
    finally:
        env.close()
    return np.stack(teacher), np.array(grasped), chain


@pytest.fixture(scope="module")
def expert_episode():
    return _expert_episode(6000)


@pytest.fixture(scope="module")
def expert_episodes(expert_episode):
    """Six expert episodes (seeds 6000-6005): the teacher rows in time order and their episode ids."""
    eps = [expert_episode[0]] + [_expert_episode(seed)[0] for seed in range(6001, 6006)]
    return np.concatenate(eps), np.concatenate([np.full(len(e), k) for k, e in enumerate(eps)])


def _estimator(chain: list[list[float]], held_cup: list[float] | None,
               full_below: float | None = None) -> StateEstimator:
    idx = POUR_STATE_INDEX
    space = gym.spaces.Dict({"image": gym.spaces.Box(0, 255, (3, IMAGE, IMAGE), np.uint8),
                             "proprio": gym.spaces.Box(-np.inf, np.inf, (len(idx.proprio),), np.float32),
                             "time": gym.spaces.Box(0.0, 1.0, (1,), np.float32)})
    th.manual_seed(0)
    return StateEstimator(space, state_mean=[0.0] * idx.dim, state_var=[1.0] * idx.dim, proprio=list(idx.proprio),
                          time=idx.time, estimated=list(idx.estimated), arm_chain=chain, keypoints=4,
                          held_cup=held_cup, full_below=full_below)


def test_the_gate_says_held_where_the_env_says_grasped(expert_episode):
    """From the pad gap and the gripper command alone, the frames where both pads touch the cup
    (MuJoCo's contacts): none while the gripper is open, nearly all once it holds."""
    teacher, grasped, _ = expert_episode
    gate = held_gate(th.as_tensor(teacher[:, list(POUR_STATE_INDEX.proprio)])).numpy()
    assert grasped.sum() > 100  # the expert held the cup for a good part of the episode
    open_ = teacher[:, OBS_LAYOUT["gripper_cmd"].start] > 0
    assert not gate[open_].any()
    assert (gate == grasped).mean() > 0.97
    # The gripper closed on nothing (at home, away from the cup): the pads meet, the gate stays off.
    env = make_env(ENV_ID, {"obs_mode": "rgb", "image_size": IMAGE, "time_feature": True}, monitor=False)
    try:
        env.reset(seed=1)
        for _ in range(15):
            obs, *_ = env.step(np.concatenate([np.zeros(6), [-1.0]]))
    finally:
        env.close()
    assert obs["proprio"][POUR_STATE_INDEX.proprio.index(OBS_LAYOUT["gripper_cmd"].start)] < 0
    assert not held_gate(th.as_tensor(obs["proprio"][None])).any()


def test_the_measured_grasp_is_the_experts(expert_episode):
    """The expert closes the pads at the cup's grasp point, GRASP_HEIGHT up its axis, with the hand's
    z axis along the cup's: the measured grasp says so to millimetres. With no held frames the
    measurement is refused, naming the option."""
    teacher, _, chain = expert_episode
    pose = np.array(distill_labels.held_cup_pose(teacher, chain))
    np.testing.assert_allclose(pose[:3], [0.0, 0.0, -GRASP_HEIGHT], atol=0.006)
    assert pose[5] > np.cos(np.radians(3.0)) and abs(np.linalg.norm(pose[3:]) - 1) < 1e-9
    # A cup that slipped out of the hand (moved 10 cm, the gripper still closed on the gap) in most of
    # the held frames does not move the measured grasp: only frames with the pinch at the grasp count.
    slipped = teacher.copy()
    rows = np.flatnonzero(held_gate(th.as_tensor(teacher[:, list(POUR_STATE_INDEX.proprio)])).numpy())
    moved = rows[: int(0.6 * len(rows))]
    for f in ("cup_pos", "pinch_to_grasp"):
        slipped[moved, OBS_LAYOUT[f].start] += 0.1
    np.testing.assert_allclose(distill_labels.held_cup_pose(slipped, chain), pose, atol=0.006)
    with pytest.raises(ValueError, match="--held-cup: only 0 expert frames"):
        distill_labels.held_cup_pose(teacher[:50], chain)  # the expert has not reached the cup yet


def test_the_held_cup_follows_the_hand_as_mujoco_moves_it(expert_episode):
    """An episode that starts with the cup in the hand; arm motions with the gripper closed move it
    and the wrist tilts it. The estimator, given the grasp measured on the expert's episode, places the cup
    where MuJoCo has it (position and axis) at every step: the kinematics compose the hand's turn
    with the grasp. Where the gate is off (the gripper opened) the cup comes from the image branch."""
    _, _, chain = expert_episode
    teacher, _, _ = expert_episode
    held_cup = distill_labels.held_cup_pose(teacher, chain)
    env = make_env(ENV_ID, {"obs_mode": "state+rgb", "image_size": IMAGE, "time_feature": True,
                            "start_grasped_prob": 1.0}, monitor=False)
    try:
        ext, plain = _estimator(chain, held_cup), _estimator(chain, None)
        full = _estimator(chain, held_cup, full_below=FULL_BELOW)
        obs, _ = env.reset(seed=11)
        rng = np.random.default_rng(11)
        rows, cup_pos, cup_up = [], [], []
        u = env.unwrapped
        for _ in range(30):
            # Random shoulder and elbow motions; the wrist turns the hand as the expert does to pour.
            a = np.concatenate([rng.uniform(-0.6, 0.6, 4), [0.5, 1.0], [-1.0]])
            obs, *_ = env.step(a)
            rows.append(student_obs(obs))
            cup_pos.append(u.data.xpos[u.cup_id].copy())
            cup_up.append(u.data.xmat[u.cup_id].reshape(3, 3)[:, 2].copy())
        opening = env.step(np.concatenate([np.zeros(6), [1.0]]))[0]
        opened = opening
        for _ in range(8):
            opened = env.step(np.concatenate([np.zeros(6), [1.0]]))[0]
    finally:
        env.close()
    batch = {k: th.as_tensor(np.stack([r[k] for r in rows])) for k in ("proprio", "time")}
    batch["image"] = th.rand(len(rows), 3, IMAGE, IMAGE)
    slot = {i: k for k, i in enumerate(POUR_STATE_INDEX.estimated)}
    cols = {f: [slot[i] for i in range(OBS_LAYOUT[f].start, OBS_LAYOUT[f].stop)] for f in ("cup_pos", "cup_quat")}
    with th.no_grad():
        est = ext.estimate(batch).numpy()  # mean 0, var 1: the estimate is in metres already
    assert held_gate(batch["proprio"]).all()
    up = np.stack(cup_up)
    assert np.degrees(np.arccos(up[:, 2])).max() > 45  # the hand tilted the cup
    # 6 mm: the grasped start seats the cup a few mm off the expert's grasp (a wrong turn of the grasp
    # would put it centimetres off at these tilts).
    np.testing.assert_allclose(est[:, cols["cup_pos"]], np.stack(cup_pos), atol=0.006)
    est_up = quat_z_axis(th.as_tensor(est[:, cols["cup_quat"]])).numpy()
    assert np.degrees(np.arccos(np.clip((est_up * up).sum(1), -1, 1))).max() < 3.0
    # With full_below: all the liquid in the cup while it is tilted less, the image's estimate beyond.
    full.load_state_dict(ext.state_dict(), strict=False)
    with th.no_grad():
        got = full.estimate(batch).numpy()[:, [slot[i] for i in range(OBS_LAYOUT["fractions"].start,
                                                                       OBS_LAYOUT["fractions"].stop)]]
    low = np.arccos(up[:, 2]) < FULL_BELOW - 0.02
    high = np.arccos(up[:, 2]) > FULL_BELOW + 0.02
    assert low.sum() >= 5 and high.sum() >= 5
    np.testing.assert_allclose(got[low], np.tile([0.0, 1.0, 0.0], (low.sum(), 1)), atol=1e-6)
    fr = [slot[i] for i in range(OBS_LAYOUT["fractions"].start, OBS_LAYOUT["fractions"].stop)]
    np.testing.assert_array_equal(got[high], est[high][:, fr])
    # The gripper commanded open lets go of the cup while its pads still stand the cup's width apart.
    first = th.as_tensor(student_obs(opening)["proprio"][None])
    assert HELD_GAP[0] < float(first[0, PROPRIO_LAYOUT["gripper_gap"].start]) < HELD_GAP[1]
    assert not held_gate(first).any()
    # The gripper open: the gate is off and the cup is the image branch's, as without held_cup.
    one = {k: th.as_tensor(v[None]) for k, v in student_obs(opened).items()}
    one["image"] = batch["image"][:1]
    assert not held_gate(one["proprio"]).any()
    plain.load_state_dict(ext.state_dict(), strict=False)
    with th.no_grad():
        np.testing.assert_array_equal(ext.estimate(one).numpy(), plain.estimate(one).numpy())


def test_the_pose_rotation_is_mujocos_site_frame(expert_episode):
    """PinchKinematics.pose's rotation is the pinch site's frame: its z axis is the cup's axis while
    the expert holds and pours (MuJoCo's cup body, to the grasp's few degrees)."""
    teacher, grasped, chain = expert_episode
    with th.no_grad():
        _, rot = PinchKinematics(chain).pose(th.as_tensor(teacher[grasped][:, list(POUR_STATE_INDEX.proprio)]))
    up = quat_z_axis(th.as_tensor(teacher[grasped][:, OBS_LAYOUT["cup_quat"]])).numpy()
    assert np.degrees(np.arccos(up[:, 2])).max() > 60  # it poured
    cos = (rot.numpy()[:, :, 2] * up).sum(1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 8.0


def test_swing_quaternion_turns_z_onto_the_axis_without_a_twist():
    rng = np.random.default_rng(3)
    axis = rng.normal(size=(50, 3))
    axis[:, 2] = np.abs(axis[:, 2]) - 0.3  # tilts past 90 degrees included
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    q = swing_quaternion(th.as_tensor(axis))
    np.testing.assert_allclose(quat_z_axis(q).numpy(), axis, atol=1e-6)
    np.testing.assert_allclose(q.norm(dim=1).numpy(), 1.0, atol=1e-6)
    assert (q[:, 3] == 0).all()  # no turn about the world's z axis
    np.testing.assert_allclose(swing_quaternion(th.tensor([[0.0, 0.0, 1.0]])).numpy(), [[1, 0, 0, 0]])


@pytest.mark.parametrize("held_cup", [[0.0, 0.0, -0.05], [0.0, 0.0, -0.05, 0.0, 0.0, 0.0],
                                      [np.nan, 0.0, -0.05, 0.0, 0.0, 1.0]])
def test_a_bad_grasp_is_refused(held_cup, expert_episode):
    with pytest.raises(ValueError, match="held_cup must be 6 finite numbers"):
        _estimator(expert_episode[2], held_cup)


def test_a_held_cup_run_ships_its_grasp_and_evaluate_loads_it(tmp_path, capsys, monkeypatch):
    """``distill --held-cup --held-full --head-on state``: the grasp and the pour onset measured on the
    run's expert episodes go into the student (and its metadata), the head is cloned on the state, the zip loads in evaluate; resuming it without the option is refused."""
    from training import evaluate
    from training.policy_io import load_policy

    out = tmp_path / "run"
    tiny = ["--episodes", "5", "--image-size", "32", "--estimator-epochs", "1", "--head-epochs", "1",
            "--keypoints", "8", "--eval-episodes", "0", "--n-envs", "2", "--no-progress"]
    seen = []
    real = distill_fits.head_features
    monkeypatch.setattr(distill_run, "head_features", lambda *a: seen.append(a[-1]) or real(*a))
    assert distill.main(["--out", str(out), "--held-cup", "--held-full", "--head-on", "state"] + tiny) == 0
    assert seen == ["state"]  # the head was cloned on the privileged state
    policy = load_policy(out / "policy.zip")
    ext = policy.model.actor.features_extractor
    measured = policy.meta["stages"][0]["held_cup"]
    assert ext.held and len(measured) == 6
    onset = policy.meta["stages"][0]["full_below_rad"]
    assert np.radians(45) < onset < np.radians(75) and ext.full_cos == pytest.approx(np.cos(onset))
    np.testing.assert_allclose(ext.held_offset.numpy(), measured[:3], atol=1e-7)
    np.testing.assert_allclose(measured[:3], [0.0, 0.0, -GRASP_HEIGHT], atol=0.008)
    # It loads and acts in evaluate; 40 steps are enough for that (the time feature follows the limit).
    res = evaluate.evaluate_policy_file(out / "policy.zip", episodes=1, seed=10000, env_extra={"max_episode_steps": 40})
    assert res["n_episodes"] == 1 and res["episode_length"]["max"] == 40
    capsys.readouterr()
    assert distill.main(["--out", str(tmp_path / "again"), "--resume", str(out / "policy.zip")] + tiny) == 2
    err = capsys.readouterr().err
    assert "distill.held_cup is True" in err and "--held-cup" in err and not (tmp_path / "again").exists()


def test_the_pour_onset_is_where_the_liquid_starts_to_leave(expert_episodes):
    """Measured on five expert episodes, the onset tilt holds on a sixth (MuJoCo's particles): the
    held cup is tilted less than it for most of the time before the pour, which starts (the first
    liquid leaves the cup) within 15 degrees above it. Too few
    pouring episodes are refused, naming the option."""
    teacher, episode = expert_episodes
    onset = distill_labels.pour_onset_tilt(teacher[episode < 5], episode[episode < 5])
    last = teacher[episode == 5]
    q = last[:, OBS_LAYOUT["cup_quat"]]
    tilt = np.arccos(np.clip(1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1, 1))
    in_cup = last[:, OBS_LAYOUT["fractions"].start + 1]
    held = held_gate(th.as_tensor(last[:, list(POUR_STATE_INDEX.proprio)])).numpy()
    start = int(np.argmax(in_cup < distill_labels.ONSET_FULL))
    before = held & (np.arange(len(last)) < start)  # held, before the pour (back upright after it, it is empty)
    assert before.sum() > 50 and (tilt[before] < onset).mean() > 0.8
    assert onset < tilt[start] < onset + np.radians(15)
    with pytest.raises(ValueError, match="--held-full: only 4 expert episodes poured"):
        distill_labels.pour_onset_tilt(teacher[episode < 4], episode[episode < 4])


def test_the_pour_onset_is_the_low_end_of_the_episodes_less_a_margin():
    """Five made-up episodes whose cups tilt steadily about x and first lose liquid at 60.5, 62.5, ...,
    68.5 degrees: the onset is their 5th percentile (60.9) less the 5-degree margin."""
    rows, episode = [], []
    for k, first in enumerate([60, 62, 64, 66, 68]):
        tilt = np.radians(np.arange(0.5, 90.0, 1.0))  # half-degree steps: no tie at the thresholds
        t = np.zeros((len(tilt), POUR_STATE_INDEX.dim), np.float32)
        t[:, OBS_LAYOUT["cup_quat"]] = np.stack([np.cos(tilt / 2), np.sin(tilt / 2), 0 * tilt, 0 * tilt], 1)
        t[:, OBS_LAYOUT["fractions"].start + 1] = np.where(np.degrees(tilt) < first, 1.0, 0.9)
        rows.append(t)
        episode.append(np.full(len(t), k))
    onset = distill_labels.pour_onset_tilt(np.concatenate(rows), np.concatenate(episode))
    assert np.degrees(onset) == pytest.approx(60.9 - 5.0, abs=1e-3)


def test_full_below_needs_the_held_cup(expert_episode):
    with pytest.raises(ValueError, match="needs held_cup"):
        _estimator(expert_episode[2], None, full_below=1.0)
    with pytest.raises(ValueError, match="--held-full needs --held-cup"):
        distill_request.check_request(distill.parse_args(["--out", "runs/never", "--held-full"]))


def test_the_head_on_the_state_reads_the_normalised_privileged_state(expert_episode):
    """``--head-on state``: the head's training features are the teacher vector in the student's
    normalisation (what a state policy reads), not the estimate; a bad choice is refused."""
    teacher, _, chain = expert_episode
    rng = np.random.default_rng(0)
    ds = distill_data.Dataset(images=rng.integers(0, 255, (len(teacher), IMAGE, IMAGE, 3), dtype=np.uint8),
                         teacher=teacher.astype(np.float32), actions=np.zeros((len(teacher), 7), np.float32),
                         episode=np.zeros(len(teacher), np.int64))
    idx = POUR_STATE_INDEX
    mean, var = rng.normal(size=idx.dim), rng.uniform(0.5, 2.0, idx.dim)
    space = gym.spaces.Dict({"image": gym.spaces.Box(0, 255, (3, IMAGE, IMAGE), np.uint8),
                             "proprio": gym.spaces.Box(-np.inf, np.inf, (len(idx.proprio),), np.float32),
                             "time": gym.spaces.Box(0.0, 1.0, (1,), np.float32)})
    ext = StateEstimator(space, state_mean=list(mean), state_var=list(var), proprio=list(idx.proprio),
                         time=idx.time, estimated=list(idx.estimated), arm_chain=chain, keypoints=4)
    rows = np.arange(0, len(teacher), 7)
    with th.no_grad():
        state = distill_fits.head_features(ext, ds, rows, idx, "state").numpy()
        est = distill_fits.head_features(ext, ds, rows, idx, "estimate").numpy()
    want = np.clip((teacher[rows] - mean) / np.sqrt(var + 1e-8), -10, 10)
    np.testing.assert_allclose(state, want, rtol=1e-4, atol=1e-4)
    cup = list(range(OBS_LAYOUT["cup_pos"].start, OBS_LAYOUT["cup_pos"].stop))
    assert np.abs(est[:, cup] - want[:, cup]).max() > 0.1  # an untrained estimator is not the state
    np.testing.assert_allclose(est[:, list(idx.proprio)], want[:, list(idx.proprio)], rtol=1e-4, atol=1e-4)
    with pytest.raises(ValueError, match="--head-on 'truth': choose one of estimate, state"):
        distill_request.check_request(distill.parse_args(["--out", "runs/never", "--head-on", "truth"]))
