"""The shipped policy (``training/policies/``) loads on a fresh clone and its evaluation runs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from training import evaluate
from training.policy_io import POLICY_DIR, load_policy

torch.set_num_threads(1)
SHIPPED = POLICY_DIR / "sac_state_servo.zip"


def test_shipped_policy_files_and_metadata():
    assert SHIPPED.is_file(), f"{SHIPPED} missing"
    policy = load_policy(SHIPPED)
    assert policy.meta["algo"] == "sac"
    assert policy.meta["env_kwargs"]["obs_mode"] == "state"
    assert policy.meta["train_command"].startswith("python -m training.train")
    assert policy.vecnorm is not None and not policy.vecnorm.training  # frozen normalisation


def test_shipped_policy_evaluates_a_few_episodes(tmp_path):
    out = tmp_path / "eval.json"
    # Two episodes of the trained policy next to one of the random policy (the expert is covered
    # by the env's own tests); --json must hold the same numbers the table prints.
    assert evaluate.main(["--policy", str(SHIPPED), "--episodes", "2", "--seed", "1000",
                          "--compare", "random", "--json", str(out)]) == 0
    res = json.loads(out.read_text())["results"]
    trained, rand = res["trained"], res["random"]
    assert trained["n_episodes"] == 2 and len(trained["per_episode"]) == 2
    assert trained["seeds"] == [1000, 1001]
    for r in (trained, rand):
        for key in ("fraction_in_glass", "fraction_spilled"):
            assert 0.0 <= r[key]["mean"] <= 1.0
        assert set(r["poured_ml"]) == {"mean", "median", "p90", "p95", "max", "n"}
        assert isinstance(r["success_rate"], float)
    assert rand["success_rate"] == 0.0  # random flailing never pours
    # The trained policy pours: it gets liquid into the glass, unlike the random policy.
    assert trained["fraction_in_glass"]["mean"] > 0.2 > rand["fraction_in_glass"]["mean"]
    assert "mujoco" in json.loads(out.read_text())["provenance"]["versions"]


def test_evaluate_policy_file_api_for_the_tour():
    res = evaluate.evaluate_policy_file(SHIPPED, episodes=1, seed=1000)
    assert res["n_episodes"] == 1 and set(res) >= {"success_rate", "fraction_in_glass", "fraction_spilled"}
    with pytest.raises(ValueError, match="observation mode mismatch"):
        evaluate.evaluate_policy_file(SHIPPED, episodes=1, seed=0, obs="rgb")
    assert np.isfinite(res["episode_return"]["mean"])


def test_another_policy_runs_beside_on_the_same_seeds(tmp_path):
    """``--compare`` takes a saved policy too: the state policy beside itself gives the same
    episodes (same seeds, deterministic), and a missing one is refused before any episode."""
    report = evaluate.run_evaluation(policy=SHIPPED, episodes=1, seed=10000, compare=("sac_state_servo",),
                                     progress=False, env_extra={"visual_randomization": True})
    a, b = report["results"]["trained"], report["results"]["sac_state_servo"]
    assert a["per_episode"] == b["per_episode"]
    assert report["env_extra"] == {"visual_randomization": True}
    with pytest.raises(FileNotFoundError, match="no_such_policy"):
        evaluate.run_evaluation(policy=SHIPPED, episodes=1, seed=0, compare=("no_such_policy",))
