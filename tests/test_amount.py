"""ViperXPourAmount-v0: the goal, the pour-over rule, success, termination, reward, expert, CLI."""

from __future__ import annotations

import json

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs
from envs import scene as sc
from envs.expert import expert_for
from envs.expert_runner import main as expert_main
from envs.expert_runner import run_episodes
from tests.test_task_truth import ZERO, count, glass_fill, place_cup, place_particles, quat_tilt

AWAY = np.array([0.15, -0.45, 0.0])  # a free spot on the table for the cup


def make(**kw):
    env = gym.make("ViperXPourAmount-v0", **kw)
    return env, env.unwrapped


def test_registered_with_its_time_limit_and_spaces():
    env, u = make()
    assert gym.spec("ViperXPourAmount-v0").max_episode_steps == envs.AMOUNT_MAX_EPISODE_STEPS == 400
    assert env.observation_space.shape == (43,)
    env.close()
    env, u = make(obs_mode="rgb", image_size=16)
    assert env.observation_space["proprio"].shape == (21,)
    env.close()


def test_target_is_drawn_in_range_and_observed():
    env, u = make()
    targets = []
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        t = info["target_ml"]
        assert 25.0 <= t <= 75.0
        assert obs[-1] == pytest.approx(t, rel=1e-6)
        assert obs[u.obs_layout["target_ml"]][0] == pytest.approx(t, rel=1e-6)
        targets.append(t)
    assert np.std(targets) > 5.0  # really drawn, not fixed
    env.close()
    env, u = make(obs_mode="rgb", image_size=16)
    obs, info = env.reset(seed=3)
    assert obs["proprio"][-1] == pytest.approx(info["target_ml"], rel=1e-6)
    env.close()


def _situation(u, env, n_glass: int, target: float, cup_quat=(1, 0, 0, 0), extra=(), extra_vz=0.0):
    """Cup upright (or as given) away from the glass; ``n_glass`` particles in the glass,
    ``extra`` placed as given (moving down at ``extra_vz`` m/s), the rest in the cup; the
    target set to ``target`` ml."""
    u.target_ml = float(target)
    place_cup(u, AWAY, cup_quat)
    pts = list(u.data.xpos[u.particle_ids].copy())
    inside = glass_fill(u, n_glass)
    pts[:n_glass] = inside
    for k, p in enumerate(extra):
        pts[n_glass + k] = p
    place_particles(u, pts)
    for k in range(len(extra)):
        u.data.qvel[u.particle_dofs[n_glass + k] + 2] = -extra_vz
    u._fr = u._fractions()  # the reward's "previous step" is this placed state
    return env.step(ZERO)


def test_success_once_the_pour_is_over_and_within_tolerance():
    env, u = make()
    env.reset(seed=1)
    _, _, term, _, info = _situation(u, env, 25, target=46.0)  # 50 ml poured, target 46
    assert count(u)["glass"] == pytest.approx(0.5)
    assert info["poured_ml"] == pytest.approx(50.0) and info["abs_error_ml"] == pytest.approx(4.0)
    assert info["pour_over"] and info["is_success"] and not term
    # It stays a success at later steps while the amounts hold.
    for _ in range(5):
        _, _, term, _, info = env.step(ZERO)
        assert info["is_success"] and not term
    env.close()


def test_no_success_outside_the_tolerance():
    env, u = make()
    env.reset(seed=1)
    _, _, term, _, info = _situation(u, env, 25, target=62.0)  # 50 ml poured, 12 ml short
    assert info["pour_over"] and not info["is_success"] and not term
    env.reset(seed=1)
    _, _, term, _, info = _situation(u, env, 25, target=38.0)  # 12 ml over: impossible now
    assert not info["is_success"] and term and info["termination"] == "overpoured"
    env.close()


def test_no_success_while_the_cup_is_tilted_or_liquid_in_flight():
    env, u = make()
    env.reset(seed=2)
    _, _, _, _, info = _situation(u, env, 25, target=50.0, cup_quat=quat_tilt(1.0))
    assert not info["pour_over"] and not info["is_success"]
    env.reset(seed=2)
    g = u.data.xpos[u.glass_id]
    falling = [g + [0.0, 0.0, sc.GLASS_HEIGHT + 0.25]]  # one particle falling towards the glass
    _, _, _, _, info = _situation(u, env, 24, target=50.0, extra=falling, extra_vz=0.5)
    assert not info["pour_over"] and not info["is_success"]
    env.close()


def test_spill_limits_success_and_ends_the_episode():
    env, u = make()
    env.reset(seed=3)
    r = u.particle_radius
    g = u.data.xpos[u.glass_id]
    mid = sc.GLASS_RADIUS - sc.GLASS_WALL / 2
    on_rim = [g + [mid * np.cos(a), mid * np.sin(a), sc.GLASS_HEIGHT + r] for a in (0.0, 2.1, 4.2)]
    _, _, term, _, info = _situation(u, env, 25, target=50.0, extra=on_rim)  # 6 % on the rim
    assert info["fraction_outside"] == pytest.approx(0.06)
    assert not info["is_success"] and not term  # above the rim: not spilled, but not a success
    env.reset(seed=3)
    table = [np.array([0.02 * k, -0.55, r + 0.0005]) for k in range(3)]
    _, _, term, _, info = _situation(u, env, 25, target=50.0, extra=table)  # 6 % on the table
    assert term and info["termination"] == "spill" and not info["is_success"]
    env.close()


def test_full_cup_in_the_glass_scores_no_fill():
    env, u = make()
    env.reset(seed=4)
    g = u.data.xpos[u.glass_id].copy()
    place_cup(u, g + [0.0, 0.0, sc.GLASS_BOTTOM + 0.001])
    for _ in range(10):
        _, _, _, _, info = env.step(ZERO)
        t = info["reward_terms"]
        assert t["fill"] == 0.0 and t["pour"] == 0.0 and t["success"] == 0.0
        assert t["cup_in_glass"] == pytest.approx(-0.5) and not info["is_success"]
    env.close()


def test_reward_terms_follow_the_documented_formula():
    env, u = make()
    env.reset(seed=5)
    _, r, _, _, info = _situation(u, env, 20, target=50.0)  # 40 ml poured, cup upright
    t = info["reward_terms"]
    p, T = 40.0, 50.0
    fill = 1 - min(abs(p - T), T) / T
    assert t["fill"] == pytest.approx(fill)
    assert t["pour"] == pytest.approx(0.0, abs=1e-12)  # the previous step was set to this state
    assert t["tilt"] == 0.0 and t["upright"] == 0.0  # not grasped
    assert t["success"] == 1.0 and info["is_success"]  # 10 ml short: inside the tolerance
    assert t["spill"] == 0.0 and t["cup_in_glass"] == 0.0
    assert r == pytest.approx(sum(t.values()))
    # One more particle into the glass: fill and pour move by the formula.
    pts = list(u.data.xpos[u.particle_ids].copy())
    pts[20] = glass_fill(u, 21)[20]
    place_particles(u, pts)
    _, r2, _, _, info2 = env.step(ZERO)
    fill2 = 1 - abs(42.0 - T) / T
    assert info2["reward_terms"]["fill"] == pytest.approx(fill2)
    assert info2["reward_terms"]["pour"] == pytest.approx(10 * (fill2 - fill))
    env.close()


def test_tilting_again_resumes_the_pour():
    env, u = make()
    env.reset(seed=1)
    _, _, _, _, info = _situation(u, env, 25, target=50.0)
    assert info["pour_over"] and info["is_success"]
    # The cup is tilted again, with the amounts unchanged: the pour is not over, no success.
    u.data.qpos[u.cup_qpos + 3 : u.cup_qpos + 7] = quat_tilt(1.0)
    mujoco.mj_forward(u.model, u.data)
    _, _, _, _, info = env.step(ZERO)
    assert not info["pour_over"] and not info["is_success"]
    env.close()


def test_reset_starts_the_goal_afresh():
    env, u = make()
    env.reset(seed=1)
    _, _, _, _, info = _situation(u, env, 25, target=50.0)
    assert info["reward_terms"]["fill"] > 0.9
    obs, info = env.reset(seed=2)
    assert not info["pour_over"] and info["poured_ml"] == 0.0
    _, _, _, _, info = env.step(ZERO)
    # Nothing poured in this episode: no fill, and no change of fill against the last one.
    assert info["reward_terms"]["fill"] == 0.0 and info["reward_terms"]["pour"] == 0.0
    env.close()


def test_bad_tolerance_is_refused():
    for bad in (0.0, -1.0, float("nan"), "10"):
        with pytest.raises(ValueError, match="tolerance_ml"):
            envs.ViperXPourAmountEnv(tolerance_ml=bad)
    with pytest.raises(ValueError, match="below half a particle"):
        envs.ViperXPourAmountEnv(n_particles=10, liquid_ml=100.0, tolerance_ml=2.0)


# ---------------------------------------------------------------- the expert
def test_expert_pours_the_amount():
    res = run_episodes(2, seed=200, progress=False, env_id="ViperXPourAmount-v0")
    assert res["success_rate"] == 1.0, res["per_episode"]
    for row in res["per_episode"]:
        assert abs(row["poured_ml"] - row["target_ml"]) <= 10.0


def test_expert_cli_writes_the_runner_schema(tmp_path):
    path = tmp_path / "amount.json"
    assert expert_main(["--env", "ViperXPourAmount-v0", "--episodes", "1", "--seed", "201",
                        "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert 0.0 <= data["success_rate"] <= 1.0 and isinstance(data["success_rate"], float)
    assert data["n_episodes"] == 1 and data["seeds"] == [201]
    assert set(data["abs_error_ml"]) == {"mean", "median", "p90", "p95", "max", "n"}
    assert {"cpu", "versions", "git_commit"} <= set(data["provenance"])
    assert "mujoco" in data["provenance"]["versions"]
    assert "NaN" not in path.read_text()


def test_lift_first_keeps_the_upright_term_on_whether_the_cup_is_held():
    # The amount task's "upright" term pays for holding the cup upright once enough is poured;
    # under reward_shaping="lift_first" it must follow the grasp itself (both pads on the cup),
    # not the grasp term's half pay while the cup is still on the table.
    env, u = make(reward_shaping="lift_first")
    obs, _ = env.reset(seed=6)
    u.target_ml = u.tolerance_ml  # nothing poured is already "enough": upright pays from the grasp on
    expert = expert_for(env)
    state, start, on_table = None, True, 0
    for _ in range(120):
        action, state = expert.predict(obs, state, episode_start=start)
        start = False
        obs, _, term, trunc, info = env.step(action)
        rise = u.data.xipos[u.cup_id][2] - u._cup_rest_z
        if info["grasped"] and abs(rise) < 0.002:
            t = info["reward_terms"]
            tilt = np.arccos(np.clip(u.data.xmat[u.cup_id][8], -1, 1))
            assert t["grasped"] < 0.15  # on the table: the grasp term's half pay
            assert t["upright"] == pytest.approx(0.3 * (1 - min(tilt / 2.0, 1.0)), abs=1e-9)
            on_table += 1
        if term or trunc:
            break
    assert on_table >= 3
    env.close()
