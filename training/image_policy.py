"""The image policy's network: a state estimator from the camera in front of a state-policy head.

The image student sees ``{"image", "proprio", "time"}`` (the ``"rgb"`` observation with the
trainer's time feature). Its SB3 features extractor, :class:`StateEstimator`, rebuilds from them
the *normalised state vector* a state policy reads:

* the proprioceptive entries (joint angles and velocities, the pad gap, the joint-target offsets,
  the gripper command) and the time feature are copied in, normalised with the state
  statistics;
* every other entry (the pinch, cup and glass positions, the cup's orientation, the liquid
  fractions and the two relative vectors) is *estimated*: a small CNN with a spatial soft-argmax
  (Levine et al. 2016, "End-to-end training of deep visuomotor policies") turns the image into
  2-D keypoints, and an MLP maps keypoints and proprioception to those entries.

SAC's actor MLP then reads that vector like the state policy does. Distillation
(:mod:`training.distill`) trains the estimator on the privileged state of ``"state+rgb"``
rollouts, then the head on the expert's actions at the *estimated* state, so the head learns to
act well on the estimator's errors. Only the image and proprioception reach the policy at run
time; the privileged state is a training label, never an input.

With the env's ``first_image`` option the observation also has ``first_image``, the camera's view
at the episode's reset: the same CNN reads it, and the objects' MLP reads its keypoints beside the
current image's. The cup and the glass stand still until the grasp, and the reset image shows them
before the arm is in the way, so a student that remembers it need not see the cup through the
closing gripper.

With ``held_cup`` (``training.distill --held-cup``) the cup, once the gripper holds it (the pad gap
and the gripper command say so: :func:`held_gate`), is placed by the pinch's forward kinematics
through the grasp measured on the expert's episodes, not read from the image, where the gripper
hides it.

Tensor shapes: ``image`` (B, 3, H, W) floats in [0, 1] (SB3 transposes and scales uint8 HWC
images before the extractor), ``proprio`` (B, P), ``time`` (B, 1); the output (B, D) with D the
state vector's length plus one (the time feature).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from envs.pour_env import FIRST_IMAGE, GRASP_HEIGHT, OBS_LAYOUT, PROPRIO_FIELDS, PROPRIO_LAYOUT, STATE_DIM
from envs.scene import CUP_HEIGHT, CUP_RADIUS, GLASS_HEIGHT

__all__ = ["AnchorLift", "CameraProjection", "PinchKinematics", "SpatialSoftArgmax", "StateEstimator", "StateIndex",
           "FIRST_IMAGE", "HELD_GAP", "POUR_STATE_INDEX", "arm_chain_of", "held_gate", "image_tensor", "quat_z_axis",
           "student_obs", "swing_quaternion"]


@dataclass(frozen=True)
class StateIndex:
    """Where the student's inputs sit in the teacher's vector (state + time feature, length ``dim``).

    ``proprio``: indices of the proprio vector's entries, in its order; ``time``: the time feature's
    index; ``estimated``: the remaining (privileged) entries, which the student must estimate.
    """

    dim: int
    proprio: tuple[int, ...]
    time: int
    estimated: tuple[int, ...]


def _pour_state_index() -> StateIndex:
    proprio = tuple(int(i) for f in PROPRIO_FIELDS
                    for i in range(OBS_LAYOUT[f].start, OBS_LAYOUT[f].stop))
    estimated = tuple(i for i in range(STATE_DIM) if i not in set(proprio))
    return StateIndex(dim=STATE_DIM + 1, proprio=proprio, time=STATE_DIM, estimated=estimated)


#: The pour task's split of the 42 state entries (+ the time feature at index 42).
POUR_STATE_INDEX = _pour_state_index()


def student_obs(teacher_obs: dict[str, np.ndarray], index: StateIndex = POUR_STATE_INDEX) -> dict[str, np.ndarray]:
    """The ``"rgb"`` + time observation from a ``"state+rgb"`` + time one (single or batched):
    exactly what the env returns in ``obs_mode="rgb"`` (tested), computed without a second render;
    ``first_image`` is passed on when the teacher's env has it."""
    state = np.asarray(teacher_obs["state"])
    out = {"image": teacher_obs["image"], "proprio": state[..., list(index.proprio)].astype(np.float32),
           "time": np.asarray(teacher_obs["time"], dtype=np.float32)}
    if FIRST_IMAGE in teacher_obs:
        out[FIRST_IMAGE] = teacher_obs[FIRST_IMAGE]
    return out


#: What the first keypoint channels are taught to find (distillation's anchor loss): the centres of these.
ANCHORS = ("cup", "glass")

#: The privileged entries the student estimates; of them, the ones read from the image alone.
ESTIMATED_FIELDS = ("pinch_pos", "cup_pos", "cup_quat", "glass_pos", "fractions", "pinch_to_grasp",
                    "cup_mouth_to_glass")
OBJECT_FIELDS = ("cup_pos", "cup_quat", "glass_pos", "fractions")


def arm_chain_of(model: mujoco.MjModel, qpos_to_proprio: dict[int, int], site: str = "pinch") -> list[list[float]]:
    """The kinematic chain from the world to ``site`` as rows for :class:`PinchKinematics`.

    One row per body from the world's child down to the site's body, and a last row for the site:
    ``[px, py, pz, qw, qx, qy, qz, ax, ay, az, jx, jy, jz, col]`` -- the body's position and
    orientation in its parent (m), its hinge's axis and anchor in the body (zeros and ``col = -1``
    for a body without a joint) and the hinge's column in the proprio vector
    (``qpos_to_proprio[qposadr]``). Raises ``ValueError`` for any joint but a hinge in the chain.
    """
    sid = model.site(site).id
    bodies = []
    b = int(model.site_bodyid[sid])
    while b != 0:
        bodies.append(b)
        b = int(model.body_parentid[b])
    rows = []
    for b in reversed(bodies):
        row = [*model.body_pos[b], *model.body_quat[b], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]
        n = int(model.body_jntnum[b])
        if n > 1:
            raise ValueError(f"body {model.body(b).name!r} on the chain to site {site!r} has {n} joints")
        if n == 1:
            j = int(model.body_jntadr[b])
            if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise ValueError(f"joint {model.joint(j).name!r} on the chain to site {site!r} is not a hinge")
            adr = int(model.jnt_qposadr[j])
            if adr not in qpos_to_proprio:
                raise ValueError(f"joint {model.joint(j).name!r} (qpos {adr}) is not in the proprio vector")
            row[7:14] = [*model.jnt_axis[j], *model.jnt_pos[j], float(qpos_to_proprio[adr])]
        rows.append([float(v) for v in row])
    rows.append([float(v) for v in (*model.site_pos[sid], *model.site_quat[sid])] + [0.0] * 6 + [-1.0])
    return rows


#: The fields placed by an anchor's ray (their anchor's index) and the height of the anchored centre
#: above the bottom (which the fields give), m.
LIFTED = {"cup_pos": ANCHORS.index("cup"), "glass_pos": ANCHORS.index("glass")}
LIFTED_HEIGHT = {"cup_pos": CUP_HEIGHT / 2, "glass_pos": GLASS_HEIGHT / 2}


@dataclass(frozen=True)
class CameraProjection:
    """A fixed pinhole camera as the MJCF defines it: world position (3,), m; orientation (3, 3),
    columns the camera's x (right), y (up) and z (backwards: it looks along -z) axes; vertical
    field of view, degrees; image width and height, px."""

    pos: np.ndarray
    mat: np.ndarray
    fovy: float
    width: int
    height: int

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> image positions (..., 2): x right, y down, -1 and +1 at the
        image's edges; NaN behind the camera."""
        p = (np.asarray(points, dtype=np.float64) - self.pos) @ self.mat  # camera frame
        depth = -p[..., 2]
        t = np.tan(np.radians(self.fovy) / 2.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            x = p[..., 0] / depth / t * (self.height / self.width)
            y = -p[..., 1] / depth / t
        out = np.stack([x, y], axis=-1)
        out[depth <= 0] = np.nan
        return out

    def rows(self) -> list[float]:
        """The camera as :class:`AnchorLift` takes it (policy keyword arguments must be plain lists):
        position (3), orientation matrix (9, row-major), tan(fovy / 2) and height / width."""
        return [float(v) for v in (*self.pos.ravel(), *self.mat.ravel())] + [
            float(np.tan(np.radians(self.fovy) / 2)), float(self.height) / float(self.width)]


class AnchorLift(nn.Module):
    """Image positions (B, 2) (x right, y down, ±1 at the edges) -> the point (B, 3), world, m, whose
    centre at ``height`` above the table (z = 0) the camera sees there, minus that height: the bottom
    centre of an upright object on the table. The inverse of :meth:`CameraProjection.project`."""

    def __init__(self, camera: list[float]):
        super().__init__()
        c = np.asarray(camera, dtype=np.float32)
        if c.shape != (14,):
            raise ValueError(f"camera must be 14 numbers (CameraProjection.rows), got {c.shape}")
        self.register_buffer("pos", th.as_tensor(c[0:3]))
        self.register_buffer("mat", th.as_tensor(c[3:12].reshape(3, 3)))
        self.tan, self.aspect = float(c[12]), float(c[13])

    def forward(self, uv: th.Tensor, height: float) -> th.Tensor:
        d_cam = th.stack([uv[:, 0] * self.tan / self.aspect, -uv[:, 1] * self.tan, -th.ones_like(uv[:, 0])], dim=1)
        d = d_cam @ self.mat.T  # world directions
        # A ray that does not reach the plane (dz >= 0) is held just below the camera's horizon.
        dz = th.clamp(d[:, 2], max=-1e-3)
        s = (height - self.pos[2]) / dz
        point = self.pos + s[:, None] * d
        return point - th.tensor([0.0, 0.0, height], dtype=uv.dtype)


def relative_vectors(*, pinch_pos: th.Tensor, cup_pos: th.Tensor, cup_quat: th.Tensor, glass_pos: th.Tensor,
                     **_: th.Tensor) -> dict[str, th.Tensor]:
    """The state's ``pinch_to_grasp`` and ``cup_mouth_to_glass`` (B, 3), m, from the pinch, the cup's
    pose and the glass's position (B, 3 or 4), as the env defines them (the glass upright)."""
    up = quat_z_axis(cup_quat)
    glass_mouth = glass_pos + th.tensor([0.0, 0.0, GLASS_HEIGHT], dtype=glass_pos.dtype)
    return {"pinch_to_grasp": cup_pos + GRASP_HEIGHT * up - pinch_pos,
            "cup_mouth_to_glass": glass_mouth - (cup_pos + CUP_HEIGHT * up)}


#: The pads' gap, m, that says a closed gripper holds the cup: the cup's outer diameter less 1 cm (the
#: pads press in) to 2 cm more (still closing on it). Closed on nothing the pads stand about 2.6 cm
#: apart, open 9.8 cm.
HELD_GAP = (2 * CUP_RADIUS - 0.01, 2 * CUP_RADIUS + 0.02)


def held_gate(proprio: th.Tensor) -> th.Tensor:
    """(B, P) proprio (raw units) -> (B,) bool: the gripper is commanded closed and its pads stand a
    cup's width apart, so the cup is in the hand. Proprioception only: a real gripper reports both."""
    gap = proprio[:, PROPRIO_LAYOUT["gripper_gap"].start]
    cmd = proprio[:, PROPRIO_LAYOUT["gripper_cmd"].start]
    return (cmd < 0) & (gap > HELD_GAP[0]) & (gap < HELD_GAP[1])


def swing_quaternion(axis: th.Tensor) -> th.Tensor:
    """(B, 3) unit vectors -> (B, 4) quaternions (w, x, y, z): the shortest rotation that turns the
    world's z axis onto ``axis`` (no turn about it). For a cylinder's pose when its turn about its own
    axis cannot be seen."""
    q = th.stack([1.0 + axis[:, 2], -axis[:, 1], axis[:, 0], th.zeros_like(axis[:, 0])], dim=-1)
    return q / q.norm(dim=-1, keepdim=True).clamp_min(1e-6)


def _quat_matrix(q: th.Tensor) -> th.Tensor:
    """(..., 4) quaternions (w, x, y, z; normalised here) -> (..., 3, 3) rotation matrices."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    w, x, y, z = q.unbind(-1)
    return th.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(*q.shape[:-1], 3, 3)


def image_tensor(images: np.ndarray) -> th.Tensor:
    """uint8 (B, H, W, 3) -> float (B, 3, H, W) in [0, 1], as SB3 feeds the extractor."""
    return th.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float().div_(255.0)


#: VecNormalize's epsilon: a normalised state entry is ``(x - mean) / sqrt(var + VECNORM_EPS)``.
VECNORM_EPS = 1e-8


def vecnorm_std(var) -> np.ndarray:
    """(D,) float32 standard deviations from VecNormalize variances, as VecNormalize divides by them."""
    return np.sqrt(np.asarray(var, np.float32) + VECNORM_EPS)


def copy_actor_head(dst, src) -> None:
    """Copy SAC actor ``src``'s MLP (``latent_pi``, ``mu``, ``log_std``) into actor ``dst``: the head of an
    image student, which reads the same state vector as a state policy."""
    dst.latent_pi.load_state_dict(src.latent_pi.state_dict())
    dst.mu.load_state_dict(src.mu.state_dict())
    dst.log_std.load_state_dict(src.log_std.state_dict())


def quat_z_axis(q: th.Tensor) -> th.Tensor:
    """(B, 4) quaternions -> (B, 3): the rotated body's z axis in the world."""
    return _quat_matrix(q)[..., :, 2]


def _axis_rotation(axis: th.Tensor, angle: th.Tensor) -> th.Tensor:
    """Rotation by ``angle`` (B,) about the unit ``axis`` (3,): (B, 3, 3), Rodrigues' formula."""
    k = th.tensor([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]],
                  dtype=angle.dtype)
    s, c = th.sin(angle)[:, None, None], th.cos(angle)[:, None, None]
    return th.eye(3, dtype=angle.dtype) + s * k + (1 - c) * (k @ k)


class PinchKinematics(nn.Module):
    """Forward kinematics of the pinch site from the proprio vector: (B, P) -> (B, 3), world, m.

    Exact (MuJoCo's body and joint frames, from :func:`arm_chain_of`), so the student knows where its
    own gripper is without learning it, and nothing about the objects can leak in through it."""

    def __init__(self, chain: list[list[float]]):
        super().__init__()
        rows = np.asarray(chain, dtype=np.float32)
        if rows.ndim != 2 or rows.shape[1] != 14 or len(rows) < 2:
            raise ValueError(f"arm_chain must be rows of 14 numbers (arm_chain_of), got shape {rows.shape}")
        self.register_buffer("pos", th.as_tensor(rows[:, 0:3]))
        self.register_buffer("rot", _quat_matrix(th.as_tensor(rows[:, 3:7])))
        self.register_buffer("axis", th.as_tensor(rows[:, 7:10]))
        self.register_buffer("anchor", th.as_tensor(rows[:, 10:13]))
        self.cols = [int(c) for c in rows[:, 13]]

    def forward(self, proprio: th.Tensor) -> th.Tensor:
        return self.pose(proprio)[0]

    def pose(self, proprio: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """(B, P) -> the pinch site's position (B, 3), m, and its frame's rotation (B, 3, 3) in the world."""
        b = proprio.shape[0]
        rot = th.eye(3, dtype=proprio.dtype).expand(b, 3, 3)
        pos = th.zeros(b, 3, dtype=proprio.dtype)
        for k, col in enumerate(self.cols):
            pos = pos + rot @ self.pos[k]
            rot = rot @ self.rot[k]
            if col >= 0:  # a hinge about an axis through its anchor: the anchor stays where it is
                r = _axis_rotation(self.axis[k], proprio[:, col])
                anchor = rot @ self.anchor[k]
                pos = pos + anchor - (rot @ r) @ self.anchor[k]
                rot = rot @ r
        return pos, rot



class SpatialSoftArgmax(nn.Module):
    """(B, C, H, W) feature maps -> (B, 2C) expected (x, y) of each channel's softmax, in [-1, 1].

    The soft-argmax keeps sub-pixel position information that pooling or flattening loses,
    which is what localising a cup to millimetres from a 64-pixel image needs."""

    def __init__(self, height: int, width: int, channels: int):
        super().__init__()
        ys, xs = th.meshgrid(th.linspace(-1.0, 1.0, height), th.linspace(-1.0, 1.0, width), indexing="ij")
        self.register_buffer("xs", xs.reshape(1, 1, -1))
        self.register_buffer("ys", ys.reshape(1, 1, -1))
        self.log_temperature = nn.Parameter(th.zeros(1, channels, 1))

    def forward(self, maps: th.Tensor) -> th.Tensor:
        b, c = maps.shape[:2]
        p = th.softmax(maps.reshape(b, c, -1) / self.log_temperature.exp(), dim=-1)
        return th.cat([(p * self.xs).sum(-1), (p * self.ys).sum(-1)], dim=1)


class StateEstimator(BaseFeaturesExtractor):
    """``{"image", "proprio", "time"}`` (and ``first_image`` when the observation space has it) -> the
    normalised teacher vector (see the module docstring).

    ``state_mean``/``state_var`` (length ``index.dim``): the normalisation of the teacher vector
    (VecNormalize's statistics: ``(x - mean) / sqrt(var + 1e-8)``, clipped to ``±clip``);
    ``arm_chain``: the pinch site's kinematic chain (:func:`arm_chain_of`), for its exact forward
    kinematics; ``keypoints``: CNN keypoint channels; ``hidden``: the estimator MLP's width.

    ``held_cup`` (6 numbers, or None for off): the cup's bottom centre (m) and its axis in the pinch
    frame while the gripper holds it (:func:`training.imitation.distill_labels.held_cup_pose` measures them on the
    expert's grasps). When :func:`held_gate` says the cup is in the hand, the cup's position and
    axis come from the pinch's forward kinematics through that grasp instead of from the image: the
    held cup moves with the hand, which the joints give exactly, while the image sees it partly
    behind the gripper. Its orientation is then :func:`swing_quaternion` of the axis (the turn of a
    round cup about its axis is not seen).

    ``full_below`` (rad, needs ``held_cup``; None for off): while the cup is held and tilted less than
    this (its axis from the kinematics), the liquid fractions are (0, 1, 0), all in the cup, instead of
    the image's estimate: the liquid is a few pixels the image cannot count, and none leaves a cup
    that is not yet tilted to its pour onset (:func:`training.imitation.distill_labels.pour_onset_tilt` measures it).
    """

    def __init__(self, observation_space: gym.spaces.Dict, state_mean: list[float], state_var: list[float],
                 proprio: list[int], time: int, estimated: list[int], arm_chain: list[list[float]],
                 camera: list[float] | None = None, keypoints: int = 32, hidden: int = 256, clip: float = 10.0,
                 held_cup: list[float] | None = None, full_below: float | None = None):
        dim = len(state_mean)
        super().__init__(observation_space, features_dim=dim)
        c, h, w = observation_space["image"].shape
        if c != 3:
            raise ValueError(f"StateEstimator needs channel-first RGB images, got shape {(c, h, w)}")
        #: Whether the reset image is an input (its keypoints join the current image's).
        self.memory = FIRST_IMAGE in observation_space.spaces
        if self.memory and observation_space[FIRST_IMAGE].shape != (c, h, w):
            raise ValueError(f"{FIRST_IMAGE} must have the image's shape {(c, h, w)}, got "
                             f"{observation_space[FIRST_IMAGE].shape}")
        if len(proprio) != observation_space["proprio"].shape[0]:
            raise ValueError(f"proprio has {observation_space['proprio'].shape[0]} entries, index lists {len(proprio)}")
        want = sorted(i for f in ESTIMATED_FIELDS for i in range(OBS_LAYOUT[f].start, OBS_LAYOUT[f].stop))
        if sorted(estimated) != want:
            raise ValueError(f"StateEstimator estimates the fields {', '.join(ESTIMATED_FIELDS)} (state indices "
                             f"{want}); got estimated={sorted(estimated)}")
        if keypoints < len(ANCHORS):
            raise ValueError(f"keypoints must be >= {len(ANCHORS)} (the anchors {ANCHORS}), got {keypoints}")
        # Two stride-2 convolutions: (H, W) -> (H/4, W/4) maps, cheap enough to train on a CPU.
        self.cnn = nn.Sequential(
            nn.Conv2d(3, 32, 5, stride=2, padding=2), nn.ReLU(),
            nn.Conv2d(32, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(32, keypoints, 3, stride=1, padding=1),
        )
        with th.no_grad():
            mh, mw = self.cnn(th.zeros(1, 3, h, w)).shape[2:]
        self.keypoints = SpatialSoftArgmax(int(mh), int(mw), keypoints)
        self.map_shape = (int(mh), int(mw))
        # The objects come from the image alone: no proprioception in this MLP (see the module docstring).
        object_idx = [i for f in OBJECT_FIELDS for i in range(OBS_LAYOUT[f].start, OBS_LAYOUT[f].stop)]
        self.mlp = nn.Sequential(nn.Linear((4 if self.memory else 2) * keypoints, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, len(object_idx)))
        self.fk = PinchKinematics(arm_chain)
        #: Whether the held cup is placed from the pinch's kinematics (``held_cup``).
        self.held = held_cup is not None
        if self.held:
            grasp = np.asarray(held_cup, dtype=np.float32)
            if grasp.shape != (6,) or not np.isfinite(grasp).all() or np.linalg.norm(grasp[3:]) < 0.5:
                raise ValueError(f"held_cup must be 6 finite numbers, the cup's bottom centre (m) and its axis "
                                 f"(near unit length) in the pinch frame, got {held_cup!r}")
            self.register_buffer("held_offset", th.as_tensor(grasp[:3]))
            self.register_buffer("held_axis", th.as_tensor(grasp[3:] / np.linalg.norm(grasp[3:])))
        if full_below is not None and (not self.held or not 0.0 < float(full_below) < np.pi):
            raise ValueError(f"full_below must be a tilt in (0, pi) rad and needs held_cup (the tilt comes from "
                             f"the held cup's kinematics), got full_below={full_below!r}, held_cup={held_cup!r}")
        #: cos of the tilt under which a held cup's liquid is all in it (None: the image's fractions).
        self.full_cos = None if full_below is None else float(np.cos(float(full_below)))
        # With a fixed camera the anchors' rays, cut with the planes of the objects' centres when they
        # stand on the table, place the cup and the glass; the MLP adds a correction (for the lifted
        # cup, and the calibration error), zero at the start.
        self.lift = AnchorLift(camera) if camera is not None else None
        if self.lift is not None:
            nn.init.zeros_(self.mlp[-1].weight)
            nn.init.zeros_(self.mlp[-1].bias)
        self.register_buffer("mean", th.as_tensor(np.asarray(state_mean, np.float32)))
        self.register_buffer("std", th.as_tensor(vecnorm_std(state_var)))
        self.register_buffer("proprio_idx", th.as_tensor(list(proprio), dtype=th.long))
        self.register_buffer("estimated_idx", th.as_tensor(list(estimated), dtype=th.long))
        self.register_buffer("object_idx", th.as_tensor(object_idx, dtype=th.long))
        self.time_idx = int(time)
        self.clip = float(clip)
        # Where each field sits in the estimated vector.
        pos = {s: k for k, s in enumerate(estimated)}
        self._slot = {f: [pos[i] for i in range(OBS_LAYOUT[f].start, OBS_LAYOUT[f].stop)] for f in ESTIMATED_FIELDS}

    def _inputs(self, obs: dict[str, th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
        proprio = (obs["proprio"] - self.mean[self.proprio_idx]) / self.std[self.proprio_idx]
        time = (obs["time"] - self.mean[self.time_idx]) / self.std[self.time_idx]
        return th.clamp(proprio, -self.clip, self.clip), th.clamp(time, -self.clip, self.clip)

    def estimate(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        """(B, len(estimated)): the privileged entries, in normalised units.

        The cup's and glass's poses and the liquid fractions from the image; the pinch from the joint
        angles (forward kinematics); the two relative vectors from those, as the env defines them."""
        return self.estimate_with_anchors(obs)[0]

    def estimate_with_anchors(self, obs: dict[str, th.Tensor], with_maps: bool = False):
        """:meth:`estimate` and the anchor keypoints (B, len(ANCHORS), 2): the image positions of the
        first keypoint channels, which distillation pulls to the cup's and the glass's centres
        (x right, y down, in [-1, 1] across the image). ``with_maps``: also the anchor channels'
        log-probability maps (B, len(ANCHORS), h * w) over the ``self.map_shape`` grid."""
        image = obs["image"]
        b = image.shape[0]
        if self.memory:  # one CNN pass over both images
            both = self.cnn(th.cat([image, obs[FIRST_IMAGE]]))
            maps = both[:b]
            kp_all = self.keypoints(both)
            kp, kp_in = kp_all[:b], th.cat([kp_all[:b], kp_all[b:]], dim=1)
        else:
            maps = self.cnn(image)
            kp = kp_in = self.keypoints(maps)
        c = kp.shape[1] // 2
        anchors = th.stack([kp[:, :len(ANCHORS)], kp[:, c:c + len(ANCHORS)]], dim=-1)
        z_obj = self.mlp(kp_in)
        obj = z_obj * self.std[self.object_idx] + self.mean[self.object_idx]  # metres, quaternion, fractions
        fields, k = {}, 0
        for f in OBJECT_FIELDS:
            n = OBS_LAYOUT[f].stop - OBS_LAYOUT[f].start
            fields[f] = obj[:, k:k + n]
            if self.lift is not None and f in LIFTED:
                sl = OBS_LAYOUT[f]
                fields[f] = self.lift(anchors[:, LIFTED[f]], LIFTED_HEIGHT[f]) + z_obj[:, k:k + n] * self.std[sl]
            k += n
        if self.held:
            pinch, rot = self.fk.pose(obs["proprio"])
            held = held_gate(obs["proprio"])[:, None]
            fields["cup_pos"] = th.where(held, pinch + rot @ self.held_offset, fields["cup_pos"])
            up = rot @ self.held_axis
            fields["cup_quat"] = th.where(held, swing_quaternion(up), fields["cup_quat"])
            if self.full_cos is not None:
                full = held & (up[:, 2:3] > self.full_cos)
                fields["fractions"] = th.where(full, th.tensor([0.0, 1.0, 0.0], dtype=up.dtype), fields["fractions"])
        else:
            pinch = self.fk(obs["proprio"])
        fields["pinch_pos"] = pinch
        fields.update(relative_vectors(**fields))
        cup = fields["cup_pos"]
        value = th.empty(cup.shape[0], len(self.estimated_idx), dtype=cup.dtype, device=cup.device)
        for f, slots in self._slot.items():
            value[:, slots] = fields[f]
        est = (value - self.mean[self.estimated_idx]) / self.std[self.estimated_idx]
        if not with_maps:
            return est, anchors
        a = len(ANCHORS)
        logits = maps[:, :a].reshape(maps.shape[0], a, -1) / self.keypoints.log_temperature[:, :a].exp()
        return est, anchors, th.log_softmax(logits, dim=-1)

    def assemble(self, obs: dict[str, th.Tensor], estimated: th.Tensor) -> th.Tensor:
        """(B, dim): the normalised teacher vector with ``estimated`` in the privileged entries."""
        proprio, time = self._inputs(obs)
        out = th.zeros(proprio.shape[0], self.features_dim, dtype=proprio.dtype, device=proprio.device)
        out[:, self.proprio_idx] = proprio
        out[:, self.time_idx] = time[:, 0]
        out[:, self.estimated_idx] = th.clamp(estimated, -self.clip, self.clip)
        return out

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        return self.assemble(observations, self.estimate(observations))
