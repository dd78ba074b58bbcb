"""The hyperparameter search space of ``python -m training.sweep``, per algorithm.

Each :class:`Param` names the config key it sets (dotted, as ``--set`` takes it), so a sampled
trial is a list of ``--set`` overrides on the base config, and the best trial becomes a config file
in ``training/configs/`` format by applying the same overrides. The ranges follow the SB3 RL Zoo's
samplers (log-uniform learning rates, categorical batch sizes, discount factors and network presets)
but are narrowed to what fits this task: a 400-step episode (so gamma stays >= 0.95), a 43-value
state vector (no network below 64 units). A key the user fixes with ``--set`` is left out of the
search. Optuna is not imported here: ``trial`` is anything with ``suggest_float`` /
``suggest_categorical``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from training.rl.config import check_algo


@dataclass(frozen=True)
class Param:
    """One searched setting.

    ``key``: the config key (``hyperparameters.learning_rate``), also the Optuna parameter name.
    ``kind``: ``"log"`` (log-uniform float in ``[low, high]``), ``"float"`` (uniform) or ``"choice"``
    (one of ``choices``). ``presets`` maps a choice's name to the JSON value written to the config
    (Optuna's categorical values must be plain scalars, so a network is stored by its name).
    """

    key: str
    kind: str
    low: float | None = None
    high: float | None = None
    choices: tuple = ()
    presets: dict[str, Any] | None = None


_OFF_POLICY_NETS = {"small": [64, 64], "medium": [256, 256], "large": [256, 256, 256]}
_PPO_NETS = {"small": {"pi": [64, 64], "vf": [64, 64]}, "medium": {"pi": [256, 256], "vf": [256, 256]}}

_OFF_POLICY_COMMON = (
    Param("hyperparameters.learning_rate", "log", 1e-5, 1e-3),
    Param("hyperparameters.batch_size", "choice", choices=(64, 128, 256, 512)),
    Param("hyperparameters.gamma", "choice", choices=(0.95, 0.98, 0.99, 0.995)),
    Param("hyperparameters.tau", "choice", choices=(0.005, 0.01, 0.02)),
    # Vector-env steps per update round and gradient steps per round: 1/32 to 1/2 gradient steps
    # per env step with 2 envs (one gradient step costs about 55 env steps: docs/training.md).
    Param("hyperparameters.train_freq", "choice", choices=(4, 8, 16)),
    Param("hyperparameters.gradient_steps", "choice", choices=(1, 2, 4)),
    Param("policy_kwargs.net_arch", "choice", choices=tuple(_OFF_POLICY_NETS), presets=_OFF_POLICY_NETS),
)

#: algorithm -> the searched parameters (documented in docs/training.md, "Hyperparameter sweeps").
SPACES: dict[str, tuple[Param, ...]] = {
    "sac": _OFF_POLICY_COMMON + (
        Param("hyperparameters.ent_coef", "choice", choices=("auto", "auto_0.1", "auto_0.01")),
    ),
    "td3": _OFF_POLICY_COMMON + (
        Param("action_noise_std", "choice", choices=(0.05, 0.1, 0.2, 0.3)),
    ),
    "ppo": (
        Param("hyperparameters.learning_rate", "log", 1e-5, 1e-3),
        Param("hyperparameters.n_steps", "choice", choices=(256, 512, 1024, 2048)),
        Param("hyperparameters.batch_size", "choice", choices=(64, 128, 256)),
        Param("hyperparameters.n_epochs", "choice", choices=(3, 5, 10)),
        Param("hyperparameters.gamma", "choice", choices=(0.95, 0.98, 0.99, 0.995)),
        Param("hyperparameters.gae_lambda", "choice", choices=(0.9, 0.95, 0.98)),
        Param("hyperparameters.clip_range", "choice", choices=(0.1, 0.2, 0.3)),
        Param("hyperparameters.ent_coef", "log", 1e-8, 1e-2),
        Param("policy_kwargs.net_arch", "choice", choices=tuple(_PPO_NETS), presets=_PPO_NETS),
    ),
}


def override_keys(overrides: list[str]) -> set[str]:
    """The dotted keys that ``KEY=VALUE`` overrides set."""
    return {item.split("=", 1)[0].strip() for item in overrides if "=" in item}


def search_space(algo: str, fixed: set[str] | None = None) -> tuple[Param, ...]:
    """The parameters searched for ``algo``, less those whose key is in ``fixed``."""
    fixed = fixed or set()
    return tuple(p for p in SPACES[check_algo(algo)] if p.key not in fixed)


def sample(trial, algo: str, fixed: set[str] | None = None) -> dict[str, Any]:
    """Draw one value per searched parameter from ``trial``; returns ``{key: value}`` as Optuna
    stores it (a network as its preset name)."""
    params: dict[str, Any] = {}
    for p in search_space(algo, fixed):
        if p.kind == "log":
            params[p.key] = trial.suggest_float(p.key, p.low, p.high, log=True)
        elif p.kind == "float":
            params[p.key] = trial.suggest_float(p.key, p.low, p.high)
        elif p.kind == "choice":
            params[p.key] = trial.suggest_categorical(p.key, list(p.choices))
        else:  # pragma: no cover - a typo in SPACES
            raise ValueError(f"search space {algo}: unknown kind {p.kind!r} for {p.key}")
    return params


def overrides_for(algo: str, params: dict[str, Any]) -> list[str]:
    """``KEY=VALUE`` config overrides (``--set`` syntax) for sampled ``params``, presets expanded.
    A key that is not in the search space is refused."""
    by_key = {p.key: p for p in SPACES[check_algo(algo)]}
    out = []
    for key, value in params.items():
        if key not in by_key:
            raise ValueError(f"parameter {key!r} is not in the {algo} search space; "
                             f"known: {', '.join(by_key)}")
        p = by_key[key]
        if p.presets is not None:
            if value not in p.presets:
                raise ValueError(f"parameter {key}: unknown preset {value!r}; choose one of {', '.join(p.presets)}")
            value = p.presets[value]
        out.append(f"{key}={json.dumps(value)}")
    return out
