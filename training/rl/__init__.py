"""Reinforcement learning with stable-baselines3: the runs behind ``training.train``, ``training.sweep``
and ``training.finetune`` (those modules are the command lines).

- ``algos``       : the one algorithm registry (names -> SB3 classes).
- ``config``      : per-algorithm hyperparameter files in ``training/configs/*.json`` and ``--set``.
- ``vec``         : vectorised environment construction; ``grouped_vec``: several envs per worker process.
- ``checkpoint``  : atomic checkpoints (model, replay buffer, normalisation) and resuming.
- ``callbacks``   : periodic success evaluation and checkpointing during a run.
- ``train_run``   : one training run (demos, cloning, DAgger, RL, interrupts, resume).
- ``finetune_run``: RL fine-tuning of a cloned SAC policy (``FineTuneSAC`` and its methods).
- ``sweep_run``   : Optuna sweeps over ``train_run``; ``sweep_space`` is the search space.
"""
