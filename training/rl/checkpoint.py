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
import zipfile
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


class CheckpointError(ValueError):
    """A checkpoint folder that cannot be resumed from (the message names the file)."""


def _read_checkpoint(folder: Path) -> Checkpoint:
    """The checkpoint in ``folder`` after the cheap checks (files present, JSON and zip intact);
    the pickles are checked when they are loaded (see :func:`training.rl.train_run.run_training`)."""
    model = folder / "model.zip"
    if not model.is_file():
        raise CheckpointError(f"{folder} has no model.zip")
    try:
        with zipfile.ZipFile(model) as z:
            bad = z.testzip()
    except (OSError, zipfile.BadZipFile, EOFError, ValueError) as exc:
        raise CheckpointError(f"{model} is damaged ({type(exc).__name__}: {exc})") from None
    if bad is not None:
        raise CheckpointError(f"{model} is damaged (member {bad} fails its CRC check)")
    state_path = folder / "state.json"
    if not state_path.is_file():
        raise CheckpointError(f"{folder} has no state.json (an incomplete checkpoint)")
    try:
        state = json.loads(state_path.read_text())
        steps = int(state["num_timesteps"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{state_path} is damaged ({type(exc).__name__}: {exc})") from None
    return Checkpoint(folder, steps, state)


def checkpoint_candidates(run_dir: Path) -> list[Checkpoint | CheckpointError]:
    """The run's checkpoints to resume from, best first: the one ``latest.json`` points at, then
    the other kept ``step_*`` folders, newest first. A folder that fails the cheap checks is
    listed as its :class:`CheckpointError` (so the caller can say why it was skipped)."""
    root = Path(run_dir) / "checkpoints"
    if not root.is_dir():
        return []
    names = sorted((p.name for p in root.glob("step_*") if p.is_dir()), reverse=True)
    pointer = root / "latest.json"
    if pointer.is_file():
        try:
            first = json.loads(pointer.read_text())["folder"]
        except (OSError, ValueError, KeyError, TypeError):
            first = None  # a damaged pointer: the folders themselves say which is newest
        out: list[Checkpoint | CheckpointError] = []
        if isinstance(first, str) and first in names:
            names.remove(first)
            names.insert(0, first)
        elif isinstance(first, str):
            out.append(CheckpointError(f"{pointer} names {root / first}, which does not exist"))
    else:
        out = []
    for name in names:
        try:
            out.append(_read_checkpoint(root / name))
        except CheckpointError as exc:
            out.append(exc)
    return out


def latest_checkpoint(run_dir: Path) -> Checkpoint | None:
    """The newest checkpoint that passes the cheap checks, or None when the run has none."""
    for c in checkpoint_candidates(run_dir):
        if isinstance(c, Checkpoint):
            return c
    return None
