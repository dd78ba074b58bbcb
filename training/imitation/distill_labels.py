"""What distillation measures on the expert's episodes beyond its actions: the objects' image
positions the anchor keypoints are taught, the grasp moment, the held cup's pose in the pinch
frame and the pour onset, and the student arm's kinematic chain."""

from __future__ import annotations

import mujoco
import numpy as np
import torch as th

from envs.pour_env import OBS_LAYOUT
from envs.scene import CUP_HEIGHT, GLASS_HEIGHT
from training.image_policy import (POUR_STATE_INDEX, CameraProjection, PinchKinematics, StateIndex,
                                   held_gate, arm_chain_of, quat_z_axis)

__all__ = ["GRASP_NEAR", "GRASP_LIFT", "camera_projection", "object_centres", "anchor_targets",
           "grasp_moment", "HELD_MIN_FRAMES", "held_cup_pose", "ONSET_MARGIN", "ONSET_FULL",
           "pour_onset_tilt", "student_arm_chain"]


#: The grasp moment (:func:`grasp_moment`): the pinch within this of the cup's grasp point, m ...
GRASP_NEAR = 0.03


#: ... and the cup's bottom less than this above the glass's (both stand on the table), m.
GRASP_LIFT = 0.05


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


def student_arm_chain(env) -> list[list[float]]:
    """The pinch site's chain (:func:`training.image_policy.arm_chain_of`) of a made pour env, its
    hinges mapped to their columns in the ``"rgb"`` observation's proprio vector."""
    u = env.unwrapped
    qpos = OBS_LAYOUT["qpos"]
    proprio = list(POUR_STATE_INDEX.proprio)
    cols = {int(adr): proprio.index(qpos.start + k) for k, adr in enumerate(u.arm_qpos)}
    return arm_chain_of(u.model, cols)
