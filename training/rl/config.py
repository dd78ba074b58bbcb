"""Per-algorithm hyperparameter files (``training/configs/<algo>.json``) and their validation."""

from __future__ import annotations

import copy
import inspect
import json
import math
from pathlib import Path
from typing import Any

from outputs.argtypes import SEED_LIMIT
from training.rl.algos import algo_class, check_algo

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"

# Top-level keys every config must have; anything else is a typo and is refused.
REQUIRED_KEYS = ("policy", "policy_kwargs", "hyperparameters", "normalize", "reward_scale",
                 "env_kwargs", "demos", "eval", "checkpoint")
OPTIONAL_KEYS = ("about", "action_noise_std", "vec_env")
#: A config's ``vec_env``: the training vector env for this algorithm, used when the command line
#: sets neither ``--n-envs`` nor ``--envs-per-worker`` (``training.rl.train_run.vec_env_sizes``).
VEC_ENV_KEYS = ("n_envs", "envs_per_worker")
DEMO_KEYS = ("expert_episodes", "expert_noise_std", "bc_epochs", "bc_batch_size", "bc_learning_rate", "dagger_iterations",
             "dagger_episodes", "dagger_epochs", "dagger_beta", "prefill_replay_buffer", "critic_warmup_steps")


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
    where = f"config {p}" + (" with --set " + " ".join(overrides) if overrides else "")
    check_values(algo, cfg, where)
    cfg["algo"] = algo
    return cfg


# The ranges of the config's values: (dotted key, kind, lowest, highest), kind "int" (an integer)
# or "float" (a finite number); "open" bounds exclude the value itself. Checked once, when the
# config is loaded, so that a bad value is refused before any demo, env or model is built
# (clip_obs=-1 would otherwise train on observations all clipped to -1).
_INT, _FLOAT = "int", "float"
RANGES: tuple[tuple[str, str, float | None, float | None, bool], ...] = (
    # key, kind, low, high, low bound open
    ("normalize.clip_obs", _FLOAT, 0.0, None, True),
    ("reward_scale", _FLOAT, 0.0, None, True),
    ("action_noise_std", _FLOAT, 0.0, None, False),
    ("demos.expert_episodes", _INT, 0, None, False),
    ("demos.expert_noise_std", _FLOAT, 0.0, None, False),
    ("demos.bc_epochs", _INT, 0, None, False),
    ("demos.bc_batch_size", _INT, 1, None, False),
    ("demos.bc_learning_rate", _FLOAT, 0.0, None, True),
    ("demos.dagger_iterations", _INT, 0, None, False),
    ("demos.dagger_episodes", _INT, 0, None, False),
    ("demos.dagger_epochs", _INT, 0, None, False),
    ("demos.dagger_beta", _FLOAT, 0.0, 1.0, False),
    ("demos.critic_warmup_steps", _INT, 0, None, False),
    ("eval.freq", _INT, 1, None, False),
    ("eval.episodes", _INT, 1, None, False),
    ("eval.seed", _INT, 0, SEED_LIMIT - 1, False),
    ("checkpoint.freq", _INT, 1, None, False),
    ("checkpoint.keep", _INT, 1, None, False),
    # SB3's own keyword arguments, where the config gives them as plain numbers.
    ("hyperparameters.learning_rate", _FLOAT, 0.0, None, True),
    ("hyperparameters.buffer_size", _INT, 1, None, False),
    ("hyperparameters.batch_size", _INT, 1, None, False),
    ("hyperparameters.gamma", _FLOAT, 0.0, 1.0, False),
    ("hyperparameters.tau", _FLOAT, 0.0, 1.0, True),
    ("hyperparameters.learning_starts", _INT, 0, None, False),
    ("hyperparameters.train_freq", _INT, 1, None, False),
    ("hyperparameters.policy_delay", _INT, 1, None, False),
    ("hyperparameters.n_steps", _INT, 1, None, False),
    ("hyperparameters.n_epochs", _INT, 1, None, False),
    ("hyperparameters.gae_lambda", _FLOAT, 0.0, 1.0, False),
    ("hyperparameters.clip_range", _FLOAT, 0.0, None, True),
    ("hyperparameters.vf_coef", _FLOAT, 0.0, None, False),
    ("hyperparameters.max_grad_norm", _FLOAT, 0.0, None, True),
    ("hyperparameters.ent_coef", _FLOAT, 0.0, None, False),
    ("hyperparameters.target_noise_clip", _FLOAT, 0.0, None, False),
    ("hyperparameters.target_policy_noise", _FLOAT, 0.0, None, False),
)
#: Switches that must be true or false.
FLAGS = ("normalize.obs", "normalize.reward", "normalize.update_during_rl", "demos.prefill_replay_buffer",
         "env_kwargs.time_feature")


def _lookup(cfg: dict[str, Any], key: str) -> tuple[bool, Any]:
    node: Any = cfg
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return False, None
        node = node[part]
    return True, node


def _in_range(value: Any, kind: str, low: float | None, high: float | None, low_open: bool) -> bool:
    if isinstance(value, bool) or not isinstance(value, int if kind == _INT else (int, float)):
        return False
    if not math.isfinite(value):  # NaN passes every comparison below
        return False
    if low is not None and (value <= low if low_open else value < low):
        return False
    return high is None or value <= high


def _describe(kind: str, low: float | None, high: float | None, low_open: bool) -> str:
    what = "an integer" if kind == _INT else "a finite number"

    def num(x: float) -> str:
        return str(x) if isinstance(x, int) else f"{x:g}"

    if low is not None and high is not None:
        return f"{what} in {'(' if low_open else '['}{num(low)}, {num(high)}]"
    if low is not None:
        return f"{what} {'>' if low_open else '>='} {num(low)}"
    return what


def check_values(algo: str, cfg: dict[str, Any], where: str) -> None:
    """Refuse a config value out of its type or range (:data:`RANGES`, :data:`FLAGS`), a count that
    a used stage needs at 1 or more, and a hyperparameter the algorithm's SB3 class does not take;
    the message names the key, the value and ``where`` the config came from."""
    for key, kind, low, high, low_open in RANGES:
        found, value = _lookup(cfg, key)
        # A string (ent_coef "auto_0.01") or list (train_freq [1, "episode"]) is SB3's to read.
        if not found or (key.startswith("hyperparameters.") and isinstance(value, (str, list))):
            continue
        if key == "action_noise_std" and value is None:
            continue
        if not _in_range(value, kind, low, high, low_open):
            raise ValueError(f"{where}: {key} must be {_describe(kind, low, high, low_open)}, "
                             f"got {json.dumps(value)}")
    for key in FLAGS:
        found, value = _lookup(cfg, key)
        if found and not isinstance(value, bool):
            raise ValueError(f"{where}: {key} must be true or false, got {json.dumps(value)}")
    d = cfg["demos"]
    used = [("bc_epochs", d.get("expert_episodes", 0) > 0, "demos.expert_episodes > 0"),
            ("dagger_episodes", d.get("expert_episodes", 0) > 0 and d.get("dagger_iterations", 0) > 0,
             "demos.dagger_iterations > 0"),
            ("dagger_epochs", d.get("expert_episodes", 0) > 0 and d.get("dagger_iterations", 0) > 0,
             "demos.dagger_iterations > 0")]
    for key, needed, because in used:
        if needed and d.get(key, 1) < 1:
            raise ValueError(f"{where}: demos.{key} must be >= 1 with {because}, got {d[key]}")
    if not isinstance(cfg["policy"], str):
        raise ValueError(f"{where}: policy must be a string (\"auto\" or an SB3 policy name), "
                         f"got {json.dumps(cfg['policy'])}")
    for section in ("hyperparameters", "policy_kwargs", "env_kwargs"):
        if not isinstance(cfg[section], dict):
            raise ValueError(f"{where}: {section} must be an object, got {json.dumps(cfg[section])}")
    _check_hyperparameter_names(algo, cfg["hyperparameters"], where)


def _check_hyperparameter_names(algo: str, hyper: dict[str, Any], where: str) -> None:
    """A key SB3's constructor does not take would fail only once the env workers run."""
    cls = algo_class(algo)
    taken = set(inspect.signature(cls.__init__).parameters) - {"self", "policy", "env", "seed", "device",
                                                                "verbose", "policy_kwargs"}
    unknown = sorted(set(hyper) - taken)
    if unknown:
        raise ValueError(f"{where}: hyperparameters {unknown} are not arguments of stable_baselines3."
                         f"{cls.__name__}; valid: {sorted(taken)}")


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
