"""The scripted expert: pours on fixed seeds with both controllers; SB3-style interface; CLI."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the env)
from envs.expert import PourExpert
from envs.expert_runner import main, record_episode, run_episodes
from envs.kinematics import ArmIK, quat_from_yaw_tilt


def test_ik_reaches_a_grasp_pose():
    ik = ArmIK()
    goal = np.array([0.42, 0.15, 0.05])
    quat = quat_from_yaw_tilt(np.arctan2(0.15, 0.42), 0.7)
    q, err = ik.solve(goal, quat, np.array([0, -0.96, 1.16, 0, -0.3, 0]))
    pos, got = ik.fk(q)
    np.testing.assert_allclose(pos, goal, atol=1e-5)
    assert abs(abs(float(np.dot(got, quat))) - 1.0) < 1e-8  # same rotation
    assert err < 1e-5


@pytest.mark.parametrize("controller, seed", [("servo", 4), ("ctc", 2)])
def test_expert_pours_successfully(controller, seed):
    res = run_episodes(1, seed=seed, controller=controller, progress=False)
    ep = res["per_episode"][0]
    assert ep["success"], ep
    assert ep["fraction_in_glass"] >= 0.8 and ep["fraction_outside"] <= 0.1
    if controller == "ctc":
        assert res["tracking_rms_rad"]["max"] < 0.02


def test_predict_is_sb3_shaped_and_batched():
    venv = gym.vector.SyncVectorEnv([lambda: gym.make("ViperXPour-v0") for _ in range(2)])
    obs, _ = venv.reset(seed=[0, 1])
    expert = PourExpert()
    actions, state = expert.predict(obs, None, episode_start=np.array([True, True]))
    assert actions.shape == (2, 7) and actions.dtype == np.float32
    assert np.all(np.abs(actions) <= 1.0)
    assert len(state) == 2 and state[0] is not state[1]
    # The two plans were made for two different cups.
    assert not np.allclose(state[0].segments[2].q, state[1].segments[2].q)
    single, st1 = expert.predict(obs[0])
    assert single.shape == (7,) and len(st1) == 1
    # Passing state back continues the plan; episode_start resets it.
    _, st2 = expert.predict(obs[0], st1)
    assert st2[0] is st1[0] and st2[0].k == 2
    _, st3 = expert.predict(obs[0], st2, episode_start=True)
    assert st3[0] is not st2[0] and st3[0].k == 1
    venv.close()


def test_predict_rejects_wrong_observations():
    expert = PourExpert()
    with pytest.raises(ValueError, match="'state' observation"):
        expert.predict({"image": np.zeros((8, 8, 3)), "proprio": np.zeros(20)})
    with pytest.raises(ValueError, match=r"shape \(42,\)"):
        expert.predict(np.zeros(41))
    with pytest.raises(ValueError, match="unknown controller"):
        PourExpert(controller="pid")


def test_cli_writes_json(tmp_path, capsys):
    path = tmp_path / "expert.json"
    assert main(["--episodes", "1", "--seed", "3", "--controller", "servo", "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert data["n_episodes"] == 1 and data["controller"] == "servo" and data["seeds"] == [3]
    assert {"success_rate", "poured_ml", "spilled_ml", "per_episode", "provenance"} <= set(data)
    assert isinstance(data["success_rate"], float) and 0.0 <= data["success_rate"] <= 1.0
    assert set(data["poured_ml"]) == {"mean", "median", "p90", "p95", "max", "n"}
    assert data["per_episode"][0]["seed"] == 3
    assert "success=" in capsys.readouterr().out


def test_cli_rejects_bad_arguments():
    with pytest.raises(SystemExit):
        main(["--episodes", "0"])
    with pytest.raises(SystemExit):
        main(["--controller", "pid"])


@pytest.mark.parametrize("flag, value, match", [
    ("--json", "missing_folder/x.json", "folder does not exist"),
    ("--json", ".", "must end in .json"),
    ("--video", "x.avi", "must end in .mp4 or .gif"),
    ("--video", "missing_folder/x.mp4", "folder does not exist"),
])
def test_cli_refuses_bad_output_paths_before_any_episode(tmp_path, monkeypatch, capsys, flag, value, match):
    import envs.expert_runner as ex

    monkeypatch.chdir(tmp_path)
    ran = []
    monkeypatch.setattr(ex, "run_episodes", lambda *a, **k: ran.append(1))
    with pytest.raises(SystemExit) as e:
        main(["--episodes", "1", flag, value])
    assert e.value.code == 2 and not ran
    assert match in capsys.readouterr().err
    assert not (tmp_path / "missing_folder").exists()  # no folder made behind the user's back


def test_record_episode_writes_gif_and_still(tmp_path):
    """A GIF of the whole episode (every GIF_STRIDE-th frame: the only ones rendered) that decodes,
    and a mid-pour still (rendered after the episode from the physics saved at its step). Without
    shadows: on llvmpipe the shadow map is most of a frame's cost, and it is no part of what is checked."""
    import imageio.v2 as imageio

    from outputs.video import GIF_STRIDE

    res = record_episode(tmp_path / "pour.gif", seed=1, width=96, height=72, still=tmp_path / "still.png",
                         shadows=False)
    assert (tmp_path / "pour.gif").stat().st_size > 1000
    still = imageio.imread(tmp_path / "still.png")
    assert still.shape == (72, 96, 3)
    assert res["frames"] > 100 and res["is_success"]
    gif = [np.asarray(f)[..., :3].astype(float) for f in imageio.mimread(tmp_path / "pour.gif")]
    assert len(gif) == -(-res["frames"] // GIF_STRIDE) and gif[0].shape == still.shape
    # The still is the pour (this seed's is at step 257, a step the GIF skips), not the episode's
    # start or end: its nearest GIF frame is in the middle half, much nearer than the first and last.
    diffs = [np.abs(f - still).mean() for f in gif]
    k = int(np.argmin(diffs))
    assert len(gif) // 4 < k < 3 * len(gif) // 4 and diffs[k] < 0.5 * min(diffs[0], diffs[-1]), (k, diffs[k])
    with pytest.raises(ValueError, match=r"\.mp4 or \.gif"):
        record_episode(tmp_path / "pour.avi")
    with pytest.raises(ValueError, match="folder does not exist"):
        record_episode(tmp_path / "nope" / "pour.gif")


def test_expert_pours_from_a_grasped_start():
    env = gym.make("ViperXPour-v0", start_grasped_prob=1.0)
    expert = PourExpert()
    obs, info = env.reset(seed=6)
    assert info["start_grasped"]
    state, start, done = None, True, False
    while not done:
        action, state = expert.predict(obs, state, episode_start=start)
        start = False
        obs, _, term, trunc, info = env.step(action)
        done = term or trunc
    assert state[0].segments[0].name == "grasp"  # no approach: the cup was in the hand
    assert info["is_success"], info
    env.close()
