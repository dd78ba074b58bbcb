"""training.reward_terms: where a policy's return comes from."""

from __future__ import annotations

import json

import numpy as np
import pytest

from envs.scene import CUP_RADIUS
from training import reward_terms
from training.policy_io import load_policy


def test_the_shipped_policy_reaches_grasps_lifts_and_pours():
    """The cloned state policy on one unseen seed: it closes on the cup (the pinch within 2 cm of
    the grasp point), grasps, lifts and pours, and the terms add up to the return."""
    rep = reward_terms.reward_terms(load_policy("sac_state_servo"), episodes=1, seed=10000)
    assert rep.grasped == rep.lifted == rep.poured == 1.0
    assert rep.closest_pinch_to_grasp_mm[0] < 20.0
    assert sum(rep.term_sums.values()) == pytest.approx(rep.episode_return, rel=1e-9, abs=1e-9)
    assert rep.term_sums["in_glass"] > 50 and rep.term_sums["grasped"] > 20
    # The rise read off the simulator: the cup's bottom must clear the 70 mm glass to pour into
    # it, so its highest rise is above that; averaged over the held steps (the grasp on the
    # table and the descent included) it is lower, and positive.
    assert 100 < rep.grasped_steps <= 400
    assert rep.max_rise_mm[0] > 70.0
    assert 10.0 < rep.mean_rise_while_grasped_mm < rep.max_rise_mm[0]
    # The same episode again, the cup's centre of mass read here against its height at reset.
    from envs.rollout import run_episode
    from training.env_spec import EnvSpec

    policy = load_policy("sac_state_servo")
    env = EnvSpec.from_meta(policy.meta).make(monitor=False)
    z, low, held = [], [], []

    def hook(e, o, a, r, info, t):
        d, cup = e.unwrapped.data, e.unwrapped.cup_id
        z.append(float(d.xipos[cup][2]))
        tilt = np.arccos(np.clip(d.xmat[cup][8], -1, 1))
        low.append(float(d.xpos[cup][2] - CUP_RADIUS * np.sin(tilt)))  # the bottom rim's lowest point
        held.append(bool(info.get("grasped")))

    run_episode(env, policy, 10000, on_step=hook)
    env.close()
    rise = (np.array(z) - z[0]) * 1000.0
    clear = (np.array(low) - low[0]) * 1000.0
    assert rep.grasped_steps == sum(held)
    assert rep.max_rise_mm[0] == pytest.approx(rise.max(), abs=0.1)
    assert rep.mean_rise_while_grasped_mm == pytest.approx(rise[np.array(held)].mean(), abs=0.5)
    assert rep.max_clearance_mm[0] == pytest.approx(clear.max(), abs=0.1)
    assert rep.mean_clearance_while_grasped_mm == pytest.approx(clear[np.array(held)].mean(), abs=0.5)


def test_a_runs_newest_checkpoint_is_read_on_the_task_itself(tmp_path, capsys):
    """--run: a PPO run with a curriculum start is scored without the curriculum; a folder that is
    no run is refused without a traceback."""
    from training.train import parse_args, run_training

    run = tmp_path / "ppo"
    argv = ["--algo", "ppo", "--steps", "64", "--n-envs", "1", "--out", str(run), "--no-progress",
            "--set", "demos.expert_episodes=0", "--set", "eval.episodes=1", "--set", "env_kwargs.max_episode_steps=40",
            "--set", "env_kwargs.start_grasped_prob=1.0", "--set", "hyperparameters.n_steps=64",
            "--set", "hyperparameters.batch_size=32", "--set", "hyperparameters.n_epochs=1",
            "--set", 'policy_kwargs.net_arch={"pi": [16], "vf": [16]}']
    run_training(parse_args(argv))
    policy = reward_terms.policy_from_run(run)
    assert "start_grasped_prob" not in policy.meta["env_kwargs"] and policy.meta["rl_timesteps"] >= 64
    out = tmp_path / "terms.json"
    assert reward_terms.main(["--run", str(run), "--episodes", "1", "--seed", "3", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["episodes"] == 1 and doc["grasped"] == 0.0  # started on the table, as the task does
    assert np.isfinite(doc["closest_pinch_to_grasp_mm"][0]) and doc["provenance"]["git_commit"]
    capsys.readouterr()
    assert reward_terms.main(["--run", str(tmp_path), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "no run.json" in err and "Traceback" not in err
    assert reward_terms.main(["--policy", "bc_rgb_servo", "--episodes", "1"]) == 2
    assert "obs_mode is 'rgb'" in capsys.readouterr().err
