"""Glue for commands that run Gymnasium episodes of a MuJoCo env (expert, evaluation).

::

    with open_recording(args.rerun, "viperx-pour-expert") as rec:
        log = trial_logger(rec, env)                 # a no-op logger when rec is off
        obs, info = env.reset(seed=s); log.reset(obs, info, meta={"seed": s})
        ...; obs, r, term, trunc, info = env.step(a); log.step(obs, a, r, info)

or pass ``log.on_step`` as a ``(env, obs, action, reward, info, t)`` hook (``t == 0`` is
the reset). The env must expose ``env.unwrapped.model`` and ``env.unwrapped.data``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .camera import CameraRenderer
from .recorder import Episode, NullRecorder, Recorder

__all__ = ["TrialLogger", "NullTrialLogger", "StepHookLogger", "trial_logger", "step_hook", "DEFAULT_CAMERAS"]

#: Cameras rendered for the recording when the observation carries no image.
DEFAULT_CAMERAS = ("overview",)


class TrialLogger:
    """Logs every reset and step of ``env`` into ``recorder``, one episode per reset.

    Images: if the observation is a dict with an ``"image"`` (the env's ``rgb`` modes),
    that image is logged as ``camera/<env camera>`` at no rendering cost; otherwise the
    ``cameras`` are rendered offscreen at ``image_size`` (H, W) after every step.

    Args:
        recorder: an open :class:`Recorder`.
        env: a Gymnasium env (wrappers allowed) whose ``unwrapped`` has ``model``/``data``.
        cameras: cameras to render when the observation has no image (``()`` for none).
        image_size: (H, W) of rendered images.
        prefix: episode names are ``<prefix>_000``, ``<prefix>_001``, ...
    """

    enabled = True

    def __init__(
        self,
        recorder: Recorder,
        env: Any,
        *,
        cameras: Sequence[str] = DEFAULT_CAMERAS,
        image_size: tuple[int, int] = (120, 160),
        prefix: str = "episode",
    ) -> None:
        base = env.unwrapped
        if not (hasattr(base, "model") and hasattr(base, "data")):
            raise TypeError(f"{type(base).__name__} has no .model/.data: not a MuJoCo env the recorder can read")
        self.recorder = recorder
        self.env = env
        self.cameras = tuple(cameras)
        self.image_size = image_size
        self.prefix = prefix
        self._renderer: CameraRenderer | None = None
        self._renderer_model = None
        self.episode: Episode | None = None
        self.episodes = 0

    def _images(self, obs: Any) -> dict[str, np.ndarray]:
        if isinstance(obs, Mapping) and "image" in obs:
            cam = getattr(self.env.unwrapped, "camera", "obs")
            return {str(cam): np.asarray(obs["image"])}
        if not self.cameras:
            return {}
        base = self.env.unwrapped
        if self._renderer is None or self._renderer_model is not base.model:
            if self._renderer is not None:
                self._renderer.close()
            h, w = self.image_size
            self._renderer = CameraRenderer(base.model, self.cameras, height=h, width=w)
            self._renderer_model = base.model
        return self._renderer.render(base.data)

    def reset(self, obs: Any, info: Mapping[str, Any], meta: Mapping[str, Any] | None = None) -> None:
        """Start a new episode at the state ``env.reset`` just produced."""
        base = self.env.unwrapped
        if meta is None:
            seed = getattr(base, "np_random_seed", None)
            meta = {"seed": seed} if seed is not None and seed >= 0 else None
        self.episode = self.recorder.episode(base.model, meta=meta, prefix=self.prefix)
        self.episodes += 1
        self.episode.log_step(base.data, info=info, images=self._images(obs))

    def step(self, obs: Any, action: Any, reward: float, info: Mapping[str, Any]) -> None:
        """Log the state after one ``env.step``, with its action, reward and fractions."""
        if self.episode is None:
            raise RuntimeError("TrialLogger.step before reset: call reset(obs, info) after env.reset()")
        scalars = None
        if action is not None:
            a = np.asarray(action, dtype=float).ravel()
            scalars = {f"action/{i}": float(v) for i, v in enumerate(a)}
        self.episode.log_step(
            self.env.unwrapped.data, reward=reward, info=info, images=self._images(obs), scalars=scalars
        )

    def on_step(self, env: Any, obs: Any, action: Any, reward: float, info: Mapping[str, Any], t: int) -> None:
        """A ``(env, obs, action, reward, info, t)`` step hook; ``t == 0`` marks a reset."""
        if t == 0:
            self.reset(obs, info)
        else:
            self.step(obs, action, reward, info)

    def close(self) -> None:
        if self.episode is not None:
            self.episode.close()
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class NullTrialLogger:
    """The logger when recording is off: every call returns at once."""

    enabled = False
    episodes = 0

    def reset(self, *args: Any, **kwargs: Any) -> None:
        pass

    def step(self, *args: Any, **kwargs: Any) -> None:
        pass

    def on_step(self, *args: Any, **kwargs: Any) -> None:
        pass

    def close(self) -> None:
        pass


def trial_logger(recorder: Recorder | NullRecorder, env: Any, **kwargs: Any) -> TrialLogger | NullTrialLogger:
    """A :class:`TrialLogger` for an enabled recorder, else a :class:`NullTrialLogger`."""
    if not recorder.enabled:
        return NullTrialLogger()
    return TrialLogger(recorder, env, **kwargs)


class StepHookLogger:
    """A ``(env, obs, action, reward, info, t)`` step hook that records every env it sees.

    For evaluation loops that already call such a hook (``t == 0`` after each reset):
    ``on_step=step_hook(rec)``. One :class:`TrialLogger` per env, made on first sight.
    """

    def __init__(self, recorder: Recorder, **kwargs: Any) -> None:
        self.recorder = recorder
        self.kwargs = kwargs
        self._loggers: dict[int, TrialLogger] = {}

    def __call__(self, env: Any, obs: Any, action: Any, reward: float, info: Mapping[str, Any], t: int) -> None:
        logger = self._loggers.get(id(env))
        if logger is None:
            logger = self._loggers[id(env)] = TrialLogger(self.recorder, env, **self.kwargs)
        logger.on_step(env, obs, action, reward, info, t)

    def close(self) -> None:
        for logger in self._loggers.values():
            logger.close()
        self._loggers.clear()


def step_hook(recorder: Recorder | NullRecorder, **kwargs: Any) -> StepHookLogger | None:
    """A recording step hook for an enabled recorder, else ``None`` (hook off)."""
    if not recorder.enabled:
        return None
    return StepHookLogger(recorder, **kwargs)
