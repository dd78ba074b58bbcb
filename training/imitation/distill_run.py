"""One distillation run (:func:`run_distill`): collect, fit, DAgger, choose a stage, save and
evaluate (the steps of :mod:`training.distill`'s docstring)."""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import SAC

from envs.rollout import evaluate_episodes
from outputs import provenance, to_jsonable
from training.imitation import demos
from training.experts import expert_factory_for
from training.image_policy import POUR_STATE_INDEX, StateEstimator, vecnorm_std
from training.imitation.distill_data import (HEAD_SEED, KEPT_KEYS, LAYOUT_SEED, Dataset, _ExpertOnState,
                                             HeadEpisodes, _StudentOnTeacherObs, collect_head_episodes,
                                             collect_layouts, _dataset)
from training.imitation.distill_fits import (_build_model, estimator_errors, fit_estimator, fit_head,
                                             head_features, _head_from_state_policy, _normalised,
                                             _statistics)
from training.imitation.distill_labels import (anchor_targets, camera_projection, grasp_moment,
                                               held_cup_pose, pour_onset_tilt, student_arm_chain)
from training.imitation.distill_request import (DistillRequest, DistillResult, check_request,
                                                _check_run_folder, expert_spec, student_spec,
                                                teacher_spec)
from training.policy_io import LoadedPolicy, atomic_write_json, load_policy, read_meta, save_policy
from training.rl.vec import close_vec_env, make_vec_env

__all__ = ["select_stage", "run_distill"]


def select_stage(stages: list[dict[str, Any]]) -> str | None:
    """The fit stage (its ``stage`` label) with the highest ``eval_success``, the later one on a
    tie (it learned from more data); None when no stage was evaluated."""
    scored = [s for s in stages if "eval_success" in s]
    if not scored:
        return None
    return max(enumerate(scored), key=lambda kv: (kv[1]["eval_success"], kv[0]))[1]["stage"]


def _evaluate(model: SAC, meta: dict[str, Any], req: DistillRequest, env) -> dict[str, Any]:
    """The student on the tuning seeds (``--eval-seed``, ``--eval-episodes``) in the student env ``env``
    (the plain ``"rgb"`` one)."""
    return evaluate_episodes(env, LoadedPolicy(model, None, meta),
                             range(req.eval_seed, req.eval_seed + req.eval_episodes),
                             progress=req.progress, desc="student")


def run_distill(req: DistillRequest) -> DistillResult:
    """Collect, fit, (DAgger), evaluate and save; see the module docstring."""
    check_request(req)
    _check_run_folder(Path(req.out))
    # The student's own env, made once: its spaces, its arm chain and camera, and its evaluations.
    student_env = student_spec(req).make(monitor=False)
    try:
        return _run(req, student_env)
    finally:
        student_env.close()


def _run(req: DistillRequest, student_env) -> DistillResult:
    out = Path(req.out)
    # One thread: on a shared 2-core machine a second torch thread spins against the env workers
    # and made every batch several times slower (measured), never faster.
    th.set_num_threads(1)
    th.manual_seed(req.seed)
    index = POUR_STATE_INDEX
    t0 = time.monotonic()
    prov = provenance()  # the code as the run starts
    venv = make_vec_env(teacher_spec(req), n_envs=req.n_envs, seed=req.seed)
    stages: list[dict[str, Any]] = []
    collect_s = fit_s = eval_s = 0.0
    selected: str | None = None

    resumed_from = None
    if req.resume is not None:
        before = read_meta(Path(req.resume))
        # What the resumed student cost before this run: the two wall times add up to the training's.
        resumed_from = {"policy": str(req.resume), "train_command": before.get("train_command"),
                        "wall_time_s": before.get("wall_time_s"),
                        "commit": before.get("provenance", {}).get("git_commit")}

    def base_meta() -> dict[str, Any]:
        meta = {"algo": "sac", **student_spec(req).to_meta(), "seed": req.seed,
                "observation_space": "Dict(image, proprio, time)", "train_command": req.command,
                "distill": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(req).items()},
                "stages": list(stages)}
        if resumed_from is not None:
            meta["resumed_from"] = resumed_from
        return meta

    try:
        expert = expert_factory_for(expert_spec(req))  # the arm the run's envs believe (belief=)
        factory = lambda: _ExpertOnState(expert())  # noqa: E731
        tc = time.monotonic()
        raw = demos.collect(venv, factory, req.episodes, noise_std=req.noise_std, seed=req.seed,
                            desc=f"expert demos (noise {req.noise_std})", replay=False, keep=KEPT_KEYS)
        collect_s += time.monotonic() - tc
        expert_success = raw.successes / max(raw.episodes, 1)
        ds = _dataset(raw, memory=req.first_image)
        del raw
        stages.append({"stage": "expert", "episodes": req.episodes, "steps": ds.steps,
                       "expert_success": expert_success})
        held_cup = None
        if req.held_cup and req.resume is None:
            # Measured on the expert's own grasps (the layout scenes' grasped starts are placed, not grasped).
            held_cup = held_cup_pose(ds.teacher, student_arm_chain(student_env), index)
            stages[-1]["held_cup"] = held_cup
        full_below = None
        if req.held_full and req.resume is None:
            full_below = pour_onset_tilt(ds.teacher, ds.episode)
            stages[-1]["full_below_rad"] = full_below
        labelled = np.ones(ds.steps, dtype=bool)  # the steps with an expert action (the head's data)
        head_only: HeadEpisodes | None = None
        if req.head_episodes:
            tc = time.monotonic()
            head_only = collect_head_episodes(req)
            collect_s += time.monotonic() - tc
            stages.append({"stage": "head_expert", "episodes": head_only.episodes, "steps": len(head_only.actions),
                           "expert_success": head_only.success, "env_seed": HEAD_SEED + req.seed})
        if req.layouts:
            tc = time.monotonic()
            lay = collect_layouts(teacher_spec(req), layouts=req.layouts, steps=req.layout_steps,
                                  every=req.layout_every, grasped=req.layout_grasped, seed=LAYOUT_SEED + req.seed,
                                  progress=req.progress)
            collect_s += time.monotonic() - tc
            stages.append({"stage": "layouts", "scenes": req.layouts, "steps": lay.steps,
                           "seeds": [LAYOUT_SEED + req.seed, LAYOUT_SEED + req.seed + req.layouts - 1]})
            ds = Dataset.concat([ds, lay])
            labelled = np.concatenate([labelled, np.zeros(lay.steps, dtype=bool)])
            del lay

        proj = camera_projection(student_env, req.camera)
        if req.resume is not None:
            # Go on from a saved student: its estimator's normalisation stays the one it learned with.
            model = load_policy(req.resume).model
        else:
            model = _build_model(req, student_env, *_statistics(ds.teacher), index, proj, held_cup=held_cup,
                                 full_below=full_below)
        ext: StateEstimator = model.actor.features_extractor
        if req.head_init is not None:
            mean, var = _head_from_state_policy(model, Path(req.head_init))
            ext.mean.copy_(th.as_tensor(np.asarray(mean, np.float32)))
            ext.std.copy_(th.as_tensor(vecnorm_std(var)))
        # Held-out episodes (10 %, at least one) measure the estimator on scenes it never saw.
        episodes = np.unique(ds.episode)
        val_eps = np.random.default_rng(req.seed).choice(episodes, max(1, len(episodes) // 10), replace=False)
        val = np.isin(ds.episode, val_eps)

        # With DAgger and an evaluation, every fit stage's student is saved (OUT/stage_LABEL.zip) and
        # scored on the tuning seeds, and the best one becomes OUT/policy.zip: one run measured DAgger
        # making the student worse (docs/training.md, run v5), so a round must earn its place.
        score_stages = req.eval_episodes > 0 and req.dagger_iterations > 0
        kept: dict[str, dict[str, th.Tensor]] = {}

        def fit(est_epochs: int, head_epochs: int, label: str) -> dict[str, Any]:
            nonlocal fit_s, eval_s
            tf = time.monotonic()
            train_idx, val_idx = np.flatnonzero(~val), np.flatnonzero(val)
            weights = None
            if req.grasp_weight != 1.0:
                weights = np.where(grasp_moment(ds.teacher[train_idx]), req.grasp_weight, 1.0)
            est_loss = fit_estimator(ext, ds, train_idx, est_epochs, req.batch_size, req.learning_rate, index,
                                     seed=req.seed, progress=req.progress, fraction=req.estimator_fraction,
                                     anchors=anchor_targets(proj, ds.teacher), anchor_weight=req.anchor_weight,
                                     weights=weights)
            errors = estimator_errors(ext, ds, val_idx, index)
            # The episodes' first frames: the arm at home, so nothing but the image tells where the objects are.
            starts = val_idx[ds.teacher[val_idx, index.time] >= 1.0]
            errors_start = estimator_errors(ext, ds, starts, index) if len(starts) else {}
            grasps = val_idx[grasp_moment(ds.teacher[val_idx])]
            errors_grasp = estimator_errors(ext, ds, grasps, index) if len(grasps) else {}
            rows = np.flatnonzero(labelled)
            feats, actions = head_features(ext, ds, rows, index, req.head_on), ds.actions[rows]
            if head_only is not None:
                feats = th.cat([feats, _normalised(ext, head_only.teacher)])
                actions = np.concatenate([actions, head_only.actions])
            mse = fit_head(model, feats, actions, head_epochs, req.batch_size, req.learning_rate,
                           seed=req.seed, progress=req.progress)
            fit_s += time.monotonic() - tf
            row = {"stage": label, "steps": ds.steps, "estimator_train_mse": est_loss,
                   "estimator_val_mm": errors, "estimator_val_start_mm": errors_start,
                   "estimator_val_grasp_mm": errors_grasp, "head_mse": mse}
            if score_stages:
                te = time.monotonic()
                stage_meta = dict(base_meta(), stage=label)
                save_policy(model, out / f"stage_{label}.zip", None, stage_meta)
                row["eval_success"] = _evaluate(model, stage_meta, req, student_env)["success_rate"]
                kept[label] = {k: v.detach().clone() for k, v in model.policy.state_dict().items()}
                eval_s += time.monotonic() - te
            row["wall_time_s"] = time.monotonic() - t0
            print(json.dumps(to_jsonable(row)), flush=True)
            return row

        stages.append(fit(req.estimator_epochs, req.head_epochs, "bc"))
        for it in range(1, req.dagger_iterations + 1):
            beta = req.dagger_beta ** it
            tc = time.monotonic()
            new = demos.collect(venv, factory, req.dagger_episodes, learner=_StudentOnTeacherObs(model), beta=beta,
                                seed=req.seed + it, desc=f"DAgger {it} (beta {beta:.2f})", replay=False,
                                keep=KEPT_KEYS)
            collect_s += time.monotonic() - tc
            part = _dataset(new, memory=req.first_image)
            ds = Dataset.concat([ds, part])
            val = np.concatenate([val, np.zeros(part.steps, dtype=bool)])
            labelled = np.concatenate([labelled, np.ones(part.steps, dtype=bool)])
            learner_success = new.successes / max(new.episodes, 1)
            del new, part
            row = fit(req.dagger_epochs, max(1, req.head_epochs // 3), f"dagger{it}")
            row["learner_success"] = learner_success
            stages.append(row)
        selected = select_stage(stages)
        if selected is not None:
            model.policy.load_state_dict(kept[selected])
    finally:
        close_vec_env(venv)

    meta = base_meta()
    if selected is not None:
        meta["selected_stage"] = selected
    # Saved before the evaluation, so that nothing after the fit can lose it.
    policy = out / "policy.zip"
    train_wall = time.monotonic() - t0
    meta.update(wall_time_s=train_wall, collect_time_s=collect_s, fit_time_s=fit_s, stage_eval_time_s=eval_s,
                provenance=prov)
    save_policy(model, policy, None, meta)
    last = next(s for s in stages if s["stage"] == selected) if selected is not None else stages[-1]
    result_eval: dict[str, Any] = {}
    if req.eval_episodes > 0:
        # A chosen stage was scored on these seeds already.
        rate = (last["eval_success"] if selected is not None
                else _evaluate(model, meta, req, student_env)["success_rate"])
        result_eval = {"seed": req.eval_seed, "episodes": req.eval_episodes, "success_rate": rate}
        meta["eval"] = result_eval
        save_policy(model, policy, None, meta)
    wall = train_wall
    res = DistillResult(policy=policy, wall_time_s=wall, collect_time_s=collect_s, fit_time_s=fit_s,
                        dataset_steps=ds.steps, expert_success=expert_success,
                        estimator_val_mm=last["estimator_val_mm"], head_mse=last["head_mse"], eval=result_eval,
                        stages=stages)
    atomic_write_json(out / "summary.json", {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(res).items()})
    return res
