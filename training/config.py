"""Per-algorithm hyperparameter files (``training/configs/<algo>.json``) and their validation."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

from training import ALGOS

CONFIG_DIR = Path(__file__).resolve().parent / "configs"

# Top-level keys every config must have; anything else is a typo and is refused.
REQUIRED_KEYS = ("policy", "policy_kwargs", "hyperparameters", "normalize", "reward_scale",
                 "env_kwargs", "demos", "eval", "checkpoint")
OPTIONAL_KEYS = ("about", "action_noise_std", "vec_env")
#: A config's ``vec_env``: the training vector env for this algorithm, used when the command line
#: sets neither ``--n-envs`` nor ``--envs-per-worker`` (``training.train.vec_env_sizes``).
VEC_ENV_KEYS = ("n_envs", "envs_per_worker")
DEMO_KEYS = ("expert_episodes", "expert_noise_std", "bc_epochs", "bc_batch_size", "bc_learning_rate", "dagger_iterations",
             "dagger_episodes", "dagger_epochs", "dagger_beta", "prefill_replay_buffer", "critic_warmup_steps")


def check_algo(algo: str) -> str:
    """Return ``algo`` lower-cased, or raise ``ValueError`` listing the known algorithms."""
    name = str(algo).lower()
    if name not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {', '.join(ALGOS)}")
    return name


def config_path(algo: str) -> Path:
    """Path of the shipped config file for ``algo``."""
    return CONFIG_DIR / f"{check_algo(algo)}.json"


def load_config(algo: str, path: str | Path | None = None,
                overrides: list[str] | None = None) -> dict[str, Any]:
    """Load and validate a config.

    ``path`` defaults to the shipped file for ``algo``. ``overrides`` are ``"dotted.key=value"``
    strings where value is parsed as JSON when possible (``demos.expert_episodes=0``,
    ``hyperparameters.ent_coef="auto"``); an override of a key that does not exist is refused
    so that a typo cannot silently do nothing.
    """
    algo = check_algo(algo)
    p = Path(path) if path is not None else config_path(algo)
    if not p.is_file():
        raise FileNotFoundError(f"config file not found: {p}")
    try:
        cfg = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"config file {p} is not valid JSON: {exc}") from None
    missing = [k for k in REQUIRED_KEYS if k not in cfg]
    unknown = [k for k in cfg if k not in REQUIRED_KEYS + OPTIONAL_KEYS]
    if missing or unknown:
        raise ValueError(f"config {p}: missing keys {missing}, unknown keys {unknown}; "
                         f"valid keys are {list(REQUIRED_KEYS + OPTIONAL_KEYS)}")
    bad_demo = [k for k in cfg["demos"] if k not in DEMO_KEYS]
    if bad_demo:
        raise ValueError(f"config {p}: unknown demos keys {bad_demo}; valid: {list(DEMO_KEYS)}")
    for item in overrides or []:
        apply_override(cfg, item)
    vec = cfg.get("vec_env", {})
    if not isinstance(vec, dict):
        bad_vec = ["(not an object)"]
    else:
        bad_vec = [k if k not in VEC_ENV_KEYS else f"{k}={v!r}" for k, v in vec.items()
                   if k not in VEC_ENV_KEYS or isinstance(v, bool) or not isinstance(v, int) or v < 1]
    if bad_vec:
        raise ValueError(f"config {p}: bad vec_env entries {bad_vec}; valid keys {list(VEC_ENV_KEYS)}, "
                         "each an integer >= 1")
    cfg["algo"] = algo
    return cfg


def apply_override(cfg: dict[str, Any], item: str) -> None:
    """Apply one ``"a.b.c=value"`` override in place (value parsed as JSON, else kept as a string)."""
    if "=" not in item:
        raise ValueError(f"override {item!r} must look like key.subkey=value")
    key, raw = item.split("=", 1)
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    parts = key.strip().split(".")
    node = cfg
    for part in parts[:-1]:
        if not isinstance(node.get(part), dict):
            raise ValueError(f"override {item!r}: {part!r} is not a section of the config")
        node = node[part]
    # New keys are allowed only inside free-form sections (hyperparameters, env_kwargs, policy_kwargs).
    free_form = parts[0] in ("hyperparameters", "env_kwargs", "policy_kwargs")
    if parts[-1] not in node and not free_form:
        raise ValueError(f"override {item!r}: no key {parts[-1]!r} in that section; "
                         f"valid: {sorted(node)}")
    if parts[-1] in node:
        _check_override_type(item, key.strip(), node[parts[-1]], value, free_form)
    node[parts[-1]] = copy.deepcopy(value)


def _kind(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true/false"
    if isinstance(v, int):
        return "an integer"
    if isinstance(v, float):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, dict):
        return "an object"
    return type(v).__name__


def _check_override_type(item: str, key: str, old: Any, new: Any, free_form: bool) -> None:
    """Refuse an override whose JSON type differs from the config's value (``demos.bc_epochs=abc``
    would otherwise fail deep inside training with a traceback). A number may replace a number
    (an integer key takes integers only, outside the free-form sections); a null config value
    takes anything. The free-form sections (SB3's own keyword arguments, which may take several
    types: ``net_arch`` a list or a dict, ``ent_coef`` a number or ``"auto_0.01"``) refuse only
    a string where the config has a number, true/false, a list or an object."""
    if old is None or (free_form and (isinstance(old, str) or not isinstance(new, str))):
        return
    number = (int, float)
    if isinstance(old, bool) or isinstance(new, bool):
        ok = isinstance(old, bool) and isinstance(new, bool)
    elif isinstance(old, int) and not free_form:
        ok = isinstance(new, int)
    elif isinstance(old, number):
        ok = isinstance(new, number)
    else:
        ok = isinstance(new, type(old))
    if not ok:
        raise ValueError(f"override {item!r}: {key} must be {_kind(old)} like the config's "
                         f"{json.dumps(old)}, got {_kind(new)} {json.dumps(new)}")
