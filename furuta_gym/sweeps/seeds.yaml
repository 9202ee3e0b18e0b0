# The 5-seed table of the default training command (SAC on Furuta-v0, `default` randomization,
# furuta_gym/hyperparams/sac.yml: 150,000 steps), each policy on the full benchmark (100 randomized +
# 10 nominal episodes, seed 0). About 12 min per trial alone on 2 cores:
#     furuta-gym sweep seeds --out sweeps/seeds            # locally, 1 CPU per trial
#     furuta-gym sweep seeds --address auto                # on a Ray cluster
name: seeds
env: Furuta-v0
algo: sac
axes:
  seed: [0, 1, 2, 3, 4]
benchmark:
  episodes: 100
  nominal_episodes: 10
  seed: 0
