# RL Zoo (rl_zoo3) hyperparameters for the pour tasks, SAC: the settings of training/configs/sac.json
# (its networks, normalisation, time feature and SAC values) without the expert demonstrations the
# project's own pipeline starts from (RL from scratch here is a baseline; it does not pour yet).
#   python -m rl_zoo3.train --algo sac --env ViperXPour-v0 --gym-packages envs \
#       --conf-file training/configs/zoo_sac.yaml
ViperXPour-v0: &pour
  policy: "MlpPolicy"
  n_timesteps: !!float 1e6
  normalize: "{'norm_obs': True, 'norm_reward': False, 'clip_obs': 10.0}"
  env_wrapper:
    - sb3_contrib.common.wrappers.TimeFeatureWrapper:
        max_steps: 400
  learning_rate: !!float 1e-4
  buffer_size: 300000
  batch_size: 256
  gamma: 0.98
  tau: 0.005
  learning_starts: 1000
  train_freq: 16
  gradient_steps: 1
  ent_coef: "auto_0.01"
  policy_kwargs: "dict(net_arch=[256, 256, 256])"

ViperXPourAmount-v0:
  <<: *pour
