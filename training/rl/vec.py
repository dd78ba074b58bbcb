"""Vectorised training environments.

Workers are separate processes (``SubprocVecEnv``) that create the env from its registered id
``"envs:ViperXPour-v0"`` (the ``envs:`` prefix imports the package inside the worker). Workers ignore
SIGINT so that Ctrl-C reaches only the trainer, which then saves a checkpoint while the workers are
still alive.
"""

from __future__ import annotations

import signal
from typing import Any, Callable

import gymnasium as gym
import numpy as np
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from training import POUR_ENV_ID
from training.env_spec import EnvMakeError, EnvSpec, TimeFeature, as_spec, is_pour_env  # noqa: F401 - re-exported
from training.rl.grouped_vec import GroupedSubprocVecEnv

def episode_plot(env: gym.Env):
    """What a recording of ``env``'s episodes plots: the pour task's own choice
    (:meth:`envs.ViperXPourEnv.recording_plot`), nothing extra for a stand-in env."""
    from envs import ViperXPourEnv
    from recording import EpisodePlot

    base = env.unwrapped
    return base.recording_plot() if isinstance(base, ViperXPourEnv) else EpisodePlot()


def env_kwargs_for(env_id: str, obs_mode: str, controller: str, extra: dict[str, Any] | None) -> dict:
    """A run's env as one flat dict (time feature inside), for callers outside ``training`` that
    pass dicts (the training code holds an :class:`training.env_spec.EnvSpec`)."""
    return EnvSpec.for_run(env_id, obs_mode, controller, extra).flat_kwargs()


def make_env(env: EnvSpec | str = POUR_ENV_ID, env_kwargs: dict | None = None, reward_scale: float = 1.0,
             render_mode: str | None = None, monitor: bool = True) -> gym.Env:
    """One env of the spec ``env`` (:meth:`EnvSpec.make`); an env id with a flat ``env_kwargs``
    dict (a ``time_feature`` key inside, as old metadata has it) is read as
    :meth:`EnvSpec.from_kwargs`."""
    return as_spec(env, env_kwargs).make(reward_scale=reward_scale, render_mode=render_mode, monitor=monitor)


def _worker_env_fn(spec: EnvSpec, reward_scale: float, seed: int) -> Callable[[], gym.Env]:
    def _init() -> gym.Env:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the trainer handles Ctrl-C, not the workers
        try:
            import torch

            torch.set_num_threads(1)
        except ImportError:  # pragma: no cover - torch is a dependency
            pass
        env = make_env(spec, reward_scale=reward_scale)
        env.action_space.seed(seed)
        return env

    return _init


def make_vec_env(env: EnvSpec | str, env_kwargs: dict | None = None, n_envs: int = 1, seed: int = 0,
                 reward_scale: float = 1.0, subprocess: bool = True, envs_per_worker: int = 1) -> VecEnv:
    """``n_envs`` envs of the spec ``env`` (or an env id and flat kwargs, as :func:`make_env`) seeded ``seed, seed+1, ...``; ``SubprocVecEnv`` unless ``subprocess`` is False
    or ``n_envs == 1``; with ``envs_per_worker`` > 1, ``envs_per_worker`` envs share each worker
    process (:class:`training.rl.grouped_vec.GroupedSubprocVecEnv`)."""
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}")
    if envs_per_worker < 1:
        raise ValueError(f"envs_per_worker must be >= 1, got {envs_per_worker}")
    spec = as_spec(env, env_kwargs)
    fns = [_worker_env_fn(spec, reward_scale, seed + i) for i in range(n_envs)]
    if subprocess and n_envs > 1 and envs_per_worker > 1:
        venv: VecEnv = GroupedSubprocVecEnv(fns, envs_per_worker)
    elif subprocess and n_envs > 1:
        venv = SubprocVecEnv(fns)
    else:
        venv = DummyVecEnv(fns)
    venv.seed(seed)
    return venv


def close_vec_env(venv: VecEnv) -> None:
    """Close ``venv`` even after an interrupted ``step``: a ``KeyboardInterrupt`` between the workers'
    replies leaves ``SubprocVecEnv.waiting`` set, and its ``close`` would then wait forever for a
    reply that was already read, so only replies actually pending are drained first."""
    base = venv
    while hasattr(base, "venv"):
        base = base.venv
    subproc = isinstance(base, (SubprocVecEnv, GroupedSubprocVecEnv))
    if subproc and base.waiting:
        for remote in base.remotes:
            try:
                if remote.poll(5.0):
                    remote.recv()
            except (EOFError, OSError):
                pass
        base.waiting = False
    try:
        venv.close()
    except (EOFError, BrokenPipeError, ConnectionResetError):
        if subproc:
            for p in base.processes:
                p.terminate()


def obs_space_signature(space: gym.Space) -> str:
    """A short description of an observation space for error messages and metadata."""
    if isinstance(space, gym.spaces.Dict):
        return "Dict(" + ", ".join(f"{k}:{obs_space_signature(v)}" for k, v in space.spaces.items()) + ")"
    if isinstance(space, gym.spaces.Box):
        return f"Box{tuple(space.shape)}:{np.dtype(space.dtype).name}"
    return repr(space)
