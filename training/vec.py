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

from envs.tasks import ENV_IDS
from training import POUR_ENV_ID
from training.grouped_vec import GroupedSubprocVecEnv

INFO_KEYS = ("is_success", "fraction_in_glass", "fraction_spilled")


def is_pour_env(env_id: str) -> bool:
    return env_id.split(":")[-1] in ENV_IDS


def episode_plot(env: gym.Env):
    """What a recording of ``env``'s episodes plots: the pour task's own choice
    (:meth:`envs.ViperXPourEnv.recording_plot`), nothing extra for a stand-in env."""
    from envs import ViperXPourEnv
    from recording import EpisodePlot

    base = env.unwrapped
    return base.recording_plot() if isinstance(base, ViperXPourEnv) else EpisodePlot()


def env_kwargs_for(env_id: str, obs_mode: str, controller: str, extra: dict[str, Any] | None) -> dict:
    """Keyword arguments for ``gymnasium.make``: obs mode and controller only for the pour env
    (stand-in envs such as ``Pendulum-v1`` take neither)."""
    kwargs: dict[str, Any] = {}
    if is_pour_env(env_id):
        kwargs.update(obs_mode=obs_mode, controller=controller)
    kwargs.update(extra or {})
    return kwargs


class _ScaleReward(gym.RewardWrapper):
    """Multiply the env's own reward by a constant (reward scaling; the reward terms are unchanged)."""

    def __init__(self, env: gym.Env, scale: float):
        super().__init__(env)
        self.scale = float(scale)

    def reward(self, reward):  # noqa: D102
        return self.scale * reward


class TimeFeature(gym.Wrapper):
    """Append the remaining-time fraction ``1 - t / T`` to a Box observation (T = the episode's
    step limit). The scripted expert follows a timed plan; this clock lets a memoryless policy tell
    apart states the expert treats differently only by when they occur (e.g. waiting for the grip)."""

    def __init__(self, env: gym.Env, max_steps: int):
        super().__init__(env)
        space = env.observation_space
        self.max_steps = int(max_steps)
        self._t = 0
        if isinstance(space, gym.spaces.Dict):  # image observations: the clock is its own key
            self.observation_space = gym.spaces.Dict(
                {**space.spaces, "time": gym.spaces.Box(0.0, 1.0, (1,), np.float32)})
        elif isinstance(space, gym.spaces.Box) and len(space.shape) == 1:
            low = np.append(space.low, 0.0).astype(space.dtype)
            high = np.append(space.high, 1.0).astype(space.dtype)
            self.observation_space = gym.spaces.Box(low, high, dtype=space.dtype)
        else:
            raise ValueError(f"time feature needs a flat Box or a Dict observation, got {space}")

    def _aug(self, obs):
        remaining = 1.0 - self._t / self.max_steps
        if isinstance(obs, dict):
            return {**obs, "time": np.array([remaining], dtype=np.float32)}
        return np.append(obs, remaining).astype(self.observation_space.dtype)

    def reset(self, **kwargs):
        self._t = 0
        obs, info = self.env.reset(**kwargs)
        return self._aug(obs), info

    def step(self, action):
        self._t += 1
        obs, r, term, trunc, info = self.env.step(action)
        return self._aug(obs), r, term, trunc, info


# Keys in env_kwargs that are ours (wrappers), not the env's.
WRAPPER_KEYS = ("time_feature",)

#: Env options that make training easier but are not the task: evaluations leave them out.
CURRICULUM_KWARGS = ("start_grasped_prob",)


def task_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` less the curriculum options (:data:`CURRICULUM_KWARGS`): the task itself."""
    return {k: v for k, v in env_kwargs.items() if k not in CURRICULUM_KWARGS}


def make_env(env_id: str = POUR_ENV_ID, env_kwargs: dict | None = None, reward_scale: float = 1.0,
             render_mode: str | None = None, monitor: bool = True) -> gym.Env:
    """One env, optionally with the time feature (``env_kwargs["time_feature"]``), reward-scaled and
    wrapped in SB3's ``Monitor`` (episode stats)."""
    kwargs = dict(env_kwargs or {})
    time_feature = bool(kwargs.pop("time_feature", False))
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    try:
        env = gym.make(env_id, **kwargs)
    except gym.error.Error as exc:
        raise EnvMakeError(f"could not make env {env_id!r} with kwargs {kwargs}: {exc}") from None
    if time_feature:
        if env.spec is None or env.spec.max_episode_steps is None:
            raise ValueError(f"time_feature needs an env with a step limit; {env_id!r} has none")
        env = TimeFeature(env, env.spec.max_episode_steps)
    if reward_scale != 1.0:
        env = _ScaleReward(env, reward_scale)
    if monitor:
        # The pour env's outcome keys go into the Monitor's episode records (stand-in envs lack them).
        env = Monitor(env, info_keywords=INFO_KEYS if is_pour_env(env_id) else ())
    return env


class EnvMakeError(ValueError):
    """Gymnasium could not make the env (an unregistered id, a bad wrapper argument)."""


def check_env(env_id: str, env_kwargs: dict[str, Any]) -> None:
    """Make one env in this process and close it, so that an unregistered id or a keyword the env
    refuses fails here with the env's own message; in a worker process it surfaces only as the
    trainer's broken pipe (``ConnectionResetError``)."""
    try:
        env = make_env(env_id, env_kwargs, monitor=False)
    except EnvMakeError:
        raise
    except (ValueError, TypeError) as exc:
        raise ValueError(f"env_kwargs {env_kwargs} for {env_id}: {exc}") from None
    env.close()


def _worker_env_fn(env_id: str, env_kwargs: dict, reward_scale: float, seed: int) -> Callable[[], gym.Env]:
    def _init() -> gym.Env:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the trainer handles Ctrl-C, not the workers
        try:
            import torch

            torch.set_num_threads(1)
        except ImportError:  # pragma: no cover - torch is a dependency
            pass
        env = make_env(env_id, env_kwargs, reward_scale)
        env.action_space.seed(seed)
        return env

    return _init




def make_vec_env(env_id: str, env_kwargs: dict, n_envs: int, seed: int, reward_scale: float = 1.0,
                 subprocess: bool = True, envs_per_worker: int = 1) -> VecEnv:
    """``n_envs`` envs seeded ``seed, seed+1, ...``; ``SubprocVecEnv`` unless ``subprocess`` is False
    or ``n_envs == 1``; with ``envs_per_worker`` > 1, ``envs_per_worker`` envs share each worker
    process (:class:`training.grouped_vec.GroupedSubprocVecEnv`)."""
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}")
    if envs_per_worker < 1:
        raise ValueError(f"envs_per_worker must be >= 1, got {envs_per_worker}")
    fns = [_worker_env_fn(env_id, env_kwargs, reward_scale, seed + i) for i in range(n_envs)]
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
