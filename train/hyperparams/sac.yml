# RL Zoo-style hyper-parameters for SAC, one entry per environment id.
# Keys other than n_timesteps, policy, n_envs, normalize, env_kwargs and vec are SAC constructor kwargs.
Furuta-v0:
  n_timesteps: 110000
  policy: MlpPolicy
  n_envs: 1
  normalize: false
  env_kwargs:
    randomization: default
  learning_rate: 0.001
  buffer_size: 200000
  batch_size: 128
  learning_starts: 2000
  gamma: 0.99
  tau: 0.01
  train_freq: 8
  gradient_steps: 8
  ent_coef: auto
  use_sde: false
  policy_kwargs:
    net_arch: [128, 128]

FurutaBalance-v0:
  n_timesteps: 40000
  policy: MlpPolicy
  n_envs: 1
  normalize: false
  env_kwargs:
    randomization: default
  learning_rate: 0.001
  buffer_size: 100000
  batch_size: 128
  learning_starts: 2000
  gamma: 0.99
  tau: 0.01
  train_freq: 8
  gradient_steps: 8
  policy_kwargs:
    net_arch: [128, 128]
