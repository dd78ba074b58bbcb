"""The identified model as an MJCF, and its open-loop check against a held-out log.

:func:`write_model` copies the nominal MJCF and replaces, for each joint's link, the inertial
of the joint's own body so that the link's lumped parameters (the body plus everything
welded to it in the trial model, e.g. the fingers) equal the identified ones: the other
welded bodies keep their nominal inertials, and their nominal share is subtracted. Joint
``damping`` and ``frictionloss`` become the identified viscous slope and Coulomb level
(MuJoCo's friction is Coulomb + viscous: a Stribeck fit writes F_c, an asymmetric fit the
mean of its two directions). The file loads in MuJoCo, the EOM (:func:`dynamics.derive_eom`)
and the envs like the nominal one.

:func:`open_loop_error` drives the identified model in MuJoCo (RK4, 1 ms) from the held-out
log's first filtered state with the log's filtered, delay-corrected torques, and returns
the largest joint error over ``duration`` seconds. A log that holds the commanded torque
(``tau_cmd``) drives a second run with it: the measured torque carries the sensor's noise
(σ = 1 % of the limit here), which integrates into a position error of its own that no model
can remove; the command carries none (see docs/identify.md).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from .regressor import NP, link_params, params_to_inertial
from .trials import TrialError, trial_model

__all__ = ["write_model", "open_loop_error", "body_params_in_link"]


def body_params_in_link(m: mujoco.MjModel, link_body: str) -> dict[str, np.ndarray]:
    """Nominal 10-parameter vectors of the bodies welded into ``link_body``'s link, in its frame.

    ``m`` is a trial model (fingers welded) at its reference configuration; returns
    ``{body name: (10,)}`` for every body whose nearest jointed ancestor is ``link_body``.
    """
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    lb = m.body(link_body).id
    R, p = d.xmat[lb].reshape(3, 3), d.xpos[lb]
    out = {}
    for b in range(1, m.nbody):
        a = b
        while a > 0 and m.body_jntnum[a] == 0:
            a = m.body_parentid[a]
        if a != lb or b == lb or m.body_mass[b] <= 0:
            continue
        Ri = d.ximat[b].reshape(3, 3)
        I = R.T @ Ri @ np.diag(m.body_inertia[b]) @ Ri.T @ R
        out[m.body(b).name] = link_params(float(m.body_mass[b]), R.T @ (d.xipos[b] - p), I)
    return out


def write_model(nominal: str | Path | None, joint_names: list[str], pi: np.ndarray | None,
                damping: np.ndarray, frictionloss: np.ndarray, out: str | Path) -> dict:
    """Write the identified MJCF to ``out``; returns per-link details (and warnings).

    ``pi`` (10 n,) identified link parameters (None: keep the nominal inertials);
    ``damping``, ``frictionloss`` (n,).
    """
    from outputs import write_text_atomic

    from .trials import _resolve_path

    path = _resolve_path(nominal)
    spec = mujoco.MjSpec.from_file(str(path))
    mt = trial_model(path)
    info: dict = {"links": {}, "warnings": []}
    damping, frictionloss = np.array(damping, float), np.array(frictionloss, float)
    for what, v in (("damping", damping), ("frictionloss", frictionloss)):
        for i in np.flatnonzero(~np.isfinite(v)):  # no value to clamp to: nothing is written
            raise TrialError(f"identified {what} of joint {joint_names[i]!r} is {v[i]}; no model written")
        # The fits bound friction at 0; a negative value reaching here (an asymmetric mean, a
        # caller's own numbers) would make MuJoCo's joint a source of energy: written as 0.
        for i in np.flatnonzero(v < 0):
            info["warnings"].append(f"{joint_names[i]}: identified {what} {v[i]:.6g} is negative; written as 0")
            v[i] = 0.0
    for i, name in enumerate(joint_names):
        jt = spec.joint(name)
        if jt is None:
            raise TrialError(f"{path}: no joint {name!r} to write")
        jt.damping = np.concatenate([[float(damping[i])], np.asarray(jt.damping)[1:]])
        jt.frictionloss = float(frictionloss[i])
        if pi is None:
            continue
        body_id = int(mt.jnt_bodyid[mt.joint(name).id])
        body = mt.body(body_id).name
        others = body_params_in_link(mt, body)
        own = pi[NP * i:NP * (i + 1)] - sum(others.values(), np.zeros(NP))
        mass, com, I = params_to_inertial(own)
        w, V = np.linalg.eigh(0.5 * (I + I.T))
        if mass <= 0 or w.min() <= 0:
            info["warnings"].append(f"link {name!r}: body {body!r} after subtracting its welded bodies "
                                    f"has mass {mass:.4g} kg, inertia eigenvalues {w.tolist()}; clipped")
            mass = max(mass, 1e-4)
            w = np.maximum(w, 1e-8)
        # A boundary solution (a rod- or plate-like pseudo-inertia) meets A + B = C only to
        # rounding; MuJoCo refuses A + B < C, so add the deficit (and 1e-4 of the trace) to all.
        deficit = max(0.0, float(np.max(2 * w - w.sum())))
        w = w + deficit + 1e-4 * w.sum()  # (the file keeps 6 digits: a smaller margin rounds away)
        if np.linalg.det(V) < 0:
            V[:, 0] = -V[:, 0]
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, V.ravel())
        sb = spec.body(body)
        sb.mass, sb.ipos, sb.iquat, sb.inertia = float(mass), com, quat, w
        sb.fullinertia = np.full(6, np.nan)
        sb.explicitinertial = True
        info["links"][name] = {"body": body, "mass": float(mass), "com": com.tolist(),
                               "inertia_principal": w.tolist(), "welded": sorted(others)}
    out = Path(out)
    xml = spec.to_xml()
    mujoco.MjModel.from_xml_string(xml)  # refuse to write a file MuJoCo would not load
    write_text_atomic(out, xml)  # complete or absent: a full disk leaves no half model
    return info


def open_loop_error(model_xml: str | Path, t: np.ndarray, q: np.ndarray, qd: np.ndarray,
                    tau: np.ndarray, duration: float = 5.0, dt: float = 0.001,
                    tau_t: np.ndarray | None = None) -> dict:
    """Open-loop MuJoCo run of ``model_xml`` (trial model: fingers welded, contacts off).

    ``t`` (N,) uniform times, ``q``, ``qd`` (N, n) the filtered held-out log; the run starts
    at ``q[0], qd[0]`` at ``t[0]`` and applies ``tau`` (linear interpolation, held per 1 ms
    step), sampled at ``tau_t`` (M,) s (default: ``t``; e.g. a log's raw times for its
    ``tau_cmd``).
    Returns ``max_abs_dq_rad`` (overall; inf if the model is unstable), ``per_joint`` (n,), ``t``,
    ``q_sim`` (M, n), ``q``, ``diverged`` (MuJoCo's warning, or None).
    """
    m = trial_model(model_xml, dt=dt)
    t_abs = np.asarray(t, float)
    tt = t_abs if tau_t is None else np.asarray(tau_t, float)
    # Joint torques go in as applied forces; actuators (a servo model's position loops) are muted.
    m.actuator_gainprm[:] = 0.0
    m.actuator_biasprm[:] = 0.0
    d = mujoco.MjData(m)
    t = t_abs - t_abs[0]
    T = min(duration, t[-1])
    steps = int(round(T / dt))
    ts = np.arange(steps + 1) * dt
    tau_s = np.stack([np.interp(ts, tt - t_abs[0], tau[:, i]) for i in range(tau.shape[1])], 1)
    d.qpos[:], d.qvel[:] = q[0], qd[0]
    qs = np.full((steps + 1, m.nv), np.inf)
    # MuJoCo's warning (an unstable model: it would reset the state and go on, and write
    # MUJOCO_LOG.TXT into the working folder) ends the run instead; the error is then inf.
    warnings: list[str] = []
    old = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(warnings.append)
    try:
        for k in range(steps + 1):
            qs[k] = d.qpos
            d.qfrc_applied[:] = tau_s[k]
            mujoco.mj_step(m, d)
            if warnings:
                break
    finally:
        mujoco.set_mju_user_warning(old)
    sel = t <= T + 1e-9
    q_sim = np.stack([np.interp(t[sel], ts, qs[:, i]) for i in range(m.nv)], 1)
    err = np.abs(q_sim - q[sel])
    err = np.where(np.isfinite(err), err, np.inf)
    per = err.max(0)
    return {"max_abs_dq_rad": float(per.max()), "per_joint": per, "t": t[sel], "q_sim": q_sim,
            "q": q[sel], "duration_s": float(T), "diverged": warnings[0] if warnings else None}
