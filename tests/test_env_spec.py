"""training.env_spec: the one typed description of an env, read from every metadata layout."""

from __future__ import annotations

import json

import pytest

from training.env_spec import EnvSpec, EnvSpecError
from training.policy_io import POLICY_DIR, read_meta

ENV_ID = "envs:ViperXPour-v0"
SHIPPED = sorted(POLICY_DIR.glob("*.zip"))


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_each_shipped_policy_reads_as_a_spec_that_builds_its_env(path):
    meta = read_meta(path)
    spec = EnvSpec.from_meta(meta)
    # The shipped metadata are today's older layout: time_feature inside env_kwargs.
    assert spec.time_feature is meta["env_kwargs"]["time_feature"] is True
    assert spec.obs_mode == meta["env_kwargs"]["obs_mode"] and spec.controller == meta["env_kwargs"]["controller"]
    assert "time_feature" not in spec.kwargs() and "obs_mode" not in spec.env_kwargs
    assert EnvSpec.from_meta(spec.to_meta()) == spec
    env = spec.validate().make(monitor=False)
    try:
        assert meta["observation_space"].startswith(("Box", "Dict"))
        obs, _ = env.reset(seed=0)
        state = obs if not isinstance(obs, dict) else obs["time"]
        assert float(state[-1]) == 1.0  # the time feature is the last entry (or its own key)
    finally:
        env.close()


def test_older_layouts_load():
    # No env_id, no env_kwargs at all: the pour task with the env's own defaults.
    assert EnvSpec.from_meta({}) == EnvSpec(ENV_ID, "state", "servo", {}, False)
    # Missing obs_mode/controller: the env's defaults; time_feature inside env_kwargs: the wrapper.
    old = EnvSpec.from_meta({"env_id": ENV_ID, "env_kwargs": {"time_feature": True, "image_size": 32}})
    assert old == EnvSpec(ENV_ID, "state", "servo", {"image_size": 32}, True)
    # A training.train run.json of before the spec: env_id under args, flat env_kwargs.
    run = {"args": {"env_id": ENV_ID}, "env_kwargs": {"obs_mode": "rgb", "controller": "ctc", "time_feature": False,
                                                      "start_grasped_prob": 0.5}}
    spec = EnvSpec.from_meta(run)
    assert (spec.obs_mode, spec.controller, spec.time_feature) == ("rgb", "ctc", False)
    assert spec.task().env_kwargs == {} and spec.env_kwargs == {"start_grasped_prob": 0.5}
    # Today's layout: the wrappers apart, and they win over a stray key.
    new = {"env_id": ENV_ID, "env_kwargs": {"obs_mode": "state", "controller": "servo"},
           "wrappers": {"time_feature": True}}
    assert EnvSpec.from_meta(new).time_feature is True


def test_a_stand_in_env_takes_no_mode_or_controller():
    spec = EnvSpec.from_meta({"env_id": "Pendulum-v1"})
    assert spec.obs_mode is None and spec.controller is None and spec.kwargs() == {}
    spec.validate().make(monitor=False).close()


def test_round_trip_through_json():
    spec = EnvSpec(ENV_ID, "state+rgb", "ctc", {"image_size": 16, "reward_shaping": "lift_first"}, True)
    back = EnvSpec.from_meta(json.loads(json.dumps(spec.to_meta())))
    assert back == spec
    assert spec.to_meta()["env_kwargs"] == {"obs_mode": "state+rgb", "controller": "ctc", "image_size": 16,
                                            "reward_shaping": "lift_first"}


def test_the_spec_is_frozen_and_owns_its_kwargs():
    kw = {"image_size": 16}
    spec = EnvSpec(ENV_ID, env_kwargs=kw)
    kw["image_size"] = 32
    assert spec.env_kwargs == {"image_size": 16}
    with pytest.raises(AttributeError):
        spec.obs_mode = "rgb"  # type: ignore[misc]
    assert spec.replace(obs_mode="rgb", camera="wrist_cam").kwargs() == {
        "obs_mode": "rgb", "controller": "servo", "image_size": 16, "camera": "wrist_cam"}


@pytest.mark.parametrize("spec, field, words", [
    (EnvSpec(ENV_ID, obs_mode="depth"), "obs_mode", "obs_mode 'depth': unknown observation mode"),
    (EnvSpec(ENV_ID, controller="pid"), "controller", "controller 'pid': unknown controller"),
    (EnvSpec(ENV_ID, time_feature="yes"), "time_feature", "time_feature must be true or false, got 'yes'"),
    (EnvSpec(ENV_ID, env_kwargs={"time_feature": True}), "env_kwargs", "env_kwargs holds ['time_feature']"),
    (EnvSpec(ENV_ID, env_kwargs={"obs_mode": "rgb"}), "env_kwargs", "env_kwargs holds ['obs_mode']"),
    (EnvSpec(ENV_ID, env_kwargs={"reward_shaping": "lift_frist"}), "env_kwargs", "unknown reward_shaping 'lift_frist'"),
    (EnvSpec(ENV_ID, env_kwargs={"n_particles": 0}), "env_kwargs", "n_particles must be an integer in 1..200, got 0"),
    (EnvSpec(ENV_ID, env_kwargs={"bogus": 1}), "env_kwargs", "unknown argument(s) ['bogus']"),
    (EnvSpec("envs:NoSuchEnv-v0"), "env_id", "could not make env 'envs:NoSuchEnv-v0'"),
    (EnvSpec(""), "env_id", "env_id must be a Gymnasium id"),
])
def test_validate_refuses_each_bad_field_by_name(spec, field, words):
    with pytest.raises(EnvSpecError) as info:
        spec.validate()
    assert info.value.field == field and words in str(info.value)


def test_validate_names_the_field_as_the_caller_calls_it():
    with pytest.raises(EnvSpecError, match=r"^--obs 'depth': unknown observation mode; choose one of state, rgb"):
        EnvSpec(ENV_ID, obs_mode="depth").check_fields({"obs_mode": "--obs"})


def test_bad_metadata_is_refused_by_name():
    with pytest.raises(EnvSpecError, match="env_kwargs must be an object"):
        EnvSpec.from_meta({"env_kwargs": ["obs_mode"]})
    with pytest.raises(EnvSpecError, match="wrappers must be an object"):
        EnvSpec.from_meta({"wrappers": True})
