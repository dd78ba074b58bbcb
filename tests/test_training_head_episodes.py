"""``distill --head-episodes``: expert episodes run without images, for the head alone. Their
state observation must be the teacher vector the image episodes store (same entries, same order),
the head must be cloned on them in the student's normalisation next to the image episodes, and
the option is refused where there is no state to clone on."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from envs.pour_env import OBS_LAYOUT
from training import distill
from training.imitation import demos
from training.image_policy import POUR_STATE_INDEX
from training.imitation import distill_data, distill_fits, distill_request, distill_run
from training.env_spec import EnvSpec
from training.experts import expert_factory_for
from training.rl.vec import close_vec_env, make_vec_env

th.set_num_threads(1)
ENV_ID = "envs:ViperXPour-v0"


def test_a_head_only_episode_is_the_image_episode_of_the_same_scene():
    """The noise-free expert on one scene (env seed ``HEAD_SEED``) run twice: by
    :func:`distill_data.collect_head_episodes` without images, and in ``"state+rgb"`` through the image
    episodes' own path (``demos.collect`` keeping ``KEPT_KEYS``, then ``distill_data._dataset``). Both
    give the same teacher vectors (state, then the time feature) and the same expert actions at
    every one of the 400 steps: the grasp, the held cup and the liquid fractions included."""
    req = distill_request.DistillRequest(out=None, head_on="state", head_episodes=1, noise_std=0.0, n_envs=1)
    teacher, actions, episodes, success = distill_data.collect_head_episodes(req)
    venv = make_vec_env(distill_request.teacher_spec(req).replace(image_size=16, visual_randomization=False),
                        n_envs=1, seed=distill_data.HEAD_SEED)
    try:
        expert = expert_factory_for(EnvSpec(controller=req.controller))
        raw = demos.collect(venv, lambda: distill_data._ExpertOnState(expert()), 1, noise_std=0.0, replay=False,
                            keep=distill_data.KEPT_KEYS)
    finally:
        close_vec_env(venv)
    ds = distill_data._dataset(raw)
    assert episodes == 1 and success == 1.0 and len(teacher) == ds.steps == 400
    np.testing.assert_allclose(teacher, ds.teacher, rtol=0, atol=1e-6)
    np.testing.assert_allclose(actions, ds.actions, rtol=0, atol=1e-6)
    glass, cup, _ = teacher[:, OBS_LAYOUT["fractions"]].T
    assert cup[0] > 0.99 and glass[-1] > 0.8  # the comparison covered a whole pour


def test_the_head_is_cloned_on_the_image_and_the_head_only_episodes(tmp_path, monkeypatch):
    """A tiny run with two head-only episodes: the head's training rows are the image episodes'
    followed by the head-only episodes' teacher vectors in the student's normalisation, with their
    expert actions; the run's metadata records them."""
    from training.policy_io import load_policy

    seen = {}
    real_fit, real_collect = distill_fits.fit_head, distill_data.collect_head_episodes

    def fit_head(model, features, actions, *a, **k):
        seen["features"], seen["actions"] = features.clone(), np.array(actions)
        seen["ext"] = model.actor.features_extractor
        return real_fit(model, features, actions, *a, **k)

    def collect(req):
        seen["head_only"] = real_collect(req)
        return seen["head_only"]

    monkeypatch.setattr(distill_run, "fit_head", fit_head)
    monkeypatch.setattr(distill_run, "collect_head_episodes", collect)
    out = tmp_path / "run"
    tiny = ["--episodes", "2", "--image-size", "32", "--estimator-epochs", "1", "--head-epochs", "1",
            "--keypoints", "8", "--eval-episodes", "0", "--n-envs", "2", "--no-progress", "--no-lift"]
    assert distill.main(["--out", str(out), "--head-on", "state", "--head-episodes", "2"] + tiny) == 0
    teacher, actions, episodes, success = seen["head_only"]
    assert len(teacher) >= 2 * 300 and teacher.shape[1] == POUR_STATE_INDEX.dim and success == 1.0
    n_head = len(actions)
    ext = seen["ext"]
    want = np.clip((teacher - ext.mean.numpy()) / ext.std.numpy(), -ext.clip, ext.clip)
    np.testing.assert_allclose(seen["features"][-n_head:].numpy(), want, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(seen["actions"][-n_head:], actions)
    meta = load_policy(out / "policy.zip").meta
    n_image = meta["stages"][0]["steps"]
    assert len(seen["features"]) == n_image + n_head
    row = next(s for s in meta["stages"] if s["stage"] == "head_expert")
    assert row["episodes"] == episodes == 2 and row["steps"] == n_head and row["env_seed"] == distill_data.HEAD_SEED
    assert meta["distill"]["head_episodes"] == 2


@pytest.mark.parametrize("args, message", [
    (["--head-episodes", "100"], "--head-episodes 100 needs --head-on state"),
    (["--head-on", "state", "--head-episodes", "-1"], "--head-episodes must be >= 0, got -1"),
])
def test_head_episodes_without_a_state_to_clone_on_are_refused(args, message):
    with pytest.raises(ValueError, match=message):
        distill_request.check_request(distill.parse_args(["--out", "runs/never"] + args))
