"""Evaluate a saved policy next to the random policy and the model-based expert.

    python -m training.evaluate --policy training/policies/sac_state_servo.zip --episodes 50 --seed 1000

prints success rate, poured fraction and spilled fraction (mean ± std over episodes with seeds
``seed, seed+1, ...``) for the trained policy, a uniform random policy and the scripted expert;
``--json PATH`` writes the same numbers (and per-episode rows), ``--video PATH.mp4`` writes the
trained policy's first episode from the overview camera.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from envs.arguments import add_robot_arguments, check_robot_flags, robot_kwargs
from envs.controllers import CONTROLLER_NAMES
from outputs import VIDEO_SUFFIXES, OutputPathError, argtypes, check_output_path, write_json
from recording import add_rerun_argument
from training.evaluation.policy_eval import (BASELINES, DEFAULT_SEED, WHO, evaluate_baseline,
                                             evaluate_policy_file, format_table, run_evaluation,
                                             write_video)

__all__ = ["WHO", "BASELINES", "DEFAULT_SEED", "evaluate_policy_file", "evaluate_baseline", "write_video",
           "format_table", "run_evaluation", "main"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m training.evaluate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", required=True, help="policy zip (or the name of a shipped one)")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=argtypes.seed, default=DEFAULT_SEED,
                    help="first evaluation seed (unseen in training)")
    ap.add_argument("--obs", default=None, help="observation mode (default: the policy's)")
    ap.add_argument("--controller", default=None, help=f"{' or '.join(CONTROLLER_NAMES)} (default: the policy's)")
    ap.add_argument("--compare", default="random,expert",
                    help="comma list to run on the same seeds: random, expert, or another policy (a path or a "
                         "shipped name such as sac_state_servo); '' for none")
    ap.add_argument("--visual-randomization", action="store_true",
                    help="evaluate every policy with the env's visual_randomization on")
    add_robot_arguments(ap)  # recorded in the JSON's env_extra
    ap.add_argument("--json", type=Path, default=None, help="write the results here (.json; its folder must exist)")
    ap.add_argument("--video", type=Path, default=None,
                    help="write the first episode as MP4/GIF (.mp4 or .gif; its folder must exist)")
    add_rerun_argument(ap)  # records the trained policy's episodes
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    if a.episodes < 1:
        print(f"error: --episodes must be >= 1, got {a.episodes}", file=sys.stderr)
        return 2
    try:  # every output path before any episode runs
        if a.json is not None:
            a.json = check_output_path(a.json, what="--json", suffixes=(".json",))
        if a.video is not None:
            a.video = check_output_path(a.video, what="--video", suffixes=VIDEO_SUFFIXES)
    except OutputPathError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:  # the robot flags, naming the flag, before any policy is loaded
        check_robot_flags(a)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    env_extra = {**({"visual_randomization": True} if a.visual_randomization else {}), **robot_kwargs(a)} or None
    try:
        report = run_evaluation(policy=a.policy, episodes=a.episodes, seed=a.seed, obs=a.obs,
                                controller=a.controller, rerun=a.rerun,
                                compare=tuple(w.strip() for w in a.compare.split(",") if w.strip()),
                                env_extra=env_extra)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{a.episodes} episodes, seeds {a.seed}..{a.seed + a.episodes - 1}")
    print(format_table(report["results"]))
    for who, p in report["paired"].items():
        print(f"{who}: success {p['difference']:+.3f}, paired {p['level']:.0%} interval "
              f"[{p['ci'][0]:+.3f}, {p['ci'][1]:+.3f}] over {p['n']} seeds")
    # The results first: a recording or a video that cannot be written must not cost them.
    if a.json is not None:
        write_json(a.json, report)
        print(f"wrote {a.json}")
    rc = 0
    if "rerun_error" in report:
        print(f"error: {report['rerun_error']}", file=sys.stderr)
        rc = 2
    elif a.rerun is not None:
        print(f"rerun recording: {a.rerun} (open it with: rerun {a.rerun})")
    if a.video is not None:
        try:
            print(f"video: {write_video(a.video, a.policy, a.seed, a.obs, a.controller, env_extra=env_extra)}")
        except (ValueError, OSError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            rc = 2
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
