"""Atomic checkpoints of a training run, and resuming from the last one.

Layout under ``RUN/checkpoints/``::

    step_000012000/model.zip            SB3 model (weights, optimiser state, num_timesteps)
    step_000012000/replay_buffer.pkl    off-policy algorithms only
    step_000012000/vecnormalize.pkl     observation/reward normalisation statistics
    step_000012000/state.json           trainer bookkeeping (demo steps, wall time, best eval)
    latest.json                         pointer to the newest complete checkpoint

Each file is written to a temp name and ``os.replace``-d; ``latest.json`` is replaced only after the
whole folder is complete, so an interruption at any moment leaves the previous checkpoint usable.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from training.policy_io import atomic_write_json, save_model_atomic, save_vecnormalize_atomic


@dataclass
class Checkpoint:
    folder: Path
    num_timesteps: int
    state: dict[str, Any]

    @property
    def model(self) -> Path:
        return self.folder / "model.zip"

    @property
    def replay_buffer(self) -> Path:
        return self.folder / "replay_buffer.pkl"

    @property
    def vecnormalize(self) -> Path:
        return self.folder / "vecnormalize.pkl"


def save_checkpoint(run_dir: Path, model: BaseAlgorithm, vecnorm: VecNormalize | None,
                    state: dict[str, Any], keep: int = 2) -> Checkpoint:
    """Write a complete checkpoint for ``model.num_timesteps`` and point ``latest.json`` at it."""
    root = Path(run_dir) / "checkpoints"
    folder = root / f"step_{model.num_timesteps:09d}"
    folder.mkdir(parents=True, exist_ok=True)
    save_model_atomic(model, folder / "model.zip")
    if isinstance(model, OffPolicyAlgorithm) and model.replay_buffer is not None:
        tmp = folder / f"replay_buffer.pkl.{os.getpid()}.tmp"
        model.save_replay_buffer(tmp)
        os.replace(tmp, folder / "replay_buffer.pkl")
    if vecnorm is not None:
        save_vecnormalize_atomic(vecnorm, folder / "vecnormalize.pkl")
    state = dict(state, num_timesteps=int(model.num_timesteps))
    atomic_write_json(folder / "state.json", state)
    atomic_write_json(root / "latest.json", {"folder": folder.name, "num_timesteps": int(model.num_timesteps)})
    _prune(root, keep=keep, current=folder.name)
    return Checkpoint(folder, int(model.num_timesteps), state)


def _prune(root: Path, keep: int, current: str) -> None:
    folders = sorted(p for p in root.glob("step_*") if p.is_dir())
    for old in folders[:-max(keep, 1)]:
        if old.name != current:
            shutil.rmtree(old, ignore_errors=True)


def latest_checkpoint(run_dir: Path) -> Checkpoint | None:
    """The checkpoint ``latest.json`` points at, or None when the run has none."""
    pointer = Path(run_dir) / "checkpoints" / "latest.json"
    if not pointer.is_file():
        return None
    info = json.loads(pointer.read_text())
    folder = pointer.parent / info["folder"]
    if not (folder / "model.zip").is_file():
        raise FileNotFoundError(f"checkpoint pointer {pointer} names {folder}, which has no model.zip")
    state = json.loads((folder / "state.json").read_text()) if (folder / "state.json").is_file() else {}
    return Checkpoint(folder, int(info["num_timesteps"]), state)
