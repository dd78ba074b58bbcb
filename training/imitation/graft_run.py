"""Grafting a state policy's actor onto an image student's estimator (the library behind ``python -m
training.graft``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch as th

from training.env_spec import EnvSpec
from training.image_policy import StateEstimator, copy_actor_head, vecnorm_std
from training.policy_io import LoadedPolicy, load_policy

__all__ = ["graft_head"]


def graft_head(*, student: str | Path, head: str | Path) -> LoadedPolicy:
    """The student's estimator under the state policy ``head``'s actor (see the module docstring)."""
    st, hd = load_policy(student), load_policy(head)
    ext = st.model.actor.features_extractor
    if not isinstance(ext, StateEstimator):
        raise ValueError(f"--student {student}: not an image student (its features extractor is {type(ext).__name__})")
    if ext.lift is not None:
        raise ValueError(f"--student {student}: its estimator lifts anchors onto the table (--lift); the graft "
                         "rescales the objects' MLP alone, so it takes --no-lift students only")
    if hd.vecnorm is None or EnvSpec.from_meta(hd.meta).obs_mode != "state":
        raise ValueError(f"--head {head}: not a state policy with observation statistics")
    mean = np.asarray(hd.vecnorm.obs_rms.mean, np.float32)
    std = vecnorm_std(hd.vecnorm.obs_rms.var)
    if mean.shape != tuple(ext.mean.shape) or float(hd.vecnorm.clip_obs) != ext.clip:
        raise ValueError(f"--head {head}: reads {mean.shape[0]} entries clipped at {hd.vecnorm.clip_obs}; the "
                         f"student's state has {ext.mean.shape[0]} clipped at {ext.clip}")
    with th.no_grad():
        oi = ext.object_idx
        old_mean, old_std = ext.mean[oi].clone(), ext.std[oi].clone()
        new_mean, new_std = th.as_tensor(mean)[oi], th.as_tensor(std)[oi]
        last = ext.mlp[-1]
        # obj = z * old_std + old_mean must equal z' * new_std + new_mean for every input.
        last.weight.mul_((old_std / new_std)[:, None])
        last.bias.copy_((last.bias * old_std + old_mean - new_mean) / new_std)
        ext.mean.copy_(th.as_tensor(mean))
        ext.std.copy_(th.as_tensor(std))
        copy_actor_head(st.model.actor, hd.model.actor)
    walls = [st.meta.get("wall_time_s"), (hd.meta.get("run_summary") or {}).get("wall_time_s")]
    meta = dict(st.meta, graft={"student": str(student), "head": str(head),
                                "student_wall_time_s": walls[0], "head_wall_time_s": walls[1]})
    if all(isinstance(w, (int, float)) for w in walls):
        meta["wall_time_s"] = float(sum(walls))
    return LoadedPolicy(st.model, None, meta)
