"""Evaluating saved policies: the runs behind ``python -m training.evaluate`` (its command line).

A saved policy in the env it was trained for (its metadata's spec; ``--obs``/``--controller`` other
than the policy's refused before any env is built), next to the random policy, the scripted expert
or other saved policies on the same seeds; the paired success differences, the printed table and
the video of an episode.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from envs.pour_env import FIRST_IMAGE
from outputs import VIDEO_SUFFIXES, OutputWriteError, argtypes, check_output_path
from recording import open_recording, step_hook
from training.env_spec import CLI_NAMES, EVALUATION_CHOOSES, EnvSpec
from training.experts import expert_factory_for
from training.policy_io import check_policy_matches_env, load_policy, read_meta, resolve_policy_path
from envs.rollout import RandomPolicy, StepHook, evaluate_episodes, run_episode
from training.rl.vec import episode_plot

WHO = ("trained", "random", "expert")
BASELINES = ("random", "expert")
DEFAULT_SEED = 1000  # the first evaluation seed: unseen in training


def _spec_for(meta: dict, obs: str | None, controller: str | None,
              env_extra: dict[str, Any] | None = None) -> EnvSpec:
    """The env a policy was trained for (its metadata's spec), with ``obs``/``controller`` and the
    env arguments ``env_extra`` changed where given (a stand-in env takes none of them)."""
    spec = EnvSpec.from_meta(meta)
    if not spec.is_pour:
        return spec
    changes = {k: v for k, v in (("obs_mode", obs), ("controller", controller)) if v is not None}
    # The arm is the evaluation's choice (env_extra), not carried over from training.
    spec = spec.without(*EVALUATION_CHOOSES).replace(**changes, **(env_extra or {}))
    # An image-mode option: the expert beside an image policy reads the state.
    return spec.without(FIRST_IMAGE) if spec.obs_mode == "state" else spec


def _env_for(meta: dict, obs: str | None, controller: str | None, render: bool = False,
             env_extra: dict[str, Any] | None = None):
    spec = _spec_for(meta, obs, controller, env_extra)
    return spec.make(monitor=False, render_mode="rgb_array" if render else None), spec


def _check_mode_and_controller(meta: dict, obs: str | None, controller: str | None = None,
                               what: str = "the policy") -> None:
    """Refuse, before any env is built, an unknown observation mode or controller, and one other than
    the policy's: a policy acts for the controller it was trained with (its action means a servo
    target or a torque), so another one scores nothing and says nothing."""
    trained = EnvSpec.from_meta(meta)
    asked = _spec_for(meta, obs, controller).check_fields(CLI_NAMES)
    if obs is not None and trained.obs_mode is not None and asked.obs_mode != trained.obs_mode:
        raise ValueError(f"--obs {obs!r}: observation mode mismatch: {what} was trained with "
                         f"obs_mode={trained.obs_mode!r}; leave --obs out or pass --obs {trained.obs_mode}")
    if controller is not None and trained.controller is not None and asked.controller != trained.controller:
        raise ValueError(f"--controller {controller!r}: {what} was trained with controller="
                         f"{trained.controller!r} and acts only for it; leave --controller out or pass "
                         f"--controller {trained.controller}")


def evaluate_policy_file(path: str | Path, episodes: int = 10, seed: int = 1000, obs: str | None = None,
                         controller: str | None = None, on_step: StepHook | None = None,
                         progress: bool = False, env_extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Evaluate the policy at ``path`` for ``episodes`` episodes (seeds ``seed..``) in the env it was
    trained for (``obs``/``controller`` override the env kwargs, ``env_extra`` adds env kwargs such
    as ``visual_randomization``; a mismatched observation mode is refused). Returns the summary
    dict of :func:`envs.rollout.summarize`."""
    policy = load_policy(path)
    _check_mode_and_controller(policy.meta, obs, controller)
    env, _ = _env_for(policy.meta, obs, controller, env_extra=env_extra)
    try:
        check_policy_matches_env(policy, env.observation_space)
        return evaluate_episodes(env, policy, range(seed, seed + episodes), progress=progress,
                                 desc="trained", on_step=on_step)
    finally:
        env.close()


def evaluate_baseline(who: str, meta: dict, episodes: int, seed: int, obs: str | None = None,
                      controller: str | None = None, progress: bool = False,
                      env_extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The random policy or the scripted expert on the same env and seeds."""
    env, spec = _env_for(meta, obs, controller, env_extra=env_extra)
    try:
        if who == "random":
            policy = RandomPolicy(env.action_space)
        elif who == "expert":
            if not spec.is_pour:
                raise ValueError(f"env {spec.env_id!r} has no expert")
            # The expert reads the state: on an image policy's env it runs in "state" mode, same scenes.
            if spec.obs_mode != "state":
                env.close()
                env, spec = _env_for(meta, "state", controller, env_extra=env_extra)
            policy = expert_factory_for(spec)()
        else:
            raise ValueError(f"unknown baseline {who!r}; choose random or expert")
        return evaluate_episodes(env, policy, range(seed, seed + episodes), progress=progress, desc=who)
    finally:
        env.close()


def write_video(path: str | Path, policy_path: str | Path, seed: int, obs: str | None = None,
                controller: str | None = None, fps: int = 25, env_extra: dict[str, Any] | None = None) -> Path:
    """Render the trained policy's episode with ``seed`` to an MP4 (or GIF by extension).

    The path is checked before the episode runs: suffix ``.mp4``/``.gif``, existing folder; the
    frames go through the one writer, :func:`outputs.write_video`."""
    from outputs import write_video

    path = check_output_path(path, what="video", suffixes=VIDEO_SUFFIXES)
    policy = load_policy(policy_path)
    _check_mode_and_controller(policy.meta, obs, controller)
    env, _ = _env_for(policy.meta, obs, controller, render=True, env_extra=env_extra)
    frames: list[np.ndarray] = []

    def grab(env_, *_):
        frames.append(np.asarray(env_.render()))

    try:
        check_policy_matches_env(policy, env.observation_space)
        run_episode(env, policy, seed, on_step=grab)
    finally:
        env.close()
    return write_video(path, frames, fps=fps)


def _fmt(stat: dict[str, Any] | None, digits: int = 1) -> str:
    if not stat or stat.get("mean") is None:
        return "n/a"
    return f"{stat['mean']:.{digits}f} (p90 {stat['p90']:.{digits}f})"


def format_table(results: dict[str, dict]) -> str:
    """The printed table: success rate, poured and spilled ml (mean, p90), return."""
    lines = [f"{'policy':<16} {'success':>8} {'poured ml':>20} {'spilled ml':>20} {'return':>20}"]
    for who, r in results.items():
        lines.append(f"{who:<16} {r['success_rate']:>8.2f} {_fmt(r.get('poured_ml')):>20} "
                     f"{_fmt(r.get('spilled_ml')):>20} {_fmt(r.get('episode_return')):>20}")
    return "\n".join(lines)


def run_evaluation(*, policy: str | Path, episodes: int, seed: int, obs: str | None = None,
                   controller: str | None = None, compare: tuple[str, ...] = (), rerun=None,
                   progress: bool = True, env_extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The trained policy at ``policy`` and the ``compare`` entries on the seeds
    ``seed..seed+episodes-1``: "random", "expert" or another saved policy (a path or a shipped
    name, each in the env it was trained for: e.g. the state policy beside an image policy). The
    trained policy's episodes are recorded to ``rerun`` (a ``.rrd`` path, an open recorder or
    None); ``env_extra`` adds env kwargs to every env (``{"visual_randomization": True}``).
    Returns the document ``--json`` writes: ``policy``, ``n_episodes``, ``seeds``, ``results``
    (who -> runner summary), ``env_extra``, ``provenance``."""
    from outputs import paired_success_difference, provenance

    argtypes.check_seed(seed, "--seed")
    others = [w for w in compare if w not in BASELINES]
    _check_mode_and_controller(read_meta(resolve_policy_path(policy)), obs, controller, f"the policy {policy}")
    for w in others:  # a missing file or another controller is refused before any episode runs
        _check_mode_and_controller(read_meta(resolve_policy_path(w)), None, controller, f"the compared policy {w}")
    results: dict[str, Any] = {}
    rerun_error: str | None = None
    try:
        with open_recording(rerun, "viperx-pour-evaluate", meta={"policy": policy}) as rec:
            results["trained"] = evaluate_policy_file(policy, episodes, seed, obs, controller,
                                                      on_step=step_hook(rec, plot_for=episode_plot),
                                                      progress=progress, env_extra=env_extra)
    except OutputWriteError as exc:  # the recording failed as it was finished: the episodes still count
        if "trained" not in results:
            raise
        rerun_error = str(exc)
    meta = load_policy(policy).meta
    for who in compare:
        if who in BASELINES:
            results[who] = evaluate_baseline(who, meta, episodes, seed, obs, controller, progress=progress,
                                             env_extra=env_extra)
        else:
            # A shipped policy by its name; run folders' zips (all "model") by the path given.
            name = resolve_policy_path(who).stem
            results[name if name not in results and name != "model" else str(who)] = evaluate_policy_file(
                who, episodes, seed, None, controller, progress=progress, env_extra=env_extra)
    # Every entry against each later one on the same seeds ("trained - random", ...): the per-seed
    # differences, so that two fine-tuned candidates compare with the cloned policy in one run.
    names = list(results)
    paired = {f"{a} - {b}": paired_success_difference(results[a]["per_episode"], results[b]["per_episode"])
              for i, a in enumerate(names) for b in names[i + 1:]}
    return {"policy": str(policy), "n_episodes": episodes, "seeds": list(range(seed, seed + episodes)),
            "results": results, "paired": paired, "env_extra": dict(env_extra or {}), "provenance": provenance(),
            **({"rerun_error": rerun_error} if rerun_error else {})}
