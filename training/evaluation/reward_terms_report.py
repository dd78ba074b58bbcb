"""Where a policy's return comes from: the runs behind ``python -m training.reward_terms`` (its
command line). A policy (a saved one, or a ``training.train`` run's newest checkpoint through
:func:`policy_from_run`) on a few seeds, its env's reward terms summed per episode with the
closest pinch-to-grasp distance and the grasp, lift, pour and cup-rise measures
(:class:`TermReport`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs.pour_env import OBS_LAYOUT
from training.rl.checkpoint import latest_checkpoint
from training.rl.algos import algo_class
from training.policy_io import LoadedPolicy, read_vecnormalize
from envs.rollout import run_episode
from training.env_spec import EnvSpec

__all__ = ["TermReport", "reward_terms", "policy_from_run"]


@dataclass
class TermReport:
    """Per episode (means over ``episodes``): each reward term's sum, the return, the closest
    pinch-to-grasp-point distance (mm) and the shares of episodes in which the cup was grasped,
    lifted (the lift term above zero) and liquid reached the glass. Read from the simulator,
    whatever the reward's shaping: the steps with the cup grasped, the cup's mean rise above
    its rest height over those steps (mm; its centre of mass) and each episode's highest rise
    (mm), and the same for its clearance off the table (``cup_clearance``: a cup tipped onto
    its edge rises but is not clear)."""

    episodes: int
    seeds: list[int]
    term_sums: dict[str, float]
    episode_return: float
    closest_pinch_to_grasp_mm: list[float]
    grasped: float
    lifted: float
    poured: float
    grasped_steps: float
    mean_rise_while_grasped_mm: float
    max_rise_mm: list[float]
    mean_clearance_while_grasped_mm: float
    max_clearance_mm: list[float]


def policy_from_run(run: Path) -> LoadedPolicy:
    """The newest checkpoint of a ``training.train`` run as a policy, with the task's env (the
    run's env options less the curriculum)."""
    saved_path = Path(run) / "run.json"
    if not saved_path.is_file():
        raise FileNotFoundError(f"--run {run}: no run.json (not a training.train run folder)")
    saved = json.loads(saved_path.read_text())
    ckpt = latest_checkpoint(Path(run))
    if ckpt is None:
        raise FileNotFoundError(f"--run {run}: no checkpoint yet")
    algo = saved["args"]["algo"]
    model = algo_class(algo).load(ckpt.model, device="cpu")
    vecnorm = None
    if ckpt.vecnormalize.is_file():
        vecnorm = read_vecnormalize(ckpt.vecnormalize)
        vecnorm.training = False
    meta = {"algo": algo, **EnvSpec.from_meta(saved).task().to_meta(),
            "checkpoint": str(ckpt.folder), "rl_timesteps": ckpt.num_timesteps}
    return LoadedPolicy(model, vecnorm, meta)


def reward_terms(policy: LoadedPolicy, *, episodes: int, seed: int) -> TermReport:
    """Run ``policy`` (deterministic) on seeds ``seed..seed+episodes-1`` in its own env (state
    observations: the pinch-to-grasp vector is read off them) and sum the reward terms."""
    spec = EnvSpec.from_meta(policy.meta)
    if spec.obs_mode != "state":
        raise ValueError("reward_terms reads the pinch-to-grasp vector from state observations; "
                         f"the policy's env_kwargs.obs_mode is {spec.obs_mode!r}")
    env = spec.make(monitor=False)
    sums: list[dict[str, float]] = []
    closest, grasped, lifted, poured, returns = [], [], [], [], []
    held_steps, rise_sum, max_rise, clear_sum, max_clear = [], [], [], [], []
    sl = OBS_LAYOUT["pinch_to_grasp"]
    try:
        for s in range(seed, seed + episodes):
            acc: dict[str, float] = {}
            seen = {"d": np.inf, "grasped": False, "lifted": False, "poured": False,
                    "held": 0, "rise_sum": 0.0, "max_rise": -np.inf, "clear_sum": 0.0, "max_clear": -np.inf}

            def on_step(env_, obs, action, reward, info, t):
                state = obs if not isinstance(obs, dict) else obs["state"]
                seen["d"] = min(seen["d"], float(np.linalg.norm(np.asarray(state)[sl])))
                for k, v in info.get("reward_terms", {}).items():
                    acc[k] = acc.get(k, 0.0) + float(v)
                seen["grasped"] |= bool(info.get("grasped", False))
                seen["lifted"] |= info.get("reward_terms", {}).get("lift", 0.0) > 0
                seen["poured"] |= float(info.get("fraction_in_glass", 0.0)) > 0
                u = env_.unwrapped
                rise, clear = u.cup_rise(), u.cup_clearance()  # m
                seen["max_rise"] = max(seen["max_rise"], rise)
                seen["max_clear"] = max(seen["max_clear"], clear)
                if info.get("grasped", False):
                    seen["held"] += 1
                    seen["rise_sum"] += rise
                    seen["clear_sum"] += clear

            res = run_episode(env, policy, s, deterministic=True, on_step=on_step)
            sums.append(acc)
            returns.append(res.episode_return)
            closest.append(round(seen["d"] * 1000.0, 1))
            grasped.append(seen["grasped"])
            lifted.append(seen["lifted"])
            poured.append(seen["poured"])
            held_steps.append(seen["held"])
            rise_sum.append(seen["rise_sum"])
            max_rise.append(round(seen["max_rise"] * 1000.0, 1))
            clear_sum.append(seen["clear_sum"])
            max_clear.append(round(seen["max_clear"] * 1000.0, 1))
    finally:
        env.close()
    keys = sorted({k for a in sums for k in a})
    return TermReport(episodes=episodes, seeds=list(range(seed, seed + episodes)),
                      term_sums={k: float(np.mean([a.get(k, 0.0) for a in sums])) for k in keys},
                      episode_return=float(np.mean(returns)), closest_pinch_to_grasp_mm=closest,
                      grasped=float(np.mean(grasped)), lifted=float(np.mean(lifted)), poured=float(np.mean(poured)),
                      grasped_steps=float(np.mean(held_steps)),
                      mean_rise_while_grasped_mm=1000.0 * float(sum(rise_sum) / max(sum(held_steps), 1)),
                      max_rise_mm=max_rise,
                      mean_clearance_while_grasped_mm=1000.0 * float(sum(clear_sum) / max(sum(held_steps), 1)),
                      max_clearance_mm=max_clear)
