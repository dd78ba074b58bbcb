"""Training pouring policies for ``ViperXPour-v0`` with stable-baselines3.

Modules (data flows top to bottom):

- ``config``     : per-algorithm hyperparameter files in ``training/configs/*.json``.
- ``vec``        : vectorised environment construction (``SubprocVecEnv`` on ``"envs:ViperXPour-v0"``).
- ``policy_io``  : a saved policy (SB3 zip + ``VecNormalize`` statistics + metadata) as one object.
- ``experts``    : the scripted expert as a policy for demos and evaluation (both tasks).
- ``demos``      : expert demonstrations, behaviour cloning (BC) and DAgger for SB3 actors.
- ``checkpoint`` : atomic checkpoints (model, replay buffer, normalisation) and resuming.
- ``callbacks``  : SB3 callbacks for periodic success evaluation and checkpointing.
- ``plot``       : training-curve PNG (success rate vs environment steps).
- ``imitation``  : distilling the expert into an image student (data, labels, fits, the run);
  ``distill`` is its command line.
- ``train`` / ``evaluate`` / ``ship`` : the command-line entry points (train a run, evaluate a
  policy next to the random policy and the expert, copy a run's policy into ``policies/``).

The episode loop and runner summary are :mod:`envs.rollout`; the expert's runner and CLI
(``python -m envs.expert``) are :mod:`envs.expert_runner`.
"""

from envs.tasks import ENV_ID as _ENV_ID
from training.algos import ALGOS  # noqa: F401 - the algorithm names, re-exported

#: The default training env; the ``envs:`` prefix makes a fresh worker process import ``envs``.
POUR_ENV_ID = f"envs:{_ENV_ID}"
