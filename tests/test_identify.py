"""Issue 14: regressor, filtering, robot-like logs and identification against known truths.

Truths are independent of the code under test: MuJoCo's mass matrix and bias for the
regressor, the robot's own (perturbed) parameters written by make-log for the
identification, analytic signals for the filter.
"""

from __future__ import annotations

import json
import os

import mujoco
import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from dynamics.eom.chain import extract_chain  # noqa: E402
from dynamics.identification.friction import get_model  # noqa: E402
from dynamics.identification.inertial_id import (_from_pseudo, _pseudo, base_parameters, identify,  # noqa: E402
                                  predict)
from dynamics.identification.log_filter import TORQUE_CHECK_FACTOR, choose_cutoff, filter_log  # noqa: E402
from dynamics.identification.regressor import Regressor, link_params, params_to_inertial  # noqa: E402
from dynamics.identification.robot_log import (ENCODER_TICKS, TORQUE_LSB, VELOCITY_UNIT, SensorModel,  # noqa: E402
                                make_log)
from dynamics.identification.trials import Trial, TrialError, trial_model  # noqa: E402

DELAY = 0.01


@pytest.fixture(scope="module")
def nominal():
    m = trial_model()
    return m, Regressor(extract_chain(m))


@pytest.fixture(scope="module")
def base(nominal):
    return base_parameters(nominal[1])


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A 30 s fitting log and a 10 s held-out log of robot 5 (payload 0.28 kg; 200 Hz, 10 ms delay)."""
    d = tmp_path_factory.mktemp("logs")
    out = {}
    for kind, exc, dur in (("fit", 5, 30.0), ("heldout", 6, 10.0)):
        r = make_log(robot_seed=5, excitation_seed=exc, duration=dur, candidates=2,
                     sensor=SensorModel(rate=200, delay=DELAY))
        np.savez(d / f"{kind}.npz", **r.log)
        (d / f"{kind}.robot.xml").write_text(r.robot_xml)
        out[kind] = r
    out["dir"] = d
    return out


@pytest.fixture(scope="module")
def regressors(nominal):
    """The compiled (C) and the NumPy regressor of the nominal chain."""
    m, _ = nominal
    chain = extract_chain(m)
    out = {"numpy": Regressor(chain, backend="numpy")}
    try:
        out["c"] = Regressor(chain, backend="c")
    except Exception as exc:  # no working C compiler here: the fallback is what runs
        out["c_error"] = exc
    return out


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_regressor_matches_mujoco(nominal, regressors, backend):
    """Y(q, q̇, q̈) π + armature q̈ = M(q) q̈ + bias(q, q̇) from MuJoCo, at random states,
    for the compiled C regressor and the NumPy one."""
    m, _ = nominal
    if backend not in regressors:
        pytest.skip(f"no C build here: {regressors['c_error']}")
    reg = regressors[backend]
    assert reg.backend == backend
    rng = np.random.default_rng(1)
    q, qd, qdd = rng.uniform(-2, 2, (3, 20, m.nv))
    tau = reg.torque(q, qd, qdd)
    d = mujoco.MjData(m)
    M = np.zeros((m.nv, m.nv))
    for k in range(20):
        d.qpos[:], d.qvel[:] = q[k], qd[k]
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        np.testing.assert_allclose(tau[k], M @ qdd[k] + d.qfrc_bias, atol=1e-10)


def test_c_and_numpy_regressors_agree_column_by_column(regressors):
    """Every column of Y (not only Y π) from the C build equals the NumPy one; one state too."""
    if "c" not in regressors:
        pytest.skip(f"no C build here: {regressors['c_error']}")
    rng = np.random.default_rng(11)
    q, qd, qdd = rng.uniform(-3, 3, (3, 5000, regressors["c"].n))
    Yc, Yn = regressors["c"](q, qd, qdd), regressors["numpy"](q, qd, qdd)
    assert np.abs(Yn).max() > 1.0
    np.testing.assert_allclose(Yc, Yn, atol=1e-11)
    np.testing.assert_allclose(regressors["c"](q[0], qd[0], qdd[0]), Yn[0], atol=1e-11)


def test_link_params_round_trip_and_pseudo_inertia():
    # A solid box 0.1 × 0.2 × 0.3 m of 0.7 kg, turned by a random rotation: a physical body.
    rng = np.random.default_rng(2)
    Rq, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    a, b, c = 0.1, 0.2, 0.3
    I = Rq @ np.diag(0.7 / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])) @ Rq.T
    p = link_params(0.7, np.array([0.01, -0.02, 0.03]), I)
    m, c, I2 = params_to_inertial(p)
    assert m == pytest.approx(0.7)
    np.testing.assert_allclose(c, [0.01, -0.02, 0.03])
    np.testing.assert_allclose(I2, I, atol=1e-12)
    np.testing.assert_allclose(_from_pseudo(_pseudo(p)), p, atol=1e-12)
    # A physical body has a positive-definite pseudo-inertia; a negative mass does not.
    assert np.linalg.eigvalsh(_pseudo(p)).min() > 0
    bad = p.copy()
    bad[0] = -0.1
    assert np.linalg.eigvalsh(_pseudo(bad)).min() < 0


def test_base_parameters_reconstruct_dependent_columns(nominal, base):
    """At fresh random states, every dependent column is the stated combination of base columns."""
    _, reg = nominal
    rng = np.random.default_rng(3)
    W = reg(*rng.uniform(-3, 3, (3, 50, reg.n))).reshape(50 * reg.n, -1)
    np.testing.assert_allclose(W[:, base.dep], W[:, base.ind] @ base.K, atol=1e-9)
    # And the base regressor has full column rank.
    assert np.linalg.matrix_rank(W[:, base.ind]) == len(base.ind) < W.shape[1]


def test_filter_cutoff_rule_and_derivatives():
    """A quantised 0.5 Hz sine: cutoff 8 × 0.5 Hz (the fit's rule), 3 × for the torque check;
    q̇ and q̈ close to the analytic ones."""
    rng = np.random.default_rng(4)
    t = np.cumsum(np.full(8000, 1 / 200) + rng.normal(0, 0.05 / 200, 8000))
    w = 2 * np.pi * 0.5
    tick = 2 * np.pi / ENCODER_TICKS
    q = np.round(np.sin(w * t)[:, None] / tick) * tick
    f = filter_log(t, q, np.zeros_like(q))
    assert f.excitation_hz == pytest.approx(0.5, abs=0.05)
    assert f.cutoff == pytest.approx(4.0, abs=0.4)
    assert filter_log(t, q, np.zeros_like(q), factor=TORQUE_CHECK_FACTOR).cutoff == pytest.approx(1.5, abs=0.15)
    k = f.keep
    np.testing.assert_allclose(f.qd[k, 0], w * np.cos(w * f.t[k]), atol=0.01 * w)
    np.testing.assert_allclose(f.qdd[k, 0], -w * w * np.sin(w * f.t[k]), atol=0.03 * w * w)
    fc, _ = choose_cutoff(np.sin(2 * np.pi * 2.0 * np.arange(4000) / 200)[:, None], 1 / 200)
    assert fc == pytest.approx(16.0, abs=0.8)
    fc, _ = choose_cutoff(np.sin(2 * np.pi * 8.0 * np.arange(4000) / 200)[:, None], 1 / 200)
    assert fc == pytest.approx(40.0)  # clipped at 0.2 f_s


def test_log_looks_like_the_sensors(logs):
    """Quantisation steps, jittered times, torque noise of 1 % of the limit, a separate truth."""
    r = logs["fit"]
    lg = r.log
    for key, step in (("q", 2 * np.pi / ENCODER_TICKS), ("qd", VELOCITY_UNIT), ("tau", TORQUE_LSB)):
        np.testing.assert_allclose(lg[key] / step, np.round(lg[key] / step), atol=1e-6)
    dt = np.diff(lg["t"])
    assert np.median(dt) == pytest.approx(1 / 200, rel=0.01) and dt.std() > 1e-4
    # Noise against the noise-free torque the truth holds (delayed like the log): σ ≈ 1 % of the limit.
    limits = trial_model().actuator_ctrlrange[:, 1]
    truth_tau = r.truth_arrays["tau"]
    shift = int(round(DELAY * 200))
    noise = lg["tau"][shift + 5:] - truth_tau[5:-shift]
    sig = noise.std(0) / limits
    assert np.all((sig > 0.008) & (sig < 0.013)), sig
    assert "damping" not in lg and set(lg) == {"t", "q", "qd", "tau", "tau_cmd", "joint_names"}
    # The robot differs from the nominal file (masses, friction).
    nominal = trial_model()
    assert not np.allclose(r.truth["robot"]["damping"], nominal.dof_damping)
    # The robot's MJCF (the truth file) holds its payload: the simulated robot and the file agree.
    robot = mujoco.MjModel.from_xml_string(r.robot_xml)
    assert robot.body("payload").mass[0] == pytest.approx(r.truth["robot"]["payload_kg"])
    assert robot.body_mass.sum() == pytest.approx(
        nominal.body_mass.sum() + r.truth["robot"]["payload_kg"]
        + sum(b["mass"] * (1 - 1 / b["mass_scale"]) for b in r.truth["robot"]["bodies"].values()))


def _errors(res, truth):
    return (res.damping() / np.array(truth["damping"]) - 1,
            res.frictionloss() / np.array(truth["frictionloss"]) - 1)


@pytest.fixture(scope="module")
def ident(logs, nominal, base):
    """Inertia + friction identified from the fitting log (delay estimated)."""
    r = logs["fit"]
    return identify(r.log["t"], r.log["q"], r.log["tau"], nominal[1], get_model("coulomb-viscous"),
                    inertial=True, base=base)


def test_identify_inertial_recovers_friction_and_delay(logs, nominal, ident):
    """From a 30 s robot-like log: damping within 5 %, delay within 4 ms, held-out NRMSE small."""
    _, reg = nominal
    de, fe = _errors(ident, logs["fit"].truth["robot"])
    assert np.all(np.abs(de) < 0.05), de
    # The waist's, elbow's and forearm's Coulomb levels are large enough to pin at this noise
    # in 30 s (the shoulder's, ~0.05 N·m against σ = 0.57 N·m of torque noise, is not).
    assert np.all(np.abs(fe[[0, 2, 3]]) < 0.1), fe
    # Within 4 ms: MuJoCo's soft dry friction reverses ~1/105 s ahead of the velocity (see
    # dynamics/identification/identify.py), which on a 30 s log pulls the estimate ~2-3 ms low.
    assert abs(ident.delay - DELAY) < 0.004
    assert all(e >= -1e-12 for e in ident.info["physical"]["min_pseudo_inertia_eig"])
    ho = logs["heldout"].log
    p = predict(ident, reg, ho["t"], ho["q"], ho["tau"])
    assert p["nrmse_overall"] < 0.05 and p["nrmse"].max() < 0.15, p["nrmse"]


def test_inertia_identification_beats_nominal_inertias(logs, nominal, base, ident):
    """The identified base parameters are much closer to the robot's true ones (its MJCF,
    written by make-log) than the nominal file's; and the held-out shoulder torque, which
    carries the gravity load of the mass, COM and payload changes, is predicted better than by
    friction-only fitting on the nominal inertias."""
    _, reg = nominal
    robot = Regressor(extract_chain(trial_model(logs["dir"] / "fit.robot.xml")))
    beta_true = base.beta(robot.nominal)
    z_ident = (ident.beta - beta_true) / ident.beta_std
    z_nominal = (base.beta(reg.nominal) - beta_true) / ident.beta_std
    assert np.sum(z_ident**2) < 0.2 * np.sum(z_nominal**2), (np.sum(z_ident**2), np.sum(z_nominal**2))
    r = logs["fit"]
    ho = logs["heldout"].log
    fo = identify(r.log["t"], r.log["q"], r.log["tau"], reg, get_model("coulomb-viscous"),
                  inertial=False, base=base, delay=ident.delay)
    with_inertia = predict(ident, reg, ho["t"], ho["q"], ho["tau"])["nrmse"]
    friction_only = predict(fo, reg, ho["t"], ho["q"], ho["tau"])["nrmse"]
    assert with_inertia[1] < 0.7 * friction_only[1], (with_inertia, friction_only)


def test_ignoring_the_delay_costs_accuracy(logs, nominal, base):
    """A broken delay (0 instead of the log's 10 ms) fits measurably worse: the estimate matters."""
    _, reg = nominal
    r = logs["fit"]
    ho = logs["heldout"].log
    out = {}
    for d in (DELAY, 0.0):
        res = identify(r.log["t"], r.log["q"], r.log["tau"], reg, get_model("coulomb-viscous"),
                       inertial=True, base=base, delay=d)
        out[d] = predict(res, reg, ho["t"], ho["q"], ho["tau"])["nrmse_overall"]
    assert out[0.0] > 1.1 * out[DELAY], out  # 3.3 % vs 4.0 % on this log


def test_cli_make_log_identify_validate(tmp_path, logs):
    """identify's JSON: per-joint friction, base parameters with std, cond, validation; no NaN."""
    from dynamics.cli import main

    d = logs["dir"]
    out = tmp_path / "id.json"
    xml = tmp_path / "id.xml"
    rc = main(["identify", "--data", str(d / "fit.npz"), "--inertial", "--json", str(out),
               "--write-model", str(xml), "--validate", str(d / "heldout.npz")])
    assert rc == 0
    text = out.read_text()
    assert "NaN" not in text and "Infinity" not in text
    doc = json.loads(text)
    truth = logs["fit"].truth["robot"]
    for i, name in enumerate(truth["joint_names"]):
        assert doc["joints"][name]["damping"] == pytest.approx(truth["damping"][i], rel=0.05)
        assert "frictionloss" in doc["joints"][name]
    bp = doc["base_parameters"]
    assert len(bp["values"]) == len(bp["std"]) == bp["count"] and all(s > 0 for s in bp["std"])
    assert doc["condition_number"] > 1
    v = doc["validation"]
    assert set(v["torque_nrmse"]["per_joint"]) == set(truth["joint_names"])
    assert v["torque_nrmse"]["overall"] < 0.05 and v["max_abs_dq_rad"] > 0
    # The log holds tau_cmd: both open-loop runs are reported, and the headline is the command's.
    assert set(v["open_loop"]) == {"tau", "tau_cmd"} and v["open_loop_torque"] == "tau_cmd"
    assert v["max_abs_dq_rad"] == v["open_loop"]["tau_cmd"]["max_abs_dq_rad"]
    assert doc["recommended_duration_s"] > 0 and doc["log_length"]["worst"].endswith(".F")
    # The written model loads in MuJoCo, and its lumped links carry the identified inertials.
    m = trial_model(xml)
    reg2 = Regressor(extract_chain(m))
    ident_mass = [doc["links"][n]["mass"] for n in truth["joint_names"]]
    np.testing.assert_allclose(reg2.nominal[::10], ident_mass, rtol=1e-3)
    # The EOM loads it too, and agrees with the regressor of that file (checked against MuJoCo above).
    from dynamics import derive_eom

    eom = derive_eom(m, backend="numpy", cache=False)
    rng = np.random.default_rng(9)
    q, qd, qdd = rng.uniform(-1, 1, (3, 4, m.nv))
    np.testing.assert_allclose(eom.inverse_dynamics(q, qd, qdd), reg2.torque(q, qd, qdd), atol=1e-9)
    # (MjSpec.to_xml writes 6 significant digits)
    np.testing.assert_allclose(m.dof_damping, [doc["joints"][n]["damping"] for n in truth["joint_names"]], rtol=1e-5)


def test_cli_refuses_bad_input_before_work(tmp_path, logs, capsys):
    from dynamics.cli import main

    d = logs["dir"]
    with pytest.raises(SystemExit) as e:  # unwritable output: refused by argparse before any work
        main(["identify", "--data", str(d / "fit.npz"), "--json", str(tmp_path / "nope" / "x.json")])
    assert e.value.code == 2
    assert "--json" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["make-log", "--robot-seed", "1", "--out", str(tmp_path / "log.txt")])
    assert not list(tmp_path.iterdir())
    # A log whose joint names disagree with the model's: one line naming the file and field.
    with np.load(d / "fit.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["joint_names"] = np.array(["a", "b", "c", "d", "e", "f"])
    np.savez(tmp_path / "renamed.npz", **arrays)
    rc = main(["identify", "--data", str(tmp_path / "renamed.npz"), "--json", str(tmp_path / "o.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "joint_names" in err and "renamed.npz" in err
    assert not (tmp_path / "o.json").exists()


def test_loader_accepts_positions_only_log(tmp_path, logs):
    """qd is optional in a log (the loader differentiates q); identification never uses it."""
    lg = logs["fit"].log
    np.savez(tmp_path / "p.npz", t=lg["t"], q=lg["q"], tau=lg["tau"])
    tr = Trial.load(tmp_path / "p.npz")
    assert tr.qd.shape == tr.q.shape and np.isfinite(tr.qd).all()
    np.savez(tmp_path / "bad.npz", t=lg["t"], q=lg["q"])
    with pytest.raises(TrialError, match="missing arrays"):
        Trial.load(tmp_path / "bad.npz")


@pytest.mark.parametrize("argv, message", [
    (["identify", "--data", "x.npz", "--delay", "soon"], "--delay must be 'auto' or a number (s), got 'soon'"),
    (["identify", "--data", "x.npz", "--delay", "0.3"], "--delay must be within 0..0.2 s, got 0.3"),
    (["identify", "--data", "x.npz", "--delay", "nan"], "--delay must be within 0..0.2 s, got nan"),
    (["fit-friction", "--v-eps", "wide"], "--v-eps must be 'auto' or a number (rad/s), got 'wide'"),
    (["fit-friction", "--v-eps", "-0.1"], "--v-eps must be at least 0 rad/s, got -0.1"),
    (["fit-friction", "--v-eps", "inf"], "--v-eps must be at least 0 rad/s, got inf"),
])
def test_cli_auto_or_number_options_refuse_bad_values(argv, message, capsys):
    """--delay and --v-eps take 'auto' or a number in range (one argparse type for both)."""
    from dynamics.cli import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_auto_or_number_accepts_auto_and_numbers_in_range():
    from dynamics.identification.argtypes import auto_or_number

    delay = auto_or_number("--delay", "s", high=0.2)
    assert delay("auto") == "auto" and delay("0") == 0.0 and delay("0.2") == 0.2
    assert auto_or_number("--v-eps", "rad/s")("1e3") == 1000.0


def test_tau_cmd_drives_the_robot_model_where_the_measured_torque_cannot(logs, nominal):
    """The log's commanded torque is the applied one (gain 1 here) without noise or delay: the
    robot's own model, driven by it open loop, stays on the held-out motion, while the measured
    torque's noise (σ = 1 % of the limit) drifts the same model much further."""
    from dynamics.identification.identify_pipeline import load_log, open_loop_runs
    from dynamics.identification.inertial_id import validation_states

    _, reg = nominal
    r = logs["heldout"]
    lg = r.log
    np.testing.assert_allclose(lg["tau_cmd"], r.truth_arrays["tau"], atol=TORQUE_LSB / 2 + 1e-12)
    held = load_log(logs["dir"] / "heldout.npz", reg.joint_names)
    assert held.tau_cmd is not None
    p = validation_states(held.t, held.q, held.tau, delay=DELAY)
    runs = open_loop_runs(logs["dir"] / "heldout.robot.xml", p, held)
    # (0.011 rad here, at 200 Hz with the 1 ms command interpolated between samples; 0.18 rad
    # with the measured torque.)
    assert runs["tau_cmd"]["max_abs_dq_rad"] < 0.02, runs["tau_cmd"]["per_joint"]
    assert runs["tau"]["max_abs_dq_rad"] > 5 * runs["tau_cmd"]["max_abs_dq_rad"], runs


def test_validation_state_filter_finds_the_start_state(logs, nominal):
    """The open loop starts from the validation's state estimate: against the log's noise-free
    truth (make-log's truth arrays), its start state is within 0.5 mrad and 0.01 rad/s, where a
    filter at 3 × the excitation band (the torque check's, and the fit's former rule) misses the
    arm's faster motion (the tracking loop's response to friction reversals) by ~0.09 rad/s; the
    robot's own model then drifts 3 × further from that start than from the validation's."""
    from scipy.interpolate import CubicHermiteSpline

    from dynamics.identification.identify_pipeline import load_log, open_loop_runs
    from dynamics.identification.inertial_id import _columns, validation_states

    _, reg = nominal
    r = logs["heldout"]
    lg, ta = r.log, r.truth_arrays
    qdd = np.gradient(ta["qd"], lg["t"], axis=0)
    st = validation_states(lg["t"], lg["q"], lg["tau"], delay=DELAY)
    cols = _columns(lg["t"], lg["q"], lg["tau"], reg, delay=DELAY, factor=TORQUE_CHECK_FACTOR)
    k = cols.filt.keep
    fit_filter = {"t": cols.t, "q": cols.filt.q[k], "qd": cols.qd, "tau": cols.filt.tau[k]}
    assert st["cutoff_hz"] > 2 * cols.filt.cutoff
    err = {}
    for name, p in (("state", st), ("fit", fit_filter)):
        q0 = CubicHermiteSpline(lg["t"], ta["q"], ta["qd"], axis=0)(p["t"][0])
        qd0 = CubicHermiteSpline(lg["t"], ta["qd"], qdd, axis=0)(p["t"][0])
        err[name] = (np.abs(p["q"][0] - q0).max(), np.abs(p["qd"][0] - qd0).max())
    assert err["state"][0] < 5e-4 and err["state"][1] < 0.01, err
    assert err["fit"][1] > 3 * err["state"][1], err
    held = load_log(logs["dir"] / "heldout.npz", reg.joint_names)
    drift = {name: open_loop_runs(logs["dir"] / "heldout.robot.xml", p, held)["tau_cmd"]["max_abs_dq_rad"]
             for name, p in (("state", st), ("fit", fit_filter))}
    assert drift["fit"] > 2 * drift["state"], drift


def test_torque_gain_error_is_what_the_fit_sees(tmp_path, nominal, base):
    """make-log --gain-error: the measured torque is gain ⊙ τ (a regression of the log on the
    noise-free torque returns the truth's gains), and the identified damping follows gain ×
    truth, not the truth: the log cannot tell a gain from the robot (docs/identify.md)."""
    _, reg = nominal
    # (excitation seed 9: its sensor draw gives four joints a gain error above 2 %)
    r = make_log(robot_seed=5, excitation_seed=9, duration=30.0, candidates=2,
                 sensor=SensorModel(rate=200, delay=0.0, gain_pct=5.0))
    gain = np.array(r.truth["sensor"]["gain"])
    assert np.abs(gain - 1).max() > 0.02 and np.abs(gain - 1).max() <= 0.05
    tau0 = r.truth_arrays["tau"]
    fitted = np.sum(r.log["tau"] * tau0, 0) / np.sum(tau0 * tau0, 0)
    np.testing.assert_allclose(fitted, gain, atol=0.004)
    np.testing.assert_allclose(r.log["tau_cmd"], gain * tau0, atol=TORQUE_LSB / 2 + 1e-12)
    res = identify(r.log["t"], r.log["q"], r.log["tau"], reg, get_model("coulomb-viscous"),
                   inertial=True, base=base, delay=0.0)
    ratio = res.damping() / np.array(r.truth["robot"]["damping"])
    # On the joints with a gain error of more than 2 %, the identified damping carries it.
    big = np.abs(gain - 1) > 0.02
    assert big.sum() >= 2, gain
    assert np.all(np.abs(ratio[big] - gain[big]) < 0.4 * np.abs(gain[big] - 1)), (ratio, gain)
    assert np.all(np.abs(ratio / gain - 1) < 0.02), (ratio, gain)


def test_friction_std_falls_as_one_over_sqrt_duration(logs, nominal, base, ident):
    """What the recommended log length rests on: half the log, √2 × the standard deviations
    (all joints' damping and frictionloss, within 25 %); and the excitation score's prediction
    (nominal file, documented noise) is the identification's own std to within a factor 1.6."""
    from dynamics.identification.inertial_id import recommended_duration

    _, reg = nominal
    lg = logs["fit"].log
    half = lg["t"] <= lg["t"][0] + 0.5 * (lg["t"][-1] - lg["t"][0])
    res = identify(lg["t"][half], lg["q"][half], lg["tau"][half], reg, get_model("coulomb-viscous"),
                   inertial=True, base=base, delay=DELAY)
    ratio = res.friction_std / ident.friction_std
    assert np.all(np.abs(ratio / np.sqrt(2) - 1) < 0.25), ratio
    rec = recommended_duration(ident)
    worst = max(max(r) for r in rec["rel_std"])
    assert rec["recommended_duration_s"] == pytest.approx(rec["log_duration_s"] * (worst / rec["goal"]) ** 2)
    exc = logs["fit"].truth["excitation"]
    nominal_f = trial_model().dof_frictionloss
    predicted = np.array(exc["predicted_rel_std"])[:, 1] * nominal_f  # at the log's 30 s
    q = predicted / ident.friction_std[:, 1]
    assert np.all((q > 1 / 1.6) & (q < 1.6)), q


def _friction_result(friction: np.ndarray, std: np.ndarray, duration: float):
    """An identification result that holds only friction values and stds (two joints)."""
    from dynamics.identification.inertial_id import Identified

    n = len(friction)
    return Identified(joint_names=[f"j{i}" for i in range(n)], model=get_model("coulomb-viscous"), inertial=False,
                      friction=np.asarray(friction, float), pi=np.zeros(10 * n), base=None, beta=None,
                      beta_std=None, beta_physical=None, condition_number=1.0, delay=0.0, cutoff_hz=2.0,
                      excitation_hz=0.5, sigma=np.ones(n), friction_std=np.asarray(std, float),
                      info={"duration_s": duration})


def test_recommended_duration_leaves_out_a_level_at_its_bound():
    """A Coulomb level the consistent fit put at its bound 0 (1e-12 here, as a bounded solver
    leaves it) would ask for a log of ~1e20 s by the relative-std rule; it is listed as
    unresolved and the length comes from the parameters the log does resolve."""
    from dynamics.identification.inertial_id import REL_STD_GOAL, recommended_duration

    T = 300.0
    ident = _friction_result([[1.0, 0.5], [2.0, 1e-12]], [[0.01, 0.02], [0.02, 0.01]], T)
    rec = recommended_duration(ident)
    assert rec["unresolved"] == ["j1.F"]
    assert rec["worst"] == "j0.F"
    assert rec["recommended_duration_s"] == pytest.approx(T * (0.02 / 0.5 / REL_STD_GOAL) ** 2)  # 108 s
    assert rec["rel_std"][1][1] == -1.0
    # A value within one std of 0 (or negative, in an unconstrained fit) is not resolved either.
    rec = recommended_duration(_friction_result([[1.0, 0.005], [2.0, -0.3]], [[0.01, 0.01], [0.02, 0.01]], T))
    assert sorted(rec["unresolved"]) == ["j0.F", "j1.F"] and rec["worst"] == "j0.b"
    # Nothing resolved: no length to recommend.
    rec = recommended_duration(_friction_result([[0.0, 0.0]], [[0.01, 0.01]], T))
    assert rec["recommended_duration_s"] is None and rec["worst"] is None


def test_fit_filter_wide_enough_for_the_arms_motion(logs, nominal, base):
    """The fit's cutoff rule (8 × the excitation band) against the former 3 ×, on the log's
    noise-free commanded torque (no delay) so that only the filter differs: the arm's tracking
    transients lie above 3 × the band, and cutting them out of the states biases the fit — the
    base parameters land further from the robot's (its MJCF) and the Coulomb levels lower."""
    _, reg = nominal
    lg = logs["fit"].log
    robot = Regressor(extract_chain(trial_model(logs["dir"] / "fit.robot.xml")))
    beta_true = base.beta(robot.nominal)
    fl_true = np.array(logs["fit"].truth["robot"]["frictionloss"])
    err = {}
    for name, cutoff in (("rule", None), ("3x", "3x")):
        if cutoff == "3x":
            cutoff = 3 * err["rule"][2]
        res = identify(lg["t"], lg["q"], lg["tau_cmd"], reg, get_model("coulomb-viscous"), inertial=True,
                       base=base, delay=0.0, cutoff=cutoff)
        err[name] = (np.linalg.norm(res.beta - beta_true), np.abs(res.frictionloss() / fl_true - 1).max(),
                     res.excitation_hz, res.cutoff_hz)
    assert err["rule"][3] == pytest.approx(8 * err["rule"][2], rel=1e-6)
    assert err["rule"][0] < 0.85 * err["3x"][0], err  # 0.0074 vs 0.0100 on this log
    assert err["rule"][1] < 0.7 * err["3x"][1], err  # 2.9 % vs 5.7 %
