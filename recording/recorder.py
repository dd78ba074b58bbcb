"""Headless rerun recordings of trials: one ``.rrd`` file per command invocation.

Typical use in a command that runs episodes::

    with open_recording(args.rerun, "viperx-pour-expert") as rec:   # no-op when None
        for k in range(episodes):
            obs, info = env.reset(seed=seed + k)
            with rec.episode(env.unwrapped.model, meta={"seed": seed + k}) as ep:
                ep.log_step(env.unwrapped.data, info=info)          # row 0: the reset state
                while not done:
                    obs, r, term, trunc, info = env.step(action)
                    ep.log_step(env.unwrapped.data, reward=r, info=info, images={"overview": img})

Each episode is its own entity subtree (``episode_000``, ``episode_001``, ...) and its own
segment of the two timelines, ``step`` (control steps, sequence) and ``sim_time``
(simulation seconds): episode k+1 starts where episode k ended, and episode k's 3D scene
and camera images are cleared there, so playing the file shows one robot at a time while
every episode's plots stay. Data is buffered and sent in columns every ``chunk_steps``
steps and when an episode or the recording closes; closing happens in ``__exit__`` too,
so an exception or Ctrl-C still leaves a readable file with everything that ran.

The file is complete or absent: rerun writes a temporary file beside the target
(``.NAME.rrd.*.tmp.rrd``), renamed over it when the recording closes. If rerun could not
write all of it (a full disk), the temporary file is removed and ``close`` raises
:class:`outputs.OutputWriteError` (``cannot write PATH: REASON``); rerun itself also logs an
``ERROR`` line to stderr. A hard kill (SIGKILL) leaves the data so far in the temporary file.
"""

from __future__ import annotations

import os
import re
import sys
import uuid
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import rerun as rr

from outputs import AtomicOutput, OutputWriteError

from .blueprint import EpisodeContents, default_blueprint
from .interrupts import sigint_deferred
from .paths import validate_rrd_path
from .scene import ScenePoses, SceneLogger
from .series import JOINT_QUANTITIES, JointSignals, ScalarBuffer, time_columns
from .spec import EpisodePlot
from .timeline import SIM_TIME, STEP, Timeline

__all__ = [
    "Recorder",
    "Episode",
    "NullRecorder",
    "NULL_RECORDER",
    "open_recording",
    "STEP",
    "SIM_TIME",
]

_NO_PLOT = EpisodePlot()


def _rerun_reason(exc: BaseException, folder: Path) -> str:
    """The user's reason from rerun's error text. A failure in rerun's writer thread reaches
    Python only as "File-writer thread shut down prematurely" (its log line names the OS
    error), so a folder with no free space left is reported as the full disk it is."""
    text = str(exc)
    for known in ("No space left on device", "File too large", "Permission denied", "Disk quota exceeded"):
        if known in text:
            return known
    try:
        st = os.statvfs(folder)
        if st.f_bavail * st.f_frsize < 1 << 20:
            return "No space left on device"
    except OSError:
        pass
    return f"rerun could not write the recording ({text}; is the disk full?)"


def _image_format(name: str, img: np.ndarray) -> rr.components.ImageFormat:
    if img.dtype != np.uint8:
        raise ValueError(f"camera {name!r}: images must be uint8, got dtype {img.dtype}")
    if img.ndim == 2:
        model = "L"
    elif img.ndim == 3 and img.shape[2] in (3, 4):
        model = "RGB" if img.shape[2] == 3 else "RGBA"
    else:
        raise ValueError(f"camera {name!r}: images must be H×W, H×W×3 or H×W×4, got shape {img.shape}")
    return rr.components.ImageFormat(
        width=img.shape[1], height=img.shape[0], color_model=model, channel_datatype="U8"
    )


class Episode:
    """One episode of one recording: its scene, joint signals, scalars and images.

    Create it with :meth:`Recorder.episode`; log each state with :meth:`log_step`;
    close it (or use it as a context manager) to send what is buffered.

    Args:
        stream: the recording's stream.
        timeline: the recording's shared cursor: the episode starts there and moves it past
            its end when it closes.
        contents: the recording's layout list; the closed episode adds what it holds.
        model, name: the simulated model and the entity subtree.
        plot: what the task wants shown besides the scene and joints (:class:`EpisodePlot`).
        joints, meta: see :meth:`Recorder.episode`.
        chunk_steps: states buffered before they are sent.
    """

    def __init__(
        self,
        stream: rr.RecordingStream,
        timeline: Timeline,
        contents: list[EpisodeContents],
        model: mujoco.MjModel,
        name: str,
        *,
        plot: EpisodePlot = _NO_PLOT,
        joints: Sequence[str] | None = None,
        meta: Mapping[str, Any] | None = None,
        chunk_steps: int = 200,
    ) -> None:
        self.stream = stream
        self.timeline = timeline
        self.contents = contents
        self.chunk_steps = int(chunk_steps)
        self.model = model
        self.name = name
        self.plot = plot
        self.scene = SceneLogger(model, f"{name}/scene", particle_prefix=plot.particle_prefix,
                                 particle_entity=plot.particle_entity)
        self.joints = JointSignals(
            model, joints, exclude_bodies=np.unique(model.geom_bodyid[self.scene.particle_geoms])
        )
        self._joint_entities = [
            [f"{name}/joints/{rr.escape_entity_path_part(j)}/{qty}" for j in self.joints.names]
            for qty in JOINT_QUANTITIES
        ]
        self.step0 = timeline.next_step
        self.t0 = timeline.next_time
        self.n_steps = 0
        self.closed = False
        self._data_t0: float | None = None
        self._last_time = self.t0
        self._dt = 0.0
        self._steps: list[int] = []
        self._times: list[float] = []
        self._poses: list[ScenePoses] = []
        self._joint_rows: list[np.ndarray] = []
        self._scalars = ScalarBuffer()
        self._plotted: dict[str, None] = {}  # reward / info series entities, in order
        self._info_paths = {k: f"{name}/{v}" for k, v in plot.info_series.items()}
        self._images: dict[str, tuple[list[int], list[float], list[np.ndarray]]] = {}
        self._image_shape: dict[str, tuple[int, ...]] = {}
        rec = stream
        if meta:
            text = "\n".join(f"- **{k}**: {v}" for k, v in meta.items())
            rec.log(f"{name}/meta", rr.TextDocument(text, media_type="text/markdown"), static=True)
        self._shapes_logged = False

    # -- logging -------------------------------------------------------------------

    def log_step(
        self,
        data: mujoco.MjData,
        *,
        reward: float | None = None,
        info: Mapping[str, Any] | None = None,
        images: Mapping[str, np.ndarray] | None = None,
        scalars: Mapping[str, float] | None = None,
        tau_cmd: np.ndarray | None = None,
        time: float | None = None,
    ) -> None:
        """Buffer one state of the episode (call after reset and after every control step).

        Args:
            data: the simulation state (poses from its last forward pass).
            reward: logged as ``<episode>/reward``.
            info: the env's info dict; the keys of the episode's
                :attr:`EpisodePlot.info_series` are logged under the series it names.
            images: camera name -> uint8 H×W×3 image, logged as ``<episode>/camera/<name>``.
            scalars: extra name -> value, logged as ``<episode>/<name>``.
            tau_cmd: (n_joints,) commanded torques, overriding the ones derived from ctrl.
            time: simulation seconds since the episode started (default ``data.time``
                relative to its value at the first call).
        """
        if self.closed:
            raise RuntimeError(f"episode {self.name!r} is closed; start a new one with recorder.episode()")
        rec = self.stream
        # Everything that can refuse the input runs before any buffer is touched, so a
        # rejected call leaves the episode consistent.
        if data.qpos.shape != (self.model.nq,) or data.ctrl.shape != (self.model.nu,):
            raise ValueError(
                f"episode {self.name!r}: data does not belong to the episode's model "
                f"(nq {data.qpos.shape[0]} vs {self.model.nq}, nu {data.ctrl.shape[0]} vs {self.model.nu})"
            )
        joint_snapshot = self.joints.capture(data, tau_cmd)
        frames = {cam: self._check_image(cam, np.asarray(img)) for cam, img in (images or {}).items()}
        if time is None:
            if self._data_t0 is None:
                self._data_t0 = float(data.time)
            time = float(data.time) - self._data_t0
        t = self.t0 + float(time)
        step = self.step0 + self.n_steps
        if not self._shapes_logged:
            rec.set_time(STEP, sequence=step)
            rec.set_time(SIM_TIME, duration=t)
            self.scene.log_shapes_posed(rec, data)
            self._shapes_logged = True
        if self.n_steps:
            self._dt = t - self._last_time
        self._last_time = t
        self._steps.append(step)
        self._times.append(t)
        self._poses.append(self.scene.capture(data))
        self._joint_rows.append(joint_snapshot)
        sc = self._scalars
        if reward is not None:
            sc.add(f"{self.name}/reward", step, t, reward)
            self._plotted.setdefault(f"{self.name}/reward")
        if info:
            for key, path in self._info_paths.items():
                if key in info:
                    sc.add(path, step, t, float(info[key]))
                    self._plotted.setdefault(path)
        if scalars:
            for key, value in scalars.items():
                sc.add(f"{self.name}/{key}", step, t, value)
        for cam, img in frames.items():
            steps, times, buf = self._images.setdefault(cam, ([], [], []))
            steps.append(step)
            times.append(t)
            buf.append(img)
        self.n_steps += 1
        if len(self._steps) >= self.chunk_steps:
            self.flush()

    def _check_image(self, cam: str, img: np.ndarray) -> np.ndarray:
        shape = self._image_shape.get(cam)
        if shape is None:
            fmt = _image_format(cam, img)
            self._image_shape[cam] = img.shape
            self.stream.log(
                self._image_entity(cam), rr.Image.from_fields(format=fmt), static=True
            )
        elif img.shape != shape or img.dtype != np.uint8:
            raise ValueError(
                f"camera {cam!r}: image shape/dtype changed within an episode: "
                f"{img.shape} {img.dtype} after {shape} uint8"
            )
        return img.copy()  # the env may reuse its render buffer

    def _image_entity(self, cam: str) -> str:
        return f"{self.name}/camera/{rr.escape_entity_path_part(cam)}"

    # -- sending -------------------------------------------------------------------

    def flush(self) -> None:
        """Send everything buffered so far to the recording (no-op when nothing is).

        A Ctrl-C can land between two appends of one :meth:`log_step`; every buffer is
        cut to its complete rows so the columns sent always have equal lengths. A Ctrl-C
        during the sending itself is held back until it is done (:func:`sigint_deferred`),
        so no row is sent twice or lost.
        """
        with sigint_deferred():
            self._send_buffered()

    def _send_buffered(self) -> None:
        rec = self.stream
        n = min(len(self._steps), len(self._times), len(self._poses), len(self._joint_rows))
        if n:
            idx = time_columns(self._steps[:n], self._times[:n], STEP, SIM_TIME)
            self.scene.send(rec, idx, self._poses[:n])
            rows = self.joints.rows(self._joint_rows[:n])  # (n, 4, n_joints)
            for qi, qty_entities in enumerate(self._joint_entities):
                for j, path in enumerate(qty_entities):
                    rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=rows[:, qi, j]))
        self._steps, self._times, self._poses, self._joint_rows = [], [], [], []
        self._scalars.send(rec, STEP, SIM_TIME)
        for cam, (steps, times, frames) in self._images.items():
            k = min(len(steps), len(times), len(frames))
            if not k:
                continue
            rec.send_columns(
                self._image_entity(cam),
                indexes=time_columns(steps[:k], times[:k], STEP, SIM_TIME),
                columns=rr.Image.columns(buffer=np.stack(frames[:k]).reshape(k, -1)),
            )
        self._images = {cam: ([], [], []) for cam in self._images}

    def close(self) -> None:
        """Send the rest, hide this episode's scene and images, and free the timeline.

        The next episode starts one step after this one's last step.
        """
        if self.closed:
            return
        self.flush()
        self.closed = True
        rec = self.stream
        end_step = self.step0 + self.n_steps
        end_time = self._last_time + (self._dt if self._dt > 0 else 0.0)
        if self.n_steps:
            rec.set_time(STEP, sequence=end_step)
            rec.set_time(SIM_TIME, duration=end_time)
            self.scene.clear(rec)
            for cam in self._image_shape:
                rec.log(self._image_entity(cam), rr.Clear(recursive=False))
        self.timeline.advance(end_step, end_time)
        self.contents.append(
            EpisodeContents(
                self.name,
                joints=[rr.escape_entity_path_part(j) for j in self.joints.names],
                cameras=[rr.escape_entity_path_part(c) for c in self._image_shape],
                scalars=list(self._plotted),
                scalars_title=self.plot.series_title,
                scalar_tabs={f"{self.name}/{k}": v for k, v in self.plot.series_tabs.items()},
                scenes=[self.scene.root],
            )
        )

    def __enter__(self) -> Episode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Recorder:
    """A rerun recording written to ``path`` without any viewer (``spawn`` is never used).

    Args:
        path: the ``.rrd`` file; checked with :func:`validate_rrd_path` first.
        app_id: rerun application id (e.g. ``"viperx-pour-expert"``; characters other
            than letters, digits, ``-`` and ``_`` become ``-``).
        chunk_steps: steps buffered before they are sent (bounds memory and what a hard
            kill can lose from the temporary file).

    Raises:
        OutputWriteError: rerun cannot start the file (here) or finish it (``close``).
        meta: shown as a Markdown document at ``info`` (command line, seeds, ...).
    """

    enabled = True

    def __init__(
        self,
        path: str | Path,
        app_id: str = "viperx-pour",
        *,
        chunk_steps: int = 200,
        meta: Mapping[str, Any] | None = None,
    ) -> None:
        if chunk_steps < 1:
            raise ValueError(f"chunk_steps must be >= 1, got {chunk_steps}")
        self.path = validate_rrd_path(path)
        self.chunk_steps = int(chunk_steps)
        # rerun application ids are entry names: letters, digits, '-' and '_' only.
        self.app_id = re.sub(r"[^A-Za-z0-9_-]", "-", app_id) or "viperx-pour"
        self.stream = rr.RecordingStream(self.app_id, recording_id=uuid.uuid4())
        # The stream goes to a temporary file beside the target, renamed over it when the
        # recording is finished: a full disk or a failed write leaves no truncated .rrd (a hard
        # kill leaves the data in the hidden ".NAME.rrd.*.tmp.rrd" beside it).
        self._file = AtomicOutput(self.path)
        try:
            self.stream.save(self._file.tmp)
        except RuntimeError as exc:  # rerun reports its file sink's OSError as RuntimeError
            self._file.discard()
            raise OutputWriteError(self.path, _rerun_reason(exc, self.path.parent)) from None
        #: Where the next episode or comparison starts on the two timelines.
        self.timeline = Timeline()
        self._episode: Episode | None = None
        self.episode_names: list[str] = []
        #: What each closed episode / comparison holds, for the default layout.
        self.contents: list[EpisodeContents] = []
        self._closed = False
        lines = [f"- **command**: `{' '.join(sys.argv)}`"]
        lines += [f"- **{k}**: {v}" for k, v in (meta or {}).items()]
        self.stream.log("info", rr.TextDocument("\n".join(lines), media_type="text/markdown"), static=True)
        # The layout's 3D view has its origin at the root: z up, like MuJoCo's world.
        self.stream.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def episode(
        self,
        model: mujoco.MjModel,
        *,
        name: str | None = None,
        plot: EpisodePlot = _NO_PLOT,
        joints: Sequence[str] | None = None,
        meta: Mapping[str, Any] | None = None,
        prefix: str = "episode",
    ) -> Episode:
        """Start the next episode (closing the previous one if still open).

        Args:
            model: the model being simulated (its geoms become the 3D scene).
            name: entity subtree; default ``<prefix>_000``, ``<prefix>_001``, ...
            plot: what the task wants shown: ``info`` series, particles, observation images.
            joints: joints for the time series (default all hinge/slide joints).
            meta: shown as a Markdown document at ``<name>/meta`` (seed, controller, ...).
            prefix: of default names (e.g. ``"expert"``, ``"policy"`` when one recording
                holds episodes of several kinds).
        """
        name = self.new_entry(name, prefix=prefix)
        self._episode = Episode(self.stream, self.timeline, self.contents, model, name, plot=plot,
                                joints=joints, meta=meta, chunk_steps=self.chunk_steps)
        return self._episode

    def log_comparison(self, t: np.ndarray, trajectories: Mapping[str, Mapping[str, np.ndarray]],
                       **kwargs: Any) -> str:
        """:func:`recording.comparison.log_comparison` into this recording."""
        from .comparison import log_comparison

        return log_comparison(self, t, trajectories, **kwargs)

    def new_entry(self, name: str | None, prefix: str = "episode") -> str:
        """Claim the name of the next episode or comparison (closing an open episode first).

        Raises:
            RuntimeError: the recording is closed.
            ValueError: ``name`` is empty or already used.
        """
        self._check_open()
        if self._episode is not None:
            self._episode.close()
            self._episode = None
        name = self._unique_name(name, prefix=prefix)
        self.episode_names.append(name)
        return name

    # -- bookkeeping ---------------------------------------------------------------

    def _unique_name(self, name: str | None, prefix: str = "episode") -> str:
        if name is None:
            k = sum(1 for n in self.episode_names if n.startswith(prefix + "_"))
            name = f"{prefix}_{k:03d}"
        name = "/".join(rr.escape_entity_path_part(p) for p in name.strip("/").split("/") if p)
        if not name:
            raise ValueError("episode name must not be empty")
        if name in self.episode_names:
            raise ValueError(f"episode name {name!r} is already used in this recording")
        return name

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"recording {str(self.path)!r} is closed")

    def close(self, error: BaseException | None = None) -> None:
        """Send what is buffered and finish the file; safe to call twice."""
        if self._closed:
            return
        # A second Ctrl-C while the file is being finished waits until it is finished.
        with sigint_deferred():
            self._finish(error)

    def _finish(self, error: BaseException | None) -> None:
        try:
            if self._episode is not None:
                self._episode.close()
            self._send_blueprint()
            if error is not None:
                self.stream.log(
                    "info/interrupted",
                    rr.TextLog(f"trial stopped by {type(error).__name__}: {error}", level=rr.TextLogLevel.ERROR),
                )
        finally:
            self._closed = True
            self._close_file(error)

    def _close_file(self, error: BaseException | None) -> None:
        """Flush the stream and rename the file into place; if rerun could not write all of it,
        remove it and raise :class:`OutputWriteError` (only a warning while ``error`` is
        already on its way out, so the run's own exception is not hidden)."""
        try:
            self.stream.flush()
            failure = None
        except RuntimeError as exc:  # rerun's file-writer thread stopped on a write error
            failure = _rerun_reason(exc, self.path.parent)
        self.stream.disconnect()
        if failure is None:
            try:
                self._file.commit()
                return
            except OutputWriteError as exc:
                failure = exc.reason
        self._file.discard()
        exc = OutputWriteError(self.path, failure)
        if error is not None:
            warnings.warn(str(exc), stacklevel=3)
            return
        raise exc

    def _send_blueprint(self) -> None:
        """The default layout (see :mod:`recording.blueprint`); never fatal to the data."""
        try:
            self.stream.send_blueprint(default_blueprint(self.contents), make_active=True, make_default=True)
        except Exception as exc:  # the layout is a convenience; the data must still be saved
            warnings.warn(f"rerun blueprint not written to {self.path}: {exc}", stacklevel=2)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(exc)


class NullRecorder:
    """Recording switched off (the default): one object for every "off" case.

    It stands in for a :class:`Recorder` (``episode``, ``log_comparison``, ``close``), an
    :class:`Episode` (``log_step``, ``flush``) and a trial logger or step hook
    (``reset``, ``step``, ``on_step``, calling it): every call returns at once, no file.
    """

    enabled = False
    path = None
    closed = False
    n_steps = 0
    episodes = 0
    name = ""
    episode_names: tuple[str, ...] = ()

    def episode(self, *args: Any, **kwargs: Any) -> NullRecorder:
        return self

    def log_comparison(self, *args: Any, **kwargs: Any) -> None:
        return None

    def log_step(self, *args: Any, **kwargs: Any) -> None:
        pass

    def reset(self, *args: Any, **kwargs: Any) -> None:
        pass

    def step(self, *args: Any, **kwargs: Any) -> None:
        pass

    def on_step(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __call__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self, error: BaseException | None = None) -> None:
        pass

    def __enter__(self) -> NullRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


#: The one null recorder (it holds no state).
NULL_RECORDER = NullRecorder()


class _Borrowed:
    """An already open recorder handed to code that opens its own: the ``with`` block
    does not close it (its owner does)."""

    def __init__(self, recorder: Recorder | NullRecorder) -> None:
        self._recorder = recorder

    def __getattr__(self, name: str) -> Any:
        return getattr(self._recorder, name)

    def __enter__(self) -> Recorder | NullRecorder:
        return self._recorder

    def __exit__(self, *exc: object) -> None:
        pass


def open_recording(
    path: str | Path | Recorder | NullRecorder | None,
    app_id: str = "viperx-pour",
    *,
    chunk_steps: int = 200,
    meta: Mapping[str, Any] | None = None,
) -> Recorder | NullRecorder | _Borrowed:
    """A :class:`Recorder` writing ``path``, or a :class:`NullRecorder` when ``path`` is None.

    ``path`` may also be an open recorder (so one file can collect several commands'
    runs, e.g. in the tour): then it is used as is and not closed by the ``with`` block.
    """
    if path is None:
        return NULL_RECORDER
    if isinstance(path, (Recorder, NullRecorder)):
        return _Borrowed(path)
    return Recorder(path, app_id, chunk_steps=chunk_steps, meta=meta)
