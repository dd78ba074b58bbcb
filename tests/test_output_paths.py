"""Every output path is checked before the work starts, one way for all commands
(:mod:`outputs`), and the tour's output folder is never someone else's (issue 11, defects 4, 6)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from outputs import OutputPathError, check_output_dir, write_json

ROOT = Path(__file__).resolve().parent.parent
SKEW = ROOT / "tests" / "models" / "skew_chain.xml"


def _no_nan(text: str):
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"JSON holds {c}"))


def _read_only_dir(tmp_path) -> Path:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    return ro


def _unprivileged(cmd: list[str]) -> list[str]:
    if os.geteuid() != 0:
        return cmd
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: permission bits cannot be made to apply")
    return ["setpriv", "--bounding-set", "-dac_override,-dac_read_search", *cmd]


def _forbid(monkeypatch, module, name):
    def work(*a, **k):
        raise AssertionError(f"{module.__name__}.{name} ran although an output path was bad")
    monkeypatch.setattr(module, name, work)


# ---------------------------------------------------------------- outputs.check_output_dir
def test_check_output_dir(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputPathError, match=r"--out is a file, not a folder"):
        check_output_dir(tmp_path / "f", what="--out")
    with pytest.raises(OutputPathError, match=r"parent folder does not exist: .*missing"):
        check_output_dir(tmp_path / "missing" / "plots", what="--out")
    assert check_output_dir(tmp_path / "missing" / "plots", create_parents=True).is_dir()
    (tmp_path / ".write_test").write_text("the user's")
    assert check_output_dir(tmp_path) == tmp_path
    assert sorted(p.name for p in tmp_path.iterdir()) == [".write_test", "f", "missing"]
    assert (tmp_path / ".write_test").read_text() == "the user's"


def test_write_json_has_no_nan(tmp_path):
    p = write_json(tmp_path / "a.json", {"x": float("nan"), "y": [float("inf"), 1.5]})
    assert _no_nan(p.read_text()) == {"x": None, "y": [None, 1.5]}
    assert p.stat().st_mode & 0o044  # readable by others, like any output (mkstemp's 0600 undone)


# ---------------------------------------------------------------- dynamics derive / fit-friction / simulate
def test_derive_json_checked_before_deriving(tmp_path, monkeypatch, capsys):
    import dynamics
    from dynamics.cli import main

    _forbid(monkeypatch, dynamics, "derive_eom")
    for bad, match in ((tmp_path / "missing" / "x.json", "folder does not exist"),
                       (tmp_path, "must end in .json"),
                       (tmp_path / "d.json", "is a folder, not a file")):
        if bad.name == "d.json":
            bad.mkdir()
        assert main(["derive", "--model", str(SKEW), "--json", str(bad)]) == 2
        err = capsys.readouterr().err
        assert match in err and "--json" in err and "Traceback" not in err


@pytest.mark.parametrize("extra, match", [
    (["--json", "{tmp}"], "must end in .json"),
    (["--json", "{tmp}/dir.json"], "--json path is a folder"),
    (["--json", "{tmp}/missing/fit.json"], "--json: folder does not exist"),
    (["--out", "{tmp}/file.txt"], "--out is a file, not a folder"),
    (["--out", "{tmp}/missing/plots"], "--out: parent folder does not exist"),
])
def test_fit_friction_outputs_checked_before_any_work(tmp_path, monkeypatch, capsys, extra, match):
    from dynamics.identification import friction_experiment
    from dynamics.cli import main

    (tmp_path / "dir.json").mkdir()
    (tmp_path / "file.txt").write_text("x")
    monkeypatch.chdir(tmp_path)  # where the default --out (./out/friction) would go
    _forbid(monkeypatch, friction_experiment, "setup")
    argv = ["fit-friction", "--quiet", *[a.format(tmp=tmp_path) for a in extra]]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err
    assert not (tmp_path / "missing").exists()
    assert not (tmp_path / "out").exists()  # a refused run creates no folder either


def test_fit_friction_json_inside_a_new_out_folder(tmp_path, monkeypatch):
    """What the tour does: --json inside the --out folder that the run creates."""
    from dynamics.identification import cli_friction

    seen = {}

    def fake_fit(args, recorder=None):
        seen.update(out=args.out, json=args.json)
        return 0

    monkeypatch.setattr(cli_friction, "_fit", fake_fit)
    out = tmp_path / "friction"
    assert cli_friction._fit_cmd(_fit_args(out, out / "fit.json")) == 0
    assert seen == {"out": out, "json": out / "fit.json"} and out.is_dir()


def _fit_args(out, json_path):
    import argparse

    from dynamics.cli import build_parser

    ns = build_parser().parse_args(["fit-friction", "--out", str(out), "--json", str(json_path)])
    assert isinstance(ns, argparse.Namespace)
    return ns


def test_simulate_outputs_checked_before_any_work(tmp_path, monkeypatch, capsys):
    from dynamics.identification import trials
    from dynamics.cli import main

    _forbid(monkeypatch, trials, "trial_model")
    assert main(["simulate", "--no-plots", "--save", str(tmp_path / "x.txt")]) == 2
    assert "--save path must end in .npz" in capsys.readouterr().err


def test_fit_friction_into_an_unwritable_folder(tmp_path):
    ro = _read_only_dir(tmp_path)
    try:
        res = subprocess.run(_unprivileged([sys.executable, "-m", "dynamics", "fit-friction", "--quiet",
                                            "--no-plots", "--json", str(ro / "fit.json")]),
                             cwd=ROOT, capture_output=True, text=True, timeout=120)
    finally:
        ro.chmod(0o755)
    assert res.returncode == 2, res.stdout + res.stderr
    assert "--json: cannot write" in res.stderr and "not writable" in res.stderr
    assert "fitting trial" not in res.stdout  # refused before the work
    assert list(ro.iterdir()) == []


def test_default_out_is_documented_in_help(capsys):
    from dynamics.cli import main

    for cmd in ("fit-friction", "simulate"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "default: out/friction/ under the current working directory" in text


# ---------------------------------------------------------------- training.evaluate
@pytest.mark.parametrize("extra, match", [
    (["--json", "{tmp}/missing/r.json"], "--json: folder does not exist"),
    (["--json", "{tmp}/r.txt"], "--json path must end in .json"),
    (["--video", "{tmp}/x.avi"], "--video path must end in .mp4 or .gif"),
    (["--video", "{tmp}/missing/x.mp4"], "--video: folder does not exist"),
])
def test_evaluate_outputs_checked_before_any_episode(tmp_path, monkeypatch, capsys, extra, match):
    from training import evaluate
    from training.evaluation import policy_eval

    _forbid(monkeypatch, policy_eval, "evaluate_policy_file")  # where run_evaluation looks it up
    argv = ["--policy", "sac_state_servo", "--episodes", "1", "--compare", "",
            *[a.format(tmp=tmp_path) for a in extra]]
    assert evaluate.main(argv) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err


# ---------------------------------------------------------------- the tour's --out (defect 6)
def test_tour_refuses_a_foreign_non_empty_folder(tmp_path, capsys):
    import tour

    mine = tmp_path / "results"
    mine.mkdir()
    (mine / "expert.json").write_text('{"mine": true}')
    with pytest.raises(SystemExit) as exc:
        tour.main(["--out", str(mine), "--only", "model"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "is not empty (expert.json)" in err and "--force" in err
    assert (mine / "expert.json").read_text() == '{"mine": true}'
    assert sorted(p.name for p in mine.iterdir()) == ["expert.json"]


def test_tour_force_and_rerun_touch_no_foreign_file(tmp_path, capsys):
    import tour

    out = tmp_path / "out"
    out.mkdir()
    (out / ".write_test").write_text("the user's probe")
    (out / "notes.txt").write_text("mine")
    assert tour.main(["--out", str(out), "--only", "model", "--force"]) == 0
    assert (out / ".write_test").read_text() == "the user's probe"
    assert (out / "notes.txt").read_text() == "mine"
    summary = _no_nan((out / "summary.json").read_text())
    fingers = {j["name"]: j for j in summary["model"]["joints"]}
    assert fingers["right_finger"]["kp"] is None and fingers["right_finger"]["limit"] is None
    # the folder is now a tour's output: the same command again needs no --force
    assert tour.main(["--out", str(out), "--only", "model"]) == 0
    assert (out / "notes.txt").read_text() == "mine"
    capsys.readouterr()


def test_the_one_video_writer(tmp_path):
    """outputs.write_video: an MP4 keeps every frame and the size; a GIF every GIF_STRIDE-th
    frame, each shown GIF_STRIDE frame periods (Pillow counts milliseconds), looping."""
    import imageio.v3 as iio
    from PIL import Image

    from outputs import write_video
    from outputs.video import GIF_STRIDE

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (72, 96, 3), dtype=np.uint8) for _ in range(10)]
    mp4 = write_video(tmp_path / "v.mp4", frames, fps=25)
    assert iio.imread(mp4).shape == (10, 72, 96, 3)
    gif = Image.open(write_video(tmp_path / "v.gif", frames, fps=25))
    assert gif.n_frames == 10 // GIF_STRIDE
    assert gif.info["duration"] == 1000 * GIF_STRIDE / 25 and gif.info["loop"] == 0
    # Given only the frames it keeps (frame_step apart, as a caller that skips rendering the rest
    # passes them), the same GIF is written; an MP4 keeps every frame and takes no other step.
    from outputs.video import frame_step

    assert frame_step(tmp_path / "v.GIF") == GIF_STRIDE and frame_step(mp4) == 1
    kept = write_video(tmp_path / "k.gif", frames[::GIF_STRIDE], fps=25, step=GIF_STRIDE)
    assert kept.read_bytes() == (tmp_path / "v.gif").read_bytes()
    with pytest.raises(ValueError, match="step must be 1 or 1"):
        write_video(tmp_path / "k.mp4", frames[::GIF_STRIDE], fps=25, step=GIF_STRIDE)
    with pytest.raises(ValueError, match="no frames"):
        write_video(tmp_path / "e.mp4", [], fps=25)


def test_a_benchmark_publishes_its_table_and_json(tmp_path, capsys):
    """bench.report.publish: the table to stdout and --markdown, the document NaN-free to --json."""
    from bench.report import publish

    publish("| a |\n|---|\n| 1 |", {"x": float("nan"), "y": 2}, markdown=tmp_path / "t.md", json=tmp_path / "t.json")
    assert capsys.readouterr().out == "| a |\n|---|\n| 1 |\n"
    assert (tmp_path / "t.md").read_text() == "| a |\n|---|\n| 1 |\n"
    assert json.loads((tmp_path / "t.json").read_text()) == {"x": None, "y": 2}
    publish("only stdout", {"x": 1})
    assert capsys.readouterr().out == "only stdout\n" and sorted(p.name for p in tmp_path.iterdir()) == ["t.json", "t.md"]
