"""A saved policy as one object: SB3 zip + optional ``VecNormalize`` statistics + metadata.

On disk a policy is ``NAME.zip`` with optional siblings ``NAME.vecnormalize.pkl`` (observation
normalisation) and ``NAME.json`` (algorithm, env id and kwargs, command, evaluation stats). Files sit
side by side so the whole policy is package data under ``training/policies/``.
"""

from __future__ import annotations

import json
import os
import pickle
import tempfile
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from outputs import write_json
from training.rl.algos import ALGOS, algo_class, check_algo
from training.rl.vec import obs_space_signature

POLICY_DIR = Path(__file__).resolve().parent / "policies"
#: The shipped policies: from the state vector, and from the camera image + proprioception.
STATE_POLICY = POLICY_DIR / "sac_state_servo.zip"
IMAGE_POLICY = POLICY_DIR / "bc_rgb_servo.zip"


def sibling(path: Path, suffix: str) -> Path:
    """``runs/x/model.zip`` -> ``runs/x/model<suffix>``."""
    return path.with_name(path.stem + suffix)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temp file in the same folder and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes files private; these are ordinary outputs
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON through :func:`outputs.write_json` (atomic; NaN and infinities become
    null, so every reader can parse it), creating the folder first."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    write_json(path, obj)


def save_model_atomic(model: BaseAlgorithm, path: Path) -> None:
    """``model.save`` to a temp name (suffix ``.tmp`` so SB3 adds no ``.zip``), then ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    model.save(tmp)
    os.replace(tmp, path)


def save_vecnormalize_atomic(vecnorm: VecNormalize, path: Path) -> None:
    # VecNormalize pickles without its venv (see its __getstate__).
    atomic_write_bytes(path, pickle.dumps(vecnorm))


def save_policy(model: BaseAlgorithm, path: Path, vecnorm: VecNormalize | None, meta: dict) -> None:
    """Write ``path`` (zip), its normalisation stats and its metadata json, each atomically."""
    path = Path(path)
    save_model_atomic(model, path)
    vn = sibling(path, ".vecnormalize.pkl")
    if vecnorm is not None:
        save_vecnormalize_atomic(vecnorm, vn)
    elif vn.exists():
        vn.unlink()
    atomic_write_json(sibling(path, ".json"), dict(meta, vecnormalize=vecnorm is not None))


class LoadedPolicy:
    """An SB3 model plus its fixed observation normalisation, acting on raw env observations.

    ``predict`` has SB3's signature so evaluation treats it like the expert or any SB3 model.
    """

    def __init__(self, model: BaseAlgorithm, vecnorm: VecNormalize | None, meta: dict):
        self.model = model
        self.vecnorm = vecnorm
        self.meta = meta
        self.observation_space = model.observation_space
        self.action_space = model.action_space

    def normalize(self, obs):
        return self.vecnorm.normalize_obs(obs) if self.vecnorm is not None else obs

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self.model.predict(self.normalize(obs), state=state, episode_start=episode_start,
                                  deterministic=deterministic)


def resolve_policy_path(path: str | Path) -> Path:
    """Accept ``NAME.zip``, ``NAME`` or a bare name of a shipped policy; raise a clear error if absent."""
    p = Path(path)
    candidates = [p, p.with_name(p.name + ".zip"), POLICY_DIR / p.name, POLICY_DIR / (p.name + ".zip")]
    for c in candidates:
        if c.is_file():
            return c
    shipped = sorted(x.name for x in POLICY_DIR.glob("*.zip"))
    raise FileNotFoundError(f"policy file not found: {path} (shipped policies in {POLICY_DIR}: "
                            f"{shipped or 'none'})")


def read_meta(path: Path) -> dict:
    mp = sibling(path, ".json")
    if not mp.is_file():
        return {}
    try:
        meta = json.loads(mp.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"policy metadata {mp} is not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"policy metadata {mp} must hold a JSON object, not a {type(meta).__name__}")
    return meta


def load_policy(path: str | Path, algo: str | None = None, device: str = "cpu") -> LoadedPolicy:
    """Load a saved policy; ``algo`` defaults to the metadata's, else it is tried for each algorithm."""
    p = resolve_policy_path(path)
    meta = read_meta(p)
    algo = algo or meta.get("algo")
    names = [check_algo(algo)] if algo else list(ALGOS)
    model, errors = None, []
    for name in names:
        try:
            model = algo_class(name).load(p, device=device)
            meta.setdefault("algo", name)
            break
        except Exception as exc:  # noqa: BLE001 - report every attempt below
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
    if model is None:
        raise ValueError(f"could not load policy {p} as {'/'.join(names)}: " + "; ".join(errors))
    vecnorm = None
    vn = sibling(p, ".vecnormalize.pkl")
    if vn.is_file():
        vecnorm = read_vecnormalize(vn)
        vecnorm.training = False
    elif uses_normalization(meta):
        raise FileNotFoundError(
            f"policy {p} was trained with observation/reward normalisation (its metadata "
            f"{sibling(p, '.json').name} says so) but {vn} is missing; without it the policy sees "
            f"unscaled observations and its numbers are wrong. Copy {vn.name} next to {p.name}"
        )
    return LoadedPolicy(model, vecnorm, meta)


def uses_normalization(meta: dict) -> bool:
    """Whether a policy's metadata says it was saved with ``VecNormalize`` statistics."""
    if "vecnormalize" in meta:  # written by save_policy since issue 11
        return bool(meta["vecnormalize"])
    norm = meta.get("config", {}).get("normalize", {}) if isinstance(meta.get("config"), dict) else {}
    return isinstance(norm, dict) and bool(norm.get("obs") or norm.get("reward"))


def read_vecnormalize(path: Path) -> VecNormalize:
    """Unpickle ``VecNormalize`` statistics (no venv attached); a clear ``ValueError`` if the
    file is damaged or holds something else."""
    try:
        with Path(path).open("rb") as f:
            obj = pickle.load(f)
    except OSError as exc:
        raise ValueError(f"cannot read normalisation statistics {path}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - unpickling raises many types on a damaged file
        raise ValueError(f"normalisation statistics {path} are damaged or not a VecNormalize pickle "
                         f"({type(exc).__name__}: {exc})") from None
    if not isinstance(obj, VecNormalize):
        raise ValueError(f"{path} does not hold VecNormalize statistics (found {type(obj).__name__})")
    return obj


def _channel_first(space):
    """``space`` as an SB3 policy stores it: channel-last images transposed to (C, H, W), as SB3's
    ``VecTransposeImage`` (and ``predict``) transpose the env's images for a CNN."""
    from gymnasium import spaces
    from stable_baselines3.common.preprocessing import is_image_space, is_image_space_channels_first
    from stable_baselines3.common.vec_env import VecTransposeImage

    def one(sp):
        if is_image_space(sp) and not is_image_space_channels_first(sp):
            return VecTransposeImage.transpose_space(sp)
        return sp

    if isinstance(space, spaces.Dict):
        return spaces.Dict({k: one(v) for k, v in space.spaces.items()})
    return one(space)


def check_policy_matches_env(policy: LoadedPolicy, observation_space) -> None:
    """Refuse to run a policy on an env whose observation space it was not trained for (the
    observation mode is compared where the env is chosen: ``training.evaluate``)."""
    want = obs_space_signature(policy.observation_space)
    got = obs_space_signature(_channel_first(observation_space))
    if want != got:
        raise ValueError(f"observation space mismatch: the policy expects {want} but the env gives {got}")
