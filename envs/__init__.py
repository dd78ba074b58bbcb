"""The pouring tasks (grasp a cup of liquid, pour it into a glass) as Gymnasium envs.

Importing this package registers them, one per row of the task table (:data:`envs.tasks.TASK_TABLE`)::

    import gymnasium as gym
    import envs  # noqa: F401  (registers ViperXPour-v0 and ViperXPourAmount-v0)
    env = gym.make("ViperXPour-v0", obs_mode="state", controller="servo")
    env = gym.make("ViperXPourAmount-v0")  # pour a drawn number of millilitres

In a fresh process (e.g. SB3's ``SubprocVecEnv``) ``gym.make("envs:ViperXPour-v0")``
imports it. See :class:`envs.pour_env.ViperXPourEnv` and
:class:`envs.pour_amount_env.ViperXPourAmountEnv` for spaces, reward and arguments.
"""

from __future__ import annotations

from .headless import choose_gl

choose_gl()  # before anything imports mujoco: headless machines render through EGL

import gymnasium as gym  # noqa: E402

from .pour_amount_env import ViperXPourAmountEnv  # noqa: E402
from .pour_env import OBS_LAYOUT, PROPRIO_LAYOUT, ViperXPourEnv
from .tasks import (
    AMOUNT_ENV_ID, AMOUNT_MAX_EPISODE_STEPS, ENV_ID, ENV_IDS, MAX_EPISODE_STEPS, TASK_ENV_IDS, TASK_TABLE, TASKS,
    task_entry, task_of,
)

__all__ = [
    "ViperXPourEnv",
    "ViperXPourAmountEnv",
    "OBS_LAYOUT",
    "PROPRIO_LAYOUT",
    "ENV_ID",
    "AMOUNT_ENV_ID",
    "ENV_IDS",
    "MAX_EPISODE_STEPS",
    "AMOUNT_MAX_EPISODE_STEPS",
    "TASK_ENV_IDS",
    "TASKS",
    "TASK_TABLE",
    "task_entry",
    "task_of",
]


# One registration per row of the task table (envs.tasks.TASK_TABLE).
for _task in TASK_TABLE:
    if _task.env_id not in gym.registry:
        gym.register(id=_task.env_id, entry_point=_task.entry_point, max_episode_steps=_task.max_episode_steps)
