"""An image policy's state estimate scored while it drives (closed loop): the runs behind
``python -m training.estimate_check`` (its command line). The student runs in its own env in
``"state+rgb"`` mode (shown only its ``"rgb"`` part); its estimate, read off its own forward pass,
is compared with the state for ``FIELDS`` at ``REPORT_STEPS`` and over each episode
(:class:`EpisodeCheck`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from envs.pour_env import OBS_LAYOUT
from training.env_spec import EnvSpec
from training.image_policy import StateEstimator, student_obs
from training.policy_io import load_policy

__all__ = ["FIELDS", "REPORT_STEPS", "EpisodeCheck", "check_policy"]

FIELDS = ("cup_pos", "glass_pos", "pinch_to_grasp")
REPORT_STEPS = (0, 40, 80, 120, 160)


@dataclass
class EpisodeCheck:
    """One episode: ``error_mm[field]`` at each of ``steps``; ``median_mm[field]`` over the episode."""

    seed: int
    steps: list[int]
    error_mm: dict[str, list[float]] = field(default_factory=dict)
    median_mm: dict[str, float] = field(default_factory=dict)
    success: bool = False
    poured_ml: float = 0.0


def check_policy(*, policy: str | Path, seeds: range, visual_randomization: bool = False,
                 max_steps: int = 400) -> list[EpisodeCheck]:
    """Run the image policy ``policy`` on ``seeds`` and score its estimate against the state."""
    th.set_num_threads(1)
    lp = load_policy(policy)
    ext = lp.model.actor.features_extractor
    if not isinstance(ext, StateEstimator):
        raise ValueError(f"{policy}: not an image student (its features extractor is {type(ext).__name__}, "
                         "not training.image_policy.StateEstimator)")
    spec = EnvSpec.from_meta(lp.meta).replace(obs_mode="state+rgb", visual_randomization=visual_randomization)
    env = spec.validate().make(monitor=False)
    std, mean = ext.std.numpy(), ext.mean.numpy()
    # The estimate is read off the policy's own forward pass (one CNN pass a step, and exactly the
    # features its action came from).
    seen: list[th.Tensor] = []
    hook = ext.register_forward_hook(lambda module, args, output: seen.append(output.detach()))
    out = []
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            rows: dict[str, list[float]] = {f: [] for f in FIELDS}
            info: dict[str, Any] = {}
            for t in range(max_steps):
                seen.clear()
                action, _ = lp.model.predict(student_obs(obs), deterministic=True)
                est = seen[-1][0].numpy() * std + mean
                for f in FIELDS:
                    rows[f].append(1000.0 * float(np.linalg.norm(est[OBS_LAYOUT[f]] - obs["state"][OBS_LAYOUT[f]])))
                obs, _, term, trunc, info = env.step(action)
                if term or trunc:
                    break
            steps = [s for s in REPORT_STEPS if s < len(rows[FIELDS[0]])]
            out.append(EpisodeCheck(seed=seed, steps=steps, error_mm={f: [rows[f][s] for s in steps] for f in FIELDS},
                                    median_mm={f: float(np.median(rows[f])) for f in FIELDS},
                                    success=bool(info.get("is_success", False)),
                                    poured_ml=float(info.get("poured_ml", 0.0))))
    finally:
        hook.remove()
        env.close()
    return out
