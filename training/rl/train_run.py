"""The training run behind ``python -m training.train``: the request, the resolved settings, the model,
the demo stage and the RL loop with its checkpoints and interrupts.
"""

from __future__ import annotations

import importlib.util
import json
import shlex
import signal
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.vec_env import VecNormalize, VecTransposeImage

from training import POUR_ENV_ID
from training.rl.algos import algo_class
from training.rl.callbacks import Evaluator, TrainerCallback
from training.rl.checkpoint import Checkpoint, CheckpointError, checkpoint_candidates, save_checkpoint
from training.rl.config import check_algo, load_config
from training.experts import expert_factory_for
from training.env_spec import CLI_NAMES, EnvSpec
from training.policy_io import LoadedPolicy, atomic_write_json, read_vecnormalize, save_policy
from training.request import RunRequest
from training.rl.vec import close_vec_env, make_vec_env, obs_space_signature


@dataclass(frozen=True, kw_only=True)
class TrainRequest(RunRequest):
    """What to train (the ``python -m training.train`` options as keywords).

    ``None`` means the default for a fresh run (:data:`DEFAULTS`) or the saved value on
    ``resume``. ``out`` is the run folder; ``overrides`` are ``KEY=VALUE`` config settings;
    ``progress`` shows progress bars.
    """

    out: Path
    resume: bool = False
    algo: str | None = None
    obs: str | None = None
    controller: str | None = None
    steps: int | None = None
    n_envs: int | None = None
    envs_per_worker: int | None = None
    seed: int | None = None
    env_id: str | None = None
    config: Path | None = None
    overrides: list[str] | None = None
    device: str = "cpu"
    progress: bool = True


DEFAULTS = {"algo": "sac", "obs": "state", "controller": "servo", "steps": 50_000, "n_envs": 2, "envs_per_worker": 1,
            "seed": 0,
            "env_id": POUR_ENV_ID, "config": None, "overrides": []}


def vec_env_sizes(vec_env: dict[str, int], n_envs: int | None, envs_per_worker: int | None) -> tuple[int, int]:
    """(envs, envs per worker) of a fresh run: a config's ``vec_env`` block when the command line
    sets neither, else the command line's values with :data:`DEFAULTS` for the one it leaves out."""
    if n_envs is None and envs_per_worker is None:
        return (vec_env.get("n_envs", DEFAULTS["n_envs"]), vec_env.get("envs_per_worker", DEFAULTS["envs_per_worker"]))
    return (DEFAULTS["n_envs"] if n_envs is None else n_envs,
            DEFAULTS["envs_per_worker"] if envs_per_worker is None else envs_per_worker)


def resolve_args(ns: TrainRequest) -> dict[str, Any]:
    """Merge CLI values with defaults (fresh run) or with the run's saved settings (``--resume``)."""
    run_dir: Path = ns.out
    given = {k: getattr(ns, k) for k in DEFAULTS if getattr(ns, k) is not None}
    if ns.resume:
        saved_path = run_dir / "run.json"
        if not saved_path.is_file():
            raise FileNotFoundError(f"--resume: {saved_path} not found (was {run_dir} started by training.train?)")
        saved = json.loads(saved_path.read_text())["args"]
        # Only the step budget and the evaluation/checkpoint schedule may change on resume;
        # anything else would silently mix two runs.
        extra = [o for o in given.pop("overrides", []) if o not in saved.get("overrides", [])]
        bad = [o for o in extra if not o.startswith(("eval.", "checkpoint."))]
        if bad:
            raise ValueError(f"--resume: only eval.* and checkpoint.* settings may change, not {bad}")
        for k, v in given.items():
            if k != "steps" and v != saved.get(k) and not (k == "config" and str(v) == str(saved.get(k))):
                raise ValueError(f"--resume: --{k.replace('_', '-')}={v!r} differs from the run's saved "
                                 f"{saved.get(k)!r}; only --steps may change when resuming")
        args = dict(saved, steps=given.get("steps", saved["steps"]),
                    overrides=list(saved.get("overrides", [])) + extra)
    else:
        if (run_dir / "checkpoints" / "latest.json").is_file():
            raise FileExistsError(f"{run_dir} already holds a training run; pass --resume to continue it "
                                  f"or choose another --out")
        args = dict(DEFAULTS, **given)
        if args["config"] is not None:
            args["config"] = str(args["config"])
        # The algorithm's config may set its own vector env (PPO: many envs per worker), as a
        # whole: a command line that sizes the vector env itself gets one env per worker unless
        # it says otherwise (e.g. a sweep's --n-envs 2 keeps two processes).
        vec = load_config(args["algo"], args["config"], args["overrides"]).get("vec_env", {})
        args["n_envs"], args["envs_per_worker"] = vec_env_sizes(vec, given.get("n_envs"), given.get("envs_per_worker"))
    args["algo"] = check_algo(args["algo"])
    replace(ns, seed=args["seed"], n_envs=args["n_envs"]).check_run_fields()
    if args["steps"] < 0:
        raise ValueError(f"--steps must be >= 0, got {args['steps']}")
    args.setdefault("envs_per_worker", 1)  # runs saved before the option
    if args["envs_per_worker"] < 1:
        raise ValueError(f"--envs-per-worker must be >= 1, got {args['envs_per_worker']}")
    return args


def _make_model(algo: str, cfg: dict, env, seed: int, device: str) -> BaseAlgorithm:
    cls = algo_class(algo)
    policy = cfg["policy"]
    if policy == "auto":
        policy = "MultiInputPolicy" if hasattr(env.observation_space, "spaces") else "MlpPolicy"
    kwargs = dict(cfg["hyperparameters"])
    if algo == "td3" and cfg.get("action_noise_std"):
        dim = env.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(dim), cfg["action_noise_std"] * np.ones(dim))
    try:
        return cls(policy, env, seed=seed, device=device, verbose=0, policy_kwargs=cfg["policy_kwargs"], **kwargs)
    except TypeError as exc:
        raise ValueError(f"config for {algo}: bad hyperparameter ({exc})") from None


def _make_vecnorm(cfg: dict, venv, resume_path: Path | None) -> VecNormalize | None:
    norm = cfg["normalize"]
    if not (norm["obs"] or norm["reward"]):
        return None
    if resume_path is not None:
        if not resume_path.is_file():
            raise CheckpointError(f"{resume_path} is missing (the run normalises observations/rewards)")
        try:
            stats = read_vecnormalize(resume_path)
        except ValueError as exc:
            raise CheckpointError(str(exc)) from None
        stats.set_venv(venv)
        return stats
    keys = None
    space = venv.observation_space
    if hasattr(space, "spaces"):  # images are left to the CNN's own /255 scaling
        keys = [k for k, s in space.spaces.items() if np.dtype(s.dtype) != np.uint8]
    return VecNormalize(venv, norm_obs=norm["obs"], norm_reward=norm["reward"], clip_obs=norm["clip_obs"],
                        gamma=cfg["hyperparameters"].get("gamma", 0.99), norm_obs_keys=keys)


def _load_one(ckpt: Checkpoint, cfg: dict, venv, algo: str, device: str):
    """``(vecnorm, model)`` restored from ``ckpt``; :class:`CheckpointError` if a file is damaged."""
    vecnorm = _make_vecnorm(cfg, venv, ckpt.vecnormalize)
    env = vecnorm if vecnorm is not None else venv
    try:
        model = algo_class(algo).load(ckpt.model, env=env, device=device)
    except Exception as exc:  # noqa: BLE001 - SB3 raises many types on a damaged or foreign zip
        raise CheckpointError(f"{ckpt.model} cannot be loaded as {algo} ({type(exc).__name__}: {exc})") from None
    if isinstance(model, OffPolicyAlgorithm):
        if not ckpt.replay_buffer.is_file():
            raise CheckpointError(f"{ckpt.replay_buffer} is missing")
        try:
            model.load_replay_buffer(ckpt.replay_buffer)
        except Exception as exc:  # noqa: BLE001 - unpickling raises many types
            raise CheckpointError(f"{ckpt.replay_buffer} is damaged ({type(exc).__name__}: {exc})") from None
    return vecnorm, model


def _load_newest_usable(candidates: list, cfg: dict, venv, algo: str, device: str, run_dir: Path):
    """The newest checkpoint that loads completely: ``(checkpoint, vecnorm, model)``. Damaged
    ones are skipped with a message; none usable is a ``ValueError`` listing why."""
    problems = []
    for c in candidates:
        if isinstance(c, CheckpointError):
            problems.append(str(c))
        else:
            try:
                vecnorm, model = _load_one(c, cfg, venv, algo, device)
            except CheckpointError as exc:
                problems.append(str(exc))
            else:
                for p in problems:
                    print(f"warning: skipping a damaged checkpoint: {p}; resuming from the older "
                          f"{c.folder.name}", file=sys.stderr, flush=True)
                return c, vecnorm, model
    raise ValueError(f"--resume: no usable checkpoint in {run_dir / 'checkpoints'}: " + "; ".join(problems))


class _Interrupt(KeyboardInterrupt):
    pass


def _sigterm_to_interrupt(signum, frame):  # noqa: ARG001
    raise _Interrupt()


def run_training(ns: TrainRequest, extra_callbacks: list[BaseCallback] | None = None,
                 on_evaluation: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run (or resume) training as ``ns`` asks; returns a summary dict (``status`` is "done" or
    "interrupted"). ``extra_callbacks`` run after the trainer's own during RL (one returning False
    ends RL early, as SB3 does); ``on_evaluation`` receives each evaluation's row (the columns of
    ``evaluations.csv``)."""
    args = resolve_args(ns)
    run_dir: Path = ns.out
    cfg = load_config(args["algo"], args["config"], args["overrides"])
    torch.set_num_threads(1)
    progress = ns.progress
    algo = args["algo"]
    # Checked once, one env made in this process before any worker starts: a bad --obs,
    # --controller, --env-id or env_kwargs is refused with the env's own message instead of a
    # worker's broken pipe.
    spec = EnvSpec.for_run(args["env_id"], args["obs"], args["controller"], cfg["env_kwargs"]).validate(CLI_NAMES)
    if cfg["demos"]["expert_episodes"] > 0 and spec.is_pour and spec.obs_mode != "state":
        # The scripted expert reads the state vector only.
        raise ValueError(f"demos need obs_mode='state' (the expert reads the state vector), got "
                         f"--obs {spec.obs_mode}; pass --set demos.expert_episodes=0 for image policies")
    candidates = checkpoint_candidates(run_dir) if ns.resume else []
    if ns.resume and not candidates:
        raise FileNotFoundError(f"--resume: {run_dir} has no checkpoint yet (interrupted before the first "
                                f"one); start it again without --resume")
    command = "python -m training.train " + " ".join(shlex.quote(a) for a in sys.argv[1:]) \
        if Path(sys.argv[0]).stem in ("train", "__main__") else None
    run_dir.mkdir(parents=True, exist_ok=True)
    if not ns.resume:
        atomic_write_json(run_dir / "run.json", {"args": args, "config": cfg, "command": command,
                                                  **spec.to_meta()})
    session = len(list((run_dir / "sb3_logs").glob("session_*"))) if (run_dir / "sb3_logs").is_dir() else 0
    # A resumed session gets fresh env seeds (it must not replay the episodes already seen); a
    # fresh start, e.g. "the same command again" after an interrupt before the first checkpoint,
    # is the same run and gets the same seeds.
    env_seed = args["seed"] + (1000 * session if ns.resume else 0)

    venv = make_vec_env(spec, n_envs=args["n_envs"], seed=env_seed, reward_scale=cfg["reward_scale"],
                        envs_per_worker=args["envs_per_worker"])
    if is_image_space(venv.observation_space) or any(
            is_image_space(sp) for sp in getattr(venv.observation_space, "spaces", {}).values()):
        # Channel-first images *below* VecNormalize, so the replay buffer (which stores
        # VecNormalize's original observations) holds what the CNN expects.
        venv = VecTransposeImage(venv)
    vecnorm = None
    ckpt = None
    try:
        if ns.resume:
            ckpt, vecnorm, model = _load_newest_usable(candidates, cfg, venv, algo, ns.device, run_dir)
            env = vecnorm if vecnorm is not None else venv
            state = dict(ckpt.state)
            print(f"resuming {run_dir} from {ckpt.folder.name} (RL step {model.num_timesteps})", flush=True)
        else:
            vecnorm = _make_vecnorm(cfg, venv, None)
            env = vecnorm if vecnorm is not None else venv
            model = _make_model(algo, cfg, env, args["seed"], ns.device)
            state = {"demo_env_steps": 0, "wall_time_s": 0.0, "demo_summary": {}}
        formats = ["stdout", "csv"] + (["tensorboard"] if importlib.util.find_spec("tensorboard") else [])
        model.set_logger(configure(str(run_dir / "sb3_logs" / f"session_{session}"), formats))
        # A curriculum start (e.g. the cup already in the gripper) is for training only: the
        # evaluations, the best policy kept and its metadata (what training.evaluate runs) are the
        # task itself.
        eval_spec = spec.task()
        meta = {"algo": algo, **eval_spec.to_meta(), "seed": args["seed"],
                "observation_space": obs_space_signature(model.observation_space),
                "train_command": command, "config": cfg}
        if eval_spec != spec:
            meta["train_env_kwargs"] = spec.kwargs()
        evaluator = Evaluator(run_dir, lambda: eval_spec.make(monitor=False),
                              cfg["eval"]["episodes"], cfg["eval"]["seed"], meta, on_row=on_evaluation)
        t0 = time.monotonic()
        wall0 = float(state.get("wall_time_s", 0.0))

        def bookkeeping() -> dict[str, Any]:
            return dict(state, wall_time_s=wall0 + time.monotonic() - t0)

        old_term = signal.signal(signal.SIGTERM, _sigterm_to_interrupt)
        try:
            if ckpt is None:
                demos_used = _demo_stage(model, cfg, venv, vecnorm, spec, evaluator, state,
                                         lambda: wall0 + time.monotonic() - t0)
                state["demos_used"] = demos_used
                save_checkpoint(run_dir, model, vecnorm, bookkeeping(), keep=cfg["checkpoint"]["keep"])
            if vecnorm is not None:
                # Stats fitted on demos stay fixed so the cloned actor and the replayed demos keep their
                # meaning; without demos the normaliser learns from RL rollouts as usual.
                vecnorm.training = bool(cfg["normalize"]["update_during_rl"] or not state.get("demos_used"))
            cb = TrainerCallback(run_dir, evaluator, cfg["eval"]["freq"], cfg["checkpoint"]["freq"],
                                 cfg["checkpoint"]["keep"], vecnorm, bookkeeping,
                                 env_steps_offset=int(state["demo_env_steps"]),
                                 wall_time=lambda: wall0 + time.monotonic() - t0)
            remaining = args["steps"] - model.num_timesteps
            if remaining > 0 and state.get("demos_used") and not state.get("critic_warmed") \
                    and isinstance(model, OffPolicyAlgorithm) and cfg["demos"]["prefill_replay_buffer"]:
                # Before the first RL step (not in the demo stage, so a BC/DAgger-only run skips it).
                from training.imitation import demos

                demos.warmup_critic(model, cfg["demos"]["critic_warmup_steps"])
                state["critic_warmed"] = True
            status = "done"
            try:
                if remaining > 0:
                    model.learn(remaining, callback=CallbackList([cb] + list(extra_callbacks or [])),
                                progress_bar=progress, reset_num_timesteps=False)
            except KeyboardInterrupt:
                status = "interrupted"
                c = save_checkpoint(run_dir, model, vecnorm, bookkeeping(), keep=cfg["checkpoint"]["keep"])
                print(f"\ninterrupted: saved checkpoint {c.folder} (RL step {c.num_timesteps}); resume with "
                      f"python -m training.train --out {run_dir} --resume", flush=True)
            if status == "done":
                last = _last_eval_steps(evaluator)
                if last != int(state["demo_env_steps"]) + model.num_timesteps:
                    evaluator(model, vecnorm, "rl", int(state["demo_env_steps"]) + model.num_timesteps,
                              wall0 + time.monotonic() - t0)
                save_checkpoint(run_dir, model, vecnorm, bookkeeping(), keep=cfg["checkpoint"]["keep"])
                save_policy(model, run_dir / "final" / "model.zip", vecnorm,
                            dict(meta, phase="final", rl_timesteps=model.num_timesteps))
        finally:
            signal.signal(signal.SIGTERM, old_term)
            evaluator.close()
        summary = {"status": status, "run_dir": str(run_dir), "rl_timesteps": int(model.num_timesteps),
                   "demo_env_steps": int(state["demo_env_steps"]), "wall_time_s": bookkeeping()["wall_time_s"],
                   "best_eval": [x if np.isfinite(x) else None for x in evaluator.best_key]}
        from training.plot import plot_curve  # matplotlib only when a run ends, not at every CLI start

        try:
            summary["curve"] = str(plot_curve(run_dir / "evaluations.csv", run_dir / "curve.png",
                                              f"{algo.upper()} {args['obs']} {args['controller']}"))
        except (FileNotFoundError, ValueError):
            pass
        atomic_write_json(run_dir / "summary.json", summary)
        return summary
    finally:
        close_vec_env(vecnorm or venv)


def _last_eval_steps(evaluator: Evaluator) -> int | None:
    from training.plot import read_evaluations

    try:
        rows = read_evaluations(evaluator.csv_path)
    except FileNotFoundError:
        return None
    return int(rows[-1]["env_steps_total"]) if rows else None


def _demo_stage(model: BaseAlgorithm, cfg: dict, venv, vecnorm: VecNormalize | None, spec: EnvSpec,
                evaluator: Evaluator, state: dict, wall_time) -> bool:
    """Expert demos -> BC -> DAgger -> replay prefill + critic warm-up. Returns whether demos were used."""
    from training.imitation import demos

    d = cfg["demos"]
    if d["expert_episodes"] <= 0:
        return False
    if not spec.is_pour:
        raise ValueError(f"demos need the pour env's expert; env {spec.env_id!r} has none "
                         f"(set demos.expert_episodes=0)")
    factory = expert_factory_for(spec)
    data = [demos.collect(venv, factory, d["expert_episodes"], noise_std=d["expert_noise_std"],
                          desc=f"expert demos (noise {d['expert_noise_std']})")]
    state["demo_summary"]["expert"] = {"episodes": data[0].episodes, "successes": data[0].successes,
                                       "steps": data[0].steps}
    state["demo_env_steps"] = data[0].steps
    if vecnorm is not None:
        demos.update_obs_stats(vecnorm, data)
    normalize = vecnorm.normalize_obs if vecnorm is not None else (lambda o: o)

    def fit(epochs: int, desc: str) -> float:
        obs = demos._obs_concat([x.flat_obs() for x in data])
        acts = np.concatenate([x.flat_expert_actions() for x in data])
        return demos.behaviour_clone(model, normalize(obs), acts, epochs, d["bc_batch_size"],
                                     d["bc_learning_rate"], desc=desc)

    mse = fit(d["bc_epochs"], "behaviour cloning")
    print(f"BC on {data[0].steps} expert steps: action MSE {mse:.4f}", flush=True)
    evaluator(model, vecnorm, "bc", state["demo_env_steps"], wall_time())
    for it in range(1, d["dagger_iterations"] + 1):
        learner = LoadedPolicy(model, vecnorm, {})
        beta = d["dagger_beta"] ** it  # expert share of the executed actions decays: beta, beta^2, ...
        new = demos.collect(venv, factory, d["dagger_episodes"], learner=learner, beta=beta, seed=it,
                            desc=f"DAgger {it} rollouts (beta {beta:.2f})")
        data.append(new)
        state["demo_env_steps"] += new.steps
        state["demo_summary"][f"dagger{it}"] = {"episodes": new.episodes, "successes": new.successes,
                                                "steps": new.steps}
        mse = fit(d["dagger_epochs"], f"DAgger {it} fit")
        print(f"DAgger {it}: learner success in its rollouts {new.successes}/{new.episodes}, "
              f"dataset {sum(x.steps for x in data)} steps, action MSE {mse:.4f}", flush=True)
        evaluator(model, vecnorm, f"dagger{it}", state["demo_env_steps"], wall_time())
    _save_dataset(Path(evaluator.run_dir) / "demos.npz", data)
    if isinstance(model, OffPolicyAlgorithm) and d["prefill_replay_buffer"]:
        n = demos.prefill_replay_buffer(model, data)
        print(f"replay buffer prefilled with {n} transitions", flush=True)
    return True


def _save_dataset(path: Path, data) -> None:
    """Keep the aggregated (raw obs, expert action) dataset of BC/DAgger next to the run (Box obs)."""
    from training.imitation import demos

    obs = demos._obs_concat([x.flat_obs() for x in data])
    if isinstance(obs, dict):
        return
    acts = np.concatenate([x.flat_expert_actions() for x in data])
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, obs=obs, expert_actions=acts)
    tmp.replace(path)
