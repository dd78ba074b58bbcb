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

Tensor shapes: ``image`` (B, 3, H, W) floats in [0, 1] (SB3 transposes and scales uint8 HWC
images before the extractor), ``proprio`` (B, P), ``time`` (B, 1); the output (B, D) with D the
state vector's length plus one (the time feature).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from envs.pour_env import OBS_LAYOUT, PROPRIO_FIELDS, STATE_DIM

__all__ = ["SpatialSoftArgmax", "StateEstimator", "StateIndex", "POUR_STATE_INDEX", "student_obs"]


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
    exactly what the env returns in ``obs_mode="rgb"`` (tested), computed without a second render."""
    state = np.asarray(teacher_obs["state"])
    return {"image": teacher_obs["image"], "proprio": state[..., list(index.proprio)].astype(np.float32),
            "time": np.asarray(teacher_obs["time"], dtype=np.float32)}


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
    """``{"image", "proprio", "time"}`` -> the normalised teacher vector (see the module docstring).

    ``state_mean``/``state_var`` (length ``index.dim``): the normalisation of the teacher vector
    (VecNormalize's statistics: ``(x - mean) / sqrt(var + 1e-8)``, clipped to ``±clip``);
    ``keypoints``: CNN keypoint channels; ``hidden``: the estimator MLP's width.
    """

    def __init__(self, observation_space: gym.spaces.Dict, state_mean: list[float], state_var: list[float],
                 proprio: list[int], time: int, estimated: list[int], keypoints: int = 32,
                 hidden: int = 256, clip: float = 10.0):
        dim = len(state_mean)
        super().__init__(observation_space, features_dim=dim)
        c, h, w = observation_space["image"].shape
        if c != 3:
            raise ValueError(f"StateEstimator needs channel-first RGB images, got shape {(c, h, w)}")
        if len(proprio) != observation_space["proprio"].shape[0]:
            raise ValueError(f"proprio has {observation_space['proprio'].shape[0]} entries, index lists {len(proprio)}")
        # Two stride-2 convolutions: (H, W) -> (H/4, W/4) maps, cheap enough to train on a CPU.
        self.cnn = nn.Sequential(
            nn.Conv2d(3, 32, 5, stride=2, padding=2), nn.ReLU(),
            nn.Conv2d(32, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(32, keypoints, 3, stride=1, padding=1),
        )
        with th.no_grad():
            mh, mw = self.cnn(th.zeros(1, 3, h, w)).shape[2:]
        self.keypoints = SpatialSoftArgmax(int(mh), int(mw), keypoints)
        n_in = 2 * keypoints + len(proprio) + 1
        self.mlp = nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, len(estimated)))
        self.register_buffer("mean", th.as_tensor(np.asarray(state_mean, np.float32)))
        self.register_buffer("std", th.as_tensor(np.sqrt(np.asarray(state_var, np.float32) + 1e-8)))
        self.register_buffer("proprio_idx", th.as_tensor(list(proprio), dtype=th.long))
        self.register_buffer("estimated_idx", th.as_tensor(list(estimated), dtype=th.long))
        self.time_idx = int(time)
        self.clip = float(clip)

    def _inputs(self, obs: dict[str, th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
        proprio = (obs["proprio"] - self.mean[self.proprio_idx]) / self.std[self.proprio_idx]
        time = (obs["time"] - self.mean[self.time_idx]) / self.std[self.time_idx]
        return th.clamp(proprio, -self.clip, self.clip), th.clamp(time, -self.clip, self.clip)

    def estimate(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        """(B, len(estimated)): the privileged entries, in normalised units."""
        proprio, time = self._inputs(obs)
        kp = self.keypoints(self.cnn(obs["image"]))
        return self.mlp(th.cat([kp, proprio, time], dim=1))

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
