"""identify vs mujoco.sysid (optional dependency: mujoco[sysid]); skipped when it is absent."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


def test_sysid_fit_runs_and_moves_damping_towards_the_robot():
    pytest.importorskip("absl", reason="mujoco[sysid] extra not installed")
    pytest.importorskip("mujoco.sysid._src.optimize", reason="mujoco[sysid] extra not installed")
    from bench.bench_identify_sysid import sysid_fit
    from dynamics.identification.identify_pipeline import nominal_regressor
    from dynamics.identification.robot_log import SensorModel, make_log

    _, reg = nominal_regressor(None)
    r = make_log(robot_seed=5, duration=12.0, candidates=1, sensor=SensorModel(rate=200))
    out = sysid_fit(r.log, reg, 0.0, 2.4, windows=6, window=0.5, max_iters=4)
    truth = np.array(r.truth["robot"]["damping"])
    from dynamics.identification.trials import trial_model

    d0 = trial_model().dof_damping
    d = np.array(out["damping"])
    assert np.all(np.isfinite(d)) and out["wall_s"] > 0
    # Better than the nominal file on the joints it moves most (waist, elbow).
    assert np.mean(np.abs(d - truth)[[0, 2]]) < np.mean(np.abs(d0 - truth)[[0, 2]])
