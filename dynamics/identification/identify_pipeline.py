"""``identify`` end to end: load a log, identify, write the model, validate on a held-out log.

:func:`run_identification` is what ``python -m dynamics identify`` runs (the CLI only parses
and checks paths); it returns the JSON document. The fit itself is
:func:`dynamics.identification.inertial_id.identify`; the model file :func:`dynamics.identification.identified_model.write_model`.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path


from .friction import get_model
from .trials import Trial, TrialError, trial_model

__all__ = ["load_log", "nominal_regressor", "run_identification", "result_doc", "open_loop_runs"]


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


def nominal_regressor(model: str | Path | None):
    """(trial model, regressor) of the nominal MJCF (fingers welded as in the trials)."""
    from dynamics.eom.chain import extract_chain
    from .regressor import Regressor

    m = trial_model(model)
    return m, Regressor(extract_chain(m))


def result_doc(ident, reg) -> dict:
    """The identification part of the JSON document (see docs/identify.md)."""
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
           "rows_used": ident.info.get("rows"), "v_band_rad_s": ident.info.get("v_band")}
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
    from .inertial_id import DEFAULT_V_BAND, identify, predict, validation_states

    t0 = time.perf_counter()
    reg = regressor or nominal_regressor(model)[1]
    tr = load_log(data, reg.joint_names)
    held = load_log(validate, reg.joint_names) if validate is not None else None
    fm = get_model(friction)
    ident = identify(tr.t, tr.q, tr.tau, reg, fm, inertial=inertial, delay=delay, cutoff=cutoff,
                     v_band=DEFAULT_V_BAND if v_band is None else v_band)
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
