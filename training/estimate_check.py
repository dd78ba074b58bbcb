"""How far off an image policy's state estimate is *while it drives* (closed loop).

    python -m training.estimate_check --policy runs/bc_rgb/policy.zip --episodes 3 --seed 6000

The held-out error that ``training.distill`` reports is measured on the expert's episodes; a
student that drives differently may see frames no expert episode showed. This runs the student
in its own env (``"state+rgb"``, so the truth is at hand; the student is shown only its
``"rgb"`` part) and prints, per episode, the estimate's error at a few steps and its median over
the episode for the cup's and the glass's positions and the pinch-to-grasp vector (mm), with the
episode's outcome. ``--json`` writes the same. Nothing here trains or changes the policy.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from envs.pour_env import OBS_LAYOUT
from outputs import argtypes
from training.env_spec import EnvSpec
from training.image_policy import StateEstimator, student_obs
from training.policy_io import load_policy

__all__ = ["EpisodeCheck", "check_policy", "main"]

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


def main(argv: list[str] | None = None) -> int:
    from outputs import check_cli_outputs, write_json

    p = argparse.ArgumentParser(prog="python -m training.estimate_check", description=__doc__.split("\n")[0])
    p.add_argument("--policy", required=True, help="an image policy zip (training.distill's policy.zip)")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--seed", type=argtypes.seed, default=6000, help="first episode seed")
    p.add_argument("--visual-randomization", action="store_true")
    p.add_argument("--json", type=Path, default=None, help="write the rows here (.json; its folder must exist)")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    check_cli_outputs(p, [("--json", args.json, (".json",))])
    try:
        rows = check_policy(policy=args.policy, seeds=range(args.seed, args.seed + args.episodes),
                            visual_randomization=args.visual_randomization)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for r in rows:
        at = "  ".join(f"{f} " + "/".join(f"{v:.0f}" for v in r.error_mm[f]) for f in FIELDS)
        med = ", ".join(f"{f} {r.median_mm[f]:.1f}" for f in FIELDS)
        print(f"seed {r.seed}: error mm at steps {r.steps}: {at}; episode median: {med}; "
              f"success {r.success}, poured {r.poured_ml:.0f} ml")
    if args.json is not None:
        write_json(args.json, {"policy": str(args.policy), "rows": [asdict(r) for r in rows]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
