"""The scripted expert as a policy for training and evaluation (below both: each imports this)."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from training import POUR_ENV_ID

__all__ = ["expert_factory_for"]


def expert_factory_for(env_kwargs: dict[str, Any], env_id: str = POUR_ENV_ID) -> Callable[[], Any]:
    """A zero-argument constructor of the scripted expert for the pour env ``env_id``
    (``ViperXPour-v0`` or ``ViperXPourAmount-v0``) made with ``env_kwargs``."""
    from envs.expert import PourExpert  # imported lazily: stand-in envs have no expert
    from envs.tasks import task_of

    if env_kwargs.get("obs_mode", "state") != "state":
        raise ValueError(f"the expert reads the 'state' observation; demos need obs_mode='state', "
                         f"got {env_kwargs.get('obs_mode')!r}")
    kwargs: dict[str, Any] = {"controller": env_kwargs.get("controller", "servo"), "task": task_of(env_id)}
    if "liquid_ml" in env_kwargs:
        kwargs["liquid_ml"] = env_kwargs["liquid_ml"]
    if env_kwargs.get("time_feature"):
        return lambda: _StripTimeFeature(PourExpert(**kwargs))
    return lambda: PourExpert(**kwargs)


class _StripTimeFeature:
    """The expert on observations that carry the time feature (last entry), which it does not read."""

    def __init__(self, expert):
        self.expert = expert

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self.expert.predict(np.asarray(obs)[..., :-1], state=state, episode_start=episode_start,
                                   deterministic=deterministic)
