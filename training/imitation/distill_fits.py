"""Distillation's fits: the estimator's regression (with the anchor loss), the head's behaviour
cloning, their held-out errors, and the student model they fit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.running_mean_std import RunningMeanStd

from envs.pour_env import FIRST_IMAGE, OBS_LAYOUT
from training.image_policy import CameraProjection, StateEstimator, StateIndex, copy_actor_head, image_tensor
from training.imitation.distill_data import Dataset
from training.imitation.distill_labels import student_arm_chain
from training.imitation.distill_request import DistillRequest
from training.imitation.minibatch import minibatch_fit
from training.policy_io import load_policy

__all__ = ["POSITION_FIELDS", "fit_estimator", "estimated_features", "head_features", "estimator_errors",
           "fit_head"]


#: The fields whose estimation error is reported in millimetres.
POSITION_FIELDS = ("cup_pos", "glass_pos", "pinch_to_grasp", "cup_mouth_to_glass")


def _bilinear_cells(uv: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(..., 2) positions in [-1, 1] (the soft-argmax's cell-centre grid) -> (..., h * w) bilinear
    weights over the four cells around each (summing to 1)."""
    h, w = shape
    gx = np.clip((uv[..., 0] + 1) / 2 * (w - 1), 0, w - 1)
    gy = np.clip((uv[..., 1] + 1) / 2 * (h - 1), 0, h - 1)
    x0, y0 = np.minimum(np.floor(gx).astype(int), w - 2), np.minimum(np.floor(gy).astype(int), h - 2)
    fx, fy = gx - x0, gy - y0
    out = np.zeros((*uv.shape[:-1], h * w), dtype=np.float32)
    lead = np.indices(uv.shape[:-1]).reshape(len(uv.shape[:-1]), -1)
    for dy, dx, wt in ((0, 0, (1 - fx) * (1 - fy)), (0, 1, fx * (1 - fy)), (1, 0, (1 - fx) * fy), (1, 1, fx * fy)):
        cell = ((y0 + dy) * w + (x0 + dx)).reshape(-1)
        out[(*lead, cell)] += wt.reshape(-1)
    return out


def _obs_tensor(ds: Dataset, idx: np.ndarray, index: StateIndex) -> dict[str, th.Tensor]:
    s = ds.student(idx, index)
    out = {"image": image_tensor(s["image"]), "proprio": th.from_numpy(np.ascontiguousarray(s["proprio"])),
           "time": th.from_numpy(np.ascontiguousarray(s["time"]))}
    if FIRST_IMAGE in s:
        out[FIRST_IMAGE] = image_tensor(s[FIRST_IMAGE])
    return out


def _normalised(ext: StateEstimator, teacher: np.ndarray) -> th.Tensor:
    z = (th.from_numpy(teacher) - ext.mean) / ext.std
    return th.clamp(z, -ext.clip, ext.clip)


def fit_estimator(ext: StateEstimator, ds: Dataset, train_idx: np.ndarray, epochs: int, batch_size: int,
                  lr: float, index: StateIndex, seed: int = 0, progress: bool = True,
                  fraction: float = 1.0, anchors: np.ndarray | None = None, anchor_weight: float = 0.0,
                  anchor_ce: bool = True, weights: np.ndarray | None = None) -> float:
    """Regress the privileged entries (normalised units); returns the last epoch's mean loss.

    Each epoch visits a fresh random ``fraction`` of ``train_idx``: neighbouring frames of an
    episode are near-duplicates, so scenes (episodes), not frames, limit what the CNN learns and
    a fraction of the frames per epoch buys more epochs for the same time. ``anchors`` (rows of
    ``ds``, :func:`anchor_targets`): the anchor loss, ``anchor_weight`` times the mean squared
    image-position error of the anchor keypoints (NaN targets left out), plus (``anchor_ce``) the
    cross-entropy of the anchor maps against the target cells. Regression alone taught
    the CNN to find a 4-pixel cup slowly (45 mm median after 6 epochs on 3 000 scenes); the anchor
    loss tells each of the first channels which pixels to look at. ``weights`` (one per
    ``train_idx`` entry): how likely each frame is drawn into an epoch's fraction."""
    est_idx = list(index.estimated)
    use_anchors = anchors is not None and anchor_weight > 0

    def loss_of(idx: np.ndarray) -> th.Tensor:
        target = _normalised(ext, ds.teacher[idx])[:, est_idx]
        if not use_anchors:
            return F.mse_loss(ext.estimate(_obs_tensor(ds, idx, index)), target)
        est, kp, logp = ext.estimate_with_anchors(_obs_tensor(ds, idx, index), with_maps=True)
        loss = F.mse_loss(est, target)
        want = anchors[idx]
        seen = ~np.isnan(want).any(axis=-1)  # (B, A)
        if seen.any():
            w = th.from_numpy(np.nan_to_num(want))
            err = ((kp - w) ** 2).sum(-1)[th.from_numpy(seen)].mean()
            # The cross-entropy of each anchor map against the target's cell (bilinear over the four
            # around it) teaches a small object's detector far faster than the position error alone.
            ce = -(th.from_numpy(_bilinear_cells(np.nan_to_num(want), ext.map_shape)) * logp).sum(-1)
            loss = loss + anchor_weight * err + (ce[th.from_numpy(seen)].mean() if anchor_ce else 0.0)
        return loss

    ext.train()
    loss = minibatch_fit(list(ext.parameters()), train_idx, loss_of, epochs=epochs, batch_size=batch_size, lr=lr,
                          fraction=fraction, seed=seed, desc="estimator", progress=progress,
                          log_epochs=not progress, weights=weights)
    ext.eval()
    return loss


@th.no_grad()
def estimated_features(ext: StateEstimator, ds: Dataset, idx: np.ndarray, index: StateIndex,
                       batch: int = 512) -> tuple[th.Tensor, th.Tensor]:
    """(features the head reads, the estimates) for the steps ``idx``, estimator in eval mode."""
    ext.eval()
    feats, ests = [], []
    for s in range(0, len(idx), batch):
        obs = _obs_tensor(ds, idx[s:s + batch], index)
        est = ext.estimate(obs)
        feats.append(ext.assemble(obs, est))
        ests.append(est)
    return th.cat(feats), th.cat(ests)


def head_features(ext: StateEstimator, ds: Dataset, idx: np.ndarray, index: StateIndex, head_on: str) -> th.Tensor:
    """(len(idx), D) features to clone the head on: the estimated state (``"estimate"``) or the
    privileged state normalised and clipped as :meth:`StateEstimator.assemble` would put it
    (``"state"``)."""
    if head_on == "state":
        return _normalised(ext, ds.teacher[idx])
    return estimated_features(ext, ds, idx, index)[0]


def estimator_errors(ext: StateEstimator, ds: Dataset, idx: np.ndarray,
                     index: StateIndex) -> dict[str, dict[str, float]]:
    """Held-out error of each position field's estimate: median and p95 of the 3-D error, mm."""
    _, est = estimated_features(ext, ds, idx, index)
    est_idx = list(index.estimated)
    mean, std = ext.mean.numpy()[est_idx], ext.std.numpy()[est_idx]
    value = est.numpy() * std + mean  # back to metres (clipping never binds for positions)
    out = {}
    for name in POSITION_FIELDS:
        cols = [est_idx.index(i) for i in range(OBS_LAYOUT[name].start, OBS_LAYOUT[name].stop)]
        err = np.linalg.norm(value[:, cols] - ds.teacher[idx][:, OBS_LAYOUT[name]], axis=1) * 1000.0
        out[name] = {"median": float(np.median(err)), "p95": float(np.percentile(err, 95))}
    return out


def fit_head(model: SAC, features: th.Tensor, actions: np.ndarray, epochs: int, batch_size: int, lr: float,
             seed: int = 0, progress: bool = True) -> float:
    """Behaviour cloning of SAC's actor MLP (``latent_pi`` + ``mu``) on fixed features; returns
    the last epoch's mean squared error of the deterministic action tanh(mu)."""
    actor = model.actor
    target_all = th.as_tensor(np.clip(actions, -1.0, 1.0))

    def loss_of(idx: np.ndarray) -> th.Tensor:
        i = th.as_tensor(idx)
        return F.mse_loss(th.tanh(actor.mu(actor.latent_pi(features[i]))), target_all[i])

    actor.train()
    # An MLP on vectors: larger batches cost nothing here.
    mse = minibatch_fit(list(actor.latent_pi.parameters()) + list(actor.mu.parameters()), np.arange(len(features)),
                         loss_of, epochs=epochs, batch_size=max(batch_size, 256), lr=lr, seed=seed, desc="head",
                         progress=progress)
    actor.eval()
    return mse


def _statistics(teacher: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rms = RunningMeanStd(shape=(teacher.shape[1],))
    rms.update(teacher.astype(np.float64))
    return rms.mean, rms.var


def _build_model(req: DistillRequest, env, mean: np.ndarray, var: np.ndarray, index: StateIndex,
                 proj: CameraProjection | None, held_cup: list[float] | None = None,
                 full_below: float | None = None) -> SAC:
    """The student for the made student env ``env`` (:func:`student_spec`), its estimator
    normalised with ``mean``/``var``; ``proj`` is that env's camera (:func:`camera_projection`);
    ``held_cup``, ``full_below``: see :class:`StateEstimator`."""
    camera = None if proj is None or not req.lift else proj.rows()
    kwargs = {"state_mean": [float(x) for x in mean], "state_var": [float(x) for x in var],
              "proprio": list(index.proprio), "time": index.time, "estimated": list(index.estimated),
              "arm_chain": student_arm_chain(env), "camera": camera, "keypoints": req.keypoints,
              "held_cup": held_cup, "full_below": full_below}
    return SAC("MultiInputPolicy", env, buffer_size=1, learning_starts=0, seed=req.seed, device="cpu",
               policy_kwargs={"features_extractor_class": StateEstimator, "features_extractor_kwargs": kwargs,
                              "net_arch": [256, 256, 256]})


def _head_from_state_policy(model: SAC, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Copy a state policy's actor MLP into ``model``; returns its normalisation (mean, var)."""
    teacher = load_policy(path)
    if teacher.vecnorm is None:
        raise ValueError(f"--head-init {path}: the state policy has no observation statistics")
    copy_actor_head(model.actor, teacher.model.actor)
    return teacher.vecnorm.obs_rms.mean, teacher.vecnorm.obs_rms.var
