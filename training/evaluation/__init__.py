"""Evaluating saved policies and reading what they do: the runs behind ``training.evaluate``,
``training.reward_terms`` and ``training.estimate_check`` (those modules are the command lines).

- ``policy_eval``        : a saved policy in the env it was trained for, beside the random policy,
  the scripted expert or other saved policies on the same seeds; paired differences, the table, a video.
- ``reward_terms_report``: a policy's return split into the env's reward terms, with the grasp, lift,
  pour and cup-rise measures (``TermReport``; ``policy_from_run`` reads a run's newest checkpoint).
- ``estimate_report``    : an image student's state estimate scored against the state while it drives
  (``EpisodeCheck``, ``check_policy``).
"""
