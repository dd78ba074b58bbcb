"""Glue for commands that run Gymnasium episodes of a MuJoCo env (expert, evaluation).

::

    with open_recording(args.rerun, "viperx-pour-expert") as rec:
        log = trial_logger(rec, env, plot=plot)      # the null recorder when rec is off
        obs, info = env.reset(seed=s); log.reset(obs, info, meta={"seed": s})
        ...; obs, r, term, trunc, info = env.step(a); log.step(obs, a, r, info)

or pass ``log.on_step`` as a ``(env, obs, action, reward, info, t)`` hook (``t == 0`` is
the reset). The env must expose ``env.unwrapped.model`` and ``env.unwrapped.data``; what
else to plot (``info`` series, particles, observation images) the task says in an
:class:`~recording.spec.EpisodePlot`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from .camera import CameraRenderer
from .recorder import NULL_RECORDER, Episode, NullRecorder, Recorder
from .spec import EpisodePlot

__all__ = ["TrialLogger", "StepHookLogger", "trial_logger", "step_hook", "DEFAULT_CAMERAS"]

#: Cameras rendered for the recording when the observation carries no image.
DEFAULT_CAMERAS = ("overview",)


class TrialLogger:
    """Logs every reset and step of ``env`` into ``recorder``, one episode per reset.

    Images: if the observation is a dict holding one of ``plot.obs_images``' keys (an env
    whose observation carries a camera image), that image is logged under the camera name
    given there at no rendering cost; otherwise the ``cameras`` are rendered offscreen at
    ``image_size`` (H, W) after every step.

    Args:
        recorder: an open :class:`Recorder`.
        env: a Gymnasium env (wrappers allowed) whose ``unwrapped`` has ``model``/``data``.
        plot: what the task wants shown (``info`` series, particles, observation images).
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
        plot: EpisodePlot = EpisodePlot(),
        cameras: Sequence[str] = DEFAULT_CAMERAS,
        image_size: tuple[int, int] = (120, 160),
        prefix: str = "episode",
    ) -> None:
        base = env.unwrapped
        if not (hasattr(base, "model") and hasattr(base, "data")):
            raise TypeError(f"{type(base).__name__} has no .model/.data: not a MuJoCo env the recorder can read")
        self.recorder = recorder
        self.env = env
        self.plot = plot
        self.cameras = tuple(cameras)
        self.image_size = image_size
        self.prefix = prefix
        self._renderer: CameraRenderer | None = None
        self._renderer_model = None
        self.episode: Episode | None = None
        self.episodes = 0

    def _images(self, obs: Any) -> dict[str, np.ndarray]:
        if isinstance(obs, Mapping):
            carried = {cam: np.asarray(obs[key]) for key, cam in self.plot.obs_images.items() if key in obs}
            if carried:
                return carried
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
        self.episode = self.recorder.episode(base.model, plot=self.plot, meta=meta, prefix=self.prefix)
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


def trial_logger(recorder: Recorder | NullRecorder, env: Any, **kwargs: Any) -> TrialLogger | NullRecorder:
    """A :class:`TrialLogger` for an enabled recorder, else the null recorder."""
    if not recorder.enabled:
        return NULL_RECORDER
    return TrialLogger(recorder, env, **kwargs)


class StepHookLogger:
    """A ``(env, obs, action, reward, info, t)`` step hook that records every env it sees.

    For evaluation loops that already call such a hook (``t == 0`` after each reset):
    ``on_step=step_hook(rec, plot_for=...)``. One :class:`TrialLogger` per env, made on first
    sight, with the :class:`EpisodePlot` that ``plot_for(env)`` gives (default: none).
    """

    def __init__(self, recorder: Recorder, *, plot_for: Callable[[Any], EpisodePlot] | None = None,
                 **kwargs: Any) -> None:
        self.recorder = recorder
        self.plot_for = plot_for
        self.kwargs = kwargs
        self._loggers: dict[int, TrialLogger] = {}

    def __call__(self, env: Any, obs: Any, action: Any, reward: float, info: Mapping[str, Any], t: int) -> None:
        logger = self._loggers.get(id(env))
        if logger is None:
            plot = self.plot_for(env) if self.plot_for is not None else EpisodePlot()
            logger = self._loggers[id(env)] = TrialLogger(self.recorder, env, plot=plot, **self.kwargs)
        logger.on_step(env, obs, action, reward, info, t)

    def close(self) -> None:
        for logger in self._loggers.values():
            logger.close()
        self._loggers.clear()


def step_hook(recorder: Recorder | NullRecorder, **kwargs: Any) -> StepHookLogger | NullRecorder:
    """A recording step hook for an enabled recorder, else the null recorder (a hook that
    does nothing). ``kwargs`` go to :class:`StepHookLogger` (``plot_for``, ``cameras``, ...)."""
    if not recorder.enabled:
        return NULL_RECORDER
    return StepHookLogger(recorder, **kwargs)
