"""How an env is built, as one typed value: :class:`EnvSpec`.

Everything in ``training`` that makes an env (train, evaluate, sweep, distill, finetune, graft,
reward_terms, estimate_check) holds an :class:`EnvSpec`, and a saved policy's metadata carries one
(:meth:`EnvSpec.to_meta`). The env's own keyword arguments (``obs_mode``, ``controller`` and the
rest) and the wrappers this package adds (``time_feature``) are kept apart; :meth:`validate`
checks it once, before any work, with messages that name the field and its value.

Saved metadata holds ``env_id``, ``env_kwargs`` (exactly what ``gymnasium.make`` takes) and
``wrappers`` (``{"time_feature": ...}``). Older metadata, with ``time_feature`` inside
``env_kwargs`` or keys missing, is read by :meth:`EnvSpec.from_meta` too.
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Mapping

import gymnasium as gym
import numpy as np
from stable_baselines3.common.monitor import Monitor

from envs.tasks import ENV_IDS
from training import POUR_ENV_ID

__all__ = ["EnvSpec", "EnvSpecError", "CLI_NAMES", "EnvMakeError", "TimeFeature", "as_spec", "is_pour_env",
           "CURRICULUM_KWARGS", "EVALUATION_CHOOSES", "WRAPPER_KEYS"]

#: The wrapper options of a spec (not the env's arguments).
WRAPPER_KEYS = ("time_feature",)
#: The env arguments that are fields of the spec itself.
FIELD_KWARGS = ("obs_mode", "controller")
#: Env options that make training easier but are not the task: evaluations leave them out.
CURRICULUM_KWARGS = ("start_grasped_prob",)
#: Env options a policy may be trained with that an evaluation chooses for itself: a policy trained
#: on drawn arms is evaluated on the shipped arm unless the evaluation asks for drawn ones.
EVALUATION_CHOOSES = ("robot_randomization",)
#: What the training command lines call the spec's fields (``validate(CLI_NAMES)`` names them so).
CLI_NAMES = {"obs_mode": "--obs", "controller": "--controller", "env_id": "--env-id"}
#: The pour env's outcome keys that SB3's ``Monitor`` keeps in its episode records.
INFO_KEYS = ("is_success", "fraction_in_glass", "fraction_spilled")


class EnvSpecError(ValueError):
    """A spec that cannot build an env; ``field`` names the offending field."""

    def __init__(self, field_name: str, message: str):
        super().__init__(message)
        self.field = field_name


def is_pour_env(env_id: str) -> bool:
    """Whether ``env_id`` (with or without the ``envs:`` prefix) is one of the pour tasks."""
    return env_id.split(":")[-1] in ENV_IDS


@lru_cache(maxsize=1)
def _pour_defaults() -> dict[str, Any]:
    """The pour env's own defaults for the spec's fields (read from its signature, not restated)."""
    from envs.pour_env import ViperXPourEnv

    params = inspect.signature(ViperXPourEnv.__init__).parameters
    return {name: params[name].default for name in FIELD_KWARGS}


@dataclass(frozen=True)
class EnvSpec:
    """One env: its Gymnasium id, observation mode and controller (None for a stand-in env such as
    ``Pendulum-v1``, which takes neither), the env's other keyword arguments and the wrappers.

    ``env_kwargs`` never holds ``obs_mode``, ``controller`` or a wrapper key: those are fields.
    """

    env_id: str = POUR_ENV_ID
    obs_mode: str | None = "state"
    controller: str | None = "servo"
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    time_feature: bool = False

    def __post_init__(self) -> None:
        # A private copy: a frozen spec must not change when the caller's dict does.
        if isinstance(self.env_kwargs, Mapping):
            object.__setattr__(self, "env_kwargs", dict(self.env_kwargs))

    # --- building ------------------------------------------------------------------------------

    @classmethod
    def from_kwargs(cls, env_id: str = POUR_ENV_ID, kwargs: Mapping[str, Any] | None = None, *,
                    time_feature: bool | None = None) -> "EnvSpec":
        """A spec from a flat dict of env arguments (a config's ``env_kwargs``, an old metadata's):
        ``obs_mode`` and ``controller`` become fields (the pour env's defaults where missing), a
        ``time_feature`` key the wrapper option (``time_feature=`` given here wins)."""
        if kwargs is None:
            kwargs = {}
        if not isinstance(kwargs, Mapping):
            raise EnvSpecError("env_kwargs", f"env_kwargs must be an object of env arguments, got {kwargs!r}")
        rest = dict(kwargs)
        wrapped = rest.pop("time_feature", False)
        if time_feature is not None:
            wrapped = time_feature
        fields: dict[str, Any] = {"obs_mode": None, "controller": None}
        if is_pour_env(str(env_id)):
            fields = {name: rest.pop(name, default) for name, default in _pour_defaults().items()}
        else:  # a stand-in env's own arguments stay its own (a spec field is None when it takes none)
            fields = {name: rest.pop(name) if name in rest else None for name in FIELD_KWARGS}
        return cls(env_id=env_id, env_kwargs=rest, time_feature=wrapped, **fields)

    @classmethod
    def for_run(cls, env_id: str, obs_mode: str, controller: str,
                config_env_kwargs: Mapping[str, Any] | None = None) -> "EnvSpec":
        """The spec of a training run: ``--env-id``, ``--obs``, ``--controller`` and the config's
        ``env_kwargs`` section (which may hold ``time_feature``). A stand-in env takes neither
        observation mode nor controller."""
        extra = dict(config_env_kwargs or {})
        if is_pour_env(env_id):
            extra.update(obs_mode=obs_mode, controller=controller)
        return cls.from_kwargs(env_id, extra)

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any]) -> "EnvSpec":
        """The spec a policy's metadata (or a run's ``run.json``) records. Reads today's layout
        (``env_id``, ``env_kwargs``, ``wrappers``) and the older ones: ``time_feature`` inside
        ``env_kwargs``, no ``wrappers``, no ``env_id`` (the pour task), no ``env_kwargs``."""
        env_id = meta.get("env_id")
        if env_id is None and isinstance(meta.get("args"), Mapping):  # a training.train run.json
            env_id = meta["args"].get("env_id")
        wrappers = meta.get("wrappers")
        if wrappers is not None and not isinstance(wrappers, Mapping):
            raise EnvSpecError("wrappers", f"wrappers must be an object, got {wrappers!r}")
        time_feature = None if wrappers is None else wrappers.get("time_feature", False)
        return cls.from_kwargs(env_id or POUR_ENV_ID, meta.get("env_kwargs") or {}, time_feature=time_feature)

    def to_meta(self) -> dict[str, Any]:
        """The metadata entries of this spec (:meth:`from_meta` reads them back)."""
        return {"env_id": self.env_id, "env_kwargs": self.kwargs(), "wrappers": {"time_feature": self.time_feature}}

    def kwargs(self) -> dict[str, Any]:
        """The keyword arguments of ``gymnasium.make`` (no wrapper options)."""
        out = {name: getattr(self, name) for name in FIELD_KWARGS if getattr(self, name) is not None}
        out.update(self.env_kwargs)
        return out

    def flat_kwargs(self) -> dict[str, Any]:
        """:meth:`kwargs` with ``time_feature`` among them: the layout of old metadata, for callers
        outside ``training`` that pass flat dicts (:func:`training.rl.vec.env_kwargs_for`)."""
        return dict(self.kwargs(), time_feature=self.time_feature)

    def replace(self, **changes: Any) -> "EnvSpec":
        """A copy with fields changed; an ``env_kwargs`` key given by name is merged into
        ``env_kwargs`` (``spec.replace(obs_mode="rgb", visual_randomization=True)``)."""
        names = {f.name for f in dataclasses.fields(self)}
        extra = {k: changes.pop(k) for k in list(changes) if k not in names}
        if extra:
            changes["env_kwargs"] = {**changes.get("env_kwargs", self.env_kwargs), **extra}
        return dataclasses.replace(self, **changes)

    def without(self, *keys: str) -> "EnvSpec":
        """A copy without the env arguments ``keys`` (those it has)."""
        return dataclasses.replace(self, env_kwargs={k: v for k, v in self.env_kwargs.items() if k not in keys})

    def task(self) -> "EnvSpec":
        """The task itself: this spec less the curriculum options (:data:`CURRICULUM_KWARGS`)."""
        return self.without(*CURRICULUM_KWARGS)

    @property
    def is_pour(self) -> bool:
        return is_pour_env(self.env_id)

    def make(self, *, reward_scale: float = 1.0, render_mode: str | None = None, monitor: bool = True) -> gym.Env:
        """One env of this spec with its wrappers (the time feature), reward-scaled (``reward_scale``)
        and wrapped in SB3's ``Monitor`` (episode stats) unless ``monitor`` is False."""
        kwargs = self.kwargs()
        if render_mode is not None:
            kwargs["render_mode"] = render_mode
        try:
            env = gym.make(self.env_id, **kwargs)
        except gym.error.Error as exc:
            raise EnvMakeError(f"could not make env {self.env_id!r} with kwargs {kwargs}: {exc}") from None
        if self.time_feature:
            if env.spec is None or env.spec.max_episode_steps is None:
                env.close()
                raise ValueError(f"time_feature needs an env with a step limit; {self.env_id!r} has none")
            env = TimeFeature(env, env.spec.max_episode_steps)
        if reward_scale != 1.0:
            env = _ScaleReward(env, reward_scale)
        if monitor:
            # The pour env's outcome keys go into the Monitor's episode records (stand-in envs lack them).
            env = Monitor(env, info_keywords=INFO_KEYS if self.is_pour else ())
        return env

    # --- checking ------------------------------------------------------------------------------

    def check_fields(self, names: Mapping[str, str] | None = None) -> "EnvSpec":
        """The spec's own fields, without building an env: ``obs_mode`` and ``controller`` among
        the pour env's (or None for a stand-in env), ``time_feature`` a bool, ``env_kwargs`` an
        object without a field's or a wrapper's key. ``names`` maps a field to what the caller
        calls it (``{"obs_mode": "--obs"}``) for the message. Returns the spec."""
        from envs.controllers import CONTROLLER_NAMES
        from envs.pour_env import OBS_MODES

        names = dict(names or {})

        def name(f: str) -> str:
            return names.get(f, f)

        if not isinstance(self.env_id, str) or not self.env_id:
            raise EnvSpecError("env_id", f"{name('env_id')} must be a Gymnasium id, got {self.env_id!r}")
        choices = {"obs_mode": ("observation mode", OBS_MODES), "controller": ("controller", CONTROLLER_NAMES)}
        for f, (what, valid) in choices.items():
            value = getattr(self, f)
            if self.is_pour and value not in valid:
                raise EnvSpecError(f, f"{name(f)} {value!r}: unknown {what}; choose one of {', '.join(valid)}")
        if not isinstance(self.time_feature, bool):
            raise EnvSpecError("time_feature", f"{name('time_feature')} must be true or false, "
                                               f"got {self.time_feature!r}")
        if not isinstance(self.env_kwargs, Mapping):
            raise EnvSpecError("env_kwargs", f"{name('env_kwargs')} must be an object of env arguments, "
                                             f"got {self.env_kwargs!r}")
        clash = sorted(k for k in self.env_kwargs if k in FIELD_KWARGS + WRAPPER_KEYS)
        if clash:
            raise EnvSpecError("env_kwargs", f"{name('env_kwargs')} holds {clash}: those are fields of the "
                                             "spec, not env arguments")
        return self

    def validate(self, names: Mapping[str, str] | None = None) -> "EnvSpec":
        """:meth:`check_fields`, then one env made in this process and closed, so that whatever the
        env itself refuses (an unregistered id, an unknown argument, ``reward_shaping`` or
        ``n_particles`` out of range) fails here with the env's own message, before any worker
        starts (in a worker it surfaces only as a broken pipe). Returns the spec."""
        self.check_fields(names)
        label = dict(names or {}).get("env_kwargs", "env_kwargs")
        try:
            env = self.make(monitor=False)
        except EnvMakeError as exc:
            raise EnvSpecError("env_id", str(exc)) from None
        except (ValueError, TypeError) as exc:
            raise EnvSpecError("env_kwargs", f"{label} {self.kwargs()} for {self.env_id}: {exc}") from None
        env.close()
        return self


def as_spec(env: EnvSpec | str, env_kwargs: Mapping[str, Any] | None = None) -> EnvSpec:
    """``env`` if it is a spec; an env id with flat kwargs as :meth:`EnvSpec.from_kwargs`."""
    if isinstance(env, EnvSpec):
        if env_kwargs is not None:
            raise TypeError("give an EnvSpec or an env id with its kwargs, not both")
        return env
    return EnvSpec.from_kwargs(env, env_kwargs)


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


class EnvMakeError(ValueError):
    """Gymnasium could not make the env (an unregistered id, a bad wrapper argument)."""
