"""Training pouring policies for ``ViperXPour-v0`` with stable-baselines3.

Subpackages by job, over a few shared modules (data flows top to bottom):

- ``env_spec``   : the one typed env spec every command builds its env from.
- ``request``    : the fields and checks every run request shares (seed, env count).
- ``policy_io``  : a saved policy (SB3 zip + ``VecNormalize`` statistics + metadata) as one object.
- ``bare_policy``: :func:`load_policy`, a saved policy acting on a plain ``gymnasium.make`` env
  (its time feature, normalisation and image size inside).
- ``experts``    : the scripted expert as a policy for demos and evaluation (both tasks).
- ``image_policy``: the image student's network (saved students pickle
  ``training.image_policy.StateEstimator``, so it stays at this path).
- ``rl``         : SB3 training: algorithms, configs, vector envs, checkpoints, callbacks and the
  train, fine-tune and sweep runs.
- ``imitation``  : demos, behaviour cloning and DAgger, the one minibatch loop, distilling the expert
  into an image student and grafting a state actor onto it.
- ``evaluation`` : evaluating saved policies beside the random policy, the expert and each other
  (``policy_eval``), a return split into reward terms (``reward_terms_report``) and an image
  student's estimate scored while it drives (``estimate_report``).
- ``plot``       : training-curve PNG (success rate vs environment steps).
- ``train`` / ``finetune`` / ``sweep`` / ``distill`` / ``graft`` / ``evaluate`` / ``reward_terms`` /
  ``estimate_check`` / ``ship`` : the command lines (``python -m training.NAME``), thin layers over
  the subpackages.

The episode loop and runner summary are :mod:`envs.rollout`; the expert's runner and CLI
(``python -m envs.expert``) are :mod:`envs.expert_runner`.
"""

from envs.tasks import ENV_ID as _ENV_ID
from training.rl.algos import ALGOS  # noqa: F401 - the algorithm names, re-exported

#: The default training env; the ``envs:`` prefix makes a fresh worker process import ``envs``.
POUR_ENV_ID = f"envs:{_ENV_ID}"


def load_policy(name_or_path, *, device: str = "cpu"):
    """A shipped policy by name or a saved policy's path, acting on a plain ``gymnasium.make``
    env's observations (:func:`training.bare_policy.load_policy`)."""
    from training.bare_policy import load_policy as _load

    return _load(name_or_path, device=device)
