algo: sbx_sac
env: Furuta-v0
seed: 0
hyperparams:
  n_timesteps: 400000
  policy: MlpPolicy
  n_envs: 16
  vec: batched
  normalize: false
  env_kwargs:
    randomization: default
  learning_rate: 0.001
  buffer_size: 400000
  batch_size: 128
  learning_starts: 2000
  gamma: 0.98
  tau: 0.01
  train_freq: 1
  gradient_steps: 8
  ent_coef: auto
  use_sde: false
  policy_kwargs:
    net_arch:
    - 128
    - 128
  mirror: true
  n_step: 3
  actor_ema: 0.001
  select:
    start: 260000
    every: 20000
    episodes: 100
    seed: 1
    nominal_episodes: 20
  train_env_kwargs:
    randomization: default
furuta_gym: 0.1.0
