# SAC of Stable-Baselines-JAX (`pip install furuta-gym[jax]`): the same algorithm and settings as sac.yml,
# with the whole update compiled by XLA.
Furuta-v0: &furuta_v0
  n_timesteps: 150000
  policy: MlpPolicy
  n_envs: 1
  normalize: false
  env_kwargs:
    randomization: default
  learning_rate: 0.001
  buffer_size: 200000
  batch_size: 128
  learning_starts: 2000
  gamma: 0.98
  tau: 0.01
  train_freq: 8
  gradient_steps: 8
  ent_coef: auto
  use_sde: false
  policy_kwargs:
    net_arch: [128, 128]
  select: {start: 110000, every: 10000, episodes: 100, seed: 1}
Furuta-v1: *furuta_v0
