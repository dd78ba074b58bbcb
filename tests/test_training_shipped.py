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
    paired = json.loads(out.read_text())["paired"]["trained - random"]
    assert paired["n"] == 2 and paired["b_rate"] == 0.0 and paired["difference"] == trained["success_rate"]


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
    assert report["paired"]["trained - sac_state_servo"]["difference"] == 0.0
    assert report["env_extra"] == {"visual_randomization": True}
    with pytest.raises(FileNotFoundError, match="no_such_policy"):
        evaluate.run_evaluation(policy=SHIPPED, episodes=1, seed=0, compare=("no_such_policy",))


def test_the_paired_interval_is_the_t_interval_of_per_seed_differences():
    """200 seeds: A solves 180, B 160; on 150 both succeed, 30 only A, 10 only B, 10 neither. The
    per-seed differences are +1 (30), -1 (10), 0 (160): mean 0.1, and the paired t-interval from
    their standard deviation by hand; shuffled row order changes nothing; other seeds are refused."""
    from scipy import stats

    from outputs import paired_success_difference

    a_s = [True] * 150 + [True] * 30 + [False] * 10 + [False] * 10
    b_s = [True] * 150 + [False] * 30 + [True] * 10 + [False] * 10
    a = [{"seed": 40000 + i, "success": v} for i, v in enumerate(a_s)]
    b = [{"seed": 40000 + i, "success": v} for i, v in enumerate(b_s)]
    p = paired_success_difference(a, b[::-1])
    d = np.array([1] * 30 + [-1] * 10 + [0] * 160, float)
    half = stats.t.ppf(0.975, 199) * np.sqrt(((d - 0.1) ** 2).sum() / 199) / np.sqrt(200)
    assert p["n"] == 200 and p["a_rate"] == 0.9 and p["b_rate"] == 0.8
    assert p["difference"] == pytest.approx(0.1) and p["ci"] == pytest.approx([0.1 - half, 0.1 + half])
    assert 0.0 < p["ci"][0] < 0.1 and len(p["a_only"]) == 30 and len(p["b_only"]) == 10
    with pytest.raises(ValueError, match="same seeds"):
        paired_success_difference(a, [dict(r, seed=r["seed"] + 1) for r in b])
    # Two seeds, one differing: the t-interval is wide, and clipped to what a difference can be.
    two = paired_success_difference([{"seed": 1, "success": True}, {"seed": 2, "success": True}],
                                    [{"seed": 1, "success": False}, {"seed": 2, "success": True}])
    assert two["difference"] == 0.5 and two["ci"] == [-1.0, 1.0]
    with pytest.raises(ValueError, match="level must be in"):
        paired_success_difference(a, b, level=95)
