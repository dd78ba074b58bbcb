"""The one log loader (``Trial.load``, ``fit-friction --data``): ``t`` against ``dt``, units,
and damaged or wrong-format files (issue 11, defect 5). Small synthetic logs, no simulation."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from dynamics.identification.trials import Trial, TrialError

N, J = 400, 6


def _arrays(step: float = 0.001, jitter: float = 0.0, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(N) * step
    if jitter:
        t = t + rng.uniform(-jitter, jitter, N) * step
    w = 2 * np.pi * np.arange(1, J + 1) * 0.5
    q = np.sin(np.outer(t, w))
    qd = np.cos(np.outer(t, w)) * w
    return {"t": t, "q": q, "qd": qd, "tau": rng.normal(size=(N, J))}


def _save(tmp_path, name="log.npz", **arrays) -> str:
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


def test_t_and_a_matching_dt_load(tmp_path):
    a = _arrays()
    trial = Trial.load(_save(tmp_path, **a, dt=np.array(0.001)))
    assert trial.dt == pytest.approx(0.001, rel=1e-9) and len(trial) == N
    # no qdd: central differences of qd over t
    w = 2 * np.pi * 3 * 0.5
    np.testing.assert_allclose(trial.qdd[1:-1, 2], -np.sin(a["t"][1:-1] * w) * w * w, atol=0.05 * w * w)


def test_jittered_sampling_is_accepted(tmp_path):
    a = _arrays(jitter=0.2)
    trial = Trial.load(_save(tmp_path, **a))
    assert trial.dt == pytest.approx(0.001, rel=0.05)
    np.testing.assert_array_equal(trial.t, a["t"])
    w = 2 * np.pi * 0.5
    np.testing.assert_allclose(trial.qdd[1:-1, 0], -np.sin(a["t"][1:-1] * w) * w * w, atol=0.05)


@pytest.mark.parametrize("edit, match", [
    (dict(dt=np.array(0.01)), r"'dt' = 0.01 s disagrees with the median step of 't', 0.001 s"),
    (dict(dt=np.array(-0.001)), r"'dt' must be a positive number of seconds, got -0.001"),
    (dict(dt=np.full(N, 0.001)), r"'dt' must be a single number \(s\), got an array of shape \(400,\)"),
    (dict(t=np.arange(N) * 1.0), r"median step of 't' is 1 s, above 0.1 s: is it in milliseconds"),
    (dict(t=np.arange(N) * 1e-6), r"median step of 't' is 1e-06 s, below 0.0001 s"),
    (dict(t=np.r_[np.arange(200), np.arange(200)] * 0.001), r"'t' must increase strictly; t\[200\] = 0.0 <= t\[199\]"),
    (dict(t=None, dt=np.array(1.0)), r"'dt' is 1 s, above 0.1 s"),
    (dict(t=None), r"needs 't' \(sample times, s\) or 'dt'"),
    (dict(t=np.arange(N)[:, None] * 0.001), r"'t' must be a 1-D array"),
    (dict(q=np.array(["a"] * N)), r"array 'q' is not numeric"),
    (dict(tau=np.zeros((N - 1, J))), r"log.npz: mismatched lengths: tau has 399 samples"),
])
def test_bad_logs_are_refused_by_name(tmp_path, edit, match):
    a = _arrays()
    a.update(edit)
    a = {k: v for k, v in a.items() if v is not None}
    with pytest.raises(TrialError, match=match):
        Trial.load(_save(tmp_path, **a))


def test_damaged_and_wrong_format_files(tmp_path):
    good = _save(tmp_path, **_arrays())
    data = good.read_bytes()
    cut = tmp_path / "truncated.npz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(TrialError, match=r"truncated.npz: (not a readable|damaged) .npz archive"):
        Trial.load(cut)
    # a member whose bytes were damaged inside an intact zip directory
    bad = tmp_path / "crc.npz"
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(bad, "w") as zout:
        for info in zin.infolist():
            raw = zin.read(info)
            if info.filename == "q.npy":
                raw = raw[:200]  # shorter than its header says
            zout.writestr(info.filename, raw)
    with pytest.raises(TrialError, match=r"crc.npz: damaged .npz archive"):
        Trial.load(bad)
    npy = tmp_path / "q.npz"
    with open(npy, "wb") as fh:
        np.save(fh, np.zeros((N, J)))
    with pytest.raises(TrialError, match=r"q.npz: holds a single array \(.npy format\)"):
        Trial.load(npy)
    text = tmp_path / "notes.npz"
    text.write_text("t,q0,q1\n0,1,2\n")
    with pytest.raises(TrialError, match=r"notes.npz: not an .npz archive; expected an .npz log .* t .*q .*tau"):
        Trial.load(text)
    obj = tmp_path / "obj.npz"
    np.savez(obj, **_arrays(), joint_names=np.array([{"a": 1}], dtype=object))
    with pytest.raises(TrialError, match=r"obj.npz: array 'joint_names' holds Python objects"):
        Trial.load(obj)


def test_cli_refuses_a_bad_log_before_any_work(tmp_path, capsys):
    from dynamics.cli import main

    a = _arrays()
    path = _save(tmp_path, **a, dt=np.array(0.01))
    rc = main(["fit-friction", "--data", str(path), "--no-plots", "--quiet",
               "--model", str(tmp_path / "unused-model-not-read.xml")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "disagrees with the median step" in err and "Traceback" not in err
