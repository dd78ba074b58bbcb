"""The scripted expert as a policy for training and evaluation: :func:`envs.expert.expert_for` for
an :class:`training.env_spec.EnvSpec`, with the spec's wrappers undone."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from training.env_spec import EnvSpec

__all__ = ["expert_factory_for"]


def expert_factory_for(spec: EnvSpec) -> Callable[[], Any]:
    """A zero-argument constructor of the scripted expert for the pour env of ``spec``
    (``ViperXPour-v0`` or ``ViperXPourAmount-v0``), for envs made elsewhere (vector workers)."""
    from envs.expert import expert_for  # imported lazily: stand-in envs have no expert

    if spec.obs_mode != "state":
        raise ValueError(f"the expert reads the 'state' observation; demos need obs_mode='state', "
                         f"got {spec.obs_mode!r}")
    env_id, kwargs = spec.env_id, spec.kwargs()
    if spec.time_feature:
        return lambda: _StripTimeFeature(expert_for(env_id=env_id, env_kwargs=kwargs))
    return lambda: expert_for(env_id=env_id, env_kwargs=kwargs)


class _StripTimeFeature:
    """The expert on observations that carry the time feature (last entry), which it does not read."""

    def __init__(self, expert):
        self.expert = expert

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self.expert.predict(np.asarray(obs)[..., :-1], state=state, episode_start=episode_start,
                                   deterministic=deterministic)
