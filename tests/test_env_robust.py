"""Faults and bad inputs built in the simulator: what the envs and the camera expert do with them.

* The camera expert on a scene it cannot see (the recorded seed whose glass the overview
  camera misses under visual randomisation, the cup moved out of the camera's view, black
  frames, NaN / zero / infinite depth): it looks again, gives up, stands still; the episode
  fails and the runner says why, with no exception.
* The expert runner: a bug in one episode keeps the finished episodes (partial JSON, exit 1);
  a negative seed is refused before any work.
* A fork-based vector env built after the parent rendered fails fast with the fix (run in a
  subprocess under ``timeout``: a hang is a failure, not a stuck suite).
* Boolean arguments take only bools; reset options are checked (the amount task's
  ``target_ml``); a deep copy or a pickle of an env steps as the original does.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers the envs)
from envs import perception as P
import envs.expert as expert_module
from envs.expert import expert_for
from envs.pour_amount_env import TARGET_RANGE

ROOT = Path(envs.__file__).resolve().parent.parent
MISSED_SEED = 10188  # with visual randomisation the overview camera misses this seed's glass
STILL_RAD_S = 2e-3  # arm joint speeds below this count as standing still, rad/s


# --------------------------------------------------------- the camera expert
def _drive(env, obs, steps: int, capture_fault=None, noise_seed: int | None = None):
    """Run a fresh camera expert for ``steps`` env steps from the env's current state (``obs``),
    shown the state without the objects as the runner shows it. ``capture_fault(frame) ->
    frame`` alters every RGB-D capture the perception reads. Returns the last plan, the arm's
    joint velocities (steps, 6) and the first step index at which the expert had given up."""
    expert = expert_for(env, perception="camera")
    cams = expert.cameras
    if noise_seed is not None:
        cams.reseed(noise_seed)
    if capture_fault is not None:
        capture = cams.sensor.capture
        cams.sensor.capture = lambda *a, **k: capture_fault(capture(*a, **k))
    u = env.unwrapped
    state, qvel, gave_up = None, [], None
    try:
        for t in range(steps):
            action, state = expert.predict(P.without_object_state(obs), state, episode_start=np.array([t == 0]))
            obs, *_ = env.step(action)
            qvel.append(u.data.qvel[u.arm_dofs].copy())
            if gave_up is None and state[0].perception_failed is not None:
                gave_up = t
    finally:
        cams.close()
    return state[0], np.array(qvel), gave_up


def _check_gave_up_and_stood_still(plan, qvel, gave_up, what: str) -> None:
    assert plan.perception_failed is not None and what in plan.perception_failed, plan.perception_failed
    tries = expert_module.LOCATE_TRIES
    assert plan.locate_tries == tries and gave_up == tries - 1
    # Standing still: from a few steps after the give-up on, the arm does not move.
    assert np.abs(qvel[gave_up + 3:]).max() < STILL_RAD_S, np.abs(qvel[gave_up + 3:]).max()
    assert plan.phase == "done" and plan.in_hand is None


@pytest.fixture(scope="module")
def state_env():
    env = gym.make("ViperXPour-v0")
    yield env
    env.close()


@pytest.fixture
def two_tries(monkeypatch):
    """The expert gives up after two missed captures (a capture costs about a second here; the
    CLI test below runs the real LOCATE_TRIES)."""
    monkeypatch.setattr(expert_module, "LOCATE_TRIES", 2)


def _move_cup(u, xy) -> None:
    """Put the cup, upright, and its liquid at ``xy`` on the table."""
    d = u.data
    shift = np.array([*xy, 0.0]) - d.qpos[u.cup_qpos: u.cup_qpos + 3]
    d.qpos[u.cup_qpos: u.cup_qpos + 3] += shift
    for adr in u.particle_qpos:
        d.qpos[adr: adr + 3] += shift
    mujoco.mj_forward(u.model, d)


def test_cup_out_of_the_cameras_view_expert_gives_up_and_stands_still(state_env, two_tries):
    env = state_env
    env.reset(seed=3)
    u = env.unwrapped
    # The table's corner below the overview camera: on the table, outside its image.
    _move_cup(u, (0.76, -0.52))
    frame = P.RGBDCamera(u.model, calibration=u.nominal_cameras)
    try:
        f = frame.capture(u.data, "overview")
        px = P.project(f, u.data.xpos[u.cup_id] + np.array([0.0, 0.0, 0.04]))
        assert not (0 <= px[0] < f.shape[1] and 0 <= px[1] < f.shape[0]), px  # really out of view
    finally:
        frame.close()
    obs = u._get_obs()
    plan, qvel, gave_up = _drive(env, obs, steps=20)
    _check_gave_up_and_stood_still(plan, qvel, gave_up, "cup")


FAULTS = {
    "black frames": lambda f: dataclasses.replace(f, rgb=np.zeros_like(f.rgb), depth=np.zeros_like(f.depth)),
    "black rgb": lambda f: dataclasses.replace(f, rgb=np.zeros_like(f.rgb)),
    "NaN depth": lambda f: dataclasses.replace(f, depth=np.full_like(f.depth, np.nan)),
    "zero depth": lambda f: dataclasses.replace(f, depth=np.zeros_like(f.depth)),
    "inf depth": lambda f: dataclasses.replace(f, depth=np.full_like(f.depth, np.inf)),
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_broken_camera_frames_expert_gives_up_and_stands_still(state_env, two_tries, fault):
    obs, _ = state_env.reset(seed=3)
    plan, qvel, gave_up = _drive(state_env, obs, steps=20, capture_fault=FAULTS[fault])
    _check_gave_up_and_stood_still(plan, qvel, gave_up, "glass")


def test_a_miss_then_a_good_frame_expert_looks_again_and_plans(state_env):
    """Two black captures, then the real ones: the expert looks again and plans the grasp."""
    obs, _ = state_env.reset(seed=3)
    n = {"captures": 0}

    def black_twice(f):
        n["captures"] += 1
        return FAULTS["black frames"](f) if n["captures"] <= 2 else f

    plan, qvel, gave_up = _drive(state_env, obs, steps=6, capture_fault=black_twice)
    assert gave_up is None and plan.perception_failed is None
    assert plan.locate_tries == 2 and not plan.locating and plan.cup is not None
    assert plan.phase == "approach" and {"overview/cup", "overview/glass"} <= set(plan.located)
    assert np.abs(qvel[-1]).max() > 0.05  # on its way to the cup


def test_missed_seed_fails_in_the_run_the_run_goes_on_and_the_json_says_why(tmp_path, capsys, monkeypatch):
    from envs.expert_runner import main

    # The seed still reproduces: with visual randomisation the overview camera misses its glass;
    # the expert gives up and stands still (two tries here; the run below makes all of them).
    env = gym.make("ViperXPour-v0", visual_randomization=True)
    obs, _ = env.reset(seed=MISSED_SEED)
    with monkeypatch.context() as mp:
        mp.setattr(expert_module, "LOCATE_TRIES", 2)
        plan, qvel, gave_up = _drive(env, obs, steps=15, noise_seed=MISSED_SEED)
        env.close()
        assert "overview/cup" in plan.located and "overview/glass" not in plan.located
        _check_gave_up_and_stood_still(plan, qvel, gave_up, "glass")

    out = tmp_path / "camera.json"
    rc = main(["--perception", "camera", "--visual-randomization", "--seed", str(MISSED_SEED),
               "--episodes", "2", "--json", str(out)])
    assert rc == 0
    res = json.loads(out.read_text())
    first, second = res["per_episode"]
    assert res["n_episodes"] == 2 and res["perception_failed_episodes"] == 1
    assert first["seed"] == MISSED_SEED and not first["success"] and first["steps"] == 400
    assert first["perception_failed"] == (f"overview camera missed the glass (tinted region too small) "
                                          f"in {expert_module.LOCATE_TRIES} captures")
    assert first["poured_ml"] == 0.0
    assert second["perception_failed"] is None and second["success"]  # the run went on
    assert res["success_rate"] == 0.5
    assert "perception_failed=1/2" in capsys.readouterr().out


# ---------------------------------------------------------------- the runner
def test_a_bug_in_one_episode_keeps_the_finished_ones(tmp_path, monkeypatch, capsys):
    from envs.expert import PourExpert
    from envs.expert_runner import main

    plan_pour = PourExpert.plan_pour
    calls = {"n": 0}

    def second_episode_breaks(self, obs, plan):
        calls["n"] += 1
        if calls["n"] == 2:
            raise ZeroDivisionError("a bug in the planner")
        return plan_pour(self, obs, plan)

    monkeypatch.setattr(PourExpert, "plan_pour", second_episode_breaks)
    out = tmp_path / "expert.json"
    rc = main(["--episodes", "3", "--seed", "3", "--json", str(out)])
    err = capsys.readouterr().err
    assert rc == 1
    assert "Traceback" in err and "ZeroDivisionError: a bug in the planner" in err  # loud
    res = json.loads(out.read_text())
    assert res["complete"] is False and res["n_episodes"] == 1 and res["seeds"] == [3]
    assert res["error"] == {"seed": 4, "type": "ZeroDivisionError", "message": "a bug in the planner"}


def test_negative_seed_is_refused_before_any_work(monkeypatch, capsys):
    import envs.expert_runner as ex

    ran = []
    monkeypatch.setattr(ex, "run_episodes", lambda *a, **k: ran.append(1))
    for bad in ("-1", "1.5", "x"):
        with pytest.raises(SystemExit) as e:
            ex.main(["--seed", bad])
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and not ran
        assert err[-1] == f"python -m envs.expert: error: argument --seed: must be an integer in 0..{2**31 - 1}, got '{bad}'"
        assert "Traceback" not in "\n".join(err)


# ------------------------------------------------------ fork after EGL (D13)
FORK_SCRIPT = """
import gymnasium as gym, envs
def main():
    e = gym.make("ViperXPour-v0", obs_mode="rgb")
    e.reset(seed=0)  # the parent renders: EGL is initialised here
    try:
        v = gym.make_vec("ViperXPour-v0", num_envs=2, vectorization_mode="async", obs_mode="rgb")
        v.reset(seed=0)
        print("FORK RENDERED")
    except RuntimeError as exc:
        print("FORK REFUSED:", exc)
    v = gym.make_vec("ViperXPour-v0", num_envs=2, vectorization_mode="async", obs_mode="rgb",
                     vector_kwargs={"context": "spawn"})
    obs, _ = v.reset(seed=0)
    print("SPAWN OK", obs["image"].shape)
    v.close()
if __name__ == "__main__":
    main()
"""


def test_fork_based_vector_env_after_a_render_fails_fast_and_spawn_works(tmp_path):
    script = tmp_path / "fork_after_egl.py"
    script.write_text(FORK_SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    # ``timeout`` kills a hang (the bug) after 90 s: exit status 124, a failure.
    out = subprocess.run(["timeout", "-k", "5", "90", sys.executable, str(script)], capture_output=True,
                         text=True, cwd=str(ROOT), env=env)
    assert out.returncode == 0, (out.returncode, out.stdout, out.stderr[-3000:])
    assert "FORK REFUSED:" in out.stdout and "context': 'spawn'" in out.stdout, out.stdout
    assert "EGL" in out.stdout
    assert "SPAWN OK (2, 84, 84, 3)" in out.stdout


# --------------------------------------------------------- arguments (D14)
@pytest.mark.parametrize("name, value", [
    ("visual_randomization", "no"), ("liquid_observer", "False"), ("first_image", 1),
    ("ctc_friction_ff", "yes"), ("visual_randomization", None),
])
def test_boolean_arguments_take_only_bools(name, value):
    with pytest.raises(ValueError) as e:
        gym.make("ViperXPour-v0", **{name: value})
    assert str(e.value) == f"{name} must be True or False, got {value!r} ({type(value).__name__})"


def test_numpy_bools_are_bools():
    env = gym.make("ViperXPour-v0", liquid_observer=np.bool_(False), visual_randomization=np.bool_(False))
    assert env.unwrapped.liquid_observer is None and env.unwrapped.visual_randomization is False
    env.close()


@pytest.fixture(scope="module")
def amount_env():
    env = gym.make("ViperXPourAmount-v0")
    yield env
    env.close()


def test_amount_reset_takes_target_ml_and_keeps_the_seeds_layout(amount_env):
    u = amount_env.unwrapped
    obs, info = amount_env.reset(seed=21)
    drawn, cup = info["target_ml"], u.data.xpos[u.cup_id].copy()
    obs, info = amount_env.reset(seed=21, options={"target_ml": 40})
    assert info["target_ml"] == 40.0 and obs[-1] == 40.0 and drawn != 40.0
    np.testing.assert_array_equal(u.data.xpos[u.cup_id], cup)  # the same layout
    _, info = amount_env.reset(seed=21, options={"target_ml": np.int64(75)})  # the range's end
    assert info["target_ml"] == 75.0
    # The option holds for that reset only.
    _, info = amount_env.reset(seed=21)
    assert info["target_ml"] == drawn


@pytest.mark.parametrize("value", [90, 10, float("nan"), float("inf"), True, "50", None])
def test_amount_reset_refuses_a_target_outside_its_range(amount_env, value):
    amount_env.reset(seed=1)
    u = amount_env.unwrapped
    before = u.data.qpos.copy()
    lo, hi = TARGET_RANGE[0] * u.liquid_ml, TARGET_RANGE[1] * u.liquid_ml
    with pytest.raises(ValueError) as e:
        amount_env.reset(seed=2, options={"target_ml": value})
    msg = str(e.value)
    assert f"option target_ml must be a number of ml in [{lo:g}, {hi:g}]" in msg and f"got {value!r}" in msg
    np.testing.assert_array_equal(u.data.qpos, before)  # refused before any work


@pytest.mark.parametrize("env_id, accepted", [("ViperXPour-v0", "none"), ("ViperXPourAmount-v0", "'target_ml'")])
def test_unknown_reset_options_are_refused_naming_the_accepted_keys(env_id, accepted):
    env = gym.make(env_id)
    with pytest.raises(ValueError) as e:
        env.reset(seed=0, options={"target": 50})
    assert str(e.value) == f"{env_id}.reset: unknown option(s) 'target'; accepted: {accepted}"
    with pytest.raises(ValueError, match="options must be a dict"):
        env.reset(seed=0, options=["target_ml"])
    env.reset(seed=0, options={})  # none given: fine (what SB3's VecEnv passes)
    env.reset(seed=0, options=None)
    env.close()


# ------------------------------------------------------------ copies (D14)
def _steps_identically(a, copies, steps: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for k in range(steps):
        action = rng.uniform(-1, 1, 7).astype(np.float32)
        ref = a.step(action)
        for c in copies:
            got = c.step(action)
            for x, y in zip(ref[:4], got[:4]):
                if isinstance(x, dict):
                    assert x.keys() == y.keys() and all(np.array_equal(x[i], y[i]) for i in x), k
                else:
                    assert np.array_equal(x, y), (k, x, y)
            for key in ("fraction_in_glass", "cup_ml", "grasped", "observed_liquid_ml", "observed_liquid_valid"):
                if key in ref[4]:
                    assert np.array_equal(ref[4][key], got[4][key], equal_nan=True), (k, key)


@pytest.mark.parametrize("env_id, kwargs", [
    ("ViperXPour-v0", {}),
    ("ViperXPour-v0", {"controller": "ctc"}),
    ("ViperXPourAmount-v0", {}),
])
def test_deepcopy_and_pickle_step_as_the_original(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    env.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(15):  # some of the scene asleep (MuJoCo's islands), the rest moving
        env.step(rng.uniform(-1, 1, 7).astype(np.float32))
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    _steps_identically(env, copies, steps=40)
    obs, _ = copies[0].reset(seed=9)
    obs_ref, _ = env.reset(seed=9)
    np.testing.assert_array_equal(obs, obs_ref)  # the copy resets as the original does
    for e in (env, *copies):
        e.close()


def test_copy_of_an_image_env_renders_the_same():
    env = gym.make("ViperXPour-v0", obs_mode="rgb", image_size=48)
    env.reset(seed=2)
    env.step(np.zeros(7, np.float32))  # the original has a renderer now; the copy makes its own
    twin = copy.deepcopy(env)
    _steps_identically(env, [twin], steps=3)
    env.close()
    twin.close()
