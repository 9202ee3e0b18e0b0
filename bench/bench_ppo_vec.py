"""What the batched simulator buys PPO: wall-clock of the same PPO run on furuta_gym.make_vec vs SubprocVecEnv.

    python bench/bench_ppo_vec.py [--timesteps 65536] [--n-envs 16]

Both runs use train/hyperparams/ppo.yml's Furuta-v0 settings (with --n-envs envs, `default`
randomization, VecNormalize) and the same seed; the table gives seconds and env-steps/s of the
whole `learn()` (simulation plus PPO updates) and the ratio.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "train"))

import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize  # noqa: E402

from train import load_hyperparams, make_vec_env  # noqa: E402


def run(vec: str, n_envs: int, timesteps: int, seed: int) -> float:
    hp = load_hyperparams("ppo", "Furuta-v0", {"n_envs": n_envs})
    algo_kwargs = {k: v for k, v in hp.items() if k not in ("n_timesteps", "policy", "n_envs", "normalize", "env_kwargs", "vec")}
    algo_kwargs["n_steps"] = min(algo_kwargs["n_steps"], timesteps // n_envs)
    algo_kwargs["batch_size"] = min(algo_kwargs["batch_size"], algo_kwargs["n_steps"] * n_envs)
    venv = VecNormalize(VecMonitor(make_vec_env("Furuta-v0", n_envs, vec, seed, hp["env_kwargs"])), norm_reward=False)
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **algo_kwargs)
    t0 = time.perf_counter()
    model.learn(timesteps)
    elapsed = time.perf_counter() - t0
    venv.close()
    return elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=65536)
    ap.add_argument("--n-envs", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = [(vec, run(vec, args.n_envs, args.timesteps, args.seed)) for vec in ("batched", "subproc")]
    print(f"PPO, Furuta-v0, default randomization, {args.n_envs} envs, {args.timesteps} env-steps\n")
    print("| vec env | learn() seconds | env-steps/s |\n|---|---|---|")
    for vec, sec in rows:
        print(f"| {vec} | {sec:.1f} | {args.timesteps / sec:,.0f} |")
    print(f"\nbatched is {rows[1][1] / rows[0][1]:.2f}x faster than SubprocVecEnv")


if __name__ == "__main__":
    main()
