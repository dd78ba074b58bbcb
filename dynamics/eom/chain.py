"""Extract a serial chain of hinge joints (kinematics + lumped inertia) from a MuJoCo model.

Everything the equations of motion need is read from the compiled ``MjModel``; nothing about a
particular robot is assumed. Bodies that have no selected joint of their own are welded to the
nearest selected joint above them (their mass, COM and inertia lumped into that link), with any
unselected joints on the way frozen at a reference configuration (default ``qpos0``).

Frames: link ``k`` has the orientation and origin of the MuJoCo body frame of joint ``k``'s body
right after joint ``k`` has rotated it (MuJoCo rotates a body about the joint anchor, by the angle
``q - qpos0``). ``Link.R_pre``/``Link.p_pre`` place joint ``k``'s *pre-rotation* frame in link
``k-1``'s frame (in the world frame for ``k = 0``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import mujoco
import numpy as np

from dynamics.eom.errors import EOMError

__all__ = ["Link", "Chain", "ChainError", "extract_chain", "load_mjmodel"]

_JNT_NAMES = {
    mujoco.mjtJoint.mjJNT_FREE: "free",
    mujoco.mjtJoint.mjJNT_BALL: "ball",
    mujoco.mjtJoint.mjJNT_SLIDE: "slide",
    mujoco.mjtJoint.mjJNT_HINGE: "hinge",
}


class ChainError(EOMError):
    """The model or the joint selection cannot be turned into a serial hinge chain."""


@dataclass(frozen=True)
class Link:
    """One hinge joint and the rigid body (lumped) it moves. Units: m, kg, kg·m², rad."""

    joint: str
    qpos0: float  # MuJoCo's reference angle: the rotation is (q - qpos0)
    armature: float  # rotor inertia added to D's diagonal, kg·m²
    range: tuple[float, float] | None  # joint limits if the joint is limited
    R_pre: np.ndarray  # (3, 3) pre-rotation frame in the previous link's frame
    p_pre: np.ndarray  # (3,)
    axis: np.ndarray  # (3,) unit rotation axis in the pre-rotation frame
    anchor: np.ndarray  # (3,) rotation centre in the pre-rotation frame
    mass: float  # lumped mass of every body welded to this link
    com: np.ndarray  # (3,) lumped COM in the link frame
    inertia: np.ndarray  # (3, 3) lumped inertia about the COM, link-frame axes
    bodies: tuple[str, ...]  # names of the bodies lumped into this link


@dataclass(frozen=True)
class Chain:
    """A fixed-base serial chain of hinges: ``links[0]`` is nearest the base."""

    links: tuple[Link, ...]
    gravity: np.ndarray  # (3,) world gravity vector, m/s²
    source: str  # where the model came from (for messages only, not hashed)
    fixed: dict[str, float] = field(default_factory=dict)  # frozen joints -> qpos used

    @property
    def n(self) -> int:
        return len(self.links)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(link.joint for link in self.links)

    def fingerprint(self) -> dict:
        """Every number that shapes the EOM, as plain JSON-able data (exact float reprs)."""

        def arr(a: np.ndarray) -> list:
            return np.asarray(a, dtype=np.float64).tolist()

        return {
            "gravity": arr(self.gravity),
            "links": [
                {
                    "joint": lk.joint,
                    "qpos0": float(lk.qpos0),
                    "armature": float(lk.armature),
                    "R_pre": arr(lk.R_pre),
                    "p_pre": arr(lk.p_pre),
                    "axis": arr(lk.axis),
                    "anchor": arr(lk.anchor),
                    "mass": float(lk.mass),
                    "com": arr(lk.com),
                    "inertia": arr(lk.inertia),
                }
                for lk in self.links
            ],
        }


def load_mjmodel(model: "mujoco.MjModel | str | os.PathLike") -> tuple[mujoco.MjModel, str]:
    """An ``MjModel`` from itself or from an MJCF path; returns ``(model, description)``."""
    if isinstance(model, mujoco.MjModel):
        return model, "<MjModel>"
    if isinstance(model, (str, os.PathLike)):
        path = os.fspath(model)
        if not os.path.isfile(path):
            raise ChainError(f"MJCF file not found: {path}")
        try:
            return mujoco.MjModel.from_xml_path(path), path
        except ValueError as exc:  # MuJoCo's compile/parse errors
            raise ChainError(f"MuJoCo could not load {path}: {exc}") from None
    raise ChainError(f"model must be an MjModel or an MJCF path, got {type(model).__name__}")


def _quat2mat(quat: np.ndarray) -> np.ndarray:
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=np.float64))
    return R.reshape(3, 3)


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=np.float64), float(angle))
    return _quat2mat(quat)


def _ancestors(m: mujoco.MjModel, body: int) -> list[int]:
    """Body ids from ``body`` up to (excluding) the world, nearest first."""
    out = []
    while body > 0:
        out.append(body)
        body = int(m.body_parentid[body])
    return out


# fixed= values may exceed a joint's range by this much (rounding of a value read from a model).
_RANGE_SLACK = 1e-9


def extract_chain(
    model: "mujoco.MjModel | str | os.PathLike",
    joints: Sequence[str] | None = None,
    *,
    qpos_ref: Sequence[float] | None = None,
    fixed: Mapping[str, float] | None = None,
) -> Chain:
    """Read the serial hinge chain ``joints`` (default: every hinge) out of ``model``.

    Args:
        model: an ``MjModel`` or an MJCF path.
        joints: hinge joint names, in any order; default every hinge joint of the model.
        qpos_ref: full ``(nq,)`` configuration at which unselected joints are frozen
            (default the model's ``qpos0``, except that a limited hinge/slide joint whose
            ``qpos0`` lies outside its range is frozen at the middle of its range).
        fixed: ``{joint: qpos}`` overrides for single frozen hinge/slide joints, applied on
            top of ``qpos_ref`` (e.g. a gripper finger's opening in m); a value outside a
            limited joint's range is refused.

    Raises:
        ChainError: unknown joint, a selected joint that is not a hinge, a free/ball joint
            (or, with ``joints=None``, a slide joint) between the base and the last hinge,
            selected joints on different branches, or a bad ``qpos_ref``/``fixed`` (wrong
            shape, not finite, outside the joint's range).
    """
    m, source = load_mjmodel(model)
    names = [m.joint(j).name for j in range(m.njnt)]
    auto = joints is None
    if auto:
        sel = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        if not sel:
            raise ChainError(f"{source}: the model has no hinge joints")
    else:
        if isinstance(joints, str):
            raise ChainError("joints must be a list of joint names, not a single string")
        sel = []
        for name in joints:
            if name not in names:
                raise ChainError(
                    f"{source}: no joint named {name!r}; joints: {', '.join(names) or '(none)'}"
                )
            j = names.index(name)
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise ChainError(
                    f"{source}: joint {name!r} is a {_JNT_NAMES[int(m.jnt_type[j])]} joint; "
                    "only hinge joints can be in the chain"
                )
            if j in sel:
                raise ChainError(f"joint {name!r} is listed twice")
            sel.append(j)
        if not sel:
            raise ChainError("joints is empty: name at least one hinge joint")
    # Tree order: a parent body always has a smaller id than its children in MuJoCo.
    sel.sort(key=lambda j: (int(m.jnt_bodyid[j]), j))
    index = {j: k for k, j in enumerate(sel)}

    qref = np.array(m.qpos0 if qpos_ref is None else qpos_ref, dtype=np.float64)
    if qref.shape != (m.nq,):
        raise ChainError(f"qpos_ref must have shape ({m.nq},) for this model, got {qref.shape}")
    if not np.all(np.isfinite(qref)):
        raise ChainError("qpos_ref contains non-finite values")
    for name, value in (fixed or {}).items():
        if name not in names:
            raise ChainError(f"fixed: no joint named {name!r}; joints: {', '.join(names)}")
        j = names.index(name)
        if _JNT_NAMES[int(m.jnt_type[j])] not in ("hinge", "slide"):
            raise ChainError(f"fixed: joint {name!r} is not a hinge or slide joint")
        if j in index:
            raise ChainError(f"fixed: joint {name!r} is in the chain; it cannot also be fixed")
        if not np.isfinite(value):
            raise ChainError(f"fixed: value for {name!r} is not finite: {value}")
        if m.jnt_limited[j]:
            lo, hi = (float(v) for v in m.jnt_range[j])
            if not lo - _RANGE_SLACK <= value <= hi + _RANGE_SLACK:
                unit = "m" if _JNT_NAMES[int(m.jnt_type[j])] == "slide" else "rad"
                raise ChainError(
                    f"fixed: value {value!r} for {name!r} lies outside the joint's range "
                    f"[{lo:g}, {hi:g}] {unit}"
                )
        qref[m.jnt_qposadr[j]] = float(value)
    if qpos_ref is None:
        # qpos0 may lie outside a joint's range (the vx300s fingers: 0 vs [0.021, 0.057] m):
        # a frozen joint is then frozen at its range's midpoint, a pose the model can take.
        for j in range(m.njnt):
            if (j in index or names[j] in (fixed or {}) or not m.jnt_limited[j]
                    or _JNT_NAMES[int(m.jnt_type[j])] not in ("hinge", "slide")):
                continue
            lo, hi = (float(v) for v in m.jnt_range[j])
            adr = m.jnt_qposadr[j]
            if not lo <= qref[adr] <= hi:
                qref[adr] = 0.5 * (lo + hi)

    # Joints strictly inside the chain: on the path from the base to the last selected joint.
    last = sel[-1]
    path = set(_ancestors(m, int(m.jnt_bodyid[last])))
    for j in range(m.njnt):
        if j in index:
            continue
        b = int(m.jnt_bodyid[j])
        in_chain = b in path and not (b == m.jnt_bodyid[last] and j > last)
        if not in_chain:
            continue
        kind = _JNT_NAMES[int(m.jnt_type[j])]
        if kind in ("free", "ball"):
            where = "under" if b in _ancestors(m, int(m.jnt_bodyid[sel[0]])) else "inside"
            raise ChainError(
                f"{source}: {kind} joint {names[j]!r} lies {where} the chain "
                f"{[names[s] for s in sel]}; only fixed-base chains of hinges are supported"
            )
        if kind == "slide" and auto:
            raise ChainError(
                f"{source}: slide joint {names[j]!r} lies inside the hinge chain; only hinge "
                "chains are supported (name joints=[...] to freeze it at its reference position)"
            )

    # Walk the tree once: every body's pose relative to its owning link (-1 = the world).
    nb = m.nbody
    owner = np.full(nb, -1)
    R_rel = np.zeros((nb, 3, 3))
    p_rel = np.zeros((nb, 3))
    R_rel[0] = np.eye(3)
    pre: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    frozen: dict[str, float] = {}
    for b in range(1, nb):
        par = int(m.body_parentid[b])
        own, R, p = int(owner[par]), R_rel[par], p_rel[par]
        p = p + R @ m.body_pos[b]
        R = R @ _quat2mat(m.body_quat[b])
        for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b]) + int(m.body_jntnum[b])):
            adr = int(m.jnt_qposadr[j])
            kind = int(m.jnt_type[j])
            if j in index:
                k = index[j]
                if own != k - 1:
                    prev = names[sel[k - 1]] if k else "the base"
                    raise ChainError(
                        f"{source}: joints {prev!r} and {names[j]!r} are on different "
                        "branches of the tree; only serial (unbranched) chains are supported"
                    )
                pre[k] = (R.copy(), p.copy())
                own, R, p = k, np.eye(3), np.zeros(3)
            elif kind == mujoco.mjtJoint.mjJNT_HINGE:
                anchor = p + R @ m.jnt_pos[j]
                R = R @ _axis_angle(m.jnt_axis[j], qref[adr] - m.qpos0[adr])
                p = anchor - R @ m.jnt_pos[j]
                frozen[names[j]] = float(qref[adr])
            elif kind == mujoco.mjtJoint.mjJNT_SLIDE:
                p = p + R @ m.jnt_axis[j] * (qref[adr] - m.qpos0[adr])
                frozen[names[j]] = float(qref[adr])
            elif kind == mujoco.mjtJoint.mjJNT_BALL:
                anchor = p + R @ m.jnt_pos[j]
                R = R @ _quat2mat(qref[adr : adr + 4] / np.linalg.norm(qref[adr : adr + 4]))
                p = anchor - R @ m.jnt_pos[j]
            else:  # free joints sit on world children only, never below a chain link
                own = -1
        owner[b], R_rel[b], p_rel[b] = own, R, p
    missing = [names[sel[k]] for k in range(len(sel)) if k not in pre]
    if missing:  # cannot happen for a compiled model, kept as a guard
        raise ChainError(f"{source}: joints {missing} were not reached in the kinematic tree")

    # Lump inertia per link: accumulate mass, first moment and inertia about the link origin.
    n = len(sel)
    mass = np.zeros(n)
    first = np.zeros((n, 3))
    I_origin = np.zeros((n, 3, 3))
    members: list[list[str]] = [[] for _ in range(n)]
    for b in range(1, nb):
        k = int(owner[b])
        if k < 0:
            continue
        members[k].append(m.body(b).name or f"body{b}")
        if m.body_gravcomp[b] != 0:
            raise ChainError(
                f"{source}: body {m.body(b).name!r} uses gravcomp, which this EOM does not model"
            )
        mb = float(m.body_mass[b])
        c = p_rel[b] + R_rel[b] @ m.body_ipos[b]
        Ri = R_rel[b] @ _quat2mat(m.body_iquat[b])
        Ic = Ri @ np.diag(m.body_inertia[b]) @ Ri.T
        mass[k] += mb
        first[k] += mb * c
        I_origin[k] += Ic + mb * (c @ c * np.eye(3) - np.outer(c, c))

    links = []
    for k, j in enumerate(sel):
        com = first[k] / mass[k] if mass[k] > 0 else np.zeros(3)
        Ic = I_origin[k] - mass[k] * (com @ com * np.eye(3) - np.outer(com, com))
        Ic = 0.5 * (Ic + Ic.T)
        axis = np.array(m.jnt_axis[j], dtype=np.float64)
        axis /= np.linalg.norm(axis)
        limited = bool(m.jnt_limited[j])
        links.append(
            Link(
                joint=names[j],
                qpos0=float(m.qpos0[m.jnt_qposadr[j]]),
                armature=float(m.dof_armature[m.jnt_dofadr[j]]),
                range=(float(m.jnt_range[j, 0]), float(m.jnt_range[j, 1])) if limited else None,
                R_pre=pre[k][0],
                p_pre=pre[k][1],
                axis=axis,
                anchor=np.array(m.jnt_pos[j], dtype=np.float64),
                mass=float(mass[k]),
                com=com,
                inertia=Ic,
                bodies=tuple(members[k]),
            )
        )
    return Chain(
        links=tuple(links),
        gravity=np.array(m.opt.gravity, dtype=np.float64),
        source=source,
        fixed=frozen,
    )
