"""training.graft: an image student's estimator under a state policy's actor acts exactly as the
state policy does on the student's own (de-normalised) estimate."""

from __future__ import annotations

import numpy as np
import torch as th

from training import distill, graft
from training.policy_io import POLICY_DIR, load_policy
from training.env_spec import EnvSpec

th.set_num_threads(1)
STATE = POLICY_DIR / "sac_state_servo.zip"


def test_the_graft_acts_as_the_state_policy_on_the_students_estimate(tmp_path, capsys):
    out = tmp_path / "run"
    tiny = ["--episodes", "1", "--image-size", "32", "--estimator-epochs", "1", "--head-epochs", "1",
            "--keypoints", "8", "--eval-episodes", "0", "--n-envs", "1", "--no-progress"]
    assert distill.main(["--out", str(out), "--no-lift"] + tiny) == 0
    student, state = load_policy(out / "policy.zip"), load_policy(STATE)
    ext = student.model.actor.features_extractor
    seen = []
    ext.register_forward_hook(lambda m, a, o: seen.append(o.detach()))
    std, mean = ext.std.numpy().copy(), ext.mean.numpy().copy()
    grafted = graft.graft_head(student=out / "policy.zip", head=STATE)
    env = EnvSpec.from_meta(student.meta).make(monitor=False)
    try:
        obs, _ = env.reset(seed=3)
        for _ in range(5):
            seen.clear()
            student.model.predict(obs, deterministic=True)
            raw = seen[-1][0].numpy() * std + mean  # the student's estimate, in the state's units
            want, _ = state.predict(raw.astype(np.float32), deterministic=True)
            got, _ = grafted.predict(obs, deterministic=True)
            np.testing.assert_allclose(got, want, atol=1e-4)
            obs, *_ = env.step(got)
    finally:
        env.close()
    assert grafted.meta["graft"]["head"] == str(STATE)
    # The CLI writes it; evaluate loads it; a student with the anchor lift is refused.
    assert graft.main(["--student", str(out / "policy.zip"), "--head", str(STATE), "--out",
                       str(tmp_path / "g.zip")]) == 0
    from training import evaluate

    assert evaluate.evaluate_policy_file(tmp_path / "g.zip", episodes=1, seed=10000)["n_episodes"] == 1
    lifted = tmp_path / "lifted"
    assert distill.main(["--out", str(lifted)] + tiny) == 0
    capsys.readouterr()
    assert graft.main(["--student", str(lifted / "policy.zip"), "--head", str(STATE), "--out",
                       str(tmp_path / "h.zip")]) == 2
    assert "--no-lift students only" in capsys.readouterr().err and not (tmp_path / "h.zip").exists()
