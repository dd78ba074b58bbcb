"""The per-step episode loop, shared by evaluation, in-training evaluation, the expert's runner
and video writing, and the one summary every runner writes.

Any object with stable-baselines3's ``predict(obs, state=None, episode_start=None,
deterministic=True) -> (action, state)`` can drive it: a trained policy, the env's scripted expert
or :class:`RandomPolicy`. Hooks (``on_step``) see every step, e.g. to grab video frames or to log
a recording, so the loop itself stays in one place.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Callable, Iterable, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np


class Policy(Protocol):
    """What drives :func:`run_episode`: stable-baselines3's ``predict`` signature."""

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True) -> tuple[Any, Any]: ...


@runtime_checkable
class SeededPolicy(Policy, Protocol):
    """A policy with randomness of its own (random actions, noisy cameras) that must repeat with the
    episode: :func:`run_episode` calls ``reseed(seed)`` with the episode's seed before
    ``env.reset(seed=seed)``. Policies without it (a trained SB3 model) are deterministic given
    the observation (or seeded by SB3) and are not reseeded."""

    def reseed(self, seed: int) -> None: ...


class RandomPolicy:
    """Uniform random actions from the env's action space (a :class:`SeededPolicy`: re-seeded per
    episode by ``reseed``)."""

    def __init__(self, action_space: gym.Space):
        self.action_space = action_space

    def reseed(self, seed: int) -> None:
        self.action_space.seed(seed)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self.action_space.sample(), state


@dataclass
class EpisodeResult:
    """One episode's outcome (the last step's info; NaN where the env does not report it)."""

    seed: int
    steps: int
    episode_return: float
    is_success: bool
    fraction_in_glass: float
    fraction_spilled: float
    terminated: bool
    truncated: bool
    unstable: bool
    fraction_outside: float = math.nan
    poured_ml: float = math.nan
    spilled_ml: float = math.nan
    abs_error_ml: float = math.nan
    termination: str | None = None
    fraction_in_container: float = math.nan
    target_ml: float = math.nan
    #: Joint-tracking error of the env's controller, rad (NaN where it measures none).
    tracking_rms_rad: float = math.nan
    tracking_max_rad: float = math.nan
    #: The simulated arm drawn at reset (``info["robot"]`` under ``robot_randomization``), else None.
    robot: dict[str, Any] | None = None


# on_step(env, obs, action, reward, info, t): called after reset (action None, t=0) and after each step.
StepHook = Callable[[gym.Env, Any, Any, float, dict, int], None]


def _info_float(info: dict, key: str) -> float:
    v = info.get(key)
    return float(v) if v is not None else math.nan


def run_episode(env: gym.Env, policy: Policy, seed: int, deterministic: bool = True,
                on_step: StepHook | None = None, max_steps: int | None = None) -> EpisodeResult:
    """Run one episode from ``env.reset(seed=seed)`` until termination/truncation (or ``max_steps``);
    a :class:`SeededPolicy` is reseeded with ``seed`` first."""
    if isinstance(policy, SeededPolicy):
        policy.reseed(seed)
    obs, info = env.reset(seed=seed)
    robot = info.get("robot")
    if on_step is not None:
        on_step(env, obs, None, 0.0, info, 0)
    state, episode_start = None, np.ones((1,), dtype=bool)
    ret, t, terminated, truncated = 0.0, 0, False, False
    while not (terminated or truncated):
        action, state = policy.predict(obs, state=state, episode_start=episode_start,
                                       deterministic=deterministic)
        episode_start = np.zeros((1,), dtype=bool)
        obs, reward, terminated, truncated, info = env.step(action)
        ret += float(reward)
        t += 1
        if on_step is not None:
            on_step(env, obs, action, float(reward), info, t)
        if max_steps is not None and t >= max_steps:
            truncated = True
    return EpisodeResult(seed=int(seed), steps=t, episode_return=ret,
                         is_success=bool(info.get("is_success", False)),
                         fraction_in_glass=_info_float(info, "fraction_in_glass"),
                         fraction_spilled=_info_float(info, "fraction_spilled"),
                         terminated=bool(terminated), truncated=bool(truncated),
                         unstable=bool(info.get("unstable", False)),
                         fraction_outside=_info_float(info, "fraction_outside"),
                         poured_ml=_info_float(info, "poured_ml"),
                         spilled_ml=_info_float(info, "spilled_ml"),
                         abs_error_ml=_info_float(info, "abs_error_ml"),
                         termination=info.get("termination"),
                         fraction_in_container=_info_float(info, "fraction_in_container"),
                         target_ml=_info_float(info, "target_ml"), robot=robot)


#: Summary statistic -> EpisodeResult field ({mean, median, p90, p95, max, n} each).
SUMMARY_STATS = {
    "fraction_in_glass": "fraction_in_glass",
    "fraction_outside": "fraction_outside",
    "fraction_spilled": "fraction_spilled",
    "poured_ml": "poured_ml",
    "spilled_ml": "spilled_ml",
    "abs_error_ml": "abs_error_ml",
    "episode_return": "episode_return",
    "episode_length": "steps",
    "tracking_rms_rad": "tracking_rms_rad",
}


def summarize(results: list[EpisodeResult], meta: dict[str, Any] | None = None,
              provenance_at_start: dict[str, Any] | None = None) -> dict[str, Any]:
    """The runner summary (:func:`outputs.episode_summary`): ``success_rate`` in [0, 1],
    ``n_episodes``, ``seeds``, a ``{mean, median, p90, p95, max, n}`` statistic per entry of
    :data:`SUMMARY_STATS` that the env reports, ``unstable_episodes``, provenance (the one
    taken when the run started, if given) and the rows; ``tracking_max_rad`` where measured."""
    from outputs import episode_summary

    if not results:
        raise ValueError("no episodes to summarize")
    rows = []
    for r in results:
        row = asdict(r)
        row["success"] = r.is_success
        if row["robot"] is None:  # rows of the nominal arm stay as they were
            del row["robot"]
        rows.append({k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()})
    stats = {k: f for k, f in SUMMARY_STATS.items() if any(row.get(f) is not None for row in rows)}
    out = episode_summary(rows=rows, stats=stats, meta=meta, provenance_at_start=provenance_at_start)
    out["unstable_episodes"] = int(sum(r.unstable for r in results))
    tracked = [r.tracking_max_rad for r in results if not math.isnan(r.tracking_max_rad)]
    if tracked:
        out["tracking_max_rad"] = float(max(tracked))
    return out


def evaluate_episodes(env: gym.Env, policy: Policy, seeds: Iterable[int], deterministic: bool = True,
                      progress: bool = False, desc: str = "eval",
                      on_step: StepHook | None = None) -> dict[str, Any]:
    """Run one episode per seed and summarise them."""
    seeds = list(seeds)
    it: Iterable[int] = seeds
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(seeds, desc=desc, unit="ep")
    results = [run_episode(env, policy, s, deterministic=deterministic, on_step=on_step) for s in it]
    return summarize(results)
