# RL Zoo (rl_zoo3) hyperparameters for the pour tasks, PPO: the settings of training/configs/ppo.json
# (its networks, normalisation, time feature and PPO values) without the expert demonstrations the
# project's own pipeline starts from (RL from scratch here is a baseline; it does not pour yet).
#   python -m rl_zoo3.train --algo ppo --env ViperXPour-v0 --gym-packages envs \
#       --conf-file training/configs/zoo_ppo.yaml --vec-env subproc
ViperXPour-v0: &pour
  policy: "MlpPolicy"
  n_timesteps: !!float 2e6
  n_envs: 8
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_obs': 10.0}"
  env_wrapper:
    - sb3_contrib.common.wrappers.TimeFeatureWrapper:
        max_steps: 400
  learning_rate: !!float 1e-4
  n_steps: 256
  batch_size: 256
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-1.5)"

ViperXPourAmount-v0:
  <<: *pour
