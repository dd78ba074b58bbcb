"""Distil the privileged expert into an image policy (camera image + proprioception only).

    python -m training.distill --out runs/bc_rgb --episodes 300 --image-size 64 --camera overview

1. **Data.** The env runs in ``obs_mode="state+rgb"`` with the time feature and, by default,
   ``visual_randomization`` (lights, colours, camera pose within calibration error). The scripted
   expert acts from the state with DART noise (Laskey et al. 2017: executed actions perturbed,
   labels clean); every step keeps the image, the state (the privileged label) and the expert's
   action.
2. **Estimator.** :class:`training.image_policy.StateEstimator` learns the privileged state
   entries (object poses, liquid fractions, relative vectors) from image + proprioception,
   by regression in the state's normalised units. Episodes are split 90/10 for a held-out error.
   ``--grasp-weight`` draws the grasp's frames (:func:`~training.imitation.distill_labels.grasp_moment`) more often. ``--held-cup``
   places the cup, while the gripper holds it, from the pinch's forward kinematics through the
   grasp measured on the expert's episodes (:func:`~training.imitation.distill_labels.held_cup_pose`), not from the image;
   ``--held-full`` adds that the held cup's liquid is all in it until it tilts to the pour onset
   measured on the same episodes (:func:`~training.imitation.distill_labels.pour_onset_tilt`).
3. **Head.** SAC's actor MLP is fitted to the expert's actions on the *estimated* state
   (behaviour cloning), so it learns to act on the estimator's errors; ``--head-on state`` fits
   it on the privileged state instead, as a state policy is cloned (at run time it still reads
   the estimate), and ``--head-episodes`` adds expert episodes run in ``obs_mode="state"`` for it
   alone (no rendering: 0.8 s an episode on this machine against 1.0-1.7 s for an image episode);
   ``--head-init`` starts it from a state policy's actor instead of from scratch.
4. **DAgger** (optional, ``--dagger-iterations``): the student drives (mixed with the expert with
   probability beta), the expert labels what it visits, and both stages are refitted on all the
   data so far. With an evaluation, each fit stage's student is saved (``OUT/stage_LABEL.zip``)
   and scored on the tuning seeds, and the best becomes ``OUT/policy.zip``.
5. **Evaluation** on ``--eval-episodes`` tuning seeds in the plain ``"rgb"`` env, and the policy
   (an SB3 SAC ``MultiInputPolicy`` zip) is written to ``OUT/policy.zip`` with its metadata
   (command, wall time, data and fit statistics). ``python -m training.evaluate --policy
   OUT/policy.zip`` loads it like the state policy.

``--robot``, ``--belief``, ``--robot-randomization`` and ``--joint-sensor`` (the env arguments of the
same names) go into every env of the run and the policy's ``env_kwargs``: with ``--robot-randomization
full`` each demonstration episode (DART) is on a newly drawn arm.

The student never reads the state at run time: the policy's observation space is the ``"rgb"``
observation (``image``, ``proprio``) plus the time feature.

This module is the command line; the run is :func:`training.imitation.distill_run.run_distill`.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from envs.arguments import add_robot_arguments
from envs.controllers import CONTROLLER_NAMES
from envs.pour_env import CAMERAS
from outputs import argtypes, to_jsonable
from training.imitation.distill_request import HEAD_INPUTS, DistillRequest
from training.imitation.distill_run import run_distill


def build_parser() -> argparse.ArgumentParser:
    d = DistillRequest(out=Path("."))
    ap = argparse.ArgumentParser(prog="python -m training.distill", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True, help="run folder (OUT/policy.zip, OUT/summary.json)")
    ap.add_argument("--controller", default=d.controller, help=f"{', '.join(CONTROLLER_NAMES)}")
    ap.add_argument("--camera", default=d.camera, help=f"observation camera: {', '.join(CAMERAS)}")
    ap.add_argument("--image-size", type=int, default=d.image_size, help="square image side, px")
    ap.add_argument("--episodes", type=int, default=d.episodes, help="expert (DART) episodes")
    ap.add_argument("--noise-std", type=argtypes.finite_float, default=d.noise_std,
                    help="DART action noise (action units)")
    ap.add_argument("--no-visual-randomization", action="store_true",
                    help="collect without visual_randomization (on by default)")
    ap.add_argument("--estimator-epochs", type=int, default=d.estimator_epochs)
    ap.add_argument("--estimator-fraction", type=argtypes.finite_float, default=d.estimator_fraction,
                    help="share of the training frames each estimator epoch visits (0, 1]")
    ap.add_argument("--head-epochs", type=int, default=d.head_epochs)
    ap.add_argument("--batch-size", type=int, default=d.batch_size)
    ap.add_argument("--learning-rate", type=argtypes.finite_float, default=d.learning_rate)
    ap.add_argument("--keypoints", type=int, default=d.keypoints, help="CNN keypoint channels")
    ap.add_argument("--anchor-weight", type=argtypes.finite_float, default=d.anchor_weight,
                    help="weight of the anchor loss (the first keypoints on the cup and the glass); 0: off")
    ap.add_argument("--no-lift", action="store_true",
                    help="estimate the objects' positions by the MLP alone, not from the anchors' rays")
    ap.add_argument("--resume", type=Path, default=None,
                    help="go on from this image student (its policy.zip): fit it on this run's data, then DAgger")
    ap.add_argument("--head-init", type=Path, default=None, help="start the head from this state policy zip")
    ap.add_argument("--dagger-iterations", type=int, default=d.dagger_iterations)
    ap.add_argument("--dagger-episodes", type=int, default=d.dagger_episodes)
    ap.add_argument("--dagger-beta", type=argtypes.finite_float, default=d.dagger_beta)
    ap.add_argument("--dagger-epochs", type=int, default=d.dagger_epochs, help="estimator epochs per DAgger fit")
    ap.add_argument("--grasp-weight", type=argtypes.finite_float, default=d.grasp_weight,
                    help="how much likelier a grasp-moment frame is drawn into an estimator epoch (needs "
                         "--estimator-fraction < 1)")
    ap.add_argument("--first-image", action="store_true",
                    help="the student also sees the episode's reset image (the env's first_image option)")
    ap.add_argument("--held-cup", action="store_true",
                    help="place the held cup from the pinch's kinematics through the expert's measured grasp")
    ap.add_argument("--held-full", action="store_true",
                    help="with --held-cup: the held cup's liquid is all in it until it tilts to the "
                         "measured pour onset")
    ap.add_argument("--head-on", default=d.head_on,
                    help=f"what the head is cloned on: {', '.join(HEAD_INPUTS)} (the privileged state)")
    ap.add_argument("--head-episodes", type=int, default=d.head_episodes,
                    help="with --head-on state: extra expert episodes for the head alone, run without images")
    ap.add_argument("--layouts", type=int, default=d.layouts,
                    help="extra scenes for the estimator only: a reset and a random sweep of the arm each")
    ap.add_argument("--layout-steps", type=int, default=d.layout_steps, help="steps of each layout scene's sweep")
    ap.add_argument("--layout-every", type=int, default=d.layout_every, help="keep every k-th frame of a sweep")
    ap.add_argument("--layout-grasped", type=argtypes.finite_float, default=d.layout_grasped,
                    help="share of layout scenes that start with the cup in the gripper")
    ap.add_argument("--n-envs", type=int, default=d.n_envs)
    ap.add_argument("--seed", type=argtypes.seed, default=d.seed)
    ap.add_argument("--eval-episodes", type=int, default=d.eval_episodes, help="tuning-seed episodes at the end")
    ap.add_argument("--eval-seed", type=argtypes.seed, default=d.eval_seed)
    ap.add_argument("--no-progress", action="store_true")
    add_robot_arguments(ap)  # in every env of the run: the expert's demonstrations are on these arms
    return ap


def parse_args(argv: list[str] | None = None) -> DistillRequest:
    ns = build_parser().parse_args(argv)
    args = argv if argv is not None else sys.argv[1:]
    command = "python -m training.distill " + " ".join(shlex.quote(a) for a in args)
    return DistillRequest(out=ns.out, controller=ns.controller, camera=ns.camera, image_size=ns.image_size,
                          episodes=ns.episodes, noise_std=ns.noise_std,
                          visual_randomization=not ns.no_visual_randomization, estimator_epochs=ns.estimator_epochs,
                          estimator_fraction=ns.estimator_fraction,
                          head_epochs=ns.head_epochs, batch_size=ns.batch_size, learning_rate=ns.learning_rate,
                          keypoints=ns.keypoints, anchor_weight=ns.anchor_weight, lift=not ns.no_lift,
                          head_init=ns.head_init, resume=ns.resume, dagger_iterations=ns.dagger_iterations,
                          dagger_episodes=ns.dagger_episodes, dagger_beta=ns.dagger_beta,
                          dagger_epochs=ns.dagger_epochs, grasp_weight=ns.grasp_weight,
                          first_image=ns.first_image, held_cup=ns.held_cup, held_full=ns.held_full, head_on=ns.head_on,
                          head_episodes=ns.head_episodes, layouts=ns.layouts, layout_steps=ns.layout_steps,
                          layout_every=ns.layout_every, layout_grasped=ns.layout_grasped, n_envs=ns.n_envs,
                          seed=ns.seed,
                          eval_episodes=ns.eval_episodes, eval_seed=ns.eval_seed, progress=not ns.no_progress,
                          command=command, robot=ns.robot, belief=ns.belief,
                          robot_randomization=ns.robot_randomization, joint_sensor=ns.joint_sensor)


def main(argv: list[str] | None = None) -> int:
    try:
        req = parse_args(argv)
        res = run_distill(req)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(to_jsonable({"policy": str(res.policy), "wall_time_s": res.wall_time_s, "eval": res.eval,
                                  "estimator_val_mm": res.estimator_val_mm}), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
