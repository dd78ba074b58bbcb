"""``--rerun`` on the real trial commands: an expert episode and a dynamics comparison.

The recordings are read back with ``rerun.chunk.RrdReader`` (via ``recording.read_recording``)
and checked against what the commands themselves report or save.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from recording import read_recording

REPO = Path(__file__).resolve().parents[1]
ARM_JOINTS = ["waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate"]
EXPERT_SEED = 0  # a seed the servo expert pours successfully


def _run(args: list[str], tmp: Path, **env_extra: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO), MUJOCO_GL="egl", **env_extra)
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=tmp, env=env, timeout=600)


# -- expert episode ------------------------------------------------------------------


@pytest.fixture(scope="module")
def expert_recording(tmp_path_factory):
    import gymnasium as gym

    import envs  # noqa: F401
    from envs.expert_runner import run_episodes

    path = tmp_path_factory.mktemp("expert") / "expert.rrd"
    summary = run_episodes(1, seed=EXPERT_SEED, controller="servo", progress=False, rerun=path)
    env = gym.make("ViperXPour-v0")
    n_particles = env.unwrapped.n_particles
    env.close()
    return summary, read_recording(path), n_particles


def test_expert_episode_entities_and_rows(expert_recording):
    summary, rec, n_particles = expert_recording
    ep = summary["per_episode"][0]
    rows = ep["steps"] + 1  # reset state + every control step
    joints = sorted({p.split("/")[3] for p in rec.entity_paths("episode_000/joints")})
    assert joints == sorted(ARM_JOINTS + ["left_finger", "right_finger"])  # no particle joints
    for j in joints:
        for qty in ("q", "qd", "tau_cmd", "tau_applied"):
            assert rec.entities[f"/episode_000/joints/{j}/{qty}"].rows == rows
    info = rec.entities["/episode_000/joints/waist/q"]
    assert info.time_range["step"] == (0, ep["steps"])
    assert info.time_range["sim_time"][1] == pytest.approx(ep["steps"] * 0.04, abs=1e-6)  # 25 Hz
    assert rec.entities["/episode_000/reward"].rows == ep["steps"]
    assert len({p for p in rec.entity_paths("episode_000/action")}) == 7
    _, frames = rec.column("episode_000/camera/overview", "Image:buffer")
    assert len(frames) == rows and len(frames[0][0]) == 120 * 160 * 3
    _, pts = rec.column("episode_000/scene/liquid", "Points3D:positions")
    assert len(pts) == rows and {len(p) for p in pts} == {n_particles}


def test_expert_episode_values_are_the_episode(expert_recording):
    summary, rec, n_particles = expert_recording
    ep = summary["per_episode"][0]
    assert ep["success"], "the chosen seed should pour (the values below assume a pour)"
    _, glass = rec.scalars("episode_000/liquid/fraction_in_glass")
    _, cup = rec.scalars("episode_000/liquid/fraction_in_container")
    assert cup[0] == 1.0 and glass[0] == 0.0  # the liquid starts in the cup
    assert glass[-1] == pytest.approx(ep["fraction_in_glass"]) and glass[-1] >= 0.8
    assert np.all((glass >= 0) & (glass <= 1))
    _, ret = rec.scalars("episode_000/reward")
    assert ret.sum() == pytest.approx(ep["episode_return"], rel=1e-9)
    # the cup was lifted, and the particles end up around the glass's axis
    _, cup_pos = rec.column("episode_000/scene/cup", "Transform3D:translation")
    cup_z = np.array([p[0][2] for p in cup_pos])
    assert cup_z.max() - cup_z[0] > 0.05
    _, glass_pos = rec.column("episode_000/scene/glass", "Transform3D:translation")
    _, pts = rec.column("episode_000/scene/liquid", "Points3D:positions")
    radial = np.linalg.norm(np.array(pts[-1])[:, :2] - np.array(glass_pos[-1][0])[:2], axis=1)
    assert np.mean(radial < 0.05) >= 0.8  # glass inner radius < 50 mm


def test_expert_cli_rejects_bad_rerun_path_before_running(tmp_path, capsys, monkeypatch):
    """The CLI's main in this process (``python -m envs.expert`` calls it): a usage error, exit 2,
    before any episode (an exception instead would escape the SystemExit check)."""
    import envs.expert_runner as ex

    ran = []
    monkeypatch.setattr(ex, "run_episodes", lambda *a, **k: ran.append(1))
    with pytest.raises(SystemExit) as e:
        ex.main(["--episodes", "1", "--rerun", str(tmp_path / "no" / "x.rrd")])
    assert e.value.code == 2 and not ran
    err = capsys.readouterr().err
    assert "--rerun" in err and str(tmp_path / "no") in err and "Traceback" not in err
    assert not (tmp_path / "no").exists()


# -- dynamics comparison -------------------------------------------------------------


@pytest.fixture(scope="module")
def eom_cache(tmp_path_factory):
    """One EOM cache for this module's dynamics commands (derived once, by the first)."""
    return tmp_path_factory.mktemp("eom_cache")


@pytest.fixture(scope="module")
def simulate_recording(tmp_path_factory, eom_cache):
    tmp = tmp_path_factory.mktemp("simulate")
    res = _run(
        ["-m", "dynamics", "simulate", "--duration", "0.3", "--no-plots",
         "--save", str(tmp / "sim.npz"), "--rerun", str(tmp / "sim.rrd")],
        tmp, VIPERX_POUR_CACHE=str(eom_cache),
    )
    assert res.returncode == 0, res.stderr
    return np.load(tmp / "sim.npz"), read_recording(tmp / "sim.rrd"), res.stdout


def test_comparison_has_both_sources_on_one_parent(simulate_recording):
    saved, rec, stdout = simulate_recording
    assert "rerun recording:" in stdout
    T = saved["q"].shape[0]
    names = [str(n) for n in saved["joint_names"]]
    assert names == ARM_JOINTS
    for qty in ("q", "qd", "qdd"):
        for j, joint in enumerate(names):
            parent = f"simulate/compare/{qty}/{joint}"
            children = set(rec.entity_paths(parent)) - {f"/{parent}"}
            assert children == {f"/{parent}/mujoco", f"/{parent}/eom"}
            _, mj = rec.scalars(f"{parent}/mujoco")
            _, eom = rec.scalars(f"{parent}/eom")
            np.testing.assert_allclose(mj, saved[qty][:, j], rtol=0, atol=1e-12)
            np.testing.assert_allclose(eom, saved[f"eom_{qty}"][:, j], rtol=0, atol=1e-12)
            _, err = rec.scalars(f"simulate/error/{qty}/{joint}")
            np.testing.assert_allclose(err, eom - mj, atol=1e-12)
    info = rec.entities["/simulate/compare/q/waist/mujoco"]
    assert info.rows == T
    assert info.time_range["sim_time"] == pytest.approx((0.0, float(saved["t"][-1] - saved["t"][0])), abs=1e-9)
    # the EOM tracks MuJoCo closely with the true friction (the issue-4 check, loosely)
    for joint in names:
        _, err = rec.scalars(f"simulate/error/q/{joint}")
        assert np.max(np.abs(err)) < 1e-2


def test_comparison_draws_both_robots(simulate_recording):
    saved, rec, _ = simulate_recording
    T = saved["q"].shape[0]
    for src in ("mujoco", "eom"):
        t, pos = rec.column(f"simulate/scene_{src}/gripper_link", "Transform3D:translation")
        assert len(pos) == T and t[0] == 0
        # the gripper moves during the trial and stays within the arm's reach (~0.75 m)
        p = np.array([row[0] for row in pos])
        assert np.ptp(p, axis=0).max() > 1e-3 and np.linalg.norm(p, axis=1).max() < 0.9
    assert "/simulate/scene_eom/upper_arm_link/upper_arm" in rec.entities


def test_fit_friction_records_each_heldout_comparison(tmp_path, eom_cache):
    res = _run(
        ["-m", "dynamics", "fit-friction", "--method", "lsq", "--duration", "2", "--heldout-duration", "0.5",
         "--no-plots", "--quiet", "--rerun", str(tmp_path / "fit.rrd")],
        tmp_path, VIPERX_POUR_CACHE=str(eom_cache),
    )
    assert res.returncode == 0, res.stderr
    rec = read_recording(tmp_path / "fit.rrd")
    assert rec.application_id == "viperx-pour-friction"
    root = "heldout/coulomb-viscous/lsq"
    for joint in ARM_JOINTS:
        for src in ("mujoco", "eom"):
            assert rec.entities[f"/{root}/compare/q/{joint}/{src}"].rows == 501  # 0.5 s at 1 ms
        _, err = rec.scalars(f"{root}/error/q/{joint}")
        assert err[0] == 0.0 and np.max(np.abs(err)) < 0.01  # the held-out target
    assert rec.entities[f"/{root}/scene_eom/gripper_link"].rows == 501


# -- policy evaluation ---------------------------------------------------------------


def test_evaluate_records_the_policy_episode(tmp_path):
    """``python -m training.evaluate --rerun``: an (untrained) SAC policy's episode is recorded."""
    import gymnasium as gym
    import json

    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv

    import envs  # noqa: F401  (registers ViperXPour-v0)
    from training import evaluate
    from training.policy_io import save_policy

    torch.set_num_threads(1)
    venv = DummyVecEnv([lambda: gym.make("ViperXPour-v0", obs_mode="state")])
    model = SAC("MlpPolicy", venv, policy_kwargs={"net_arch": [16]}, buffer_size=100, seed=0, device="cpu")
    policy = tmp_path / "p.zip"
    save_policy(model, policy, None, {"algo": "sac", "env_id": "envs:ViperXPour-v0",
                                      "env_kwargs": {"obs_mode": "state", "controller": "servo"}})
    venv.close()
    rrd, js = tmp_path / "eval.rrd", tmp_path / "eval.json"
    code = evaluate.main(["--policy", str(policy), "--episodes", "1", "--seed", "7", "--compare", "",
                          "--json", str(js), "--rerun", str(rrd)])
    assert code == 0
    ep = json.loads(js.read_text())["results"]["trained"]["per_episode"][0]
    rec = read_recording(rrd)
    assert rec.application_id == "viperx-pour-evaluate"
    assert rec.entities["/episode_000/joints/elbow/q"].rows == ep["steps"] + 1
    _, reward = rec.scalars("episode_000/reward")
    assert len(reward) == ep["steps"] and reward.sum() == pytest.approx(ep["episode_return"], rel=1e-9)
    assert rec.entities["/episode_000/camera/overview"].time_range["step"][1] == ep["steps"] + 1  # + clear
    assert "**seed**: 7" in rec.static("episode_000/meta", "TextDocument:text")[0]
    assert str(policy) in rec.static("info", "TextDocument:text")[0]
