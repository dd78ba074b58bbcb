"""Friction models, identification (synthetic and MuJoCo truth), bad inputs, and the CLI."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from assets import model_path
from dynamics import derive_eom
from dynamics.cli import main as cli_main
from dynamics.identification.friction import MODELS, get_model, stable_width
from dynamics.identification.friction_experiment import compare_to_truth
from dynamics.identification.identify import ShootingProblem, fit_lsq, fit_nelder_mead, fit_pso, friction_residual
from dynamics.identification.simulate import min_inertia, simulate_fixed
from dynamics.identification.trials import (
    Trial,
    TrialError,
    excitation_trial,
    make_excitation,
    torque_trial,
    trial_model,
)

N = 6


@pytest.fixture(scope="module")
def model():
    return trial_model()


@pytest.fixture(scope="module")
def eom(model):
    return derive_eom(model)


@pytest.fixture(scope="module")
def excitation(model):
    trial, _ = excitation_trial(model, seed=0, duration=8.0)
    return trial


# ---------------------------------------------------------------------- models

def test_models_closed_forms_and_regressors():
    qd = np.array([[-2.0, -0.5, 0.3, 1.5]]).T @ np.ones((1, 3))  # (4, 3)
    cv = get_model("coulomb-viscous", 0.0)
    p = np.array([[1.0, 0.5], [2.0, 0.1], [0.3, 0.0]])
    np.testing.assert_allclose(cv.torque(qd, p), p[:, 0] * qd + p[:, 1] * np.sign(qd))
    asym = get_model("asymmetric", 0.0)
    pa = np.array([[1.0, 0.5, 2.0, 0.25]] * 3)
    expect = np.where(qd > 0, 1.0 * qd + 0.5, 2.0 * qd - 0.25)
    np.testing.assert_allclose(asym.torque(qd, pa), expect)
    st = get_model("stribeck", 0.0)
    ps = np.array([[0.5, 0.2, 0.6, 0.4]] * 3)
    lvl = 0.2 + 0.4 * np.exp(-((qd / 0.4) ** 2))
    np.testing.assert_allclose(st.torque(qd, ps), 0.5 * qd + lvl * np.sign(qd))
    # Linear models: regressor @ p reproduces the torque (smooth sign too).
    for name, pp in (("coulomb-viscous", p), ("asymmetric", pa)):
        mdl = get_model(name, 0.05)
        phi = mdl.regressor(qd)
        np.testing.assert_allclose(np.einsum("tjk,jk->tj", phi, pp), mdl.torque(qd, pp), atol=1e-14)
    # Per-joint widths, and the width formula.
    w = get_model("coulomb-viscous", np.array([0.0, 0.1, 1.0]))
    out = w.torque(np.full((1, 3), 0.1), np.array([[0, 1.0]] * 3))
    np.testing.assert_allclose(out[0], [1.0, np.tanh(1.0), np.tanh(0.1)])
    np.testing.assert_allclose(stable_width(np.array([0.1, 2.0]), np.array([0.001, 0.2]), 1e-3),
                               [0.1, 0.01])


def test_model_bad_inputs():
    with pytest.raises(ValueError, match="unknown friction model 'lugre'"):
        get_model("lugre")
    with pytest.raises(ValueError, match="v_eps"):
        get_model("stribeck", -1.0)
    with pytest.raises(ValueError, match=r"must have shape \(6, 4\)"):
        get_model("asymmetric").check_params(np.zeros((6, 2)), 6)
    with pytest.raises(ValueError, match="NaN"):
        get_model("coulomb-viscous").check_params(np.full((6, 2), np.nan), 6)


# ---------------------------------------------------------------------- synthetic recovery

def _synthetic(eom, mdl, p_true, n=4000, seed=0):
    """Random states, torques = inverse dynamics + known friction (exact sign)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1.5, 1.5, (n, N))
    qd = rng.uniform(-2.5, 2.5, (n, N))
    qdd = rng.uniform(-5, 5, (n, N))
    tau = eom.inverse_dynamics(q, qd, qdd) + mdl.with_width(0.0).torque(qd, p_true)
    return Trial(np.arange(n) * 1e-3, q, qd, qdd, tau, list(eom.joint_names), 1e-3)


@pytest.mark.parametrize("name", list(MODELS))
def test_lsq_recovers_known_parameters_from_synthetic_data(eom, name):
    mdl = get_model(name)
    rng = np.random.default_rng(1)
    base = rng.uniform(0.5, 5.0, (N, 1)), rng.uniform(0.05, 1.0, (N, 1))
    p_true = {
        "coulomb-viscous": np.hstack(base),
        # Really asymmetric: different slopes and levels for each direction.
        "asymmetric": np.hstack([base[0], base[1], 1.3 * base[0], 0.6 * base[1]]),
        "stribeck": np.hstack([base[0], base[1], 2.0 * base[1], np.linspace(0.3, 0.8, N)[:, None]]),  # own v_s per joint
    }[name]
    res = fit_lsq(_synthetic(eom, mdl, p_true), eom, mdl, v_band=0.05)
    tol = 1e-3 if name == "stribeck" else 1e-8  # stribeck: a 1-D search in v_s
    np.testing.assert_allclose(res.params, p_true, rtol=tol, atol=tol)
    assert res.residual < 1e-3
    assert res.wall_time > 0


def test_nelder_mead_and_pso_reduce_simulation_error_on_synthetic_trial(eom, model, tmp_path, monkeypatch):
    """Trial simulated by the EOM itself with known friction; the optimisers must get close."""
    monkeypatch.chdir(tmp_path)  # pyswarms' Reporter would drop a report.log here
    mdl = get_model("coulomb-viscous")
    p_true = mdl.from_truth(model.dof_damping, model.dof_frictionloss)
    src, _ = excitation_trial(model, seed=2, duration=1.5)
    sim_model = mdl.with_width(stable_width(p_true[:, 1], min_inertia(eom, src.q), 1e-3))
    sim = simulate_fixed(eom, src.tau, src.q[0], src.qd[0], src.dt, sim_model, p_true)
    trial = Trial(sim.t, sim.q, sim.qd, sim.qdd, src.tau, list(eom.joint_names), src.dt)
    kw = dict(window=0.08, n_windows=3, v_eps=sim_model.v_eps, progress=False)
    prob = ShootingProblem(trial, eom, mdl, window=0.08, n_windows=3, v_eps=sim_model.v_eps)
    assert prob.cost(p_true) < 1e-20  # the truth reproduces the trial exactly
    start = p_true * 1.25
    nm = fit_nelder_mead(trial, eom, mdl, x0=start, maxfev=150, **kw)
    # A short budget in 12 dimensions: the simplex must still cut the error substantially
    # (the full-budget accuracy is what `python -m dynamics fit-friction` reports).
    assert nm.residual < 0.2 * prob.cost(start)
    assert nm.residual == pytest.approx(prob.cost(nm.params), rel=1e-9)
    assert nm.info["nfev"] <= 150 + 13
    pso = fit_pso(trial, eom, mdl, n_particles=10, iters=6, **kw)
    lo, hi = pso.info["bounds"]
    assert np.all(pso.params >= lo - 1e-12) and np.all(pso.params <= hi + 1e-12)
    assert pso.residual < prob.cost(mdl.initial_guess(N))
    assert pso.info["evaluations"] == 10 * 6
    assert not (tmp_path / "report.log").exists()


# ---------------------------------------------------------------------- MuJoCo truth

def test_lsq_recovers_mjcf_damping_and_frictionloss(model, eom, excitation):
    mdl = get_model("coulomb-viscous")
    res = fit_lsq(excitation, eom, mdl)
    rows = compare_to_truth(res, {"damping": model.dof_damping, "frictionloss": model.dof_frictionloss},
                            list(eom.joint_names))
    for r in rows:
        limit = 1.0 if r["param"] == "b" else 2.0  # well inside the 5 % / 10 % targets
        assert r["error_pct"] < limit, r
    # Outside the excluded band the residual is damping·q̇ + frictionloss·sign(q̇) (up to the
    # rare samples where the acceleration is so large that MuJoCo's dry friction, which
    # leads the velocity by about q̈/105 s⁻¹, has not switched yet).
    r = friction_residual(excitation, eom)
    mask = np.abs(excitation.qd) > 0.3
    pred = model.dof_damping * excitation.qd + model.dof_frictionloss * np.sign(excitation.qd)
    exact = np.abs(r - pred)[mask] < 1e-6
    assert exact.mean() > 0.999, exact.mean()
    # ... and inside it MuJoCo's soft dry friction is not sign(q̇)·F: the band matters.
    inside = (np.abs(excitation.qd) < 0.02)
    assert np.max(np.abs((r - pred)[inside])) > 0.05


# ---------------------------------------------------------------------- bad inputs

def test_trial_bad_inputs_are_named(excitation):
    t, q = excitation.t, excitation.q
    with pytest.raises(TrialError, match="mismatched lengths: qd has 10 samples but t has"):
        Trial(t, q, q[:10], q, q, excitation.joint_names, 1e-3)
    nanq = q.copy()
    nanq[7, 2] = np.nan
    with pytest.raises(TrialError, match="q has 1 NaN/inf value.*sample 7, joint elbow"):
        Trial(t, nanq, q, q, q, excitation.joint_names, 1e-3)
    with pytest.raises(TrialError, match="3 joint names for 6 joint columns"):
        Trial(t, q, q, q, q, ["a", "b", "c"], 1e-3)
    with pytest.raises(TrialError, match="strictly increasing"):
        Trial(t[::-1].copy(), q, q, q, q, excitation.joint_names, 1e-3)


def test_trajectory_leaving_joint_limits_is_refused(model):
    lower, upper = model.jnt_range[:, 0], model.jnt_range[:, 1]
    # A reference planned beyond the limits (negative margin) ...
    with pytest.raises(TrialError, match="excitation for joint '.*' leaves its limits"):
        make_excitation(lower, upper, seed=0, margin=-0.5, max_span=10.0, max_speed=50.0,
                        names=[model.joint(i).name for i in range(N)])
    # ... and a recorded motion that runs into a limit.
    tau = np.zeros((1500, N))
    tau[:, 1] = 50.0  # shoulder driven hard forwards
    with pytest.raises(TrialError, match="trial leaves the limits of joint 'shoulder' at t ="):
        torque_trial(model, tau, np.array([0, 0.0, 0, 0, 0, 0]))


def test_fit_bad_inputs(eom, excitation):
    mdl = get_model("coulomb-viscous")
    one_way = excitation.slice(0, 50)  # too short to move every joint both ways
    with pytest.raises(TrialError, match="only .* samples with q̇ > 0.2 rad/s"):
        fit_lsq(one_way, eom, mdl)
    short = Trial(excitation.t, excitation.q[:, :5], excitation.qd[:, :5], excitation.qdd[:, :5],
                  excitation.tau[:, :5], excitation.joint_names[:5], excitation.dt)
    with pytest.raises(TrialError, match="trial has 5 joints but the EOM has 6"):
        fit_lsq(short, eom, mdl)


def test_trial_model_refuses_non_torque_models(tmp_path):
    with pytest.raises(TrialError, match="not a direct torque motor"):
        trial_model(model_path("arm"))  # position servos
    with pytest.raises(TrialError, match="model file not found"):
        trial_model(tmp_path / "missing.xml")


# ---------------------------------------------------------------------- CLI

def _modified_model(tmp_path, damping: dict, frictionloss: dict):
    spec = mujoco.MjSpec.from_file(str(model_path("arm_torque")))
    for name, v in damping.items():
        spec.joint(name).damping[0] = v
    for name, v in frictionloss.items():
        spec.joint(name).frictionloss = v
    path = tmp_path / "vx300s_other_friction.xml"
    path.write_text(spec.to_xml())
    return path


def test_cli_fit_friction_recovers_a_modified_model(tmp_path, capsys):
    damping = {"waist": 4.0, "shoulder": 3.1, "elbow": 5.5, "forearm_roll": 1.9,
               "wrist_angle": 0.7, "wrist_rotate": 0.45}
    frictionloss = {"waist": 0.25, "shoulder": 0.4, "elbow": 0.9, "forearm_roll": 0.15,
                    "wrist_angle": 0.35, "wrist_rotate": 0.05}
    path = _modified_model(tmp_path, damping, frictionloss)
    out_json = tmp_path / "fit.json"
    rc = cli_main(["fit-friction", "--model", str(path), "--method", "lsq", "--friction",
                   "coulomb-viscous", "--duration", "8", "--heldout-duration", "3",
                   "--json", str(out_json), "--out", str(tmp_path / "plots"), "--quiet"])
    assert rc == 0
    doc = json.loads(out_json.read_text())
    names = doc["joints"]
    # The truth is read from the modified file, not the shipped one.
    assert doc["truth"]["damping"] == pytest.approx([damping[n] for n in names])
    assert doc["truth"]["frictionloss"] == pytest.approx([frictionloss[n] for n in names])
    (entry,) = doc["results"]
    fitted = np.array(entry["params"])
    np.testing.assert_allclose(fitted[:, 0], [damping[n] for n in names], rtol=0.05)
    np.testing.assert_allclose(fitted[:, 1], [frictionloss[n] for n in names], rtol=0.10)
    assert max(r["error_pct"] for r in entry["table"]) < 2.0
    # Open loop for 3 s the fitted model follows MuJoCo (a few 1e-2 rad at worst here: the
    # shoulder's large dry friction reverses earlier in MuJoCo's soft constraint, and the
    # raised arm amplifies that; the shipped model stays within 0.01 rad over 5 s).
    assert max(entry["heldout_max_abs_q"]) < 0.06
    assert (tmp_path / "plots" / "heldout_coulomb-viscous_lsq.png").stat().st_size > 10_000
    assert (tmp_path / "plots" / "friction_curves_coulomb-viscous.png").is_file()
    printed = capsys.readouterr().out
    assert "wrist_rotate" in printed and "error %" in printed


def test_cli_simulate_and_errors(tmp_path, capsys):
    js = tmp_path / "sim.json"
    npz = tmp_path / "sim.npz"
    rc = cli_main(["simulate", "--duration", "1.5", "--no-plots", "--json", str(js),
                   "--save", str(npz)])
    assert rc == 0
    doc = json.loads(js.read_text())
    assert max(doc["errors"]["max_abs_q"]) < 0.01  # truth friction: EOM follows MuJoCo
    with np.load(npz) as z:
        assert z["q"].shape == z["eom_q"].shape == (1501, 6)
    # A zero-friction EOM does not follow the damped robot: the comparison can fail.
    rc = cli_main(["simulate", "--duration", "1.5", "--no-plots", "--params", "zero",
                   "--json", str(js)])
    assert rc == 0 and max(json.loads(js.read_text())["errors"]["max_abs_q"]) > 0.05
    capsys.readouterr()
    rc = cli_main(["fit-friction", "--model", str(tmp_path / "nope.xml"), "--no-plots"])
    assert rc == 2
    assert "model file not found" in capsys.readouterr().err
    rc = cli_main(["fit-friction", "--model", str(model_path("arm")), "--no-plots"])
    assert rc == 2
    assert "not a direct torque motor" in capsys.readouterr().err


def test_cli_fits_a_recorded_log(tmp_path, excitation, model):
    """A log saved as .npz (what a real robot would provide) is fitted the same way."""
    log = tmp_path / "log.npz"
    excitation.save(log)
    loaded = Trial.load(log)
    np.testing.assert_array_equal(loaded.qdd, excitation.qdd)
    assert loaded.joint_names == excitation.joint_names
    out_json = tmp_path / "fit.json"
    rc = cli_main(["fit-friction", "--data", str(log), "--heldout-duration", "1", "--no-plots",
                   "--json", str(out_json), "--quiet"])
    assert rc == 0
    (entry,) = json.loads(out_json.read_text())["results"]
    np.testing.assert_allclose(np.array(entry["params"])[:, 0], model.dof_damping, rtol=0.01)
    # A log without accelerations gets them by differentiation (less exact, still close).
    with np.load(log) as z:
        np.savez(tmp_path / "noacc.npz", **{k: z[k] for k in ("t", "q", "qd", "tau", "joint_names")})
    no_acc = Trial.load(tmp_path / "noacc.npz")
    from dynamics.identification.identify import fit_lsq as _fit
    res = _fit(no_acc, derive_eom(model), get_model("coulomb-viscous"))
    np.testing.assert_allclose(res.params[:, 0], model.dof_damping, rtol=0.05)
    with pytest.raises(TrialError, match="missing arrays"):
        np.savez(tmp_path / "bad.npz", q=np.zeros((3, 6)))
        Trial.load(tmp_path / "bad.npz")


def test_excitation_is_seeded_inside_limits_and_rich(model, excitation):
    """Same seed → the same trial; every joint moves both ways at several speeds."""
    again, _ = excitation_trial(model, seed=0, duration=8.0)
    np.testing.assert_array_equal(again.tau, excitation.tau)
    other, _ = excitation_trial(model, seed=1, duration=8.0)
    assert np.max(np.abs(other.q - excitation.q)) > 0.1
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    assert np.all(excitation.q > lo) and np.all(excitation.q < hi)
    bins = np.array([0.2, 0.6, 1.0, 1.4])  # rad/s
    for i, name in enumerate(excitation.joint_names):
        v = excitation.qd[:, i]
        for sign in (1, -1):
            hits = [np.mean((sign * v > a) & (sign * v <= b)) for a, b in zip(bins[:-1], bins[1:])]
            assert min(hits) > 0.02, (name, sign, hits)  # ≥ 2 % of samples in each speed band


def test_run_fit_is_a_library_call_with_a_typed_result(model):
    """run_fit takes keyword arguments and returns a FitRun: the experiment and one outcome per
    (friction model, method), models outer, in the order asked for, each reported to on_fit."""
    from dynamics.identification.cli_friction import FitRun, run_fit

    seen = []
    run = run_fit(frictions=("coulomb-viscous", "asymmetric"), methods=("lsq",), duration=6.0,
                  heldout_duration=1.0, on_setup=lambda exp, s: seen.append(("setup", s)),
                  on_fit=lambda out: seen.append((out.fit.model.name, out.fit.method)))
    assert isinstance(run, FitRun) and run.setup_s > 0
    assert seen[1:] == [("coulomb-viscous", "lsq"), ("asymmetric", "lsq")] and seen[0][0] == "setup"
    assert [o.fit.model.name for o in run.outcomes] == ["coulomb-viscous", "asymmetric"]
    # The shipped arm's MJCF damping, recovered from noise-free simulated data.
    np.testing.assert_allclose(run.outcomes[0].fit.params[:, 0], model.dof_damping, rtol=0.05)
