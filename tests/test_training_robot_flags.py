"""--robot, --belief, --robot-randomization and --joint-sensor on training.train and training.distill:
in the env kwargs each run builds, checked before any work, saved in the policy's metadata."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from assets import model_path
from training import POUR_ENV_ID, distill, train
from training.env_spec import EnvSpec
from training.imitation import distill_run
from training.imitation.distill_request import (check_request, expert_spec, head_spec, student_spec,
                                                teacher_spec)
from training.rl.config import load_config
from training.rl.train_run import resolve_args

SHIPPED_ARM = str(model_path("arm_torque"))  # a valid --belief: the shipped arm's own MJCF
FLAGS = ["--belief", SHIPPED_ARM, "--robot-randomization", "full", "--joint-sensor", "dynamixel"]
WANT = {"belief": SHIPPED_ARM, "robot_randomization": "full", "joint_sensor": "dynamixel"}


def _foreign_arm(tmp_path: Path) -> Path:
    p = tmp_path / "box.xml"
    p.write_text("<mujoco><worldbody><body><joint type='hinge'/><geom size='0.1'/></body></worldbody></mujoco>")
    return p


def _has(kwargs: dict, want: dict) -> bool:
    return all(kwargs.get(k) == v for k, v in want.items())


def test_train_puts_the_flags_in_the_env_kwargs_and_the_metadata(tmp_path):
    req = train.parse_args(["--out", str(tmp_path / "run"), *FLAGS])
    args = resolve_args(req)
    cfg = load_config(args["algo"], args["config"], args["overrides"])
    spec = EnvSpec.for_run(args["env_id"], args["obs"], args["controller"], cfg["env_kwargs"])
    assert _has(spec.kwargs(), WANT)
    assert _has(spec.task().to_meta()["env_kwargs"], WANT)  # what the saved policy's metadata records
    assert EnvSpec.from_meta(json.loads(json.dumps(spec.to_meta()))) == spec
    spec.validate()  # the env takes them
    plain = train.parse_args(["--out", str(tmp_path / "run")])
    assert plain.overrides is None  # no flag, no override: the run it always was


def test_train_refuses_a_bad_robot_file_before_any_work(tmp_path, capsys):
    out = tmp_path / "run"
    for bad in (tmp_path / "missing.xml", _foreign_arm(tmp_path)):
        with pytest.raises(SystemExit) as exc:
            train.main(["--out", str(out), "--robot", str(bad)])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert "--robot" in err and str(bad) in err
    assert not out.exists()


def test_train_refuses_a_flag_and_a_set_of_the_same_argument(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        train.parse_args(["--out", str(tmp_path / "run"), "--joint-sensor", "dynamixel",
                          "--set", "env_kwargs.joint_sensor=\"exact\""])
    assert exc.value.code == 2 and "env_kwargs.joint_sensor" in capsys.readouterr().err


def test_distill_puts_the_flags_in_every_env_it_makes_and_its_metadata(tmp_path):
    req = distill.parse_args(["--out", str(tmp_path / "run"), *FLAGS])
    check_request(req)
    for spec in (student_spec(req), teacher_spec(req), head_spec(req), expert_spec(req)):
        assert _has(spec.kwargs(), WANT), spec
    assert _has(student_spec(req).to_meta()["env_kwargs"], WANT)  # the saved policy's env
    plain = distill.parse_args(["--out", str(tmp_path / "run")])
    assert head_spec(plain) == EnvSpec(POUR_ENV_ID, obs_mode="state", controller="servo", time_feature=True)
    assert not any(k in student_spec(plain).kwargs() for k in WANT)


def test_distill_collects_the_demonstrations_on_the_flagged_envs(tmp_path, monkeypatch):
    """The expert's vector env is the teacher's spec with the flags, the expert believes --belief."""
    seen: dict[str, EnvSpec] = {}

    class Stop(Exception):
        pass

    def fake_vec(spec, **kw):
        seen["venv"] = spec
        return object()

    def fake_expert(spec):
        seen["expert"] = spec
        raise Stop

    monkeypatch.setattr(distill_run, "make_vec_env", fake_vec)
    monkeypatch.setattr(distill_run, "expert_factory_for", fake_expert)
    monkeypatch.setattr(distill_run, "close_vec_env", lambda venv: None)
    req = distill.parse_args(["--out", str(tmp_path / "run"), "--image-size", "16", *FLAGS])
    with pytest.raises(Stop):
        distill_run.run_distill(req)
    assert _has(seen["venv"].kwargs(), WANT) and seen["venv"].obs_mode == "state+rgb"
    assert _has(seen["expert"].kwargs(), WANT)


def test_distill_refuses_a_bad_robot_file_before_any_work(tmp_path, capsys):
    out = tmp_path / "run"
    for flag in ("--robot", "--belief"):
        bad = tmp_path / "missing.xml"
        assert distill.main(["--out", str(out), flag, str(bad)]) == 2
        err = capsys.readouterr().err
        assert flag in err and str(bad) in err
    assert not out.exists()


@pytest.mark.parametrize("field, value, flag", [("robot_randomization", "wild", "--robot-randomization"),
                                                ("joint_sensor", "noisy", "--joint-sensor")])
def test_distill_request_refuses_a_bad_choice_naming_the_flag(tmp_path, field, value, flag):
    req = distill_run.DistillRequest(out=tmp_path / "run", **{field: value})
    with pytest.raises(ValueError) as exc:
        check_request(req)
    assert flag in str(exc.value) and repr(value) in str(exc.value)


def test_an_evaluation_chooses_the_arm_not_the_training():
    """A policy trained on drawn arms is evaluated on the shipped arm unless the evaluation asks."""
    from training.env_spec import EnvSpec
    from training.evaluation.policy_eval import _spec_for

    trained = EnvSpec(env_kwargs={"robot_randomization": "full", "joint_sensor": "dynamixel"}).to_meta()
    plain = _spec_for(trained, None, None)
    assert "robot_randomization" not in plain.env_kwargs
    assert plain.env_kwargs["joint_sensor"] == "dynamixel"  # what the policy observes is kept
    asked = _spec_for(trained, None, None, {"robot_randomization": "dynamics"})
    assert asked.env_kwargs["robot_randomization"] == "dynamics"
