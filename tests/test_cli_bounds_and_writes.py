"""Numeric flags refused while parsing (no NaN, no infinity, documented ranges), and every
output complete or absent: a write that fails after the work (a full disk) is one line
``error: cannot write PATH: REASON``, exit 2, no 0-byte or partial file, and the outputs that
could be written are.

A full disk is injected at the OS level without root: writes to the chosen files go to
``/dev/full``, whose every write fails with ENOSPC in the kernel (the file itself is created
first, as on a real full disk, so code that writes in place leaves its 0-byte file). rerun
writes from Rust, so its mid-run failure is a real one: a child process under a file-size
limit (RLIMIT_FSIZE, EFBIG).
"""

from __future__ import annotations

import builtins
import errno
import io
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from outputs import OutputWriteError, atomic_write, save_npz_atomic, write_json, write_text_atomic

ROOT = Path(__file__).resolve().parent.parent


def _disk_full_for(monkeypatch, *names: str) -> None:
    """Writes to files called ``name`` (or their temporary ``.name.*``) fail with ENOSPC."""
    real_open = builtins.open

    def full_open(file, mode="r", *args, **kwargs):
        if isinstance(file, (str, os.PathLike)) and any(c in mode for c in "wax+"):
            name = Path(os.fspath(file)).name
            if any(name == n or name.startswith(f".{n}.") for n in names):
                real_open(file, "ab").close()  # the file exists, its data never arrive
                return real_open("/dev/full", mode.replace("x", "w"), *args, **kwargs)
        return real_open(file, mode, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", full_open)
    monkeypatch.setattr(io, "open", full_open)


def _names(folder: Path) -> list[str]:
    """Everything in ``folder``, hidden temporary files included."""
    return sorted(p.name for p in folder.iterdir())


def _one_error(err: str, path: Path, reason: str = "No space left on device") -> None:
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert f"error: cannot write {path}: {reason}" in lines, err
    assert "Traceback" not in err


# ---------------------------------------------------------------- the helper
def test_atomic_write_on_a_full_disk_leaves_nothing(tmp_path, monkeypatch):
    old = tmp_path / "old.txt"
    old.write_text("the user's")
    _disk_full_for(monkeypatch, "new.npz", "old.txt")
    with pytest.raises(OutputWriteError) as e:
        save_npz_atomic(tmp_path / "new.npz", a=np.zeros(1000))
    assert str(e.value) == f"cannot write {tmp_path / 'new.npz'}: No space left on device"
    assert e.value.errno == errno.ENOSPC and isinstance(e.value, OSError)
    with pytest.raises(OutputWriteError, match="No space left"):
        write_text_atomic(old, "half a new text")
    assert _names(tmp_path) == ["old.txt"] and old.read_text() == "the user's"


def test_atomic_write_complete_and_exact_path(tmp_path):
    p = save_npz_atomic(tmp_path / "log.npz", t=np.arange(3.0))
    assert p == tmp_path / "log.npz" and np.load(p)["t"].tolist() == [0.0, 1.0, 2.0]
    with pytest.raises(RuntimeError):
        with atomic_write(tmp_path / "log.npz", "wb") as f:
            f.write(b"partial")
            raise RuntimeError("the writer failed half way")
    assert _names(tmp_path) == ["log.npz"] and np.load(p)["t"].size == 3  # the old file stands
    write_json(tmp_path / "a.json", {"x": float("nan")})
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": None}
    assert (tmp_path / "a.json").stat().st_mode & 0o044  # an ordinary output, not mkstemp's 0600


def test_atomic_write_in_a_folder_that_became_read_only(tmp_path):
    """A folder made read-only after the path checks: one line, no traceback (root-proof)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    script = (f"import os; from outputs import write_text_atomic, OutputWriteError\n"
              f"os.chmod({str(ro)!r}, 0o555)\n"
              f"try:\n    write_text_atomic({str(ro / 'x.xml')!r}, '<mujoco/>')\n"
              f"except OutputWriteError as e:\n    print(e)\n")
    cmd = [sys.executable, "-c", script]
    if os.geteuid() == 0:
        cmd = ["setpriv", "--bounding-set", "-dac_override,-dac_read_search", *cmd]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=60)
    ro.chmod(0o755)
    assert out.stdout.strip() == f"cannot write {ro / 'x.xml'}: Permission denied", out.stderr
    assert _names(ro) == []


# ---------------------------------------------------------------- make-log
def _fake_log(**_):
    from dynamics.identification.robot_log import LogResult

    t = np.arange(0.0, 1.0, 0.01)
    q = np.zeros((t.size, 6))
    return LogResult(log={"t": t, "q": q, "qd": q, "tau": q, "joint_names": np.array(["a"] * 6)},
                     truth={"excitation": {"cond": 3.0, "predicted_rel_std": [[0.1] * 6]}},
                     truth_arrays={"q": q}, robot_xml="<mujoco/>", info={"wall_s": 0.0})


@pytest.mark.parametrize("full", ["log.npz", "all"])
def test_make_log_full_disk(tmp_path, monkeypatch, capsys, full):
    from dynamics.cli import main
    from dynamics.identification import robot_log

    monkeypatch.setattr(robot_log, "make_log", _fake_log)
    everything = ["log.npz", "log.truth.npz", "log.robot.xml", "log.truth.json"]
    _disk_full_for(monkeypatch, *(everything if full == "all" else [full]))
    out = tmp_path / "log.npz"
    assert main(["make-log", "--robot-seed", "1", "--duration", "10", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    failed = everything if full == "all" else [full]
    for name in failed:
        _one_error(err, tmp_path / name)
    assert err.count("error:") == len(failed)
    # Nothing partial; what could be written, was (the truth beside a log that failed).
    assert _names(tmp_path) == sorted(set(everything) - set(failed))
    if full != "all":
        assert json.loads((tmp_path / "log.truth.json").read_text())["log"] == str(out)


# ---------------------------------------------------------------- identify
def _fake_identification(**kw):
    """What run_identification returns, and the files it writes, in milliseconds."""
    doc = {"friction_model": "coulomb-viscous", "inertial": False, "delay_s": 0.0, "condition_number": 1.0,
           "filter": {"cutoff_hz": 5.0}, "joints": {"waist": {"damping": 2.0, "frictionloss": 0.5}},
           "log_length": {"log_duration_s": 20.0, "rel_std": [[0.01]], "worst": "waist", "goal": 0.05,
                          "unresolved": []},
           "recommended_duration_s": 30.0}
    if kw["write_model"] is not None:
        Path(kw["write_model"]).write_text("<mujoco/>")
        doc["written_model"] = {"path": str(kw["write_model"]), "links": {}, "warnings": []}
    return doc


@pytest.mark.parametrize("full", ["id.xml", "id.json"])
def test_identify_full_disk_keeps_the_other_output(tmp_path, monkeypatch, capsys, full):
    from dynamics.cli import main
    from dynamics.identification import identify_pipeline

    monkeypatch.setattr(identify_pipeline, "run_identification", _fake_identification)
    (tmp_path / "fit.npz").write_bytes(b"")
    _disk_full_for(monkeypatch, full)
    js, xml = tmp_path / "id.json", tmp_path / "id.xml"
    rc = main(["identify", "--data", str(tmp_path / "fit.npz"), "--json", str(js), "--write-model", str(xml)])
    cap = capsys.readouterr()
    assert rc == 2
    _one_error(cap.err, tmp_path / full)
    assert cap.err.count("error:") == 1
    if full == "id.xml":  # the fit is not lost: the JSON has it and says what failed
        assert _names(tmp_path) == ["fit.npz", "id.json"]
        doc = json.loads(js.read_text())
        assert doc["joints"]["waist"]["damping"] == 2.0
        assert doc["written_model"]["path"] == str(xml)
        assert doc["written_model"]["error"] == f"cannot write {xml}: No space left on device"
        assert "json: " in cap.out
    else:
        assert _names(tmp_path) == ["fit.npz", "id.xml"] and xml.read_text() == "<mujoco/>"
        assert "json: " not in cap.out


def test_identify_json_points_at_the_written_model(tmp_path, monkeypatch, capsys):
    from dynamics.cli import main
    from dynamics.identification import identify_pipeline

    monkeypatch.setattr(identify_pipeline, "run_identification", _fake_identification)
    (tmp_path / "fit.npz").write_bytes(b"")
    js, xml = tmp_path / "id.json", tmp_path / "id.xml"
    assert main(["identify", "--data", str(tmp_path / "fit.npz"), "--json", str(js), "--write-model", str(xml)]) == 0
    doc = json.loads(js.read_text())
    assert doc["written_model"] == {"path": str(xml), "links": {}, "warnings": []}
    assert xml.read_text() == "<mujoco/>" and _names(tmp_path) == ["fit.npz", "id.json", "id.xml"]


def test_write_model_full_disk_leaves_no_half_model(tmp_path, monkeypatch):
    from dynamics.identification.identified_model import write_model

    names = ["waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate"]
    _disk_full_for(monkeypatch, "m.xml")
    with pytest.raises(OutputWriteError, match=r"cannot write .*m\.xml: No space left on device"):
        write_model(None, names, None, np.ones(6), np.ones(6) * 0.1, tmp_path / "m.xml")
    assert _names(tmp_path) == []


# ---------------------------------------------------------------- observe --json (through dynamics.cli.main)
def test_observe_json_full_disk_is_one_line(tmp_path, monkeypatch, capsys):
    from dynamics import observer_trial
    from dynamics.cli import main

    class R:
        hold_mass, move_mass, move_com, com_error = 0.1, 0.1, np.zeros(3), 0.0
        hold_error = move_error = 0.0

    monkeypatch.setattr(observer_trial, "payload_trial", lambda *a, **k: R())
    _disk_full_for(monkeypatch, "obs.json")
    assert main(["observe", "--masses", "0.1", "--json", str(tmp_path / "obs.json")]) == 2
    _one_error(capsys.readouterr().err, tmp_path / "obs.json")
    assert _names(tmp_path) == []


# ---------------------------------------------------------------- rerun
def test_rerun_cannot_start_the_file(tmp_path, monkeypatch):
    """The file cannot even be started (rerun writes its header at once)."""
    import tempfile

    from recording import open_recording

    real = tempfile.mkstemp

    def full_mkstemp(*a, **k):  # the temporary .rrd is the kernel's always-full device
        fd, tmp = real(*a, **k)
        os.close(fd)
        os.unlink(tmp)
        os.symlink("/dev/full", tmp)
        return os.open(tmp, os.O_WRONLY), tmp

    monkeypatch.setattr(tempfile, "mkstemp", full_mkstemp)
    with pytest.raises(OutputWriteError, match=rf"cannot write {tmp_path / 'r.rrd'}: No space left on device"):
        open_recording(tmp_path / "r.rrd")
    assert _names(tmp_path) == []


def test_rerun_full_disk_mid_run_is_one_line_and_no_file(tmp_path):
    """A real write failure in rerun's writer thread half way through `simulate --rerun`."""
    rrd = tmp_path / "sim.rrd"

    def limit():  # files of this process may not grow past 200 kB: writes beyond fail (EFBIG)
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, resource.RLIM_INFINITY))

    env = dict(os.environ, MUJOCO_GL="egl", PYTHONDONTWRITEBYTECODE="1")
    out = subprocess.run([sys.executable, "-m", "dynamics", "simulate", "--duration", "1", "--no-plots",
                          "--out", str(tmp_path / "plots"), "--rerun", str(rrd)],
                         capture_output=True, text=True, cwd=ROOT, env=env, preexec_fn=limit, timeout=300)
    assert out.returncode == 2, out.stderr[-3000:]
    assert f"error: cannot write {rrd}: " in out.stderr and "Traceback" not in out.stderr
    assert [n for n in _names(tmp_path) if "rrd" in n] == []  # no truncated recording, no temporary
    assert "rerun recording:" not in out.stdout  # never announced as written when it was not


# ---------------------------------------------------------------- numbers refused while parsing
@pytest.mark.parametrize("flag, value", [
    ("--duration", "inf"), ("--duration", "1e9"), ("--duration", "nan"), ("--duration", "9"),
    ("--candidates", "0"), ("--candidates", "1001"), ("--candidates", "2.5"),
    ("--rate", "nan"), ("--rate", "inf"), ("--jitter", "nan"), ("--jitter", "inf"),
    ("--delay", "nan"), ("--delay", "inf"), ("--gain-error", "nan"), ("--gain-error", "-inf"),
    ("--robot-seed", "-1"), ("--excitation-seed", "-1"),
])
def test_make_log_numbers_refused_before_work(tmp_path, monkeypatch, capsys, flag, value):
    from dynamics.cli import main
    from dynamics.identification import robot_log

    def work(**_):
        raise AssertionError("make_log ran with a bad number")

    monkeypatch.setattr(robot_log, "make_log", work)
    argv = ["make-log", "--out", str(tmp_path / "log.npz"), f"{flag}={value}"]
    if flag != "--robot-seed":
        argv += ["--robot-seed", "1"]
    t0 = time.perf_counter()
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and time.perf_counter() - t0 < 5
    assert f"argument {flag}: " in err and repr(value) in err and "Traceback" not in err
    assert len(err.strip().splitlines()[-1]) > 0 and _names(tmp_path) == []


def test_make_log_duration_message_says_why(capsys):
    from dynamics.cli import main

    with pytest.raises(SystemExit):
        main(["make-log", "--robot-seed", "1", "--out", "x.npz", "--duration", "1e9"])
    err = capsys.readouterr().err
    assert "[10, 3600] s" in err and "GB of memory" in err


@pytest.mark.parametrize("argv, flag, value", [
    (["--hold", "nan"], "--hold", "nan"), (["--hold", "1e9"], "--hold", "1e9"), (["--hold", "0.1"], "--hold", "0.1"),
    (["--move", "inf"], "--move", "inf"), (["--move", "1e6"], "--move", "1e6"),
    (["--offset", "0", "0", "nan"], "--offset", "nan"), (["--offset", "0", "inf", "0"], "--offset", "inf"),
    (["--offset", "0", "0", "5"], "--offset", "5"),
    (["--masses", "0.1", "nan"], "--masses", "nan"), (["--masses", "inf"], "--masses", "inf"),
])
def test_observe_numbers_refused_before_work(monkeypatch, capsys, argv, flag, value):
    import dynamics
    from dynamics.cli import main

    def work(*a, **k):
        raise AssertionError("observe derived the EOM with a bad number")

    monkeypatch.setattr(dynamics, "derive_eom", work)
    t0 = time.perf_counter()
    with pytest.raises(SystemExit) as e:
        main(["observe", *argv])
    err = capsys.readouterr().err
    assert e.value.code == 2 and time.perf_counter() - t0 < 5
    assert f"argument {flag}: " in err and repr(value) in err and "Traceback" not in err


def test_good_numbers_still_parse():
    from dynamics.cli import build_parser

    a = build_parser().parse_args(["make-log", "--robot-seed", "0", "--out", "x.npz", "--duration", "3600",
                                   "--candidates", "1", "--rate", "500", "--jitter", "0", "--delay", "0.05",
                                   "--gain-error", "20"])
    assert (a.duration, a.candidates, a.rate, a.delay, a.gain_error) == (3600.0, 1, 500.0, 0.05, 20.0)
    b = build_parser().parse_args(["observe", "--hold", "0.3", "--move", "300", "--offset", "0", "0", "-0.25",
                                   "--masses", "2"])
    assert (b.hold, b.move, b.offset, b.masses) == (0.3, 300.0, [0.0, 0.0, -0.25], [2.0])


def test_finite_number_one_sided_refuses_infinity():
    import argparse

    from outputs.argtypes import finite_number

    parse = finite_number("s", low=0.0)
    assert parse("1e300") == 1e300
    for bad in ("inf", "-inf", "nan", "-1", "x"):
        with pytest.raises(argparse.ArgumentTypeError, match=repr(bad)):
            parse(bad)


def test_payload_trial_refuses_non_finite_before_work(monkeypatch):
    import dynamics
    from dynamics.observer_trial import payload_trial

    def work(*a, **k):
        raise AssertionError("payload_trial derived the EOM with a bad number")

    monkeypatch.setattr(dynamics, "derive_eom", work)
    for kw, match in (({"offset": (0.0, 0.0, float("nan"))}, "offset must be 3 finite"),
                      ({"hold": float("nan")}, "hold must be a finite"), ({"move": 1e9}, "move must be a finite")):
        with pytest.raises(ValueError, match=match):
            payload_trial(0.1, **kw)


# ---------------------------------------------------------------- simulate --save, Trial.save
def test_trial_save_full_disk_leaves_no_partial_log(tmp_path, monkeypatch):
    from dynamics.identification.trials import Trial

    t = np.arange(5) * 0.01
    z = np.zeros((5, 2))
    trial = Trial(t=t, q=z, qd=z, qdd=z, tau=z, joint_names=["a", "b"], dt=0.01)
    assert trial.save(tmp_path / "ok").name == "ok.npz"  # numpy's rule: .npz appended
    np.testing.assert_array_equal(np.load(tmp_path / "ok.npz")["t"], t)
    _disk_full_for(monkeypatch, "trial.npz")
    with pytest.raises(OutputWriteError, match="No space left on device"):
        trial.save(tmp_path / "trial.npz")
    assert _names(tmp_path) == ["ok.npz"]


def test_simulate_save_full_disk_is_one_line(tmp_path, monkeypatch, capsys):
    from dynamics.cli import main

    _disk_full_for(monkeypatch, "sim.npz")
    rc = main(["simulate", "--duration", "0.2", "--no-plots", "--out", str(tmp_path / "plots"),
               "--save", str(tmp_path / "sim.npz")])
    assert rc == 2
    _one_error(capsys.readouterr().err, tmp_path / "sim.npz")
    assert "sim.npz" not in " ".join(_names(tmp_path))


def test_expert_rerun_full_disk_keeps_the_episodes_and_their_json(tmp_path):
    """The recording fails when it is finished: the episode ran, so its JSON is still written
    (naming the failure), the one error line is the recording's, and no partial .rrd is left."""
    rrd, js = tmp_path / "ex.rrd", tmp_path / "ex.json"

    def limit():  # a 4 MB recording cannot grow past 500 kB; the 3 kB JSON can be written
        resource.setrlimit(resource.RLIMIT_FSIZE, (500_000, resource.RLIM_INFINITY))

    env = dict(os.environ, MUJOCO_GL="egl", PYTHONDONTWRITEBYTECODE="1")
    out = subprocess.run([sys.executable, "-m", "envs.expert", "--episodes", "1", "--seed", "3",
                          "--json", str(js), "--rerun", str(rrd)],
                         capture_output=True, text=True, cwd=ROOT, env=env, preexec_fn=limit, timeout=300)
    assert out.returncode == 2, out.stderr[-3000:]
    assert f"error: cannot write {rrd}: " in out.stderr and "Traceback" not in out.stderr
    doc = json.loads(js.read_text())
    assert doc["n_episodes"] == 1 and doc["success_rate"] == 1.0  # the episode itself poured
    assert doc["rerun_error"].startswith(f"cannot write {rrd}: ")
    assert [n for n in _names(tmp_path) if "rrd" in n] == []
    assert f"wrote {rrd}" not in out.stdout


@pytest.mark.parametrize("argv", [
    ["fit-friction", "--seed", "-1"], ["fit-friction", "--heldout-seed", "-1"], ["simulate", "--seed", "-1"],
    ["make-log", "--robot-seed", str(2**31), "--out", "x.npz"],
])
def test_dynamics_seeds_are_the_one_seed_type(argv, capsys):
    """Every seed flag of ``python -m dynamics`` goes through outputs.argtypes.seed."""
    from dynamics.cli import main

    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert f"must be an integer in 0..{2**31 - 1}, got '{argv[2]}'" in capsys.readouterr().err


VIDEO_CHILD = """
import resource, sys
from pathlib import Path
import numpy as np
from outputs import OutputWriteError, write_video
rng = np.random.default_rng(0)
frames = [rng.integers(0, 255, (96, 96, 3), dtype=np.uint8) for _ in range(40)]
write_video(Path(sys.argv[1]) / ("ok" + sys.argv[2]), frames[:4], fps=5)
resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, resource.RLIM_INFINITY))  # then the disk is full
try:
    write_video(Path(sys.argv[1]) / ("v" + sys.argv[2]), frames, fps=5)
except OutputWriteError as exc:
    print(exc)
"""


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_video_full_disk_leaves_no_partial_video(tmp_path, suffix):
    """Pillow and ffmpeg both swallow a failed write (a truncated file, no exception): the one
    video writer must notice, say so and leave nothing."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONDONTWRITEBYTECODE="1")
    out = subprocess.run([sys.executable, "-c", VIDEO_CHILD, str(tmp_path), suffix], capture_output=True,
                         text=True, cwd=ROOT, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.startswith(f"cannot write {tmp_path / ('v' + suffix)}: "), (out.stdout, out.stderr[-2000:])
    assert _names(tmp_path) == [f"ok{suffix}"]  # no truncated video, no temporary


def test_evaluate_rerun_full_disk_keeps_the_results_json(tmp_path):
    """The recording fails as it is finished: the evaluation's JSON is still written, with the
    failure in it; one error line, exit 2, no partial .rrd."""
    rrd, js = tmp_path / "ev.rrd", tmp_path / "ev.json"

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, resource.RLIM_INFINITY))

    env = dict(os.environ, MUJOCO_GL="egl", PYTHONDONTWRITEBYTECODE="1")
    out = subprocess.run([sys.executable, "-m", "training.evaluate", "--policy", "sac_state_servo", "--episodes", "1",
                          "--seed", "10000", "--compare", "", "--json", str(js), "--rerun", str(rrd)],
                         capture_output=True, text=True, cwd=ROOT, env=env, preexec_fn=limit, timeout=300)
    assert out.returncode == 2, out.stderr[-3000:]
    assert f"error: cannot write {rrd}: " in out.stderr and "Traceback" not in out.stderr
    doc = json.loads(js.read_text())
    assert doc["results"]["trained"]["n_episodes"] == 1
    assert doc["rerun_error"].startswith(f"cannot write {rrd}: ")
    assert [n for n in _names(tmp_path) if "rrd" in n] == []
    assert "rerun recording:" not in out.stdout


def test_atomic_write_through_a_symlink_keeps_the_link_and_the_mode(tmp_path):
    """Like open(): a symlinked output is written where it points, and an existing file keeps its mode."""
    shared = tmp_path / "shared"
    shared.mkdir()
    real = shared / "results.json"
    real.write_text("old")
    real.chmod(0o640)
    link = tmp_path / "results.json"
    link.symlink_to(real)
    write_text_atomic(link, "new")
    assert link.is_symlink() and real.read_text() == "new"
    assert (real.stat().st_mode & 0o777) == 0o640
    assert sorted(p.name for p in shared.iterdir()) == ["results.json"]  # no temporary left
