"""MuJoCo torque trials: the "measured robot" for friction identification.

The robot is MuJoCo running a torque-actuated MJCF (default: the shipped ``arm_torque``
variant). For a like-for-like comparison with the EOM, which treats the gripper fingers as
fixed bodies, :func:`trial_model` removes every slide joint (the fingers), the equality
constraints and actuators that refer to them, and welds the finger bodies at a given
opening (default: the joint's reference position ``qpos0``, the configuration the EOM
uses). The EOM must then be derived from the same compiled model (see
:func:`dynamics.friction_fit.eom_for`).

A trial records, per sample k at time ``t[k] = k * dt``: the state ``q[k]``, ``qd[k]``,
the acceleration ``qdd[k]`` MuJoCo computes at that state, and the joint torque
``tau[k]`` applied (zero-order hold) over ``[t[k], t[k] + dt)``. All arrays are float64,
shape ``(N, n)`` (``t``: ``(N,)``); angles rad, velocities rad/s, torques N·m.

Excitation references are sums of sines (seeded, reproducible) that stay inside the
joint limits with a margin and move every joint in both directions at several speeds;
a computed-torque PD loop on MuJoCo's own mass matrix and bias tracks them, and the
torques it applies are what the trial records (they can then be replayed open-loop).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import mujoco
import numpy as np

__all__ = [
    "TrialError",
    "Trial",
    "Excitation",
    "trial_model",
    "trial_spec",
    "truth_friction",
    "make_excitation",
    "excitation_trial",
    "torque_trial",
    "check_trial_arrays",
]

DEFAULT_DT = 0.001  # s; RK4 at 2 ms is unstable for the vx300s wrist (damping/inertia ~1800 1/s)


class TrialError(ValueError):
    """Bad trial input: mismatched lengths, NaN samples, limits left, unsupported model."""


@dataclass
class Trial:
    """One recorded trial (MuJoCo or a real robot log).

    Attributes:
        t: (N,) sample times, s, spaced by ``dt`` (a recorded log may jitter around it).
        q, qd, qdd: (N, n) joint positions (rad), velocities (rad/s), accelerations (rad/s²).
        tau: (N, n) joint torques (N·m) applied over ``[t[k], t[k+1])``.
        joint_names: the n joint names, in column order.
        dt: sample period, s (a loaded log's: the median step of its ``t``).
        meta: free-form provenance (model path, seed, ...), JSON-serialisable.
        tau_cmd: optional (N, n) commanded joint torques, N·m (a servo's goal current ×
            its torque constant), beside the measured ``tau``; validation drives the
            open-loop run with it when present (see docs/identify.md).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    joint_names: list[str]
    dt: float
    meta: dict = field(default_factory=dict)
    tau_cmd: np.ndarray | None = None

    def __post_init__(self) -> None:
        check_trial_arrays(self.t, self.q, self.qd, self.qdd, self.tau, self.joint_names)
        if self.tau_cmd is not None:
            c = np.asarray(self.tau_cmd)
            if c.shape != np.shape(self.tau):
                raise TrialError(f"tau_cmd has shape {c.shape}, tau {np.shape(self.tau)} (same samples and joints)")
            if not np.all(np.isfinite(c)):
                k = int(np.argwhere(~np.isfinite(c))[0][0])
                raise TrialError(f"tau_cmd holds NaN/inf values (first at sample {k})")

    @property
    def n(self) -> int:
        return self.q.shape[1]

    def __len__(self) -> int:
        return self.t.shape[0]

    def arrays(self) -> dict[str, np.ndarray]:
        """The plain arrays ``t, q, qd, qdd, tau`` (and ``tau_cmd`` if any; for logging / saving)."""
        out = {"t": self.t, "q": self.q, "qd": self.qd, "qdd": self.qdd, "tau": self.tau}
        if self.tau_cmd is not None:
            out["tau_cmd"] = self.tau_cmd
        return out

    def save(self, path: str | Path) -> Path:
        """Write the trial to an ``.npz`` file (arrays + joint names + dt), atomically: a failed
        write leaves no partial file. ``.npz`` is appended to a path without it, as numpy does."""
        from outputs import save_npz_atomic

        path = Path(path)
        if path.suffix != ".npz":
            path = Path(f"{path}.npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        return save_npz_atomic(path, **self.arrays(), joint_names=np.array(self.joint_names),
                               dt=np.array(self.dt))

    @classmethod
    def load(cls, path: str | Path) -> "Trial":
        """Read a trial written by :meth:`save`, or a recorded log with the same keys.

        The one loader for logs (``fit-friction --data`` and the identification code use it).
        Arrays: ``q``, ``tau`` (samples, joints); optional ``qd`` (else estimated from ``q``)
        and ``qdd`` (else from ``qd``), by central differences over ``t``; ``joint_names``, and ``t`` and/or
        ``dt`` (s). ``t`` is authoritative: a ``dt`` beside it must match the median of
        ``diff(t)`` within 1 %; ``t`` must increase strictly; its median step (or ``dt``
        alone) must lie in [1e-4, 0.1] s (a larger one usually means ``t`` in ms). Jittered
        sampling is accepted; the trial's ``dt`` is then the median step.

        Raises:
            TrialError: a missing, unreadable or malformed file or array, named in the message.
        """
        path = Path(path)
        if not path.is_file():
            raise TrialError(f"trial file not found: {path}")
        with open(path, "rb") as fh:
            magic = fh.read(6)
        # numpy reads any file that is neither a zip nor an .npy as a pickle, and then says
        # "pickled data": a text or CSV log would be reported as objects.
        if magic[:2] != b"PK" and magic != b"\x93NUMPY":
            kind = "an empty file" if not magic else "not an .npz archive"
            raise TrialError(f"{path}: {kind}; expected an .npz log (numpy.savez) with arrays t (s), "
                             "q (rad) and tau (N·m)")
        try:
            z = np.load(path, allow_pickle=False)
        except Exception as exc:  # text, pickles, truncated archives: numpy raises many types
            raise TrialError(f"{path}: not a readable .npz archive ({type(exc).__name__}: {exc})") from None
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise TrialError(f"{path}: holds a single array (.npy format), not an .npz archive of "
                             "named arrays q, qd, tau, t/dt (save it with numpy.savez)")
        try:
            with z:
                arrays = {k: _read_member(z, k, path) for k in z.files}
        except TrialError:
            raise
        except Exception as exc:  # a damaged member (truncated, bad CRC)
            raise TrialError(f"{path}: damaged .npz archive ({type(exc).__name__}: {exc})") from None
        return cls._from_arrays(arrays, path)

    @classmethod
    def _from_arrays(cls, z: dict[str, np.ndarray], path: Path) -> "Trial":
        missing = {"q", "tau"} - set(z)
        if missing:
            raise TrialError(f"{path}: missing arrays {sorted(missing)} (have {sorted(z)})")
        q, tau = (_numeric(z[k], k, path) for k in ("q", "tau"))
        qd = _numeric(z["qd"], "qd", path) if "qd" in z else None
        dt = None
        if "dt" in z:
            dt_arr = _numeric(z["dt"], "dt", path)
            if dt_arr.size != 1:
                raise TrialError(f"{path}: 'dt' must be a single number (s), got an array of shape "
                                 f"{dt_arr.shape} (store sample times as 't')")
            dt = float(dt_arr.reshape(()))
            if not np.isfinite(dt) or dt <= 0:
                raise TrialError(f"{path}: 'dt' must be a positive number of seconds, got {dt!r}")
        if "t" in z:
            t = _numeric(z["t"], "t", path)
            if t.ndim != 1 or t.size < 2:
                raise TrialError(f"{path}: 't' must be a 1-D array of at least 2 sample times, got shape {t.shape}")
            if not np.all(np.isfinite(t)):
                raise TrialError(f"{path}: 't' holds NaN/inf values")
            steps = np.diff(t)
            if np.any(steps <= 0):
                k = int(np.argmax(steps <= 0))
                raise TrialError(f"{path}: 't' must increase strictly; t[{k + 1}] = {float(t[k + 1])!r} <= t[{k}] = {float(t[k])!r}")
            step = float(np.median(steps))
            _check_step(step, f"the median step of 't' is {step:g} s", path)
            if dt is not None and abs(dt - step) > 0.01 * step:
                raise TrialError(f"{path}: 'dt' = {dt:g} s disagrees with the median step of 't', "
                                 f"{step:g} s (more than 1 %); 't' is used when present: drop 'dt' or fix it")
            dt = step
        elif dt is not None:
            _check_step(dt, f"'dt' is {dt:g} s", path)
            t = dt * np.arange(len(q))
        else:
            raise TrialError(f"{path}: needs 't' (sample times, s) or 'dt' (sample period, s)")
        if qd is None:  # a log of positions only: central differences over t
            qd = (np.gradient(q, t, axis=0) if q.ndim == 2 and len(q) == len(t) and len(q) > 1
                  else np.zeros_like(q))
        if "qdd" in z:
            qdd = _numeric(z["qdd"], "qdd", path)
        elif qd.ndim == 2 and len(qd) == len(t) and len(qd) > 1:
            qdd = np.gradient(qd, t, axis=0)  # central differences, also for jittered t
        else:
            qdd = np.zeros_like(qd)  # shapes are refused below with a message
        names = ([str(s) for s in np.atleast_1d(z["joint_names"])] if "joint_names" in z
                 else [f"joint{i}" for i in range(q.shape[-1] if q.ndim == 2 else 0)])
        tau_cmd = _numeric(z["tau_cmd"], "tau_cmd", path) if "tau_cmd" in z else None
        try:
            return cls(t, q, qd, qdd, tau, names, dt, {"source": str(path)}, tau_cmd)
        except TrialError as exc:
            raise TrialError(f"{path}: {exc}") from None

    def slice(self, start: int, stop: int) -> "Trial":
        s = np.s_[start:stop]
        return Trial(self.t[s], self.q[s], self.qd[s], self.qdd[s], self.tau[s],
                     list(self.joint_names), self.dt, dict(self.meta),
                     None if self.tau_cmd is None else self.tau_cmd[s])


#: Sample periods a log may have, s: outside this it is almost surely in other units.
LOG_STEP_RANGE = (1e-4, 0.1)


def _read_member(z, key: str, path: Path) -> np.ndarray:
    try:
        return z[key]
    except ValueError as exc:
        if "pickle" in str(exc):  # object arrays need pickle, refused on purpose
            raise TrialError(f"{path}: array {key!r} holds Python objects, which are not read "
                             "(pickle is disabled); store numbers and strings only") from None
        raise TrialError(f"{path}: damaged .npz archive: array {key!r}: {exc}") from None


def _numeric(a: np.ndarray, key: str, path: Path) -> np.ndarray:
    try:
        return np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise TrialError(f"{path}: array {key!r} is not numeric (dtype {a.dtype})") from None


def _check_step(step: float, what: str, path: Path) -> None:
    lo, hi = LOG_STEP_RANGE
    if step > hi:
        raise TrialError(f"{path}: {what}, above {hi:g} s: is it in milliseconds? Times must be in seconds")
    if step < lo:
        raise TrialError(f"{path}: {what}, below {lo:g} s: are the times in seconds?")


def check_trial_arrays(t, q, qd, qdd, tau, joint_names: Sequence[str] | None = None) -> None:
    """Raise :class:`TrialError` naming the problem if trial arrays are inconsistent.

    Checks: ``t`` is 1-D and strictly increasing; ``q, qd, qdd, tau`` are 2-D with the
    same shape ``(len(t), n)``; ``joint_names`` has n entries; no NaN/inf anywhere
    (the first bad sample and joint are named).
    """
    t = np.asarray(t)
    if t.ndim != 1 or t.size < 2:
        raise TrialError(f"t must be a 1-D array of at least 2 samples, got shape {t.shape}")
    arrays = {"q": q, "qd": qd, "qdd": qdd, "tau": tau}
    shape = None
    for name, a in arrays.items():
        a = np.asarray(a)
        if a.ndim != 2:
            raise TrialError(f"{name} must be 2-D (samples, joints), got shape {a.shape}")
        if a.shape[0] != t.shape[0]:
            raise TrialError(
                f"mismatched lengths: {name} has {a.shape[0]} samples but t has {t.shape[0]}")
        if shape is None:
            shape = a.shape
        elif a.shape != shape:
            raise TrialError(f"mismatched shapes: {name} is {a.shape}, q is {shape}")
    n = shape[1]
    if joint_names is not None and len(joint_names) != n:
        raise TrialError(f"{len(joint_names)} joint names for {n} joint columns")
    for name, a in {"t": t, **arrays}.items():
        a = np.asarray(a, dtype=float)
        bad = ~np.isfinite(a)
        if bad.any():
            idx = np.argwhere(bad)[0]
            where = f"sample {idx[0]}" + (
                f", joint {joint_names[idx[1]] if joint_names else idx[1]}" if a.ndim == 2 else "")
            raise TrialError(f"{name} has {int(bad.sum())} NaN/inf value(s); first at {where}")
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise TrialError(f"t must be strictly increasing; t[{k + 1}] = {t[k + 1]} <= t[{k}] = {t[k]}")


# --------------------------------------------------------------------------------------
# The trial model
# --------------------------------------------------------------------------------------

def _resolve_path(model: str | Path | None) -> Path:
    if model is None:
        from assets import model_path

        return model_path("arm_torque")
    path = Path(model)
    if not path.is_file():
        raise TrialError(f"model file not found: {path}")
    return path


def trial_spec(
    model: str | Path | None = None,
    *,
    dt: float = DEFAULT_DT,
    integrator: str = "RK4",
    slide_positions: dict[str, float] | None = None,
) -> tuple[mujoco.MjSpec, Path]:
    """The edits behind :func:`trial_model`, before compiling: slide joints (the fingers)
    welded, their equalities and actuators removed, keyframes dropped, contacts off.

    Returns the edited ``MjSpec`` (e.g. to write the same model as MJCF for another
    library) and the resolved MJCF path. Raises :class:`TrialError` as ``trial_model``.
    """
    path = _resolve_path(model)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with the parser message
        raise TrialError(f"cannot load MJCF {path}: {exc}") from None

    slide_positions = dict(slide_positions or {})
    removed: set[str] = set()
    for j in list(spec.joints):
        if j.type == mujoco.mjtJoint.mjJNT_SLIDE:
            offset = float(slide_positions.pop(j.name, 0.0))
            if offset:
                # Welding at q = offset: move the body along the joint axis (body frame).
                body = j.parent
                body.pos = np.asarray(body.pos) + offset * np.asarray(j.axis) / np.linalg.norm(j.axis)
            removed.add(j.name)
            spec.delete(j)
        elif j.type != mujoco.mjtJoint.mjJNT_HINGE:
            raise TrialError(
                f"{path}: joint {j.name!r} is a {j.type.name}; trials support hinge chains "
                "(slide joints, e.g. fingers, are welded)")
    if slide_positions:
        raise TrialError(f"slide_positions names unknown slide joints: {sorted(slide_positions)}")
    for e in list(spec.equalities):
        if e.name1 in removed or e.name2 in removed:
            spec.delete(e)
    for a in list(spec.actuators):
        if a.target in removed:
            spec.delete(a)
    # Keyframes refer to the old qpos size.
    for k in list(spec.keys):
        spec.delete(k)
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    spec.option.timestep = float(dt)
    try:
        spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
    except AttributeError:
        raise TrialError(f"unknown MuJoCo integrator {integrator!r}") from None
    return spec, path


def trial_model(
    model: str | Path | None = None,
    *,
    dt: float = DEFAULT_DT,
    integrator: str = "RK4",
    slide_positions: dict[str, float] | None = None,
    damping: Sequence[float] | None = None,
    frictionloss: Sequence[float] | None = None,
) -> mujoco.MjModel:
    """Compile the torque-actuated MJCF as a fingers-welded, contact-free trial model.

    Args:
        model: path of a torque-actuated MJCF (default: the shipped ``arm_torque``).
        dt: timestep, s (the RK4 stability limit for the vx300s wrist is ~1.5 ms).
        integrator: MuJoCo integrator name (``"RK4"``, ``"Euler"``, ``"implicitfast"``...).
        slide_positions: weld each named slide joint at this position (m) instead of
            its reference position (``qpos0``, which is what the EOM assumes by default).
        damping, frictionloss: optional overrides of the kept joints' values (length n).

    Returns:
        An ``MjModel`` whose joints are exactly the hinge joints, each driven by one
        direct-torque motor, contacts disabled (the EOM has none).

    Raises:
        TrialError: the file is missing or not a serial hinge chain with one torque motor
            per hinge (the message names the joint/actuator).
    """
    spec, path = trial_spec(model, dt=dt, integrator=integrator, slide_positions=slide_positions)
    try:
        m = spec.compile()
    except Exception as exc:
        raise TrialError(f"{path}: the fingers-welded trial model does not compile: {exc}") from None

    if m.njnt == 0:
        raise TrialError(f"{path}: no hinge joints")
    # One direct torque motor per hinge.
    act_of = {}
    for i in range(m.nu):
        if m.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT:
            raise TrialError(f"{path}: actuator {m.actuator(i).name!r} does not act on a joint")
        if (m.actuator_gaintype[i] != mujoco.mjtGain.mjGAIN_FIXED
                or m.actuator_biastype[i] != mujoco.mjtBias.mjBIAS_NONE
                or m.actuator_dyntype[i] != mujoco.mjtDyn.mjDYN_NONE):
            raise TrialError(
                f"{path}: actuator {m.actuator(i).name!r} is not a direct torque motor "
                "(servo or filtered actuator); use a torque-actuated MJCF such as "
                "assets.model_path('arm_torque')")
        act_of.setdefault(int(m.actuator_trnid[i, 0]), []).append(i)
    for j in range(m.njnt):
        if len(act_of.get(j, [])) != 1:
            raise TrialError(
                f"{path}: joint {m.joint(j).name!r} has {len(act_of.get(j, []))} torque motors "
                "(need exactly one)")
    for name, values, arr in (("damping", damping, m.dof_damping),
                              ("frictionloss", frictionloss, m.dof_frictionloss)):
        if values is not None:
            values = np.asarray(values, dtype=float)
            if values.shape != (m.nv,):
                raise TrialError(f"{name} needs {m.nv} values, got shape {values.shape}")
            arr[:] = values
    return m


def joint_names(m: mujoco.MjModel) -> list[str]:
    return [m.joint(j).name for j in range(m.njnt)]


def truth_friction(m: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Ground truth read from the model: ``damping`` (N·m·s/rad), ``frictionloss`` (N·m), (n,)."""
    return {"damping": m.dof_damping.copy(), "frictionloss": m.dof_frictionloss.copy()}


def _actuator_matrix(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per joint: actuator index, gear, and torque range (n, 2) in joint torque units."""
    idx = np.empty(m.njnt, dtype=int)
    for i in range(m.nu):
        idx[m.actuator_trnid[i, 0]] = i
    gear = m.actuator_gear[idx, 0].copy()
    lo, hi = m.actuator_ctrlrange[idx, 0] * gear, m.actuator_ctrlrange[idx, 1] * gear
    limited = m.actuator_ctrllimited[idx].astype(bool)
    rng = np.where(limited[:, None], np.sort(np.stack([lo, hi], 1), axis=1),
                   np.array([-np.inf, np.inf]))
    return idx, gear, rng


# --------------------------------------------------------------------------------------
# Excitation
# --------------------------------------------------------------------------------------

@dataclass
class Excitation:
    """Sum-of-sines joint reference ``q_ref(t) = c + w(t) Σ_k a_k sin(2π f_k t + φ_k)``.

    ``w`` is a smooth 0→1 ramp over ``ramp`` seconds so the reference starts at rest at
    ``c``. Shapes: ``center (n,)``, ``amps (n, K)`` rad, ``freqs (K,)`` Hz, ``phases (n, K)``.
    """

    center: np.ndarray
    amps: np.ndarray
    freqs: np.ndarray
    phases: np.ndarray
    ramp: float = 0.5

    def reference(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd references at times ``t`` (N,), each (N, n)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        w = 2 * np.pi * self.freqs  # (K,)
        arg = w[None, None, :] * t[:, None, None] + self.phases[None]  # (N, n, K)
        s = np.sum(self.amps * np.sin(arg), -1)
        sd = np.sum(self.amps * w * np.cos(arg), -1)
        sdd = -np.sum(self.amps * w**2 * np.sin(arg), -1)
        # Quintic smoothstep ramp: w(0)=0, w'(0)=w''(0)=0, w(T)=1.
        x = np.clip(t / self.ramp, 0, 1) if self.ramp > 0 else np.ones_like(t)
        r = x**3 * (10 - 15 * x + 6 * x**2)
        rd = np.where((x > 0) & (x < 1), 30 * x**2 * (1 - x) ** 2 / max(self.ramp, 1e-12), 0)
        rdd = np.where((x > 0) & (x < 1), 60 * x * (1 - x) * (1 - 2 * x) / max(self.ramp, 1e-12) ** 2, 0)
        q = self.center + r[:, None] * s
        qd = r[:, None] * sd + rd[:, None] * s
        qdd = r[:, None] * sdd + 2 * rd[:, None] * sd + rdd[:, None] * s
        return q, qd, qdd


def make_excitation(
    lower: np.ndarray,
    upper: np.ndarray,
    seed: int = 0,
    *,
    duration: float = 10.0,
    n_sines: int = 4,
    base_freq: float = 0.15,
    max_span: float = 1.4,
    max_speed: float = 2.5,
    margin: float = 0.2,
    names: Sequence[str] | None = None,
) -> Excitation:
    """Seeded sum-of-sines excitation inside ``[lower + margin, upper - margin]``.

    Every joint gets ``n_sines`` sines at distinct harmonics of ``base_freq`` (Hz, so the
    joints are not in lock-step) with random phases; amplitudes are scaled so the joint
    sweeps at most ``max_span`` rad and reaches at most ``max_speed`` rad/s, which gives
    both directions and a spread of speeds on every joint.

    Raises:
        TrialError: a joint range is too narrow for the margin (named).
    """
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    n = lower.shape[0]
    names = list(names) if names is not None else [f"joint{i}" for i in range(n)]
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(lower), lower, -np.pi) + margin
    hi = np.where(np.isfinite(upper), upper, np.pi) - margin
    for i in range(n):
        if hi[i] - lo[i] <= 0.1:
            raise TrialError(
                f"joint {names[i]!r}: range [{lower[i]:.3f}, {upper[i]:.3f}] rad is too narrow "
                f"for a {margin} rad margin")
    span = np.minimum(hi - lo, max_span)
    center = 0.5 * (lo + hi)
    # Harmonics: a random choice per joint from 1..12 times base_freq.
    harmonics = np.stack([np.sort(rng.choice(np.arange(1, 13), n_sines, replace=False))
                          for _ in range(n)])  # (n, K)
    # Frequencies shared as a (K,) vector per joint are simpler: use per-joint by folding
    # the harmonic into the amplitude/phase grid of all 12 harmonics.
    freqs = base_freq * np.arange(1, 13, dtype=float)
    amps = np.zeros((n, freqs.size))
    phases = rng.uniform(0, 2 * np.pi, (n, freqs.size))
    for i in range(n):
        h = harmonics[i] - 1
        amps[i, h] = rng.uniform(0.5, 1.0, n_sines) / harmonics[i] ** 0.5
    exc = Excitation(center, amps, freqs, phases)
    # Scale amplitudes to the span and the speed limit (measured on a dense grid).
    t = np.linspace(0, max(duration, 1.0 / base_freq), 4000)
    zero = Excitation(np.zeros(n), amps, freqs, phases, ramp=0.0)
    q, qd, _ = zero.reference(t)
    half = 0.5 * span
    peak_q = np.max(np.abs(q), 0)
    peak_v = np.max(np.abs(qd), 0)
    scale = np.minimum(half / peak_q, max_speed / peak_v)
    exc.amps = amps * scale[:, None]
    check_reference_limits(exc, lower, upper, duration, names)
    return exc


def check_reference_limits(exc: Excitation, lower, upper, duration: float,
                           names: Sequence[str]) -> None:
    """Raise :class:`TrialError` if the reference leaves ``[lower, upper]`` in ``[0, duration]``."""
    t = np.linspace(0, duration, max(int(duration * 500), 10))
    q, _, _ = exc.reference(t)
    for i, name in enumerate(names):
        lo, hi = q[:, i].min(), q[:, i].max()
        if lo < lower[i] or hi > upper[i]:
            raise TrialError(
                f"excitation for joint {name!r} leaves its limits: reference spans "
                f"[{lo:.3f}, {hi:.3f}] rad, range is [{lower[i]:.3f}, {upper[i]:.3f}] rad")


def _limits(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    limited = m.jnt_limited.astype(bool)
    lower = np.where(limited, m.jnt_range[:, 0], -np.inf)
    upper = np.where(limited, m.jnt_range[:, 1], np.inf)
    return lower, upper


def _check_in_limits(m: mujoco.MjModel, q: np.ndarray, t: np.ndarray) -> None:
    lower, upper = _limits(m)
    bad = (q < lower) | (q > upper)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise TrialError(
            f"trial leaves the limits of joint {m.joint(int(j)).name!r} at t = {t[k]:.3f} s: "
            f"q = {q[k, j]:.4f} rad, range [{lower[j]:.4f}, {upper[j]:.4f}] rad")


def _record(m: mujoco.MjModel, d: mujoco.MjData, steps: int, torque_fn, meta: dict,
            progress: bool = False) -> Trial:
    n = m.nv
    idx, gear, trange = _actuator_matrix(m)
    t = np.arange(steps) * m.opt.timestep
    q = np.empty((steps, n))
    qd = np.empty((steps, n))
    qdd = np.empty((steps, n))
    tau = np.empty((steps, n))
    it = range(steps)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="MuJoCo trial", unit="step", leave=False)
    for k in it:
        mujoco.mj_forward(m, d)  # qacc at this state (ctrl from the previous step is overwritten below)
        cmd = torque_fn(k, d)
        d.ctrl[idx] = np.clip(cmd, trange[:, 0], trange[:, 1]) / gear
        mujoco.mj_forward(m, d)
        q[k] = d.qpos
        qd[k] = d.qvel
        qdd[k] = d.qacc
        tau[k] = d.qfrc_actuator
        mujoco.mj_step(m, d)
    if not np.all(np.isfinite(q)):
        raise TrialError("MuJoCo trial diverged (NaN state); reduce dt or the torques")
    _check_in_limits(m, q, t)
    return Trial(t, q, qd, qdd, tau, joint_names(m), float(m.opt.timestep), meta)


def excitation_trial(
    m: mujoco.MjModel,
    seed: int = 0,
    duration: float = 10.0,
    *,
    bandwidth_hz: float = 5.0,
    min_stiffness: float = 20.0,
    progress: bool = False,
    **excitation_kw,
) -> tuple[Trial, Excitation]:
    """Track a seeded excitation with a computed-torque PD loop and record the trial.

    The controller uses MuJoCo's own mass matrix and bias (like a robot's model-based
    controller) but knows nothing of friction; the applied, clamped torques are recorded.
    Its stiffness is ``M (2π bandwidth_hz)²`` with a per-joint floor of ``min_stiffness``
    N·m/rad, so that light joints with heavy damping (the wrist) still follow the
    reference; the physical damping keeps that stiff loop stable at ``dt``.

    Returns:
        (trial, excitation). Raises :class:`TrialError` if the motion leaves a joint limit.
    """
    lower, upper = _limits(m)
    exc = make_excitation(lower, upper, seed, duration=duration, names=joint_names(m),
                          **excitation_kw)
    steps = int(round(duration / m.opt.timestep)) + 1
    tt = np.arange(steps) * m.opt.timestep
    qr, qdr, qddr = exc.reference(tt)
    wn = 2 * np.pi * bandwidth_hz
    kp, kd = wn**2, 2 * 0.8 * wn
    M = np.zeros((m.nv, m.nv))
    d = mujoco.MjData(m)
    d.qpos[:] = qr[0]
    d.qvel[:] = qdr[0]

    def control(k: int, d: mujoco.MjData) -> np.ndarray:
        mujoco.mj_fullM(m, d, M)
        e = qr[k] - d.qpos
        a = qddr[k] + kp * e + kd * (qdr[k] - d.qvel)
        floor = np.maximum(min_stiffness - kp * np.diag(M), 0.0)
        return M @ a + d.qfrc_bias + floor * e

    meta = {"kind": "excitation", "seed": int(seed), "duration": float(duration)}
    return _record(m, d, steps, control, meta, progress), exc


def torque_trial(
    m: mujoco.MjModel,
    tau: np.ndarray,
    q0: np.ndarray,
    qd0: np.ndarray | None = None,
    *,
    feedback=None,
    progress: bool = False,
) -> Trial:
    """Apply a torque sequence (zero-order hold per step) and record the trial.

    Args:
        tau: (N, n) joint torques, N·m; sample k acts over ``[k dt, (k+1) dt)``.
        q0, qd0: (n,) initial state.
        feedback: optional ``feedback(k, q, qd) -> (n,)`` added to ``tau[k]`` (the same
            digital-controller convention as :func:`dynamics.identification.simulate.simulate_fixed`);
            None = open loop.
    """
    tau = np.asarray(tau, dtype=float)
    if tau.ndim != 2 or tau.shape[1] != m.nv:
        raise TrialError(f"tau must have shape (N, {m.nv}), got {tau.shape}")
    if not np.all(np.isfinite(tau)):
        raise TrialError(f"tau has NaN/inf at sample {int(np.argwhere(~np.isfinite(tau))[0, 0])}")
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(q0, dtype=float)
    d.qvel[:] = 0.0 if qd0 is None else np.asarray(qd0, dtype=float)
    if feedback is None:
        fn, kind = (lambda k, d: tau[k]), "open-loop"
    else:
        fn, kind = (lambda k, d: tau[k] + feedback(k, d.qpos.copy(), d.qvel.copy())), "closed-loop"
    return _record(m, d, tau.shape[0], fn, {"kind": kind}, progress)


def torque_limits(m: mujoco.MjModel) -> np.ndarray:
    """(n, 2) joint torque range of each joint's motor, N·m (±inf if unlimited)."""
    return _actuator_matrix(m)[2]
