"""``identify`` on logs it must not fit as they are: gaps in ``t``, bands above the log's speeds,
a still arm, a dead torque channel, positions in degrees, logs too short, a text file; the
friction it writes is never negative; the friction-only fit never builds the full regressor.

Each refusal is checked in process (``dynamics.cli.main``): exit code 2, one ``error:`` line
naming the file, the field and the value, no traceback, nothing written.
"""

from __future__ import annotations

import json
import os
import re

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from dynamics.identification.log_filter import GAP_FACTOR, filter_log, split_segments  # noqa: E402
from dynamics.identification.robot_log import SensorModel, make_log  # noqa: E402


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """A 12 s log of robot 10000 at 100 Hz (arrays, and the path of its .npz)."""
    d = tmp_path_factory.mktemp("input")
    r = make_log(robot_seed=10000, duration=12.0, candidates=1, sensor=SensorModel(rate=100))
    path = d / "base.npz"
    np.savez(path, **r.log)
    return {"arrays": {k: np.array(v) for k, v in r.log.items()}, "path": path, "dir": d, "truth": r.truth}


def _variant(log, name, **changes):
    a = {k: v.copy() for k, v in log["arrays"].items()}
    a.update(changes)
    path = log["dir"] / name
    np.savez(path, **a)
    return path


def _identify(tmp_path, capsys, *args):
    from dynamics.cli import main

    out = tmp_path / "id.json"
    rc = main(["identify", "--json", str(out), *map(str, args)])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err, out


def _refused(tmp_path, capsys, *args, match: str):
    rc, _, err, out = _identify(tmp_path, capsys, *args)
    assert rc == 2, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert re.search(match, lines[0]), lines[0]
    assert not out.exists()
    return lines[0]


# -- text file, short logs ------------------------------------------------------------------

def test_text_file_as_data_is_named_as_not_an_npz(tmp_path, capsys):
    text = tmp_path / "log.npz"
    text.write_text("t,q0,tau0\n0,0.1,0.2\n")
    line = _refused(tmp_path, capsys, "--data", text, match=r"log.npz: not an .npz archive; expected an .npz log")
    assert "pickle" not in line and "t (s)" in line and "tau" in line


@pytest.mark.parametrize("samples", [2, 10, 300])
def test_short_log_refused_with_the_minimum_length(tmp_path, capsys, log, samples):
    a = log["arrays"]
    short = _variant(log, f"short{samples}.npz", **{k: v[:samples] for k, v in a.items() if k != "joint_names"})
    line = _refused(tmp_path, capsys, "--data", short, match=rf"short{samples}.npz: 't' spans .* \({samples} samples\)")
    assert "at least 5 s" in line and "samples at its" in line


def test_short_validation_log_refused(tmp_path, capsys, log):
    a = log["arrays"]
    short = _variant(log, "held2.npz", **{k: v[:2] for k, v in a.items() if k != "joint_names"})
    _refused(tmp_path, capsys, "--data", log["path"], "--validate", short, match=r"held2.npz: 't' spans .*at least 5 s")


def test_repeated_time_refused_with_its_index(tmp_path, capsys, log):
    t = log["arrays"]["t"].copy()
    t[500] = t[499]
    bad = _variant(log, "repeat.npz", t=t)
    _refused(tmp_path, capsys, "--data", bad, match=r"repeat.npz: 't' must increase strictly; t\[500\]")


# -- the band and rows ------------------------------------------------------------------------

@pytest.mark.parametrize("band", ["nan", "inf", "-0.1"])
def test_v_band_not_a_finite_speed_refused_while_parsing(tmp_path, capsys, log, band):
    from dynamics.cli import main

    with pytest.raises(SystemExit) as e:
        main(["identify", "--data", str(log["path"]), "--json", str(tmp_path / "x.json"), "--v-band", band])
    assert e.value.code == 2
    assert "--v-band" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


def test_v_band_above_the_logs_speeds_refused(tmp_path, capsys, log):
    xml = tmp_path / "id.xml"
    line = _refused(tmp_path, capsys, "--data", log["path"], "--v-band", "1e9", "--write-model", xml,
                    match=r"base.npz: with --v-band 1e\+09, joint 'waist' has 0 samples")
    assert "largest |q̇|" in line
    assert not xml.exists()


def test_still_arm_refused_naming_the_joint(tmp_path, capsys, log):
    a = log["arrays"]
    q = a["q"].copy()
    q[:, 2] = q[0, 2]  # the elbow never moves
    still = _variant(log, "still.npz", q=q, qd=np.where(np.arange(6) == 2, 0.0, a["qd"]))
    xml = tmp_path / "id.xml"
    _refused(tmp_path, capsys, "--data", still, "--write-model", xml, match=r"still.npz: .*joint 'elbow' has 0 samples")
    assert not xml.exists()


def test_fit_checks_rows_per_joint_after_filtering(log):
    """The library fit (no CLI pre-check) refuses a joint without rows above the band."""
    from dynamics.eom.chain import extract_chain
    from dynamics.identification.friction import get_model
    from dynamics.identification.inertial_id import identify
    from dynamics.identification.regressor import Regressor
    from dynamics.identification.trials import trial_model

    reg = Regressor(extract_chain(trial_model()))
    a = log["arrays"]
    with pytest.raises(ValueError, match=r"joint 'waist' has 0 samples"):
        identify(a["t"], a["q"], a["tau"], reg, get_model("coulomb-viscous"), inertial=False, delay=0.0, v_band=50.0)


# -- physical plausibility ------------------------------------------------------------------

def test_dead_torque_channel_refused(tmp_path, capsys, log):
    tau = log["arrays"]["tau"].copy()
    tau[:, 2] = 0.0
    dead = _variant(log, "dead.npz", tau=tau)
    xml = tmp_path / "id.xml"
    _refused(tmp_path, capsys, "--data", dead, "--write-model", xml,
             match=r"dead.npz: 'tau' of joint 'elbow' is constant \(0 N·m in all")
    assert not xml.exists()


def test_positions_in_degrees_refused_with_a_hint(tmp_path, capsys, log):
    deg = _variant(log, "deg.npz", q=np.rad2deg(log["arrays"]["q"]))
    line = _refused(tmp_path, capsys, "--data", deg, match=r"deg.npz: 'q' of joint '\w+' is -?[\d.]+ at sample \d+, "
                                                            r"outside its range \[")
    assert "numpy.deg2rad" in line


def test_position_outside_range_not_degrees_has_no_hint(tmp_path, capsys, log):
    q = log["arrays"]["q"].copy()
    q[100, 1] = 2.5  # shoulder range is [-1.85, 1.26] rad
    bad = _variant(log, "far.npz", q=q)
    line = _refused(tmp_path, capsys, "--data", bad, match=r"far.npz: 'q' of joint 'shoulder' is 2.5 at sample 100")
    assert "deg2rad" not in line


def test_friction_lsq_is_bounded_at_zero():
    """A joint whose data ask for a negative Coulomb level gets 0 and the best slope under that
    bound; a joint with positive coefficients gets exactly the unconstrained solution."""
    from dynamics.identification.inertial_id import friction_lsq

    rng = np.random.default_rng(0)
    N = 2000
    qd = rng.uniform(-2, 2, (N, 2))
    Phi = np.stack([qd, np.sign(qd)], -1)
    truth = np.array([[2.0, 0.5], [1.0, -0.3]])  # joint 1: a "negative" level, e.g. a bad channel
    y = np.einsum("nik,ik->ni", Phi, truth) + rng.normal(0, 0.01, (N, 2))
    phi, std, _, _ = friction_lsq(y, Phi, np.ones((N, 2), bool))
    free = np.linalg.lstsq(Phi[:, 0], y[:, 0], rcond=None)[0]
    np.testing.assert_allclose(phi[0], free, rtol=1e-10)
    assert phi[1, 1] == 0.0 and phi[1, 0] > 0
    best = np.sum(qd[:, 1] * y[:, 1]) / np.sum(qd[:, 1] ** 2)  # slope alone, level at its bound
    assert phi[1, 0] == pytest.approx(best, rel=1e-9)
    assert np.all(std > 0)


def test_write_model_never_writes_negative_friction(tmp_path):
    import mujoco

    from dynamics.identification.identified_model import write_model
    from dynamics.identification.trials import trial_model

    m = trial_model()
    names = [m.joint(j).name for j in range(m.njnt)]
    damping = np.array(m.dof_damping, float)
    loss = np.array(m.dof_frictionloss, float)
    damping[2], loss[1] = -4.7, -2.2
    out = tmp_path / "id.xml"
    info = write_model(None, names, None, damping, loss, out)
    w = mujoco.MjModel.from_xml_path(str(out))
    assert w.dof_damping[w.jnt_dofadr[w.joint("elbow").id]] == 0.0
    assert w.dof_frictionloss[w.jnt_dofadr[w.joint("shoulder").id]] == 0.0
    assert any("elbow" in s and "damping" in s and "-4.7" in s for s in info["warnings"])
    assert any("shoulder" in s and "frictionloss" in s for s in info["warnings"])


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_write_model_refuses_a_non_finite_friction_and_writes_nothing(tmp_path, bad):
    from dynamics.identification.identified_model import write_model
    from dynamics.identification.trials import TrialError, trial_model

    m = trial_model()
    names = [m.joint(j).name for j in range(m.njnt)]
    damping, loss = np.array(m.dof_damping, float), np.array(m.dof_frictionloss, float)
    loss[3] = bad
    with pytest.raises(TrialError, match=f"frictionloss of joint 'forearm_roll' is {bad}"):
        write_model(None, names, None, damping, loss, tmp_path / "id.xml")
    assert list(tmp_path.iterdir()) == []


# -- gaps ---------------------------------------------------------------------------------------

def test_split_segments_at_steps_above_the_gap_factor():
    t = np.arange(1000) * 0.01
    t[400:] += 0.01 * (GAP_FACTOR + 1)
    t[700:] += 2.0
    assert split_segments(t) == [(0, 400), (400, 700), (700, 1000)]
    t2 = np.arange(1000) * 0.01
    t2[400:] += 0.01 * (GAP_FACTOR - 1.5)  # a short dropout: bridged
    assert split_segments(t2) == [(0, 1000)]


def test_filter_does_not_invent_motion_across_a_gap():
    """A 0.5 Hz sine with 3 s missing: each segment's filtered q̇ follows the sine, and no grid
    row falls inside the gap (the one-segment spline ran through it)."""
    dt, w = 0.005, 2 * np.pi * 0.5
    t = np.arange(0, 30, dt)
    t = t[(t < 12) | (t >= 15)]
    q = np.sin(w * t)[:, None] * np.ones(2)
    f = filter_log(t, q, np.zeros_like(q))
    k = f.keep
    assert not np.any((f.t[k] > 12) & (f.t[k] < 15))
    np.testing.assert_allclose(f.qd[k, 0], w * np.cos(w * f.t[k]), atol=0.01 * w)
    assert [s["used"] for s in f.segments] == [True, True] and f.gaps_s == [pytest.approx(3.0 + dt)]
    assert f.duration_s == pytest.approx(30 - 3 - 4 * 2 / f.cutoff, abs=0.05)


def test_identify_splits_a_log_at_a_gap_and_reports_it(tmp_path, capsys, log):
    t = log["arrays"]["t"].copy()
    cut = len(t) // 2
    t[cut:] += 5.0
    gap = _variant(log, "gap.npz", t=t)
    rc, out, err, js = _identify(tmp_path, capsys, "--data", gap, "--delay", "0")
    assert rc == 0, err
    doc = json.loads(js.read_text())
    rc0, _, _, js0 = _identify(tmp_path, capsys, "--data", log["path"], "--delay", "0")
    base = json.loads(js0.read_text())
    seg = doc["segments"]
    assert seg["count"] == 2 and seg["of"] == 2 and seg["gaps_s"] == [pytest.approx(5.0, abs=0.02)]
    # the same samples, fewer rows (each segment loses its own edges), no invented 5 s
    assert doc["rows_used"] < base["rows_used"]
    assert doc["log_length"]["log_duration_s"] < base["log_length"]["log_duration_s"]
    assert "split at 1 gap" in out
    truth = log["truth"]["robot"]
    for i, name in enumerate(doc["joints"]):
        d = doc["joints"][name]["damping"]
        assert abs(d - truth["damping"][i]) < 0.25 * truth["damping"][i] + 0.1, (name, d, truth["damping"][i])


def test_gap_leaving_no_usable_segment_refused(tmp_path, capsys, log):
    n = len(log["arrays"]["t"])
    t = np.cumsum(np.where(np.arange(n) % 3 == 0, 0.2, 0.01))  # a 0.2 s gap every third sample
    bad = _variant(log, "shattered.npz", t=t)
    _refused(tmp_path, capsys, "--data", bad, "--delay", "0", match=r"shattered.npz: .*too short")


# -- memory: the friction-only fit never builds the full regressor --------------------------

def test_friction_only_fit_contracts_the_regressor_in_chunks(log):
    """Without --inertial the fit needs only Y π: evaluated at most REGRESSOR_CHUNK states at a
    time (so the working memory does not grow with the log beyond its (N, n) signals), and
    equal to the full (N, n, 10 n) regressor's contraction."""
    from dynamics.eom.chain import extract_chain
    from dynamics.identification import inertial_id
    from dynamics.identification.friction import get_model
    from dynamics.identification.regressor import Regressor
    from dynamics.identification.trials import trial_model

    reg = Regressor(extract_chain(trial_model()))
    a = log["arrays"]
    full = inertial_id._columns(a["t"], a["q"], a["tau"], reg, max_delay=0.04)  # identify's grid
    part = inertial_id._columns(a["t"], a["q"], a["tau"], reg, max_delay=0.04, pi=reg.nominal)
    ref = np.einsum("nip,p->ni", full.Y, reg.nominal)
    np.testing.assert_allclose(part.Ypi, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())

    calls = []

    class Counting:
        def __init__(self, inner):
            self.inner = inner

        def __getattr__(self, name):
            return getattr(self.inner, name)

        def __call__(self, q, qd, qdd):
            calls.append(len(q))
            return self.inner(q, qd, qdd)

    old = inertial_id.REGRESSOR_CHUNK
    inertial_id.REGRESSOR_CHUNK = 256
    try:
        chunked = inertial_id.identify(a["t"], a["q"], a["tau"], Counting(reg), get_model("coulomb-viscous"),
                                       inertial=False, delay="auto")
    finally:
        inertial_id.REGRESSOR_CHUNK = old
    assert calls and max(calls) <= 256
    one = inertial_id.identify(a["t"], a["q"], a["tau"], reg, get_model("coulomb-viscous"), inertial=False,
                               delay="auto")
    np.testing.assert_allclose(chunked.friction, one.friction, rtol=1e-9)
    assert chunked.delay == pytest.approx(one.delay, rel=1e-9)

    # and against the one-shot fit on the full regressor (what identify did before)
    y0 = full.tau - ref
    phi, _, _, _ = inertial_id.friction_fit(y0, full.filt.qd, get_model("coulomb-viscous"),
                                            np.abs(full.qd) >= inertial_id.DEFAULT_V_BAND,
                                            v_band=inertial_id.DEFAULT_V_BAND, columns=full.filt.parallel)
    ref_fit = inertial_id.identify(a["t"], a["q"], a["tau"], reg, get_model("coulomb-viscous"), inertial=False,
                                   delay=0.0)
    np.testing.assert_allclose(ref_fit.friction, phi, rtol=1e-9, atol=1e-12)


def test_inertial_fit_too_large_for_memory_refused_up_front(tmp_path, capsys, log, monkeypatch):
    from dynamics.identification import identify_pipeline

    monkeypatch.setattr(identify_pipeline, "available_memory", lambda: 1e6)  # 1 MB left
    line = _refused(tmp_path, capsys, "--data", log["path"], "--inertial",
                    match=r"base.npz: --inertial on \d+ samples needs about [\d.]+ GB .*GB available")
    assert "drop --inertial" in line
