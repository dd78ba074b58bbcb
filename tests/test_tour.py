"""The main job (``make demo``): its quick stage and its output-folder checks."""

from __future__ import annotations

import json
import pytest

import tour


def test_model_stage_writes_summary_and_picture(tmp_path, capsys):
    assert tour.main(["--out", str(tmp_path), "--only", "model"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    names = [j["name"] for j in summary["model"]["joints"]]
    assert names[:6] == ["waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate"]
    import imageio.v3 as iio

    img = iio.imread(tmp_path / "scene.png")
    assert img.shape == (480, 640, 3)
    assert img.std() > 10  # a rendered scene, not a blank frame
    assert capsys.readouterr().out.strip().endswith(str(tmp_path))


def test_shipped_policies_exist():
    from training.policy_io import IMAGE_POLICY

    kinds = (("state", "state"), ("image", "rgb")) if IMAGE_POLICY.is_file() else (("state", "state"),)
    for kind, mode in kinds:
        path = tour.shipped_policy(kind)
        assert path.suffix == ".zip" and path.stat().st_size > 0
        meta = json.loads(path.with_suffix(".json").read_text())
        assert meta["env_kwargs"]["obs_mode"] == mode


def test_output_path_that_is_a_file_is_refused(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(SystemExit) as exc:
        tour.main(["--out", str(blocker / "sub")])
    assert exc.value.code == 2
    assert "cannot write to output folder" in capsys.readouterr().err
