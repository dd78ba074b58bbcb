"""``identify`` end to end: load a log, identify, write the model, validate on a held-out log.

:func:`run_identification` is what ``python -m dynamics identify`` runs (the CLI only parses
and checks paths); it returns the JSON document. The fit itself is
:func:`dynamics.identification.inertial_id.identify`; the model file :func:`dynamics.identification.identified_model.write_model`.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from .friction import get_model
from .trials import Trial, TrialError, joint_names, trial_model

__all__ = ["load_log", "check_log", "nominal_regressor", "run_identification", "result_doc", "open_loop_runs",
           "MIN_LOG_S", "Q_RANGE_MARGIN", "INERTIAL_BYTES_PER_SAMPLE", "available_memory"]

#: Shortest log ``identify`` takes, s: the fit's filter drops 2/f_c at each end (2 s at its
#: lowest cutoff, 1 Hz) and its cutoff rule reads the spectrum of the motion in between.
MIN_LOG_S = 5.0
#: How far (rad) a logged position may lie outside the model's joint range: encoders read a
#: little past the file's limits on a real arm; much further, the log is in other units or
#: another joint order.
Q_RANGE_MARGIN = 0.2
#: Peak memory of ``--inertial`` per log sample, bytes: its (N, 6, 60) regressor, filtered, and
#: the design matrices (measured: 2.07 GB at 150 000 samples, 0.3 GB of it the process itself).
INERTIAL_BYTES_PER_SAMPLE = 12_000


def available_memory() -> float | None:
    """Bytes the kernel reports as available (``MemAvailable``), None where it does not say."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def load_log(path: str | Path, joint_names: list[str]) -> Trial:
    """The log through the project's one loader, its joints checked against the model's."""
    tr = Trial.load(path)
    if tr.n != len(joint_names):
        raise TrialError(f"{path}: 'q' has {tr.n} joint columns but the model has {len(joint_names)} "
                         f"hinge joints {joint_names}")
    generic = all(n == f"joint{i}" for i, n in enumerate(tr.joint_names))
    if not generic and list(tr.joint_names) != list(joint_names):
        raise TrialError(f"{path}: 'joint_names' {list(tr.joint_names)} do not match the model's "
                         f"{joint_names} (same joints, same order)")
    return tr


def check_log(tr: Trial, path: str | Path, m, joint_names: list[str]) -> None:
    """Refuse a log ``identify`` cannot fit (raises :class:`TrialError` naming file, field, joint, value).

    Checks: at least :data:`MIN_LOG_S` s; ``q`` inside each limited joint's range of the
    trial model ``m`` within :data:`Q_RANGE_MARGIN` rad (a hint when it fits in degrees);
    ``tau`` not constant on any joint (an unconnected or unscaled torque channel).
    """
    t = tr.t
    span = float(t[-1] - t[0])
    if span < MIN_LOG_S:
        need = int(np.ceil(MIN_LOG_S / tr.dt)) + 1
        raise TrialError(f"{path}: 't' spans {span:.3g} s ({len(t)} samples); identify needs a log of at least "
                         f"{MIN_LOG_S:g} s ({need} samples at its {1000 * tr.dt:.3g} ms step)")
    for i, name in enumerate(joint_names):
        jid = m.joint(name).id
        q = tr.q[:, i]
        if m.jnt_limited[jid]:
            lo, hi = (float(v) for v in m.jnt_range[jid])
            out = (q < lo - Q_RANGE_MARGIN) | (q > hi + Q_RANGE_MARGIN)
            if out.any():
                k = int(np.argmax(out))
                deg = np.deg2rad(tr.q)
                hint = ""
                ranges = [m.jnt_range[m.joint(n).id] for n in joint_names]
                # Degrees: beyond a full turn somewhere (no joint here turns that far), and inside
                # every range once converted (a single glitch also fits once converted: no hint).
                if np.abs(tr.q).max() > 2 * np.pi and all(
                        (deg[:, j] >= r[0] - Q_RANGE_MARGIN).all() and (deg[:, j] <= r[1] + Q_RANGE_MARGIN).all()
                        for j, r in enumerate(ranges)):
                    hint = "; the log fits the ranges in degrees: store q in radians (numpy.deg2rad)"
                raise TrialError(f"{path}: 'q' of joint {name!r} is {float(q[k]):.4g} at sample {k}, outside its "
                                 f"range [{lo:.4g}, {hi:.4g}] rad by more than {Q_RANGE_MARGIN:g} rad{hint}")
        tau = tr.tau[:, i]
        if float(np.ptp(tau)) == 0.0:
            raise TrialError(f"{path}: 'tau' of joint {name!r} is constant ({float(tau[0]):.4g} N·m in all "
                             f"{len(tau)} samples): no torque signal to fit (a channel not logged or not scaled?)")


def nominal_regressor(model: str | Path | None):
    """(trial model, regressor) of the nominal MJCF (fingers welded as in the trials)."""
    from dynamics.eom.chain import extract_chain
    from .regressor import Regressor

    m = trial_model(model)
    return m, Regressor(extract_chain(m))


def result_doc(ident, reg) -> dict:
    """The identification part of the JSON document (see docs/identify.md)."""
    from .log_filter import GAP_FACTOR

    model = ident.model
    joints = {}
    for i, name in enumerate(ident.joint_names):
        e = {"damping": float(ident.damping()[i]), "frictionloss": float(ident.frictionloss()[i])}
        for j, pn in enumerate(model.param_names):
            e[pn] = float(ident.friction[i, j])
            e[f"{pn}_std"] = float(ident.friction_std[i, j])
        joints[name] = e
    doc = {"friction_model": model.name, "inertial": ident.inertial, "joints": joints,
           "condition_number": ident.condition_number, "delay_s": ident.delay,
           "filter": {"cutoff_hz": ident.cutoff_hz, "excitation_hz": ident.excitation_hz,
                      "rule": "cutoff = 3 x the frequency below which 99.5 % of the joint-position "
                              "power lies (max over joints), clipped to [1 Hz, 0.2 fs]; Butterworth "
                              "order 4, filtfilt"},
           "residual_rms_per_joint": dict(zip(ident.joint_names, ident.sigma.tolist())),
           "rows_used": ident.info.get("rows"), "v_band_rad_s": ident.info.get("v_band"),
           "rows_per_joint": dict(zip(ident.joint_names, ident.info.get("rows_per_joint", []))),
           "segments": {"count": sum(s["used"] for s in ident.info.get("segments", [])),
                        "of": len(ident.info.get("segments", [])), "list": ident.info.get("segments", []),
                        "gaps_s": ident.info.get("gaps_s", []),
                        "rule": f"the log is split where a step of t exceeds {GAP_FACTOR:g} x its median step "
                                "(log_filter.GAP_FACTOR); each segment is resampled and filtered on its own, "
                                "a segment too short for the filter's edges is not used"}}
    from .inertial_id import recommended_duration

    rec = recommended_duration(ident)
    doc["recommended_duration_s"] = rec.pop("recommended_duration_s")
    doc["log_length"] = {**rec, "rule": "std falls as 1/sqrt(duration): the length at which every joint's "
                                        "damping and frictionloss would have a std of at most goal x its "
                                        "value; parameters whose value is not above one std (at the bound 0) "
                                        "are listed in 'unresolved' and left out (rel_std -1)"}
    if ident.inertial:
        from .regressor import NP, PARAM_NAMES, params_to_inertial

        doc["base_parameters"] = {
            "count": len(ident.base.ind), "of": len(ident.pi),
            "names": ident.base.describe(), "values": ident.beta.tolist(),
            "std": ident.beta_std.tolist(), "physical_values": ident.beta_physical.tolist()}
        links = {}
        for i, name in enumerate(ident.joint_names):
            p = ident.pi[NP * i:NP * (i + 1)]
            mass, com, I = params_to_inertial(p)
            links[name] = {"params": dict(zip(PARAM_NAMES, p.tolist())), "mass": mass,
                           "com": com.tolist(), "inertia_com": I.tolist(),
                           "nominal_mass": float(reg.nominal[NP * i])}
        doc["links"] = links
        doc["physical_consistency"] = ident.info.get("physical")
    return doc


def open_loop_runs(model_xml, p: dict, held: Trial, *, duration: float = 5.0) -> dict:
    """Open-loop runs of ``model_xml`` on a held-out log: ``{"tau": ..., "tau_cmd": ...}``.

    ``p`` is :func:`~dynamics.identification.inertial_id.validation_states` of ``held`` (its
    filtered grid, states and delay-corrected torques): ``tau`` drives the run with those;
    ``tau_cmd`` (only if the log has it) with the logged command at the log's own times.
    """
    from .identified_model import open_loop_error

    out = {"tau": open_loop_error(model_xml, p["t"], p["q"], p["qd"], p["tau"], duration=duration)}
    if held.tau_cmd is not None:
        out["tau_cmd"] = open_loop_error(model_xml, p["t"], p["q"], p["qd"], held.tau_cmd, duration=duration,
                                         tau_t=held.t)
    return out


def run_identification(*, model: str | Path | None, data: str | Path, friction: str = "coulomb-viscous",
                       inertial: bool = False, delay: float | str = "auto", cutoff: float | None = None,
                       v_band: float | None = None, validate: str | Path | None = None,
                       write_model: str | Path | None = None, plot: str | Path | None = None,
                       open_loop_s: float = 5.0, regressor=None) -> dict:
    """Identify from ``data``; optionally write the MJCF and validate on ``validate``.

    Returns the JSON document (plain data; arrays as lists). Raises :class:`TrialError` on
    bad input (named file and field).
    """
    from .identified_model import write_model as _write
    from .inertial_id import DEFAULT_V_BAND, check_band_rows, identify, predict, validation_states

    t0 = time.perf_counter()
    band = DEFAULT_V_BAND if v_band is None else float(v_band)
    if not (np.isfinite(band) and band >= 0):
        raise TrialError(f"v_band must be a finite speed >= 0 rad/s, got {v_band!r}")
    fm = get_model(friction)
    # The logs are checked against the model's joints before the regressor is built.
    m = trial_model(model)
    names = joint_names(m)
    tr = load_log(data, names)
    check_log(tr, data, m, names)
    # The loader's q̇ (logged, or differences of q) before any filtering: a band above the log's
    # speeds is refused here, in milliseconds, not after the fit.
    try:
        check_band_rows(tr.qd, band, names, where=f"{data}: with --v-band {band:g}, ")
    except ValueError as exc:
        raise TrialError(str(exc)) from None
    held = load_log(validate, names) if validate is not None else None
    if held is not None:
        check_log(held, validate, m, names)
    need = INERTIAL_BYTES_PER_SAMPLE * len(tr)
    avail = available_memory() if inertial else None  # only the inertial fit holds the regressor
    if avail is not None and need > avail:
        raise TrialError(f"{data}: --inertial on {len(tr)} samples needs about {need / 1e9:.1f} GB "
                         f"({INERTIAL_BYTES_PER_SAMPLE / 1e3:.0f} kB per sample for its (N, 6, 60) regressor), "
                         f"{avail / 1e9:.1f} GB available: fit a shorter part of the log, or drop --inertial "
                         "(the friction-only fit holds no regressor of that size)")
    reg = regressor or nominal_regressor(model)[1]
    if list(reg.joint_names) != names:
        raise TrialError(f"the regressor's joints {list(reg.joint_names)} differ from the model's {names}")
    try:
        ident = identify(tr.t, tr.q, tr.tau, reg, fm, inertial=inertial, delay=delay, cutoff=cutoff, v_band=band)
    except TrialError:
        raise
    except ValueError as exc:  # the filter's and the fit's checks know no file name
        raise TrialError(f"{data}: {exc}") from None
    doc = {"model": str(model or "arm_torque"), "data": str(data), **result_doc(ident, reg),
           "identify_wall_s": ident.info["wall_s"]}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(write_model) if write_model else Path(tmp) / "identified.xml"
        minfo = _write(model, reg.joint_names, ident.pi if inertial else None, ident.damping(),
                       ident.frictionloss(), out)
        if write_model:
            doc["written_model"] = {"path": str(out), **minfo}
        elif minfo["warnings"]:
            doc["model_warnings"] = minfo["warnings"]
        if held is not None:
            p = predict(ident, reg, held.t, held.q, held.tau)
            states = validation_states(held.t, held.q, held.tau, delay=ident.delay)
            runs = open_loop_runs(out, states, held, duration=open_loop_s)
            ol = runs["tau_cmd"] if "tau_cmd" in runs else runs["tau"]
            doc["validation"] = {
                "data": str(validate),
                "torque_nrmse": {"per_joint": dict(zip(reg.joint_names, p["nrmse"].tolist())),
                                 "overall": p["nrmse_overall"]},
                "max_abs_dq_rad": ol["max_abs_dq_rad"],
                "max_abs_dq_per_joint": dict(zip(reg.joint_names, ol["per_joint"].tolist())),
                "open_loop_torque": "tau_cmd" if "tau_cmd" in runs else "tau",
                "open_loop": {k: {"max_abs_dq_rad": r["max_abs_dq_rad"],
                                  "max_abs_dq_per_joint": dict(zip(reg.joint_names, r["per_joint"].tolist())),
                                  "diverged": r["diverged"]} for k, r in runs.items()},
                "open_loop_s": ol["duration_s"], "open_loop_diverged": ol["diverged"],
                "state_cutoff_hz": states["cutoff_hz"],
                "note": "torques compared after the identification's filter and delay; the open-loop "
                        "runs start from the held-out log's first state by the validation's state filter "
                        "(state_cutoff_hz) and are compared with its states; 'tau': driven by its "
                        "filtered measured torques; 'tau_cmd' (when the log holds it): by its commanded "
                        "torques as logged. max_abs_dq_rad is the tau_cmd run when there is one (the "
                        "measured torque's noise drifts the robot's own model as far: docs/identify.md)"}
            if plot:
                from .identify_report import plot_validation

                doc["validation"]["plot"] = str(plot_validation(
                    p, ol, reg.joint_names, plot, title=f"held-out: {Path(validate).name}, "
                                                        f"{fm.name}{' + inertia' if inertial else ''}",
                    driven_by="commanded torque" if "tau_cmd" in runs else "measured torque"))
    doc["wall_s"] = time.perf_counter() - t0
    return doc
