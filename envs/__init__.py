"""The ``ViperXPour-v0`` Gymnasium task (grasp a cup of liquid, pour it into a glass).

Importing this package registers the environment::

    import gymnasium as gym
    import envs  # noqa: F401  (registers ViperXPour-v0)
    env = gym.make("ViperXPour-v0", obs_mode="state", controller="servo")

In a fresh process (e.g. SB3's ``SubprocVecEnv``) ``gym.make("envs:ViperXPour-v0")``
imports it. See :class:`envs.pour_env.ViperXPourEnv` for spaces, reward and arguments.
"""

from __future__ import annotations

import gymnasium as gym

from .pour_env import OBS_LAYOUT, PROPRIO_LAYOUT, ViperXPourEnv

__all__ = ["ViperXPourEnv", "OBS_LAYOUT", "PROPRIO_LAYOUT", "ENV_ID", "MAX_EPISODE_STEPS"]

ENV_ID = "ViperXPour-v0"
MAX_EPISODE_STEPS = 300  # 12 s at 25 Hz

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="envs.pour_env:ViperXPourEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )
