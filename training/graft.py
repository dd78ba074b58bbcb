"""Put a state policy's actor behind an image student's estimator: one image policy.

    python -m training.graft --student runs/bc_rgb_v10/policy.zip \
        --head training/policies/sac_state_servo.zip --out runs/bc_rgb_v10_state_head/policy.zip

The image student (:mod:`training.distill`) is an estimator (image + proprioception -> the
normalised state) and a head. A state policy's actor reads the same state vector, in its own
normalisation. The graft keeps the student's estimator and takes the state policy's actor as the
head: the estimator's state statistics become the state policy's, and the objects' MLP's last
layer is rescaled so that its estimates in metres stay exactly what they were. The result is an
SB3 SAC ``MultiInputPolicy`` zip like the student's (``training.evaluate`` loads it); its
metadata names both parts and adds their training wall times.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch as th

from training.env_spec import EnvSpec
from training.image_policy import StateEstimator, copy_actor_head, vecnorm_std
from training.policy_io import LoadedPolicy, load_policy, save_policy

__all__ = ["graft_head", "main"]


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


def main(argv: list[str] | None = None) -> int:
    from outputs import check_cli_outputs

    p = argparse.ArgumentParser(prog="python -m training.graft", description=__doc__.split("\n")[0])
    p.add_argument("--student", required=True, help="an image student zip (training.distill, --no-lift)")
    p.add_argument("--head", required=True, help="a state policy zip whose actor becomes the head")
    p.add_argument("--out", type=Path, required=True, help="the grafted policy (.zip; never overwritten)")
    args = p.parse_args(argv)
    check_cli_outputs(p, [("--out", args.out, (".zip",))])
    try:
        lp = graft_head(student=args.student, head=args.head)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    save_policy(lp.model, args.out, None, lp.meta)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
