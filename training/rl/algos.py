"""The algorithms ``training`` trains and loads: one table, name -> stable-baselines3 class.

The classes are looked up when asked for, so that importing this table (the command lines'
help, config checks) does not import torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = ["ALGO_CLASS_NAMES", "ALGOS", "check_algo", "algo_class"]

#: Algorithm name (``--algo``, ``configs/<name>.json``, a policy's ``algo``) -> its SB3 class name.
ALGO_CLASS_NAMES: dict[str, str] = {"sac": "SAC", "ppo": "PPO", "td3": "TD3"}
ALGOS: tuple[str, ...] = tuple(ALGO_CLASS_NAMES)


def check_algo(algo: str) -> str:
    """Return ``algo`` lower-cased, or raise ``ValueError`` listing the known algorithms."""
    name = str(algo).lower()
    if name not in ALGO_CLASS_NAMES:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {', '.join(ALGOS)}")
    return name


def algo_class(algo: str) -> type[BaseAlgorithm]:
    """The stable-baselines3 class of the algorithm ``algo`` (checked by :func:`check_algo`)."""
    return getattr(importlib.import_module("stable_baselines3"), ALGO_CLASS_NAMES[check_algo(algo)])
