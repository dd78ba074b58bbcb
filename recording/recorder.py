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
"""

from __future__ import annotations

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

from .blueprint import EpisodeContents, default_blueprint
from .interrupts import sigint_deferred
from .paths import validate_rrd_path
from .scene import ScenePoses, SceneLogger
from .series import JOINT_QUANTITIES, JointSignals, ScalarBuffer, time_columns

__all__ = [
    "Recorder",
    "Episode",
    "NullRecorder",
    "NullEpisode",
    "open_recording",
    "STEP",
    "SIM_TIME",
    "INFO_FRACTIONS",
]

STEP = "step"  #: sequence timeline: control steps, continuing across episodes
SIM_TIME = "sim_time"  #: duration timeline: simulation seconds, continuing across episodes
#: ``info`` keys logged under ``<episode>/liquid/<key>`` when present.
INFO_FRACTIONS = ("fraction_in_glass", "fraction_in_container", "fraction_spilled")
#: ``info`` keys (ml) logged under ``<episode>/liquid_ml/<name>``: the simulator's count of the
#: liquid in the cup, and the joint-torque observer's estimate on the steps it is valid.
INFO_LIQUID_ML = (("cup_ml", "in_cup", None), ("observed_liquid_ml", "observed", "observed_liquid_valid"))
#: Colours of comparison sources, in order (the first is MuJoCo, the ground truth).
_SOURCE_COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40)]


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
    """

    def __init__(
        self,
        recorder: Recorder,
        model: mujoco.MjModel,
        name: str,
        *,
        joints: Sequence[str] | None,
        liquid_prefix: str,
        meta: Mapping[str, Any] | None,
    ) -> None:
        self.recorder = recorder
        self.model = model
        self.name = name
        self.scene = SceneLogger(model, f"{name}/scene", liquid_prefix=liquid_prefix)
        self.joints = JointSignals(
            model, joints, exclude_bodies=np.unique(model.geom_bodyid[self.scene.liquid_geoms])
        )
        self._joint_entities = [
            [f"{name}/joints/{rr.escape_entity_path_part(j)}/{qty}" for j in self.joints.names]
            for qty in JOINT_QUANTITIES
        ]
        self.step0 = recorder._next_step
        self.t0 = recorder._next_time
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
        self._plotted: dict[str, None] = {}  # reward / liquid / success entities, in order
        self._ml_plotted: dict[str, None] = {}  # liquid in ml: the count and the observer
        self._images: dict[str, tuple[list[int], list[float], list[np.ndarray]]] = {}
        self._image_shape: dict[str, tuple[int, ...]] = {}
        rec = recorder.stream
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
            info: the env's info dict; the keys in :data:`INFO_FRACTIONS` are logged as
                ``<episode>/liquid/<key>``, ``is_success`` as ``<episode>/is_success``.
            images: camera name -> uint8 H×W×3 image, logged as ``<episode>/camera/<name>``.
            scalars: extra name -> value, logged as ``<episode>/<name>``.
            tau_cmd: (n_joints,) commanded torques, overriding the ones derived from ctrl.
            time: simulation seconds since the episode started (default ``data.time``
                relative to its value at the first call).
        """
        if self.closed:
            raise RuntimeError(f"episode {self.name!r} is closed; start a new one with recorder.episode()")
        rec = self.recorder.stream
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
            self._fk_forward(data)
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
            for key in INFO_FRACTIONS:
                if key in info:
                    sc.add(f"{self.name}/liquid/{key}", step, t, info[key])
                    self._plotted.setdefault(f"{self.name}/liquid/{key}")
            for key, name, valid in INFO_LIQUID_ML:
                if key in info and (valid is None or info.get(valid)):
                    sc.add(f"{self.name}/liquid_ml/{name}", step, t, info[key])
                    self._ml_plotted.setdefault(f"{self.name}/liquid_ml/{name}")
            if "is_success" in info:
                sc.add(f"{self.name}/is_success", step, t, float(bool(info["is_success"])))
                self._plotted.setdefault(f"{self.name}/is_success")
        if scalars:
            for key, value in scalars.items():
                sc.add(f"{self.name}/{key}", step, t, value)
        for cam, img in frames.items():
            steps, times, buf = self._images.setdefault(cam, ([], [], []))
            steps.append(step)
            times.append(t)
            buf.append(img)
        self.n_steps += 1
        if len(self._steps) >= self.recorder.chunk_steps:
            self.flush()

    def _fk_forward(self, data: mujoco.MjData) -> None:
        """Log the shapes, with fixed bodies posed by the private kinematics of ``data``."""
        fk = self.scene._fk
        fk.qpos[:] = data.qpos
        fk.mocap_pos[:] = data.mocap_pos
        fk.mocap_quat[:] = data.mocap_quat
        mujoco.mj_kinematics(self.model, fk)
        self.scene.log_shapes(self.recorder.stream, fk)

    def _check_image(self, cam: str, img: np.ndarray) -> np.ndarray:
        shape = self._image_shape.get(cam)
        if shape is None:
            fmt = _image_format(cam, img)
            self._image_shape[cam] = img.shape
            self.recorder.stream.log(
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
        rec = self.recorder.stream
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
        rec = self.recorder.stream
        end_step = self.step0 + self.n_steps
        end_time = self._last_time + (self._dt if self._dt > 0 else 0.0)
        if self.n_steps:
            rec.set_time(STEP, sequence=end_step)
            rec.set_time(SIM_TIME, duration=end_time)
            self.scene.clear(rec)
            for cam in self._image_shape:
                rec.log(self._image_entity(cam), rr.Clear(recursive=False))
        self.recorder._episode_closed(self, end_step, end_time)
        self.recorder._contents.append(
            EpisodeContents(
                self.name,
                joints=[rr.escape_entity_path_part(j) for j in self.joints.names],
                cameras=[rr.escape_entity_path_part(c) for c in self._image_shape],
                scalars=list(self._plotted),
                liquid_ml=list(self._ml_plotted),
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
            kill can lose).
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
        self.stream.save(self.path)
        self._next_step = 0
        self._next_time = 0.0
        self._episode: Episode | None = None
        self.episode_names: list[str] = []
        self._contents: list[EpisodeContents] = []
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
        joints: Sequence[str] | None = None,
        liquid_prefix: str = "liquid_",
        meta: Mapping[str, Any] | None = None,
        prefix: str = "episode",
    ) -> Episode:
        """Start the next episode (closing the previous one if still open).

        Args:
            model: the model being simulated (its geoms become the 3D scene).
            name: entity subtree; default ``<prefix>_000``, ``<prefix>_001``, ...
            joints: joints for the time series (default all hinge/slide joints).
            liquid_prefix: geom-name prefix of the liquid particles.
            meta: shown as a Markdown document at ``<name>/meta`` (seed, controller, ...).
            prefix: of default names (e.g. ``"expert"``, ``"policy"`` when one recording
                holds episodes of several kinds).
        """
        self._check_open()
        if self._episode is not None:
            self._episode.close()
        name = self._unique_name(name, prefix=prefix)
        self._episode = Episode(self, model, name, joints=joints, liquid_prefix=liquid_prefix, meta=meta)
        self.episode_names.append(name)
        return self._episode

    def log_comparison(
        self,
        t: np.ndarray,
        trajectories: Mapping[str, Mapping[str, np.ndarray]],
        *,
        joint_names: Sequence[str],
        name: str | None = None,
        model: mujoco.MjModel | None = None,
        qpos_ref: np.ndarray | None = None,
        meta: Mapping[str, Any] | None = None,
    ) -> str:
        """Log trajectories of several sources (e.g. MuJoCo and the EOM) to plot together.

        Args:
            t: (T,) times, s.
            trajectories: source -> quantity -> (T, n) array, e.g.
                ``{"mujoco": {"q": ..., "qd": ...}, "eom": {"q": ..., "qd": ...}}``.
                Each (quantity, joint) becomes ``<name>/compare/<quantity>/<joint>``
                with one child series per source; with exactly two sources the
                difference (second minus first) goes to ``<name>/error/<quantity>/<joint>``.
            joint_names: the n joints, in column order.
            name: entity subtree (default ``comparison_000``, ...).
            model: if given, each source with a ``"q"`` is also drawn as a robot in 3D
                (``<name>/scene_<source>``, sources after the first semi-transparent).
            qpos_ref: (model.nq,) positions of the joints not in ``joint_names`` for the
                3D drawing (default the ``home`` keyframe if the model has one, else qpos0).

        Returns:
            The entity subtree's name.

        Raises:
            ValueError: an array has the wrong shape, a joint is not in ``model``.
        """
        self._check_open()
        if self._episode is not None:
            self._episode.close()
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or t.size == 0:
            raise ValueError(f"t must be a non-empty 1-D array of times, got shape {t.shape}")
        if not trajectories:
            raise ValueError("trajectories is empty: give at least one source, e.g. {'mujoco': {'q': q}}")
        n = len(joint_names)
        arrays: dict[str, dict[str, np.ndarray]] = {}
        for src, quantities in trajectories.items():
            arrays[src] = {}
            for qty, arr in quantities.items():
                a = np.asarray(arr, dtype=float)
                if a.shape != (t.size, n):
                    raise ValueError(
                        f"trajectory {src!r} {qty!r} must have shape ({t.size}, {n}) "
                        f"(times × joints {list(joint_names)}), got {a.shape}"
                    )
                arrays[src][qty] = a
        name = self._unique_name(name, prefix="comparison")
        self.episode_names.append(name)
        rec = self.stream
        steps = self._next_step + np.arange(t.size)
        times = self._next_time + (t - t[0])
        idx = time_columns(steps, times, STEP, SIM_TIME)
        if meta:
            text = "\n".join(f"- **{k}**: {v}" for k, v in meta.items())
            rec.log(f"{name}/meta", rr.TextDocument(text, media_type="text/markdown"), static=True)
        sources = list(arrays)
        for s_i, src in enumerate(sources):
            color = _SOURCE_COLORS[s_i % len(_SOURCE_COLORS)]
            for qty, a in arrays[src].items():
                for j, joint in enumerate(joint_names):
                    path = f"{name}/compare/{qty}/{rr.escape_entity_path_part(joint)}/{rr.escape_entity_path_part(src)}"
                    rec.log(path, rr.SeriesLines(names=src, colors=color), static=True)
                    rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=a[:, j]))
        if len(sources) == 2:
            a_src, b_src = sources
            for qty in arrays[a_src].keys() & arrays[b_src].keys():
                diff = arrays[b_src][qty] - arrays[a_src][qty]
                for j, joint in enumerate(joint_names):
                    path = f"{name}/error/{qty}/{rr.escape_entity_path_part(joint)}"
                    rec.log(path, rr.SeriesLines(names=f"{b_src} - {a_src}"), static=True)
                    rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=diff[:, j]))
        scenes = []
        if model is not None:
            self._log_comparison_scenes(name, model, joint_names, arrays, idx, qpos_ref, steps, times)
            scenes = [f"{name}/scene_{rr.escape_entity_path_part(s)}" for s in sources if "q" in arrays[s]]
        quantities = list(dict.fromkeys(q for src in sources for q in arrays[src]))
        joints_esc = [rr.escape_entity_path_part(j) for j in joint_names]
        self._contents.append(
            EpisodeContents(name, compare={q: joints_esc for q in quantities}, scenes=scenes)
        )
        dt = float(times[-1] - times[-2]) if t.size > 1 else 0.0
        self._next_step = int(steps[-1]) + 1
        self._next_time = float(times[-1]) + dt
        return name

    def _log_comparison_scenes(self, name, model, joint_names, arrays, idx, qpos_ref, steps, times) -> None:
        jid = []
        for j in joint_names:
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            if i < 0:
                valid = [model.joint(k).name for k in range(model.njnt)]
                raise ValueError(f"joint {j!r} is not in the model; its joints: {valid}")
            jid.append(i)
        adr = model.jnt_qposadr[jid]
        data = mujoco.MjData(model)
        if qpos_ref is not None:
            qpos_ref = np.asarray(qpos_ref, dtype=float)
            if qpos_ref.shape != (model.nq,):
                raise ValueError(f"qpos_ref must have shape ({model.nq},), got {qpos_ref.shape}")
            base = qpos_ref.copy()
        else:
            key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
            base = model.key_qpos[key].copy() if key >= 0 else model.qpos0.copy()
        rec = self.stream
        for s_i, (src, quantities) in enumerate(arrays.items()):
            if "q" not in quantities:
                continue
            tint = None if s_i == 0 else (1.0, 0.5, 0.05, 0.45)
            scene = SceneLogger(model, f"{name}/scene_{rr.escape_entity_path_part(src)}", liquid_prefix="", tint=tint)
            states = []
            for q in quantities["q"]:
                qpos = base.copy()
                qpos[adr] = q
                states.append(ScenePoses(qpos, data.mocap_pos.copy(), data.mocap_quat.copy()))
            data.qpos[:] = states[0].qpos
            mujoco.mj_kinematics(model, data)
            rec.set_time(STEP, sequence=int(steps[0]))
            rec.set_time(SIM_TIME, duration=float(times[0]))
            scene.log_shapes(rec, data)
            scene.send(rec, idx, states)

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

    def _episode_closed(self, ep: Episode, end_step: int, end_time: float) -> None:
        if self._episode is ep:
            self._episode = None
        self._next_step = max(self._next_step, end_step)
        self._next_time = max(self._next_time, end_time)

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
            self.stream.flush()
            self.stream.disconnect()

    def _send_blueprint(self) -> None:
        """The default layout (see :mod:`recording.blueprint`); never fatal to the data."""
        try:
            self.stream.send_blueprint(default_blueprint(self._contents), make_active=True, make_default=True)
        except Exception as exc:  # the layout is a convenience; the data must still be saved
            warnings.warn(f"rerun blueprint not written to {self.path}: {exc}", stacklevel=2)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(exc)


class NullEpisode:
    """What :class:`NullRecorder` hands out: every method does nothing."""

    closed = False
    n_steps = 0
    name = ""

    def log_step(self, *args: Any, **kwargs: Any) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> NullEpisode:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


_NULL_EPISODE = NullEpisode()


class NullRecorder:
    """Recording switched off (the default): same interface, no work, no file."""

    enabled = False
    path = None
    episode_names: list[str] = []

    def episode(self, *args: Any, **kwargs: Any) -> NullEpisode:
        return _NULL_EPISODE

    def log_comparison(self, *args: Any, **kwargs: Any) -> None:
        return None

    def close(self, error: BaseException | None = None) -> None:
        pass

    def __enter__(self) -> NullRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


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
        return NullRecorder()
    if isinstance(path, (Recorder, NullRecorder)):
        return _Borrowed(path)
    return Recorder(path, app_id, chunk_steps=chunk_steps, meta=meta)
