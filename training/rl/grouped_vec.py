"""A subprocess vector env with several envs per worker process.

SB3's ``SubprocVecEnv`` runs one env per process and steps in lockstep: per vector step the
trainer sends one action down each pipe, every worker steps its env, and the trainer waits for
all replies before it computes the next actions. On a 2-core machine more workers than cores
only time-share, so the policy's forward pass and the pipe round trips (paid once per vector
step) are spread over as many env steps as there are workers. :class:`GroupedSubprocVecEnv`
keeps the workers at the core count and gives each of them ``envs_per_worker`` envs, stepped one
after the other: the same number of round trips and forward passes per vector step, for
``envs_per_worker`` times the env steps (measured in ``bench.bench_train_throughput``).

Semantics are SB3's: envs are numbered in order (worker ``w`` holds ``w * k ... w * k + k - 1``),
a finished env is reset at once and its last observation is ``info["terminal_observation"]``,
``info["TimeLimit.truncated"]`` marks a time-out, and seeds set by :meth:`seed` apply at the next
:meth:`reset`.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnv, VecEnvIndices

__all__ = ["GroupedSubprocVecEnv"]


def _step(env: gym.Env, action) -> tuple[Any, float, bool, dict, dict]:
    obs, reward, terminated, truncated, info = env.step(action)
    done = terminated or truncated
    info["TimeLimit.truncated"] = truncated and not terminated
    reset_info: dict = {}
    if done:
        info["terminal_observation"] = obs
        obs, reset_info = env.reset()
    return obs, reward, done, info, reset_info


def _worker(remote, parent_remote, fns_wrapper: CloudpickleWrapper) -> None:
    from stable_baselines3.common.env_util import is_wrapped

    parent_remote.close()
    envs = [fn() for fn in fns_wrapper.var]
    while True:
        try:
            cmd, data = remote.recv()
        except (EOFError, KeyboardInterrupt):
            break
        if cmd == "step":
            remote.send([_step(env, a) for env, a in zip(envs, data)])
        elif cmd == "reset":
            out = []
            for env, (seed, options) in zip(envs, data):
                out.append(env.reset(seed=seed, **({"options": options} if options else {})))
            remote.send(out)
        elif cmd == "get_spaces":
            remote.send((envs[0].observation_space, envs[0].action_space))
        elif cmd == "render":
            remote.send([envs[j].render() for j in data])
        elif cmd == "get_attr":
            name, local = data
            remote.send([envs[j].get_wrapper_attr(name) for j in local])
        elif cmd == "has_attr":
            found = True
            for env in envs:
                try:
                    env.get_wrapper_attr(data)
                except AttributeError:
                    found = False
            remote.send(found)
        elif cmd == "set_attr":
            name, value, local = data
            for j in local:
                setattr(envs[j], name, value)
            remote.send(None)
        elif cmd == "env_method":
            name, args, kwargs, local = data
            remote.send([envs[j].get_wrapper_attr(name)(*args, **kwargs) for j in local])
        elif cmd == "is_wrapped":
            cls, local = data
            remote.send([is_wrapped(envs[j], cls) for j in local])
        elif cmd == "close":
            for env in envs:
                env.close()
            remote.close()
            break
        else:
            raise NotImplementedError(f"GroupedSubprocVecEnv worker: unknown command {cmd!r}")


def _stack(obs: Sequence[Any], space: gym.Space):
    if isinstance(space, gym.spaces.Dict):
        return {k: np.stack([o[k] for o in obs]) for k in space.spaces}
    return np.stack(obs)


class GroupedSubprocVecEnv(VecEnv):
    """``len(env_fns)`` envs in ``ceil(len(env_fns) / envs_per_worker)`` worker processes.

    ``start_method``: as SB3's ``SubprocVecEnv`` (default ``forkserver`` where available).
    ``remotes``, ``processes`` and ``waiting`` mean what they mean there.
    """

    def __init__(self, env_fns: list[Callable[[], gym.Env]], envs_per_worker: int, start_method: str | None = None):
        if envs_per_worker < 1:
            raise ValueError(f"envs_per_worker must be >= 1, got {envs_per_worker}")
        n = len(env_fns)
        self.waiting = False
        self.closed = False
        self.groups = [list(range(s, min(n, s + envs_per_worker))) for s in range(0, n, envs_per_worker)]
        if start_method is None:
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(start_method)
        self.remotes, work_remotes = zip(*[ctx.Pipe() for _ in self.groups])
        self.processes = []
        for work, remote, group in zip(work_remotes, self.remotes, self.groups):
            proc = ctx.Process(target=_worker, args=(work, remote, CloudpickleWrapper([env_fns[i] for i in group])),
                               daemon=True)
            proc.start()
            self.processes.append(proc)
            work.close()
        self.remotes[0].send(("get_spaces", None))
        observation_space, action_space = self.remotes[0].recv()
        super().__init__(n, observation_space, action_space)

    def _by_worker(self, indices: VecEnvIndices) -> list[tuple[int, list[int], list[int]]]:
        """(worker, its local env indices, their positions in ``indices``) for the workers involved."""
        idx = list(self._get_indices(indices))
        out = []
        for w, group in enumerate(self.groups):
            pos = [p for p, i in enumerate(idx) if group[0] <= i <= group[-1]]
            if pos:
                out.append((w, [idx[p] - group[0] for p in pos], pos))
        return out

    def _ask(self, cmd: str, make_data: Callable[[list[int]], Any], indices: VecEnvIndices) -> list[Any]:
        plan = self._by_worker(indices)
        for w, local, _ in plan:
            self.remotes[w].send((cmd, make_data(local)))
        result: list[Any] = [None] * sum(len(p) for _, _, p in plan)
        for w, _, pos in plan:
            for p, value in zip(pos, self.remotes[w].recv()):
                result[p] = value
        return result

    def step_async(self, actions: np.ndarray) -> None:
        for remote, group in zip(self.remotes, self.groups):
            remote.send(("step", [actions[i] for i in group]))
        self.waiting = True

    def step_wait(self):
        results = [r for remote in self.remotes for r in remote.recv()]
        self.waiting = False
        obs, rews, dones, infos, self.reset_infos = zip(*results)
        return _stack(obs, self.observation_space), np.stack(rews), np.stack(dones), list(infos)

    def reset(self):
        for remote, group in zip(self.remotes, self.groups):
            remote.send(("reset", [(self._seeds[i], self._options[i]) for i in group]))
        results = [r for remote in self.remotes for r in remote.recv()]
        obs, self.reset_infos = zip(*results)
        self._reset_seeds()
        self._reset_options()
        return _stack(obs, self.observation_space)

    def close(self) -> None:
        if self.closed:
            return
        if self.waiting:
            for remote in self.remotes:
                remote.recv()
        for remote in self.remotes:
            remote.send(("close", None))
        for proc in self.processes:
            proc.join()
        for remote in self.remotes:
            remote.close()
        self.closed = True

    def get_images(self) -> Sequence[np.ndarray | None]:
        return self._ask("render", lambda local: local, None)

    def has_attr(self, attr_name: str) -> bool:
        for remote in self.remotes:
            remote.send(("has_attr", attr_name))
        return all([remote.recv() for remote in self.remotes])

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._ask("get_attr", lambda local: (attr_name, local), indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for w, local, _ in self._by_worker(indices):
            self.remotes[w].send(("set_attr", (attr_name, value, local)))
            self.remotes[w].recv()

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return self._ask("env_method", lambda local: (method_name, method_args, method_kwargs, local), indices)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._ask("is_wrapped", lambda local: (wrapper_class, local), indices)
