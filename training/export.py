"""Export a saved policy's deterministic actor as one ONNX graph, for the arm's own computer.

    python -m training.export --policy sac_state_servo --out policy.onnx
    python -m training.export --policy bc_rgb_servo --out policy_rgb.onnx

The graph holds everything between the env's observation and the action: the remaining-time
feature, the observation normalisation (``VecNormalize``'s statistics, clipped as in training),
for image policies the image preprocessing (HWC uint8 to CHW in [0, 1]), the actor and SAC's
``tanh`` squashing. It runs with ``onnxruntime`` alone, without SB3 or torch (the optional
``export`` extra installs both ``onnx`` and ``onnxruntime``).

Inputs (batch N; float32 unless said):

* state policies: ``obs`` (N, D): the ``"state"`` observation of the env (D = 42 for
  ``ViperXPour-v0``, 43 for ``ViperXPourAmount-v0``; fields and units:
  ``envs.observation.STATE_FIELDS``);
* image policies: ``image`` (N, H, W, 3) uint8 (the env's ``"image"``, H = W = the policy's
  ``image_size``) and ``proprio`` (N, P) (the env's ``"proprio"``: ``envs.observation.PROPRIO_FIELDS``);
* ``step`` (N, 1): env steps since the episode's reset (0 for the reset's observation), which
  the graph turns into the time feature ``1 - step / T`` (T the episode limit, 400).

Output: ``action`` (N, 7) in [-1, 1], one per env step (25 Hz: the env's ``CONTROL_DT``): six
joint-target increments (times ``MAX_DELTA`` rad per step for the servo controller) and the
gripper command (+1 open, -1 closed); see ``envs.pour_env.ViperXPourEnv``'s action space.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
import torch as th
from torch import nn

__all__ = ["export_onnx", "ExportedActor", "main"]

OPSET = 17


class ExportedActor(nn.Module):
    """The deterministic actor of a :class:`training.bare_policy.Policy` with its observation
    wrappers, as one torch module (what :func:`export_onnx` traces)."""

    def __init__(self, policy) -> None:
        super().__init__()
        saved = policy.saved
        model = saved.model
        if type(model).__name__ != "SAC":
            raise ValueError(f"export supports SAC policies (the shipped ones), not {type(model).__name__}")
        self.actor = model.actor
        self.image = policy.image_size is not None
        self.time_limit = float(policy.time_limit) if policy.time_limit is not None else 0.0
        space = model.action_space
        self.register_buffer("low", th.as_tensor(space.low, dtype=th.float32))
        self.register_buffer("high", th.as_tensor(space.high, dtype=th.float32))
        vn = saved.vecnorm
        if vn is not None and vn.norm_obs:
            if self.image:
                raise ValueError("an image policy with VecNormalize observation statistics is not supported")
            self.register_buffer("mean", th.as_tensor(vn.obs_rms.mean, dtype=th.float32))
            self.register_buffer("std", th.as_tensor(np.sqrt(vn.obs_rms.var + vn.epsilon), dtype=th.float32))
            self.clip = float(vn.clip_obs)
        else:
            self.mean = self.std = None
            self.clip = 0.0

    def _act(self, features: th.Tensor) -> th.Tensor:
        mean_actions = self.actor.mu(self.actor.latent_pi(features))
        a = th.tanh(mean_actions)  # SAC's squashed Gaussian: the deterministic action
        return self.low + 0.5 * (a + 1.0) * (self.high - self.low)

    def forward(self, *inputs: th.Tensor) -> th.Tensor:
        if self.image:
            image, proprio, step = inputs
            obs = {"image": image.permute(0, 3, 1, 2).float() / 255.0, "proprio": proprio}
            if self.time_limit:
                obs["time"] = 1.0 - step / self.time_limit
            return self._act(self.actor.features_extractor(obs))
        obs, step = inputs
        if self.time_limit:
            obs = th.cat([obs, 1.0 - step / self.time_limit], dim=1)
        if self.mean is not None:
            obs = th.clamp((obs - self.mean) / self.std, -self.clip, self.clip)
        return self._act(self.actor.features_extractor(obs))


def export_onnx(*, policy: str | Path, out: Path) -> dict:
    """Write ``out`` (.onnx) for ``policy`` (a shipped name or a zip path); return a summary of
    its inputs and output (names, shapes)."""
    import training

    loaded = training.load_policy(policy)
    module = ExportedActor(loaded).eval()
    if loaded.image_size is not None:
        h, w = loaded.image_size
        n_proprio = loaded.saved.observation_space["proprio"].shape[0]
        example = (th.zeros(1, h, w, 3, dtype=th.uint8), th.zeros(1, n_proprio), th.zeros(1, 1))
        names = ["image", "proprio", "step"]
    else:
        dim = loaded.saved.observation_space.shape[0] - (1 if loaded.time_limit is not None else 0)
        example = (th.zeros(1, dim), th.zeros(1, 1))
        names = ["obs", "step"]
    axes = {n: {0: "batch"} for n in names + ["action"]}
    with th.no_grad(), warnings.catch_warnings():
        # The TorchScript exporter: it traces these fixed-shape graphs exactly (the tests compare
        # the graph with the policy); its deprecation and tracer notes say nothing about them.
        warnings.simplefilter("ignore")
        th.onnx.export(module, example, str(out), input_names=names, output_names=["action"],
                       dynamic_axes=axes, opset_version=OPSET, dynamo=False)
    return {"out": str(out), "inputs": {n: list(x.shape[1:]) for n, x in zip(names, example)},
            "output": {"action": [7]}, "env_id": loaded.env_id, "env_kwargs": loaded.env_kwargs}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.export", description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", required=True, help="a shipped policy's name or a saved policy zip")
    p.add_argument("--out", type=Path, required=True, help="the ONNX file to write (.onnx; never overwritten)")
    a = p.parse_args(argv)
    from outputs import check_cli_outputs

    if a.out.exists():
        p.error(f"--out {a.out} exists; choose another path (an export never overwrites a file)")
    check_cli_outputs(p, [("--out", a.out, (".onnx",))])
    try:
        info = export_onnx(policy=a.policy, out=a.out)
    except (FileNotFoundError, ValueError) as exc:
        p.error(str(exc))
    ins = ", ".join(f"{k} {tuple(v)}" for k, v in info["inputs"].items())
    print(f"wrote {info['out']}: inputs {ins} -> action (7,); env {info['env_id']} {info['env_kwargs']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
