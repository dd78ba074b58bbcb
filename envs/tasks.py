"""The pouring tasks' ids, one home for them: env id <-> task name, and the episode length."""

from __future__ import annotations

__all__ = ["ENV_ID", "AMOUNT_ENV_ID", "ENV_IDS", "TASK_ENV_IDS", "TASKS", "MAX_EPISODE_STEPS", "AMOUNT_MAX_EPISODE_STEPS", "EPISODE_STEPS", "task_of"]

ENV_ID = "ViperXPour-v0"
AMOUNT_ENV_ID = "ViperXPourAmount-v0"
#: Task name (what the expert is told) -> Gymnasium id.
TASK_ENV_IDS = {"pour": ENV_ID, "amount": AMOUNT_ENV_ID}
TASKS = tuple(TASK_ENV_IDS)
ENV_IDS = tuple(TASK_ENV_IDS.values())
#: ViperXPour-v0: 16 s at 25 Hz (12 s before the 100 ml revision: the expert's pour of the
#: fuller cup takes 250-280 steps, which left a learned copy of it no time to recover).
MAX_EPISODE_STEPS = 400
#: ViperXPourAmount-v0: 16 s. A metered pour is slower than emptying the cup: the flow is
#: held thin, the cup is turned back at the target and the last drops must land.
AMOUNT_MAX_EPISODE_STEPS = 400
#: Gymnasium id -> its time limit, env steps.
EPISODE_STEPS = {ENV_ID: MAX_EPISODE_STEPS, AMOUNT_ENV_ID: AMOUNT_MAX_EPISODE_STEPS}


def task_of(env_id: str) -> str:
    """The task name of a pour env id (a ``"envs:"`` module prefix is allowed)."""
    bare = env_id.split(":", 1)[-1]
    for task, eid in TASK_ENV_IDS.items():
        if eid == bare:
            return task
    raise ValueError(f"unknown pour env id {env_id!r}; valid ids: {', '.join(ENV_IDS)}")
