"""The pouring tasks, one table: each task's id, class, episode length and extra observation fields.

:data:`TASK_TABLE` is what registration (:mod:`envs`), the observation layout
(:meth:`envs.observation.ObsLayout.for_task`), the envs and the expert read; a new task is a new
row (and its class). The id dicts below are views of it, for code that looks a task up by name.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "TaskEntry", "TASK_TABLE", "task_entry", "ENV_ID", "AMOUNT_ENV_ID", "ENV_IDS", "TASK_ENV_IDS", "TASKS",
    "MAX_EPISODE_STEPS", "AMOUNT_MAX_EPISODE_STEPS", "EPISODE_STEPS", "task_of",
]


@dataclass(frozen=True)
class TaskEntry:
    """One pouring task.

    Attributes:
        name: the task's name (what the expert is told; "pour", "amount").
        env_id: its Gymnasium id.
        entry_point: its env class, ``"module:Class"`` (what ``gymnasium.register`` is given).
        max_episode_steps: its time limit, env steps (25 per second).
        extra_fields: what its state (and proprio) vector appends to :data:`envs.observation.STATE_FIELDS`,
            as (name, size, meaning), in order.
        meters_amount: the goal is an amount to pour, not the whole cup: the last state element is
            the target in ml and the expert meters the flow to it.
    """

    name: str
    env_id: str
    entry_point: str
    max_episode_steps: int
    extra_fields: tuple[tuple[str, int, str], ...] = ()
    meters_amount: bool = False


ENV_ID = "ViperXPour-v0"
AMOUNT_ENV_ID = "ViperXPourAmount-v0"

TASK_TABLE: tuple[TaskEntry, ...] = (
    # 16 s at 25 Hz (12 s before the 100 ml revision: the expert's pour of the fuller cup takes
    # 250-280 steps, which left a learned copy of it no time to recover).
    TaskEntry(name="pour", env_id=ENV_ID, entry_point="envs.pour_env:ViperXPourEnv", max_episode_steps=400),
    # 16 s. A metered pour is slower than emptying the cup: the flow is held thin, the cup is
    # turned back at the target and the last drops must land.
    TaskEntry(name="amount", env_id=AMOUNT_ENV_ID, entry_point="envs.pour_amount_env:ViperXPourAmountEnv",
              max_episode_steps=400, extra_fields=(("target_ml", 1, "the target amount to pour, ml"),),
              meters_amount=True),
)

#: Task name -> Gymnasium id.
TASK_ENV_IDS = {t.name: t.env_id for t in TASK_TABLE}
TASKS = tuple(TASK_ENV_IDS)
ENV_IDS = tuple(TASK_ENV_IDS.values())
#: Gymnasium id -> its time limit, env steps.
EPISODE_STEPS = {t.env_id: t.max_episode_steps for t in TASK_TABLE}
MAX_EPISODE_STEPS = EPISODE_STEPS[ENV_ID]
AMOUNT_MAX_EPISODE_STEPS = EPISODE_STEPS[AMOUNT_ENV_ID]


def task_entry(task: str) -> TaskEntry:
    """The table's entry of a task name or a pour env id (a ``"envs:"`` module prefix is allowed)."""
    bare = task.split(":", 1)[-1]
    for t in TASK_TABLE:
        if bare in (t.name, t.env_id):
            return t
    raise ValueError(f"unknown pour task or env id {task!r}; valid tasks: {', '.join(map(repr, TASKS))}; "
                     f"valid ids: {', '.join(ENV_IDS)}")


def task_of(env_id: str) -> str:
    """The task name of a pour env id (a ``"envs:"`` module prefix is allowed)."""
    bare = env_id.split(":", 1)[-1]
    for t in TASK_TABLE:
        if t.env_id == bare:
            return t.name
    raise ValueError(f"unknown pour env id {env_id!r}; valid ids: {', '.join(ENV_IDS)}")
