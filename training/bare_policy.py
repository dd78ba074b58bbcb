"""A saved policy that acts on a plain ``gymnasium.make`` env's observations.

The policies here are trained behind wrappers: the remaining-time feature (``1 - t/T``, a
43rd state entry or an image policy's ``time`` key), ``VecNormalize``'s observation scaling and,
for image policies, the render size. :func:`load_policy` reads those from the policy's metadata
and applies them inside :meth:`Policy.predict`, so an outside user needs only the env::

    import gymnasium as gym
    import envs  # noqa: F401  (registers the env ids)
    from training import load_policy

    policy = load_policy("sac_state_servo")
    env = gym.make("ViperXPour-v0", **policy.env_kwargs)
    obs, info = env.reset(seed=0)
    policy.reset()  # the clock starts again with each episode
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy.predict(obs)[0])
        done = terminated or truncated

``policy.env_kwargs`` are the env arguments the policy was trained with (its controller, image
size, ...); a plain ``gym.make("ViperXPour-v0")`` works for a state policy of the default
controller. An image of another size is resized to the policy's (bilinear); the policy was
trained on renders of its own size, so make the env with ``policy.env_kwargs`` for its numbers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from envs.tasks import EPISODE_STEPS
from training.env_spec import EnvSpec
from training.policy_io import LoadedPolicy
from training.policy_io import load_policy as _load_saved

__all__ = ["Policy", "load_policy"]


class Policy:
    """A saved policy with its observation wrappers inside (see the module doc).

    Attributes:
        env_id: the Gymnasium id it was trained on (e.g. ``"ViperXPour-v0"``).
        env_kwargs: the ``gymnasium.make`` arguments it was trained with.
        time_limit: the episode's step limit T of the time feature (None without one).
        image_size: (H, W) of the images it reads (None for a state policy).
        saved: the underlying :class:`training.policy_io.LoadedPolicy` (SB3 model, normaliser, metadata).
    """

    def __init__(self, saved: LoadedPolicy) -> None:
        self.saved = saved
        spec = EnvSpec.from_meta(saved.meta)
        self.env_id = spec.env_id.split(":", 1)[-1]
        self.env_kwargs = spec.kwargs()
        self.time_limit = EPISODE_STEPS.get(self.env_id) if spec.time_feature else None
        space = saved.observation_space
        image = space.spaces.get("image") if isinstance(space, gym.spaces.Dict) else None
        self.image_size = None if image is None else tuple(int(s) for s in image.shape[1:3])
        self._t = 0

    @property
    def meta(self) -> dict:
        return self.saved.meta

    def reset(self) -> None:
        """Start the clock of a new episode (call it after ``env.reset``)."""
        self._t = 0

    def _wrap(self, obs: Any) -> Any:
        if isinstance(obs, dict):
            obs = dict(obs)
            if self.image_size is not None and "image" in obs:
                obs["image"] = _resized(np.asarray(obs["image"]), self.image_size)
            if self.time_limit is not None:
                obs["time"] = np.array([1.0 - self._t / self.time_limit], dtype=np.float32)
            return obs
        obs = np.asarray(obs, dtype=np.float32)
        if self.time_limit is not None:
            obs = np.append(obs, np.float32(1.0 - self._t / self.time_limit)).astype(np.float32)
        return obs

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """The action (7,) for one observation of the bare env, and SB3's state (None).
        ``episode_start`` True (or :meth:`reset` before) restarts the clock."""
        if episode_start is not None and bool(np.any(episode_start)):
            self._t = 0
        action, state = self.saved.predict(self._wrap(obs), state=state, deterministic=deterministic)
        self._t += 1
        return action, state


def _resized(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """An (H, W, 3) uint8 image at ``size`` (H, W), bilinear (as it is when it already is)."""
    h, w = size
    if image.shape[:2] == (h, w):
        return image
    from scipy import ndimage

    zoom = (h / image.shape[0], w / image.shape[1], 1.0)
    return np.clip(np.rint(ndimage.zoom(image.astype(np.float32), zoom, order=1)), 0, 255).astype(np.uint8)


def load_policy(name_or_path: str | Path, *, device: str = "cpu") -> Policy:
    """A shipped policy by name (``"sac_state_servo"``, ``"bc_rgb_servo"``) or a saved policy's
    zip path, ready to act on a plain ``gymnasium.make`` env's observations."""
    return Policy(_load_saved(name_or_path, device=device))
