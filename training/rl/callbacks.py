"""SB3 callbacks: periodic success evaluation (CSV + logger + best policy) and atomic checkpoints."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize

from training.rl.checkpoint import save_checkpoint
from training.policy_io import LoadedPolicy, save_policy
from envs.rollout import evaluate_episodes

EVAL_FIELDS = ("phase", "env_steps_total", "rl_timesteps", "wall_time_s", "episodes", "success_rate",
               "fraction_in_glass", "fraction_spilled", "episode_return", "episode_length")


class Evaluator:
    """Evaluates the current model on fixed seeds, appends a row to ``evaluations.csv`` and keeps the
    best policy (highest success rate, ties broken by poured fraction) in ``RUN/best/``.
    ``on_row`` (optional) is handed each row after it is written (a sweep's pruning reports)."""

    def __init__(self, run_dir: Path, make_eval_env: Callable[[], gym.Env], episodes: int, seed: int,
                 meta: dict[str, Any], on_row: Callable[[dict[str, Any]], None] | None = None):
        self.run_dir = Path(run_dir)
        self.csv_path = self.run_dir / "evaluations.csv"
        self.best_path = self.run_dir / "best" / "model.zip"
        self._make_env = make_eval_env
        self._env: gym.Env | None = None
        self.episodes = int(episodes)
        self.seeds = list(range(int(seed), int(seed) + self.episodes))
        self.meta = meta
        self.on_row = on_row
        self.best_key = self._best_from_csv()

    def _best_from_csv(self) -> tuple[float, float]:
        best = (-math.inf, -math.inf)
        if self.csv_path.is_file():
            with self.csv_path.open() as f:
                for row in csv.DictReader(f):
                    key = (float(row["success_rate"]), _nan_to(float(row["fraction_in_glass"]), -1.0))
                    best = max(best, key)
        return best

    @property
    def env(self) -> gym.Env:
        if self._env is None:
            self._env = self._make_env()
        return self._env

    def __call__(self, model: BaseAlgorithm, vecnorm: VecNormalize | None, phase: str,
                 env_steps_total: int, wall_time_s: float) -> dict[str, Any]:
        policy = LoadedPolicy(model, vecnorm, self.meta)
        stats = evaluate_episodes(self.env, policy, self.seeds, deterministic=True)
        row = {"phase": phase, "env_steps_total": int(env_steps_total),
               "rl_timesteps": int(model.num_timesteps), "wall_time_s": round(float(wall_time_s), 1),
               "episodes": stats["n_episodes"], "success_rate": round(stats["success_rate"], 4)}
        for k in ("fraction_in_glass", "fraction_spilled", "episode_return", "episode_length"):
            mean = stats.get(k, {}).get("mean")
            row[k] = round(mean, 4) if mean is not None else math.nan
        new = not self.csv_path.is_file()
        self.csv_path.parent.mkdir(parents=True, exist_ok=True)
        with self.csv_path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=EVAL_FIELDS)
            if new:
                w.writeheader()
            w.writerow(row)
        for k in ("success_rate", "fraction_in_glass", "fraction_spilled", "episode_return"):
            model.logger.record(f"eval/{k}", row[k])
        model.logger.record("eval/env_steps_total", row["env_steps_total"])
        key = (row["success_rate"], _nan_to(row["fraction_in_glass"], -1.0))
        if key > self.best_key:
            self.best_key = key
            save_policy(model, self.best_path, vecnorm,
                        dict(self.meta, phase=phase, env_steps_total=row["env_steps_total"],
                             rl_timesteps=row["rl_timesteps"], eval_during_training=row))
            row["new_best"] = True
        print(f"[eval {phase}] env steps {row['env_steps_total']}: success {row['success_rate']:.2f}, "
              f"in glass {row['fraction_in_glass']:.3f}, spilled {row['fraction_spilled']:.3f}, "
              f"return {row['episode_return']:.2f}" + ("  (new best)" if row.get("new_best") else ""),
              flush=True)
        if self.on_row is not None:
            self.on_row(dict(row))
        return row

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None


def _nan_to(x: float, default: float) -> float:
    return default if math.isnan(x) else x


class TrainerCallback(BaseCallback):
    """Every ``eval_freq`` RL steps: evaluate; every ``ckpt_freq`` RL steps: checkpoint atomically.

    ``bookkeeping()`` returns the trainer state stored with each checkpoint (demo steps, wall time);
    ``env_steps_offset`` is the number of env steps spent before RL (expert demos, DAgger);
    ``wall_time()`` the training wall time so far in seconds (earlier sessions included).
    """

    def __init__(self, run_dir: Path, evaluator: Evaluator | None, eval_freq: int, ckpt_freq: int,
                 keep: int, vecnorm: VecNormalize | None, bookkeeping: Callable[[], dict[str, Any]],
                 env_steps_offset: int, wall_time: Callable[[], float]):
        super().__init__(verbose=0)
        self.run_dir = Path(run_dir)
        self.evaluator = evaluator
        self.eval_freq = max(int(eval_freq), 1)
        self.ckpt_freq = max(int(ckpt_freq), 1)
        self.keep = keep
        self.vecnorm = vecnorm
        self.bookkeeping = bookkeeping
        self.env_steps_offset = int(env_steps_offset)
        self.wall_time = wall_time  # seconds of training so far, earlier sessions included
        self._last_eval = self._last_ckpt = None

    def _on_training_start(self) -> None:
        self._last_eval = self._last_ckpt = self.model.num_timesteps

    def _on_step(self) -> bool:
        n = self.model.num_timesteps
        if self.evaluator is not None and n - self._last_eval >= self.eval_freq:
            self._last_eval = n
            self.evaluator(self.model, self.vecnorm, "rl", self.env_steps_offset + n, self.wall_time())
        if n - self._last_ckpt >= self.ckpt_freq:
            self._last_ckpt = n
            self.save()
        return True

    def save(self) -> None:
        save_checkpoint(self.run_dir, self.model, self.vecnorm, self.bookkeeping(), keep=self.keep)
