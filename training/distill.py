"""Distil the privileged expert into an image policy (camera image + proprioception only).

    python -m training.distill --out runs/bc_rgb --episodes 300 --image-size 64 --camera overview

1. **Data.** The env runs in ``obs_mode="state+rgb"`` with the time feature and, by default,
   ``visual_randomization`` (lights, colours, camera pose within calibration error). The scripted
   expert acts from the state with DART noise (Laskey et al. 2017: executed actions perturbed,
   labels clean); every step keeps the image, the state (the privileged label) and the expert's
   action.
2. **Estimator.** :class:`training.image_policy.StateEstimator` learns the privileged state
   entries (object poses, liquid fractions, relative vectors) from image + proprioception,
   by regression in the state's normalised units. Episodes are split 90/10 for a held-out error.
   ``--grasp-weight`` draws the grasp's frames (:func:`grasp_moment`) more often. ``--held-cup``
   places the cup, while the gripper holds it, from the pinch's forward kinematics through the
   grasp measured on the expert's episodes (:func:`held_cup_pose`), not from the image;
   ``--held-full`` adds that the held cup's liquid is all in it until it tilts to the pour onset
   measured on the same episodes (:func:`pour_onset_tilt`).
3. **Head.** SAC's actor MLP is fitted to the expert's actions on the *estimated* state
   (behaviour cloning), so it learns to act on the estimator's errors; ``--head-on state`` fits
   it on the privileged state instead, as a state policy is cloned (at run time it still reads
   the estimate), and ``--head-episodes`` adds expert episodes run in ``obs_mode="state"`` for it
   alone (no rendering: 0.8 s an episode on this machine against 1.0-1.7 s for an image episode);
   ``--head-init`` starts it from a state policy's actor instead of from scratch.
4. **DAgger** (optional, ``--dagger-iterations``): the student drives (mixed with the expert with
   probability beta), the expert labels what it visits, and both stages are refitted on all the
   data so far. With an evaluation, each fit stage's student is saved (``OUT/stage_LABEL.zip``)
   and scored on the tuning seeds, and the best becomes ``OUT/policy.zip``.
5. **Evaluation** on ``--eval-episodes`` tuning seeds in the plain ``"rgb"`` env, and the policy
   (an SB3 SAC ``MultiInputPolicy`` zip) is written to ``OUT/policy.zip`` with its metadata
   (command, wall time, data and fit statistics). ``python -m training.evaluate --policy
   OUT/policy.zip`` loads it like the state policy.

The student never reads the state at run time: the policy's observation space is the ``"rgb"``
observation (``image``, ``proprio``) plus the time feature.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, NamedTuple

import mujoco
import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.running_mean_std import RunningMeanStd
from tqdm.auto import tqdm

from envs.controllers import CONTROLLER_NAMES
from envs.pour_env import CAMERAS, FIRST_IMAGE, OBS_LAYOUT
from envs.scene import CUP_HEIGHT, GLASS_HEIGHT
from outputs import OutputPathError, argtypes, check_output_path, provenance, to_jsonable
from training import POUR_ENV_ID, demos
from training.env_spec import EnvSpec
from training.experts import expert_factory_for
from training.image_policy import (ANCHORS, POUR_STATE_INDEX, CameraProjection, PinchKinematics, StateEstimator,
                                   StateIndex, held_gate,
                                   arm_chain_of, copy_actor_head, image_tensor, quat_z_axis, student_obs,
                                   vecnorm_std)
from training.minibatch import minibatch_fit
from training.policy_io import LoadedPolicy, atomic_write_json, load_policy, read_meta, save_policy, sibling
from training.request import RunRequest
from envs.rollout import evaluate_episodes
from training.vec import close_vec_env, make_vec_env

__all__ = ["DistillRequest", "DistillResult", "Dataset", "run_distill", "student_spec", "teacher_spec", "main"]

#: The layout scenes' first seed (plus --seed): far from the expert's (from --seed) and the evaluations' seeds.
LAYOUT_SEED = 100_000

#: The head-only expert episodes' first env seed (plus --seed): apart from the image episodes' and the layouts'.
HEAD_SEED = 200_000

#: The grasp moment (:func:`grasp_moment`): the pinch within this of the cup's grasp point, m ...
GRASP_NEAR = 0.03
#: ... and the cup's bottom less than this above the glass's (both stand on the table), m.
GRASP_LIFT = 0.05

#: The fields whose estimation error is reported in millimetres.
POSITION_FIELDS = ("cup_pos", "glass_pos", "pinch_to_grasp", "cup_mouth_to_glass")


@dataclass(frozen=True, kw_only=True)
class DistillRequest(RunRequest):
    """What to distil (the ``python -m training.distill`` options as keywords).

    Sizes in pixels, noise in action units (the env's [-1, 1] actions), seeds are episode seeds.
    """

    out: Path
    controller: str = "servo"
    camera: str = "overview"
    image_size: int = 64
    episodes: int = 300
    noise_std: float = 0.2
    visual_randomization: bool = True
    estimator_epochs: int = 15
    estimator_fraction: float = 1.0
    head_epochs: int = 150
    batch_size: int = 128
    learning_rate: float = 1e-3
    keypoints: int = 32
    anchor_weight: float = 10.0
    lift: bool = True
    head_init: Path | None = None
    resume: Path | None = None
    dagger_iterations: int = 0
    dagger_episodes: int = 60
    dagger_beta: float = 0.5
    dagger_epochs: int = 5
    grasp_weight: float = 1.0
    first_image: bool = False
    held_cup: bool = False
    held_full: bool = False
    head_on: str = "estimate"
    head_episodes: int = 0
    layouts: int = 0
    layout_steps: int = 15
    layout_every: int = 5
    layout_grasped: float = 0.3
    eval_episodes: int = 20
    eval_seed: int = 6000
    progress: bool = True
    command: str | None = None


def first_rows(episode: np.ndarray) -> np.ndarray:
    """(N,) episode ids -> (N,) int64: the row of each row's episode's first row (its reset frame,
    when the rows of an episode are in time order)."""
    ids, first = np.unique(episode, return_index=True)
    return first[np.searchsorted(ids, episode)].astype(np.int64)


@dataclass
class Dataset:
    """Aggregated steps: images (N, H, W, 3) uint8, teacher vectors (N, D) float32 (state + time
    feature), expert actions (N, 7) in [-1, 1], and each step's episode id (N,) for splits.
    ``memory``: the student also sees each episode's first image (the env's ``first_image``),
    looked up as the episode's first row (kept once, not with every step)."""

    images: np.ndarray
    teacher: np.ndarray
    actions: np.ndarray
    episode: np.ndarray
    memory: bool = False

    def __post_init__(self) -> None:
        self.first = first_rows(self.episode)

    @property
    def steps(self) -> int:
        return len(self.actions)

    def student(self, idx: np.ndarray, index: StateIndex) -> dict[str, np.ndarray]:
        out = {"image": self.images[idx], "proprio": self.teacher[idx][:, list(index.proprio)],
               "time": self.teacher[idx][:, [index.time]]}
        if self.memory:
            out[FIRST_IMAGE] = self.images[self.first[idx]]
        return out

    @staticmethod
    def concat(parts: list["Dataset"]) -> "Dataset":
        offset, eps = 0, []
        for p in parts:
            eps.append(p.episode + offset)
            offset += int(p.episode.max()) + 1 if len(p.episode) else 0
        return Dataset(np.concatenate([p.images for p in parts]), np.concatenate([p.teacher for p in parts]),
                       np.concatenate([p.actions for p in parts]), np.concatenate(eps),
                       memory=any(p.memory for p in parts))


@dataclass
class DistillResult:
    """What a run produced: the policy path, timings (s; ``wall_time_s`` is the training, data
    collection included, up to the saved policy, without the closing evaluation but with the
    stages' evaluations that chose it), the data, the fits (``estimator_val_mm``, ``head_mse``: the
    chosen stage's) and the evaluation."""

    policy: Path
    wall_time_s: float
    collect_time_s: float
    fit_time_s: float
    dataset_steps: int
    expert_success: float
    estimator_val_mm: dict[str, dict[str, float]]
    head_mse: float
    eval: dict[str, Any] = field(default_factory=dict)
    stages: list[dict[str, Any]] = field(default_factory=list)


def student_spec(req: DistillRequest) -> EnvSpec:
    """The env the student acts in (and is evaluated in): the plain ``"rgb"`` observation (with
    ``first_image``, the reset's image too) and the time feature."""
    kwargs: dict[str, Any] = {"camera": req.camera, "image_size": req.image_size}
    if req.first_image:
        kwargs[FIRST_IMAGE] = True
    return EnvSpec(POUR_ENV_ID, obs_mode="rgb", controller=req.controller, env_kwargs=kwargs, time_feature=True)


def teacher_spec(req: DistillRequest) -> EnvSpec:
    """The env the expert's episodes are collected in: the student's with the state beside the
    image and (by default) visual randomisation."""
    return student_spec(req).replace(obs_mode="state+rgb", visual_randomization=req.visual_randomization)


def head_spec(req: DistillRequest) -> EnvSpec:
    """The env of the head-only expert episodes: the state observation with the time feature."""
    return EnvSpec(POUR_ENV_ID, obs_mode="state", controller=req.controller, time_feature=True)


class _ExpertOnState:
    """The scripted expert on ``"state+rgb"`` observations: it reads the ``state`` key only."""

    def __init__(self, expert):
        self.expert = expert

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self.expert.predict(obs["state"], state=state, episode_start=episode_start,
                                   deterministic=deterministic)


class _StudentOnTeacherObs:
    """The student acting in the teacher's env (DAgger): it is shown the ``"rgb"`` part only."""

    def __init__(self, model: SAC):
        self.model = model

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self.model.predict(student_obs(obs), state=state, episode_start=episode_start,
                                  deterministic=deterministic)


#: What the collected steps keep of the teacher's observation: the first image is each episode's
#: first frame (:class:`Dataset`), not stored again with every step.
KEPT_KEYS = ("image", "state", "time")


def _dataset(t: demos.Transitions, memory: bool = False) -> Dataset:
    obs = t.flat_obs()
    n_envs = t.obs[0]["state"].shape[0]
    # Episode ids per env: a new episode starts after each executed step whose env finished.
    steps = len(t.obs)
    ep = np.zeros((steps, n_envs), dtype=np.int64)
    # The teacher's episode ends are not kept (replay=False); the time feature resets to 1 at each
    # start, which marks them.
    times = np.stack([o["time"][:, 0] for o in t.obs])
    counter = np.arange(n_envs)
    for s in range(steps):
        if s > 0:
            new = times[s] >= times[s - 1]  # strictly falling within an episode; a reset returns to 1
            counter = np.where(new, counter + n_envs, counter)
        ep[s] = counter
    teacher = np.concatenate([obs["state"], obs["time"]], axis=1).astype(np.float32)
    return Dataset(images=obs["image"], teacher=teacher, actions=t.flat_expert_actions().astype(np.float32),
                   episode=ep.reshape(-1), memory=memory)


def collect_layouts(spec: EnvSpec, *, layouts: int, steps: int, every: int, grasped: float,
                    seed: int, progress: bool = True) -> Dataset:
    """Estimator-only frames of ``layouts`` fresh scenes (no expert; the actions are zeros, unused).

    An expert episode shows one cup and glass layout for 400 frames, and its arm always heads for
    the cup; the estimator needs many layouts, and arm poses that do not follow the objects. Each
    scene here is an env reset (seed ``seed + k``; with probability ``grasped`` the cup starts in
    the gripper) and ``steps`` steps of one random constant action, so that the arm sweeps up to
    ``0.04 * steps`` rad per joint in a random direction; every ``every``-th frame is kept, the
    first included. ``spec``: the teacher's (``"state+rgb"``, with the time feature)."""
    env = spec.replace(start_grasped_prob=grasped).make(monitor=False)
    rng = np.random.default_rng(seed)
    images, teacher, episode = [], [], []
    try:
        for k in tqdm(range(layouts), desc="layout scenes", disable=not progress):
            obs, _ = env.reset(seed=seed + k)
            action = rng.uniform(-1.0, 1.0, size=env.action_space.shape).astype(np.float32)
            for t in range(steps + 1):
                if t % every == 0:
                    images.append(obs["image"])
                    teacher.append(np.concatenate([obs["state"], obs["time"]]).astype(np.float32))
                    episode.append(k)
                if t == steps:
                    break
                obs, _, term, trunc, _ = env.step(action)
                if term or trunc:
                    break
    finally:
        env.close()
    return Dataset(images=np.stack(images), teacher=np.stack(teacher),
                   actions=np.zeros((len(images), 7), np.float32), episode=np.asarray(episode, dtype=np.int64),
                   memory=bool(spec.env_kwargs.get(FIRST_IMAGE, False)))


class HeadEpisodes(NamedTuple):
    """The head-only expert episodes: (N, D) teacher vectors laid out as :class:`Dataset`'s (the state
    observation is the state with the time feature last), (N, 7) expert actions, the episodes
    finished (``demos.collect`` stops once enough have, so with several envs it can be a few more,
    and the steps of unfinished ones are kept too) and the expert's success rate over them."""

    teacher: np.ndarray
    actions: np.ndarray
    episodes: int
    success: float


def collect_head_episodes(req: DistillRequest) -> HeadEpisodes:
    """``req.head_episodes`` expert (DART) episodes in ``obs_mode="state"`` (same controller, the time
    feature, env seeds from ``HEAD_SEED + req.seed``)."""
    spec = head_spec(req)
    venv = make_vec_env(spec, n_envs=req.n_envs, seed=HEAD_SEED + req.seed)
    try:
        raw = demos.collect(venv, expert_factory_for(spec), req.head_episodes, noise_std=req.noise_std,
                            seed=HEAD_SEED + req.seed, desc=f"head-only expert demos (noise {req.noise_std})",
                            replay=False)
    finally:
        close_vec_env(venv)
    return HeadEpisodes(raw.flat_obs().astype(np.float32), raw.flat_expert_actions().astype(np.float32),
                        raw.episodes, raw.successes / max(raw.episodes, 1))


def camera_projection(env, camera: str) -> CameraProjection | None:
    """The nominal (calibrated) projection of the env's camera ``camera``, or None for a camera that
    moves with a body (the wrist camera: its pose needs the arm's kinematics)."""
    u = env.unwrapped
    m = u.model
    cid = m.camera(camera).id
    if int(m.cam_bodyid[cid]) != 0:
        return None
    pos, quat = u.nominal_cameras
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat[cid])
    h, w = u.image_size
    return CameraProjection(pos=pos[cid].copy(), mat=mat.reshape(3, 3), fovy=float(m.cam_fovy[cid]), width=w, height=h)


def object_centres(teacher: np.ndarray) -> np.ndarray:
    """(N, D) teacher vectors -> (N, len(ANCHORS), 3): the cup's centre (halfway up its axis) and the
    glass's (upright), world, m: the points the anchor keypoints are taught to find."""
    cup = teacher[:, OBS_LAYOUT["cup_pos"]].astype(np.float64)
    up = quat_z_axis(th.from_numpy(teacher[:, OBS_LAYOUT["cup_quat"]].astype(np.float64))).numpy()
    glass = teacher[:, OBS_LAYOUT["glass_pos"]].astype(np.float64) + [0.0, 0.0, GLASS_HEIGHT / 2]
    return np.stack([cup + up * (CUP_HEIGHT / 2), glass], axis=1)


def anchor_targets(proj: CameraProjection | None, teacher: np.ndarray) -> np.ndarray | None:
    """(N, len(ANCHORS), 2) float32 image positions of the objects' centres; NaN where a centre is
    outside the image or behind the camera (not scored); None without a projection."""
    if proj is None:
        return None
    uv = proj.project(object_centres(teacher))
    uv[~(np.abs(uv) <= 1.0).all(axis=-1)] = np.nan
    return uv.astype(np.float32)


def grasp_moment(teacher: np.ndarray) -> np.ndarray:
    """(N, D) teacher vectors -> (N,) bool: the frames of the grasp, the pinch within
    :data:`GRASP_NEAR` of the cup's grasp point while the cup is still down (bottom less than
    :data:`GRASP_LIFT` above the glass's). There the gripper covers the cup in the overview image,
    and there the estimate was worst (v4, expert episodes: median 26-30 mm, worst 110-160 mm at
    steps 100-120, against 9-13 mm on the approach)."""
    near = np.linalg.norm(teacher[:, OBS_LAYOUT["pinch_to_grasp"]], axis=1) < GRASP_NEAR
    down = teacher[:, OBS_LAYOUT["cup_pos"]][:, 2] - teacher[:, OBS_LAYOUT["glass_pos"]][:, 2] < GRASP_LIFT
    return near & down


#: Fewer expert frames than this with the cup in the hand at its grasp point, and no grasp is measured.
HELD_MIN_FRAMES = 20


def held_cup_pose(teacher: np.ndarray, arm_chain: list[list[float]],
                  index: StateIndex = POUR_STATE_INDEX) -> list[float]:
    """The grasp in the pinch frame, from (N, D) teacher vectors (the expert's steps): the cup's bottom
    centre (3, m) and its axis (3, unit), each the median over the frames where :func:`held_gate`
    says the cup is in the hand and the pinch is within :data:`GRASP_NEAR` of the cup's grasp point
    (a cup that slipped or fell does not count). For ``StateEstimator(held_cup=...)``."""
    proprio = th.as_tensor(teacher[:, list(index.proprio)], dtype=th.float32)
    with th.no_grad():
        pinch, rot = PinchKinematics(arm_chain).pose(proprio)
        near = np.linalg.norm(teacher[:, OBS_LAYOUT["pinch_to_grasp"]], axis=1) < GRASP_NEAR
        rows = held_gate(proprio).numpy() & near
    if rows.sum() < HELD_MIN_FRAMES:
        raise ValueError(f"--held-cup: only {int(rows.sum())} expert frames hold the cup at its grasp point "
                         f"(at least {HELD_MIN_FRAMES} are needed to measure the grasp); collect more --episodes")
    r = rot.numpy()[rows].astype(np.float64)
    cup = teacher[rows][:, OBS_LAYOUT["cup_pos"]] - pinch.numpy()[rows]
    up = quat_z_axis(th.as_tensor(teacher[rows][:, OBS_LAYOUT["cup_quat"]], dtype=th.float64)).numpy()
    offset = np.median(np.einsum("nji,nj->ni", r, cup), axis=0)
    axis = np.median(np.einsum("nji,nj->ni", r, up), axis=0)
    return [float(v) for v in offset] + [float(v) for v in axis / np.linalg.norm(axis)]


#: The pour onset's margin below the measured tilt, rad (5 degrees).
ONSET_MARGIN = np.radians(5.0)
#: A cup that holds less than this share of its liquid has begun to pour.
ONSET_FULL = 0.99


def pour_onset_tilt(teacher: np.ndarray, episode: np.ndarray) -> float:
    """The tilt, rad, under which the expert's cups still hold all their liquid: per episode the cup's
    tilt at the first frame with less than :data:`ONSET_FULL` of the liquid in the cup, then the 5th
    percentile over the episodes less :data:`ONSET_MARGIN`. From (N, D) teacher vectors in time order
    and their (N,) episode ids. (A particle liquid leaves the cup later than a continuous one would:
    at about 70 degrees here, where the liquid's surface would reach the lip at 39.)"""
    up = quat_z_axis(th.as_tensor(teacher[:, OBS_LAYOUT["cup_quat"]], dtype=th.float64)).numpy()
    tilt = np.arccos(np.clip(up[:, 2], -1.0, 1.0))
    poured = teacher[:, OBS_LAYOUT["fractions"].start + 1] < ONSET_FULL
    onsets = []
    for e in np.unique(episode):
        rows = np.flatnonzero((episode == e) & poured)
        if len(rows):
            onsets.append(tilt[rows[0]])
    if len(onsets) < 5:
        raise ValueError(f"--held-full: only {len(onsets)} expert episodes poured (at least 5 are needed to "
                         "measure the pour onset); collect more --episodes")
    return float(np.percentile(onsets, 5) - ONSET_MARGIN)


def select_stage(stages: list[dict[str, Any]]) -> str | None:
    """The fit stage (its ``stage`` label) with the highest ``eval_success``, the later one on a
    tie (it learned from more data); None when no stage was evaluated."""
    scored = [s for s in stages if "eval_success" in s]
    if not scored:
        return None
    return max(enumerate(scored), key=lambda kv: (kv[1]["eval_success"], kv[0]))[1]["stage"]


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


#: What the head is cloned on: the estimator's output, or the privileged state (see the module docstring).
HEAD_INPUTS = ("estimate", "state")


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


def _check_resume(req: DistillRequest) -> None:
    """A --resume policy must be an image student made for the same camera, image size, controller and
    memory (``first_image``)."""
    if req.resume is None:
        return
    path = Path(req.resume)
    if req.head_init is not None:
        raise ValueError("--resume and --head-init contradict each other: a resumed student keeps its own head")
    if not path.is_file():
        raise FileNotFoundError(f"--resume {path}: no such file (give an image student's policy.zip)")
    meta = read_meta(path)
    theirs = EnvSpec.from_meta(meta)
    if theirs.obs_mode != "rgb" or "distill" not in meta:
        raise ValueError(f"--resume {path}: not an image student of training.distill "
                         f"({sibling(path, '.json')} has obs_mode {theirs.obs_mode!r})")
    kw = theirs.kwargs()
    for name, want in (("camera", req.camera), ("image_size", req.image_size), ("controller", req.controller)):
        if kw.get(name) != want:
            raise ValueError(f"--resume {path}: its env_kwargs.{name} is {kw.get(name)!r} in "
                             f"{sibling(path, '.json')}, this run's is {want!r}")
    for name, flag in (("held_cup", "--held-cup"), ("held_full", "--held-full")):
        theirs, ours = bool(meta["distill"].get(name, False)), bool(getattr(req, name))
        if theirs != ours:
            raise ValueError(f"--resume {path}: its distill.{name} is {theirs} in {sibling(path, '.json')}, "
                             f"this run's is {ours} ({flag})")
    if bool(kw.get(FIRST_IMAGE, False)) != req.first_image:
        raise ValueError(f"--resume {path}: its env_kwargs.{FIRST_IMAGE} is {bool(kw.get(FIRST_IMAGE, False))} in "
                         f"{sibling(path, '.json')}, this run's is {req.first_image} (--first-image)")


def student_arm_chain(env) -> list[list[float]]:
    """The pinch site's chain (:func:`training.image_policy.arm_chain_of`) of a made pour env, its
    hinges mapped to their columns in the ``"rgb"`` observation's proprio vector."""
    u = env.unwrapped
    qpos = OBS_LAYOUT["qpos"]
    proprio = list(POUR_STATE_INDEX.proprio)
    cols = {int(adr): proprio.index(qpos.start + k) for k, adr in enumerate(u.arm_qpos)}
    return arm_chain_of(u.model, cols)


def _head_from_state_policy(model: SAC, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Copy a state policy's actor MLP into ``model``; returns its normalisation (mean, var)."""
    teacher = load_policy(path)
    if teacher.vecnorm is None:
        raise ValueError(f"--head-init {path}: the state policy has no observation statistics")
    copy_actor_head(model.actor, teacher.model.actor)
    return teacher.vecnorm.obs_rms.mean, teacher.vecnorm.obs_rms.var


def _check_head_init(path: Path | None) -> None:
    if path is None:
        return
    if not Path(path).is_file():
        raise FileNotFoundError(f"--head-init {path}: no such file (give a state policy's zip)")
    spec = EnvSpec.from_meta(read_meta(path))
    if spec.obs_mode != "state" or not spec.time_feature:
        raise ValueError(f"--head-init {path}: need a state policy with the time feature "
                         f"(obs_mode 'state', time_feature true in {sibling(path, '.json')}), "
                         f"got obs_mode {spec.obs_mode!r}")


def check_request(req: DistillRequest) -> None:
    """Refuse bad settings before any env starts (messages name the option and the value)."""
    for name in ("noise_std", "estimator_fraction", "learning_rate", "anchor_weight", "dagger_beta", "grasp_weight",
                 "layout_grasped"):
        argtypes.check_finite(getattr(req, name), f"--{name.replace('_', '-')}")
    req.check_run_fields()
    argtypes.check_seed(req.eval_seed, "--eval-seed")
    student_spec(req).check_fields({"controller": "--controller"})
    if req.camera not in CAMERAS:
        raise ValueError(f"--camera {req.camera!r}: choose one of {', '.join(CAMERAS)}")
    for name in ("episodes", "image_size", "batch_size"):
        if getattr(req, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(req, name)}")
    if req.keypoints < len(ANCHORS):
        raise ValueError(f"--keypoints must be >= {len(ANCHORS)} (the anchor keypoints), got {req.keypoints}")
    if req.anchor_weight < 0:
        raise ValueError(f"--anchor-weight must be >= 0, got {req.anchor_weight}")
    if req.head_on not in HEAD_INPUTS:
        raise ValueError(f"--head-on {req.head_on!r}: choose one of {', '.join(HEAD_INPUTS)}")
    if req.held_full and not req.held_cup:
        raise ValueError("--held-full needs --held-cup (the held cup's tilt comes from its kinematics)")
    if req.image_size < 16:
        raise ValueError(f"--image-size must be >= 16 (two stride-2 convolutions), got {req.image_size}")
    for name in ("estimator_epochs", "head_epochs", "head_episodes", "dagger_iterations", "eval_episodes",
                 "dagger_epochs", "layouts", "layout_steps"):
        if getattr(req, name) < 0:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(req, name)}")
    if req.head_episodes and req.head_on != "state":
        raise ValueError(f"--head-episodes {req.head_episodes} needs --head-on state: those episodes are run "
                         "without images, so there is no estimate to clone the head on")
    if not 0.0 < req.estimator_fraction <= 1.0:
        raise ValueError(f"--estimator-fraction must be in (0, 1], got {req.estimator_fraction}")
    if not req.grasp_weight > 0:
        raise ValueError(f"--grasp-weight must be > 0, got {req.grasp_weight}")
    if req.grasp_weight != 1.0 and req.estimator_fraction == 1.0:
        raise ValueError(f"--grasp-weight {req.grasp_weight} needs --estimator-fraction < 1: an epoch that visits "
                         "every frame draws each once, whatever its weight")
    if req.layout_every < 1:
        raise ValueError(f"--layout-every must be >= 1, got {req.layout_every}")
    if not 0.0 <= req.layout_grasped <= 1.0:
        raise ValueError(f"--layout-grasped must be in [0, 1], got {req.layout_grasped}")
    if not 0.0 <= req.dagger_beta <= 1.0:
        raise ValueError(f"--dagger-beta must be in [0, 1], got {req.dagger_beta}")
    if req.noise_std < 0 or req.learning_rate <= 0:
        raise ValueError(f"--noise-std must be >= 0 and --learning-rate > 0, got {req.noise_std}, {req.learning_rate}")
    _check_head_init(req.head_init)
    _check_resume(req)
    policy = Path(req.out) / "policy.zip"
    if policy.exists():
        raise FileExistsError(f"{policy} exists: choose a new --out (a finished run is never overwritten)")
    if Path(req.out).exists() and not Path(req.out).is_dir():
        raise ValueError(f"--out {req.out} is a file, not a run folder")


def _check_run_folder(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    try:
        check_output_path(out / "summary.json")
    except OutputPathError as exc:
        raise ValueError(str(exc)) from None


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
        expert = expert_factory_for(EnvSpec(controller=req.controller))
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


def build_parser() -> argparse.ArgumentParser:
    d = DistillRequest(out=Path("."))
    ap = argparse.ArgumentParser(prog="python -m training.distill", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True, help="run folder (OUT/policy.zip, OUT/summary.json)")
    ap.add_argument("--controller", default=d.controller, help=f"{', '.join(CONTROLLER_NAMES)}")
    ap.add_argument("--camera", default=d.camera, help=f"observation camera: {', '.join(CAMERAS)}")
    ap.add_argument("--image-size", type=int, default=d.image_size, help="square image side, px")
    ap.add_argument("--episodes", type=int, default=d.episodes, help="expert (DART) episodes")
    ap.add_argument("--noise-std", type=argtypes.finite_float, default=d.noise_std,
                    help="DART action noise (action units)")
    ap.add_argument("--no-visual-randomization", action="store_true",
                    help="collect without visual_randomization (on by default)")
    ap.add_argument("--estimator-epochs", type=int, default=d.estimator_epochs)
    ap.add_argument("--estimator-fraction", type=argtypes.finite_float, default=d.estimator_fraction,
                    help="share of the training frames each estimator epoch visits (0, 1]")
    ap.add_argument("--head-epochs", type=int, default=d.head_epochs)
    ap.add_argument("--batch-size", type=int, default=d.batch_size)
    ap.add_argument("--learning-rate", type=argtypes.finite_float, default=d.learning_rate)
    ap.add_argument("--keypoints", type=int, default=d.keypoints, help="CNN keypoint channels")
    ap.add_argument("--anchor-weight", type=argtypes.finite_float, default=d.anchor_weight,
                    help="weight of the anchor loss (the first keypoints on the cup and the glass); 0: off")
    ap.add_argument("--no-lift", action="store_true",
                    help="estimate the objects' positions by the MLP alone, not from the anchors' rays")
    ap.add_argument("--resume", type=Path, default=None,
                    help="go on from this image student (its policy.zip): fit it on this run's data, then DAgger")
    ap.add_argument("--head-init", type=Path, default=None, help="start the head from this state policy zip")
    ap.add_argument("--dagger-iterations", type=int, default=d.dagger_iterations)
    ap.add_argument("--dagger-episodes", type=int, default=d.dagger_episodes)
    ap.add_argument("--dagger-beta", type=argtypes.finite_float, default=d.dagger_beta)
    ap.add_argument("--dagger-epochs", type=int, default=d.dagger_epochs, help="estimator epochs per DAgger fit")
    ap.add_argument("--grasp-weight", type=argtypes.finite_float, default=d.grasp_weight,
                    help="how much likelier a grasp-moment frame is drawn into an estimator epoch (needs "
                         "--estimator-fraction < 1)")
    ap.add_argument("--first-image", action="store_true",
                    help="the student also sees the episode's reset image (the env's first_image option)")
    ap.add_argument("--held-cup", action="store_true",
                    help="place the held cup from the pinch's kinematics through the expert's measured grasp")
    ap.add_argument("--held-full", action="store_true",
                    help="with --held-cup: the held cup's liquid is all in it until it tilts to the "
                         "measured pour onset")
    ap.add_argument("--head-on", default=d.head_on,
                    help=f"what the head is cloned on: {', '.join(HEAD_INPUTS)} (the privileged state)")
    ap.add_argument("--head-episodes", type=int, default=d.head_episodes,
                    help="with --head-on state: extra expert episodes for the head alone, run without images")
    ap.add_argument("--layouts", type=int, default=d.layouts,
                    help="extra scenes for the estimator only: a reset and a random sweep of the arm each")
    ap.add_argument("--layout-steps", type=int, default=d.layout_steps, help="steps of each layout scene's sweep")
    ap.add_argument("--layout-every", type=int, default=d.layout_every, help="keep every k-th frame of a sweep")
    ap.add_argument("--layout-grasped", type=argtypes.finite_float, default=d.layout_grasped,
                    help="share of layout scenes that start with the cup in the gripper")
    ap.add_argument("--n-envs", type=int, default=d.n_envs)
    ap.add_argument("--seed", type=argtypes.seed, default=d.seed)
    ap.add_argument("--eval-episodes", type=int, default=d.eval_episodes, help="tuning-seed episodes at the end")
    ap.add_argument("--eval-seed", type=argtypes.seed, default=d.eval_seed)
    ap.add_argument("--no-progress", action="store_true")
    return ap


def parse_args(argv: list[str] | None = None) -> DistillRequest:
    ns = build_parser().parse_args(argv)
    args = argv if argv is not None else sys.argv[1:]
    command = "python -m training.distill " + " ".join(shlex.quote(a) for a in args)
    return DistillRequest(out=ns.out, controller=ns.controller, camera=ns.camera, image_size=ns.image_size,
                          episodes=ns.episodes, noise_std=ns.noise_std,
                          visual_randomization=not ns.no_visual_randomization, estimator_epochs=ns.estimator_epochs,
                          estimator_fraction=ns.estimator_fraction,
                          head_epochs=ns.head_epochs, batch_size=ns.batch_size, learning_rate=ns.learning_rate,
                          keypoints=ns.keypoints, anchor_weight=ns.anchor_weight, lift=not ns.no_lift,
                          head_init=ns.head_init, resume=ns.resume, dagger_iterations=ns.dagger_iterations,
                          dagger_episodes=ns.dagger_episodes, dagger_beta=ns.dagger_beta,
                          dagger_epochs=ns.dagger_epochs, grasp_weight=ns.grasp_weight,
                          first_image=ns.first_image, held_cup=ns.held_cup, held_full=ns.held_full, head_on=ns.head_on,
                          head_episodes=ns.head_episodes, layouts=ns.layouts, layout_steps=ns.layout_steps,
                          layout_every=ns.layout_every, layout_grasped=ns.layout_grasped, n_envs=ns.n_envs,
                          seed=ns.seed,
                          eval_episodes=ns.eval_episodes, eval_seed=ns.eval_seed, progress=not ns.no_progress,
                          command=command)


def main(argv: list[str] | None = None) -> int:
    try:
        req = parse_args(argv)
        res = run_distill(req)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(to_jsonable({"policy": str(res.policy), "wall_time_s": res.wall_time_s, "eval": res.eval,
                                  "estimator_val_mm": res.estimator_val_mm}), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
