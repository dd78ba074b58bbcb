"""Running the scripted expert (:class:`envs.expert.PourExpert`): episodes, a video, the CLI.

The episodes go through the one rollout loop (:func:`envs.rollout.run_episode`) and are
summarised in the one runner schema (:func:`envs.rollout.summarize`). The CLI is
``python -m envs.expert`` (also ``python -m envs.expert_runner``)::

    python -m envs.expert --episodes 50 --seed 10000 --controller servo --json out/expert.json
    python -m envs.expert --env ViperXPourAmount-v0 --episodes 50 --seed 10000 --json out/amount.json
    python -m envs.expert --episodes 1 --video out/pour.mp4 --still out/pour.png
    python -m envs.expert --perception camera --episodes 50 --seed 10000 --json out/camera.json

When things go wrong: an object the camera expert cannot find is part of the task (the
expert looks again, gives up and stands still; the episode fails, its row's
``perception_failed`` says why, and the run goes on). An exception in an episode is a bug:
the run stops loudly (traceback, exit status 1), and ``--json`` still gets the finished
episodes, marked ``"complete": false`` with the ``error`` (seed, type, message).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

import numpy as np

from outputs import VIDEO_SUFFIXES

from .controllers import CONTROLLER_NAMES
from .arguments import add_robot_arguments, check_robot_flags, robot_kwargs
from .expert import ESTIMATORS, PERCEPTION_MODES, expert_for
from .rollout import EpisodeResult, run_episode, summarize
from .tasks import ENV_ID, ENV_IDS, TASK_TABLE, task_entry, task_of

__all__ = ["run_episodes", "record_episode", "summary_line", "main", "RunAborted"]


class RunAborted(RuntimeError):
    """An episode raised: the run stopped there. ``summary`` is what the finished episodes
    give (the runner schema with ``complete: False`` and ``error``: the seed, the exception's
    type and message; only those keys when no episode finished); the exception is the cause."""

    def __init__(self, message: str, summary: dict) -> None:
        super().__init__(message)
        self.summary = summary


def _make_env(env_id: str, **kwargs: Any):
    import gymnasium as gym

    task_of(env_id)  # an unknown id is refused with the valid ones
    return gym.make(env_id, **kwargs)


def _with_tracking(result: EpisodeResult, env: Any) -> EpisodeResult:
    """The episode's result with the env controller's tracking error (where it measures one)."""
    tracking = env.unwrapped.controller.tracking()
    if tracking is None:
        return result
    return dataclasses.replace(result, tracking_rms_rad=tracking.rms_rad, tracking_max_rad=tracking.max_rad)


class _CameraExpertRun:  # an envs.rollout.SeededPolicy
    """The camera expert as the runner drives it: it is shown observations with every object
    and liquid entry set to NaN (:func:`envs.perception.without_object_state`), its camera
    noise is reseeded per episode, and its last plan is kept (for its estimates)."""

    def __init__(self, expert: Any) -> None:
        self.expert = expert
        self.plan: Any = None

    def reseed(self, seed: int) -> None:
        self.expert.cameras.reseed(seed)
        self.plan = None

    @property
    def perception_failed(self) -> str | None:
        """Why the expert gave up this episode (an object missed by the cameras), or None."""
        return None if self.plan is None else self.plan.perception_failed

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        from envs.perception import without_object_state

        action, state = self.expert.predict(without_object_state(obs), state, episode_start=episode_start)
        self.plan = state[0]
        return action, state


def _localisation(plan: Any, truth: dict[str, np.ndarray], cup_on_table: bool = True) -> dict[str, float | None]:
    """Error, mm, of each estimate the camera expert made ("camera/object"; None: missed),
    and of the two it planned from ("planned/cup": the wrist's if it refined the cup).
    ``cup_on_table=False`` (the episode started with the cup in the hand): the cup is not
    looked for, and its keys are left out."""
    located = plan.located if plan is not None else {}
    out: dict[str, float | None] = {}
    keys = ("overview/cup", "overview/glass", "wrist/cup") if cup_on_table else ("overview/glass",)
    for key in keys:
        pos = located.get(key)
        out[key] = None if pos is None else float(np.linalg.norm(pos - truth[key.split("/")[1]]) * 1e3)
    if cup_on_table:
        out["planned/cup"] = out["wrist/cup"] if out["wrist/cup"] is not None else out["overview/cup"]
    out["planned/glass"] = out["overview/glass"]
    return out


def run_episodes(
    episodes: int,
    seed: int = 0,
    controller: str = "servo",
    n_particles: int | None = None,
    progress: bool = True,
    rerun: str | Path | None = None,
    env_kwargs: dict | None = None,
    env_id: str = ENV_ID,
    perception: str = "state",
    estimator: str = "privileged",
) -> dict:
    """Run the expert for ``episodes`` seeded resets (seeds seed, seed+1, ...).

    ``estimator``: amount task: "privileged" (the observation's fractions), "torque" (the
    env's joint-torque liquid observer), "camera" (the overview camera's glass fill) or "fused"
    (both; see :class:`envs.expert.PourExpert`). The summary
    always adds ``observer_error_ml``: the observer's |estimate − the simulator's cup_ml|
    over every step it is valid.

    ``perception="camera"``: the expert locates the objects with the env's cameras
    (:mod:`envs.perception`; noise seeded per episode) and is shown observations with every
    object and liquid entry set to NaN; the summary adds ``localisation_error_mm``
    (``{mean, median, p90, p95, max, n, n_missed}`` over the cup and glass estimates the
    expert planned from, a miss counting as ``envs.perception.MISS_MM``),
    ``localisation_error_mm_by`` (each estimate) and a ``localisation_error_mm`` per row. An
    object the cameras miss is not an error: the expert gives up and stands still, the episode
    fails, and its row's ``perception_failed`` says why (None where it planned);
    ``perception_failed_episodes`` counts them.

    An exception in an episode (a bug, not a miss) stops the run: :class:`RunAborted` carries
    the summary of the episodes before it (``complete: False``, ``error``), so they are not lost.

    ``env_id``: ``"ViperXPour-v0"`` or ``"ViperXPourAmount-v0"``.
    ``rerun``: optional ``.rrd`` path (or an open recorder); the episodes are recorded there.
    ``env_kwargs``: extra ``gym.make`` arguments (e.g. ``{"ctc_friction_ff": False}``; ``robot``,
    ``belief``, ``robot_randomization``: the simulated and the believed arm, recorded in the
    summary's ``env_kwargs``; a drawn arm's ``info["robot"]`` goes into its ``per_episode`` row).

    Returns the runner summary (:func:`envs.rollout.summarize`): ``success_rate`` in
    [0, 1], ``n_episodes``, ``seeds``, statistics such as ``poured_ml``, ``spilled_ml``,
    ``abs_error_ml`` (amount task) and ``tracking_rms_rad`` (``"ctc"``) as
    ``{mean, median, p90, p95, max, n}``, ``provenance`` and ``per_episode`` rows.
    """
    from outputs import OutputWriteError, provenance
    from recording import open_recording, trial_logger

    started = provenance()
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    kwargs = {"controller": controller, **(env_kwargs or {})}
    if n_particles is not None:
        kwargs["n_particles"] = n_particles
    env = _make_env(env_id, **kwargs)
    camera = perception == "camera"
    expert = expert_for(env, perception=perception, estimator=estimator)
    policy = _CameraExpertRun(expert) if camera else expert
    results, located, failed, observer_err = [], [], [], []
    error: dict | None = None
    seeds = range(seed, seed + episodes)
    if progress:
        from tqdm import tqdm

        seeds = tqdm(seeds, desc=f"expert ({controller})", unit="ep")
    rerun_error: str | None = None
    try:
        with open_recording(rerun, "viperx-pour-expert", meta={"controller": controller, "env_id": env_id}) as rec:
            log = trial_logger(rec, env, plot=env.unwrapped.recording_plot())
            for s in seeds:
                truth: dict = {}

                def on_step(env_, obs, action, reward, info, t, s=s):
                    if t == 0:
                        log.reset(obs, info, meta={"seed": s, "controller": controller})
                        u = env_.unwrapped  # the judge's truth (never shown to the camera expert)
                        truth.update(cup=u.data.xpos[u.cup_id].copy(), glass=u.data.xpos[u.glass_id].copy(),
                                     cup_on_table=not info.get("start_grasped", False))
                    else:
                        log.step(obs, action, reward, info)
                        if info.get("observed_liquid_valid"):
                            observer_err.append(abs(info["observed_liquid_ml"] - info["cup_ml"]))

                if expert.glass_source is not None:
                    expert.glass_source.reseed(s)  # the glass camera's noise, per episode seed
                try:
                    result = _with_tracking(run_episode(env, policy, s, on_step=on_step), env)
                except Exception as exc:  # a bug, not a perception miss (those end an episode as failed)
                    error, cause = {"seed": int(s), "type": type(exc).__name__, "message": str(exc)}, exc
                    break
                results.append(result)
                if camera:
                    located.append(_localisation(policy.plan, truth, cup_on_table=truth["cup_on_table"]))
                    failed.append(policy.perception_failed)
            log.close()
    except OutputWriteError as exc:  # the recording could not be written when it was closed
        if not results and error is None:
            raise
        rerun_error = str(exc)  # the episodes still count: said in the summary, the run goes on
    env.close()
    if camera:
        expert.cameras.close()
    if expert.glass_source is not None:
        expert.glass_source.close()
    meta = {"runner": "envs.expert", "env_id": env_id, "controller": controller, "env_kwargs": kwargs,
            "liquid_ml": env.unwrapped.liquid_ml, "perception": perception, "estimator": estimator}
    if error is not None and not results:
        summary = {**meta, "n_episodes": 0, "complete": False, "error": error,
                   **({"rerun_error": rerun_error} if rerun_error else {})}
        raise RunAborted(f"episode seed {error['seed']} raised {error['type']}: {error['message']}",
                         summary) from cause
    summary = summarize(results, meta=meta, provenance_at_start=started)
    from outputs import error_stats

    summary["observer_error_ml"] = error_stats(observer_err)
    if camera:
        from envs.perception import error_stats_with_misses

        for row, loc, why in zip(summary["per_episode"], located, failed):
            row["localisation_error_mm"] = loc
            row["perception_failed"] = why
        summary["perception_failed_episodes"] = sum(why is not None for why in failed)
        summary["localisation_error_mm"] = error_stats_with_misses(
            [x[k] for x in located for k in ("planned/cup", "planned/glass") if k in x]
        )
        keys = dict.fromkeys(k for x in located for k in x)
        summary["localisation_error_mm_by"] = {
            k: error_stats_with_misses([x[k] for x in located if k in x]) for k in keys
        }
        summary["perception_data"] = "simulated renders with a modelled depth noise (not a real camera)"
    if rerun_error is not None:
        summary["rerun_error"] = rerun_error
    if error is not None:
        summary.update(complete=False, error=error)
        raise RunAborted(f"episode seed {error['seed']} raised {error['type']}: {error['message']} "
                         f"(after {len(results)} finished episodes)", summary) from cause
    return summary


def record_episode(
    path: str | Path,
    seed: int = 0,
    controller: str = "servo",
    still: str | Path | None = None,
    width: int = 640,
    height: int = 480,
    fps: int = 25,
    camera: str = "closeup",
    env_id: str = ENV_ID,
    perception: str = "state",
    shadows: bool = True,
    env_kwargs: dict | None = None,
) -> dict:
    """Run one expert episode and write a video/GIF of it (``.mp4`` or ``.gif``).

    Only the frames the video keeps are rendered (a GIF's every GIF_STRIDE-th, see
    :func:`outputs.video.frame_step`); the still is rendered from the physics saved at its step.

    Args:
        path: output file; its suffix chooses the format; its folder must exist.
        still: optional PNG path for one frame at the height of the pour.
        camera: the env's ``render_camera`` ("closeup", "overview" or "wrist_cam").
        shadows: False renders without the model's shadows: a quicker, flatter preview (on a
            software renderer such as llvmpipe the shadow map is most of a frame's cost); the
            observation images, rendered without shadows either way, are unchanged.
    Returns: the final ``info`` plus ``frames`` (the episode's frame count: its steps and the
    reset) and the written paths.
    """
    import copy

    import imageio.v2 as imageio
    import mujoco

    from outputs import check_output_path, write_video
    from outputs.video import frame_step

    path = check_output_path(path, what="video", suffixes=VIDEO_SUFFIXES)
    if still is not None:
        still = check_output_path(still, what="still", suffixes=(".png",))
    env = _make_env(env_id, controller=controller, render_mode="rgb_array", render_width=width,
                    render_height=height, render_camera=camera, **(env_kwargs or {}))
    if not shadows:
        env.unwrapped.model.vis.quality.shadowsize = 0  # read when the renderer is made
    step = frame_step(path)
    frames: list = []
    n_frames = 0
    last: dict = {}
    best = {"flight": -1.0, "frame": None, "data": None}

    def grab(env_, obs, action, reward, info, t):
        nonlocal n_frames
        n_frames += 1
        frame = env_.render() if t % step == 0 else None
        if frame is not None:
            frames.append(frame)
        last.clear()
        last.update(info)
        if t == 0 or still is None:
            return
        # The still: the frame with most liquid in the air (mid-pour); a frame the video skips
        # is rendered after the episode from a copy of the physics at its step.
        flight = info["fraction_outside"] - info["fraction_spilled"]
        if flight > best["flight"] or (best["frame"] is None and best["data"] is None):
            data = None if frame is not None else copy.copy(env_.unwrapped.data)
            best.update(flight=flight, frame=frame, data=data)

    try:
        expert = expert_for(env, perception=perception)
        run_episode(env, _CameraExpertRun(expert) if perception == "camera" else expert, seed, on_step=grab)
        if still is not None and best["frame"] is None:
            u = env.unwrapped
            mujoco.mj_copyData(u.data, u.model, best["data"])
            best["frame"] = env.render()
    finally:
        env.close()
    write_video(path, frames, fps=fps, step=step)
    out = {k: v for k, v in last.items() if k != "reward_terms"}
    out.update(frames=n_frames, video=str(path))
    if still is not None:
        imageio.imwrite(still, best["frame"])
        out["still"] = str(still)
    return out


def summary_line(summary: dict) -> str:
    """The one-line result the CLI prints: env, controller, success, poured and spilled ml, errors."""
    line = (
        f"{summary['env_id']} controller={summary['controller']} episodes={summary['n_episodes']} "
        f"success={summary['success_rate']:.0%} "
        f"poured={summary['poured_ml']['mean']:.1f} ml spilled={summary['spilled_ml']['mean']:.1f} ml"
    )
    if "abs_error_ml" in summary:
        e = summary["abs_error_ml"]
        line += f" |error| median={e['median']:.1f} p90={e['p90']:.1f} max={e['max']:.1f} ml"
    if "tracking_rms_rad" in summary:
        line += (f" tracking_rms={summary['tracking_rms_rad']['mean']:.4f} rad"
                 f" max={summary['tracking_max_rad']:.4f} rad")
    if summary.get("observer_error_ml", {}).get("n"):
        e = summary["observer_error_ml"]
        line += f" observer |error| median={e['median']:.1f} p90={e['p90']:.1f} ml"
    if "localisation_error_mm" in summary:
        e = summary["localisation_error_mm"]
        line += (f" localisation median={e['median']:.2f} p95={e['p95']:.2f} mm"
                 f" missed={e['n_missed']}/{e['n']}")
    if summary.get("perception_failed_episodes"):
        line += f" perception_failed={summary['perception_failed_episodes']}/{summary['n_episodes']}"
    return line


def main(argv: list[str] | None = None) -> int:
    from outputs import check_cli_outputs, write_json
    from recording import add_rerun_argument
    from outputs import argtypes

    p = argparse.ArgumentParser(prog="python -m envs.expert",
                                description="Run the model-based scripted expert on the pour tasks.")
    p.add_argument("--env", default=ENV_ID, choices=list(ENV_IDS), help="the task")
    p.add_argument("--episodes", type=int, default=10, help="number of seeded episodes")
    p.add_argument("--seed", type=argtypes.seed, default=0,
                   help="seed of the first episode, a non-negative integer (tune below 10000, report "
                        "from 10000 on)")
    p.add_argument("--controller", default="servo", choices=list(CONTROLLER_NAMES))
    p.add_argument("--particles", type=int, default=None, help="liquid particle count")
    p.add_argument("--perception", default="state", choices=list(PERCEPTION_MODES),
                   help="where the expert learns the cup and glass poses: the state, or the cameras "
                        "(envs.perception; the amount task with --estimator torque, camera or fused)")
    p.add_argument("--estimator", default="privileged", choices=list(ESTIMATORS),
                   help="amount task: stop the pour on the simulator's fractions (privileged), the "
                        "joint-torque liquid observer (torque), the overview camera's glass fill "
                        "(camera, envs.glass_fill) or both (fused)")
    p.add_argument("--visual-randomization", action="store_true",
                   help="the env option: lights, colours and camera poses (5 mm, 0.5 deg) varied per episode")
    add_robot_arguments(p)
    p.add_argument(
        "--no-friction-ff", action="store_true",
        help="ctc only: leave out the joint-friction feed-forward (the bare formula)",
    )
    p.add_argument("--json", type=Path, default=None, help="write the results here (its folder must exist)")
    p.add_argument("--video", type=Path, default=None,
                   help="also record episode --seed to .mp4/.gif (its folder must exist)")
    p.add_argument("--still", type=Path, default=None, help="with --video: PNG of the pour")
    add_rerun_argument(p)
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.still is not None and args.video is None:
        p.error("--still needs --video")
    if args.estimator != "privileged" and not task_entry(args.env).meters_amount:
        metered = ", ".join(e.env_id for e in TASK_TABLE if e.meters_amount)
        p.error(f"--estimator {args.estimator} meters the liquid for a task that meters an amount ({metered}), "
                f"not {args.env}")
    if args.perception == "camera" and task_entry(args.env).meters_amount and args.estimator == "privileged":
        p.error(f"--perception camera on {args.env} needs --estimator torque, camera or fused (--estimator "
                "privileged reads the simulator's liquid fractions, which no camera measures)")
    # Every output path is checked before any episode runs.
    check_cli_outputs(p, [("--json", args.json, (".json",)), ("--video", args.video, VIDEO_SUFFIXES),
                          ("--still", args.still, (".png",))])
    try:  # the robot flags name the flag (an arm file of another arm, say) before any episode
        check_robot_flags(args)
    except ValueError as exc:
        p.error(str(exc))
    env_kwargs = {**({"ctc_friction_ff": False} if args.no_friction_ff else {}),
                  **({"visual_randomization": True} if args.visual_randomization else {}),
                  **robot_kwargs(args)} or None
    try:
        summary = run_episodes(
            args.episodes, args.seed, args.controller, args.particles, rerun=args.rerun,
            env_kwargs=env_kwargs,
            env_id=args.env, perception=args.perception, estimator=args.estimator,
        )
    except RunAborted as exc:
        # A bug in an episode: loud (the traceback, exit 1), but the finished episodes are kept.
        import traceback

        traceback.print_exception(exc.__cause__ if exc.__cause__ is not None else exc)
        print(f"error: {exc}", file=sys.stderr)
        if exc.summary.get("rerun_error"):
            print(f"error: {exc.summary['rerun_error']}", file=sys.stderr)
        if args.json is not None:
            write_json(args.json, exc.summary)
            print(f"wrote {args.json} (partial: complete=false)", file=sys.stderr)
        return 1
    except ValueError as exc:  # e.g. a particle count the cup cannot hold (before any episode)
        p.error(str(exc))
    print(summary_line(summary))
    if args.json is not None:
        write_json(args.json, summary)
        print(f"wrote {args.json}")
    if args.video is not None:
        res = record_episode(args.video, args.seed, args.controller, still=args.still, env_id=args.env,
                             perception=args.perception, env_kwargs=env_kwargs)
        print(f"wrote {res['video']}" + (f" and {res['still']}" if "still" in res else ""))
    if summary.get("rerun_error"):  # the episodes and their JSON stand; the recording does not
        print(f"error: {summary['rerun_error']}", file=sys.stderr)
        return 2
    if args.rerun is not None:
        print(f"wrote {args.rerun} (open it with: rerun {args.rerun})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
