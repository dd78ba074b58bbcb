"""Trajectories of several sources side by side (e.g. MuJoCo and the EOM), and their robots.

``log_comparison`` plots each (quantity, joint) of every source under one parent, the
difference of two sources, and draws each source's robot in 3D; ``log_simulation`` is the
same for one EOM-vs-MuJoCo simulation given as arrays.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
import rerun as rr

from .blueprint import EpisodeContents
from .scene import SceneLogger, ScenePoses
from .series import time_columns
from .timeline import SIM_TIME, STEP

if TYPE_CHECKING:  # annotations only: the recorder calls into this module (Recorder.log_comparison)
    from .recorder import NullRecorder, Recorder

__all__ = ["log_comparison", "log_simulation"]

#: Colours of comparison sources, in order (the first is MuJoCo, the ground truth).
_SOURCE_COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40)]


def _markdown(meta: Mapping[str, Any]) -> rr.TextDocument:
    return rr.TextDocument("\n".join(f"- **{k}**: {v}" for k, v in meta.items()), media_type="text/markdown")


def log_comparison(
    recorder: Recorder,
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
        recorder: an open recording (also reachable as ``recorder.log_comparison``).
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
        meta: shown as a Markdown document at ``<name>/meta``.

    Returns:
        The entity subtree's name.

    Raises:
        ValueError: an array has the wrong shape, a joint is not in ``model``.
    """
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
    name = recorder.new_entry(name, prefix="comparison")
    rec, cursor = recorder.stream, recorder.timeline
    steps = cursor.next_step + np.arange(t.size)
    times = cursor.next_time + (t - t[0])
    idx = time_columns(steps, times, STEP, SIM_TIME)
    if meta:
        rec.log(f"{name}/meta", _markdown(meta), static=True)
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
        _log_scenes(rec, name, model, joint_names, arrays, idx, qpos_ref, int(steps[0]), float(times[0]))
        scenes = [f"{name}/scene_{rr.escape_entity_path_part(s)}" for s in sources if "q" in arrays[s]]
    quantities = list(dict.fromkeys(q for src in sources for q in arrays[src]))
    joints_esc = [rr.escape_entity_path_part(j) for j in joint_names]
    recorder.contents.append(EpisodeContents(name, compare={q: joints_esc for q in quantities}, scenes=scenes))
    dt = float(times[-1] - times[-2]) if t.size > 1 else 0.0
    cursor.advance(int(steps[-1]) + 1, float(times[-1]) + dt)
    return name


def _log_scenes(rec, name, model, joint_names, arrays, idx, qpos_ref, step0: int, time0: float) -> None:
    """Each source with a ``"q"`` as a robot: ``<name>/scene_<source>`` (later ones tinted)."""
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
    for s_i, (src, quantities) in enumerate(arrays.items()):
        if "q" not in quantities:
            continue
        tint = None if s_i == 0 else (1.0, 0.5, 0.05, 0.45)
        scene = SceneLogger(model, f"{name}/scene_{rr.escape_entity_path_part(src)}", tint=tint)
        states = []
        for q in quantities["q"]:
            qpos = base.copy()
            qpos[adr] = q
            states.append(ScenePoses(qpos, data.mocap_pos.copy(), data.mocap_quat.copy()))
        data.qpos[:] = states[0].qpos
        mujoco.mj_kinematics(model, data)
        rec.set_time(STEP, sequence=step0)
        rec.set_time(SIM_TIME, duration=time0)
        scene.log_shapes(rec, data)
        scene.send(rec, idx, states)


def log_simulation(
    recorder: Recorder | NullRecorder,
    *,
    t: np.ndarray,
    joint_names: Sequence[str],
    mujoco_arrays: Mapping[str, np.ndarray],
    eom_arrays: Mapping[str, np.ndarray],
    model: mujoco.MjModel | None = None,
    meta: Mapping[str, Any] | None = None,
    name: str = "simulate",
) -> None:
    """Log one EOM-vs-MuJoCo simulation (nothing when recording is off).

    Args:
        recorder: from :func:`recording.open_recording`.
        t: (T,) times, s.
        joint_names: the n joints.
        mujoco_arrays, eom_arrays: quantity -> array; the (T, n) ones are plotted (e.g.
            ``q, qd, qdd`` and MuJoCo's ``tau``).
        model: the model both robots are drawn with (None: plots only).
        meta: shown at ``<name>/meta`` (model, seed, friction, per-joint errors, ...).
        name: entity subtree.

    Entities: ``<name>/compare/<q|qd|qdd|tau>/<joint>/{mujoco,eom}``,
    ``<name>/error/<q|qd|qdd>/<joint>`` (EOM minus MuJoCo), ``<name>/scene_mujoco``
    and ``<name>/scene_eom`` (the two robots, the EOM one translucent orange).
    """
    if not recorder.enabled:
        return
    t = np.asarray(t, dtype=float)
    shape = (t.size, len(joint_names))
    trajectories = {
        src: {k: np.asarray(v) for k, v in arrays.items() if np.ndim(v) == 2 and np.shape(v) == shape}
        for src, arrays in (("mujoco", mujoco_arrays), ("eom", eom_arrays))
    }
    log_comparison(recorder, t, trajectories, joint_names=list(joint_names), name=name, model=model, meta=meta)
