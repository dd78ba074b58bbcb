"""``python -m training.export``: the ONNX graph of a shipped policy acts as the policy does on a
bare env's observations (to 1e-5, on recorded observations) and, run with onnxruntime alone,
pours an episode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import envs  # noqa: F401 - registers the env ids
import training
from training import export

ort = pytest.importorskip("onnxruntime", reason="the export extra (onnx, onnxruntime) is not installed")
th.set_num_threads(1)


def _recorded(policy, env_kwargs: dict, steps: int, seed: int = 10000) -> tuple[list, np.ndarray]:
    """The bare env's observations of ``steps`` steps driven by ``policy``, and its actions."""
    env = gym.make("ViperXPour-v0", **env_kwargs)
    obs_list, actions = [], []
    try:
        obs, _ = env.reset(seed=seed)
        policy.reset()
        for _ in range(steps):
            a, _ = policy.predict(obs)
            obs_list.append(obs)
            actions.append(a)
            obs, *_ = env.step(a)
    finally:
        env.close()
    return obs_list, np.array(actions)


def test_the_state_graph_is_the_policy_and_pours_with_onnxruntime_alone(tmp_path):
    out = tmp_path / "state.onnx"
    assert export.main(["--policy", "sac_state_servo", "--out", str(out)]) == 0
    policy = training.load_policy("sac_state_servo")
    obs_list, actions = _recorded(policy, {}, 120)
    sess = ort.InferenceSession(str(out))
    assert [i.name for i in sess.get_inputs()] == ["obs", "step"]
    batch = {"obs": np.stack(obs_list).astype(np.float32), "step": np.arange(120, dtype=np.float32)[:, None]}
    np.testing.assert_allclose(sess.run(["action"], batch)[0], actions, atol=1e-5)  # a batch of 120 at once
    # One episode driven by the graph alone.
    env = gym.make("ViperXPour-v0")
    try:
        obs, _ = env.reset(seed=10001)
        done, t = False, 0
        while not done:
            a = sess.run(["action"], {"obs": obs[None].astype(np.float32), "step": np.array([[t]], np.float32)})[0][0]
            obs, _, term, trunc, info = env.step(a)
            done, t = term or trunc, t + 1
    finally:
        env.close()
    assert info["is_success"], info


def test_the_image_graph_is_the_policy_on_recorded_frames(tmp_path):
    out = tmp_path / "rgb.onnx"
    assert export.main(["--policy", "bc_rgb_servo", "--out", str(out)]) == 0
    policy = training.load_policy("bc_rgb_servo")
    obs_list, actions = _recorded(policy, policy.env_kwargs, 30)
    sess = ort.InferenceSession(str(out))
    got = [sess.run(["action"], {"image": o["image"][None], "proprio": o["proprio"][None].astype(np.float32),
                                 "step": np.array([[t]], np.float32)})[0][0] for t, o in enumerate(obs_list)]
    np.testing.assert_allclose(np.array(got), actions, atol=1e-5)


def test_an_existing_file_is_never_overwritten(tmp_path, capsys):
    out = tmp_path / "mine.onnx"
    out.write_text("keep")
    with pytest.raises(SystemExit) as exc:
        export.main(["--policy", "sac_state_servo", "--out", str(out)])
    assert exc.value.code == 2 and out.read_text() == "keep" and "never overwrites" in capsys.readouterr().err
