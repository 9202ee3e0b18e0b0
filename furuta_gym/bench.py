"""Speed benchmark of the single environment: `python -m furuta_gym.bench [--steps N]`.

Prints, in one run, env.step() throughput of Furuta-v0 (nominal and with `default` randomization), the
bare-engine limit for the same physics (the same physics steps, each episode replayed from its start
state with the recorded controls by one `mujoco.rollout` call: no Python between control periods), the same two figures for Gymnasium's InvertedPendulum-v5, the
per-step overhead (env.step time minus bare-engine time) of each, and the cost of a randomized reset.
Step figures are the best of `--repeats` interleaved rounds (env, then engine); reset figures are medians.
Compare ratios, not absolute numbers (shared machines are noisy).
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Callable

import gymnasium as gym
import mujoco
import numpy as np
from mujoco import rollout

import furuta_gym  # registers the envs


def _median_seconds(fn: Callable[[], None], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def env_step_seconds(env: gym.Env, steps: int, repeats: int) -> tuple[float, list[tuple[np.ndarray, np.ndarray]]]:
    """Median over repeats of the mean seconds per env.step() with random actions (resets not timed),
    and the last run's episodes as (physics state at reset, control applied in each step)."""
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, *env.action_space.shape)).astype(np.float32)
    model, data = env.model, env.data
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    clock = time.perf_counter
    runs = []
    for _ in range(repeats):
        episodes: list[tuple[np.ndarray, list[np.ndarray]]] = []

        def start() -> None:
            state = np.empty(mujoco.mj_stateSize(model, spec))
            mujoco.mj_getState(model, data, state, spec)
            episodes.append((state, []))

        env.reset(seed=0)
        start()
        total = 0.0
        for a in actions:
            t0 = clock()
            _, _, term, trunc, _ = env.step(a)
            total += clock() - t0
            episodes[-1][1].append(data.ctrl.copy())
            if term or trunc:
                env.reset()
                start()
        runs.append(total / steps)
    return statistics.median(runs), [(s0, np.array(c)) for s0, c in episodes if c]


def bare_step_seconds(model: mujoco.MjModel, frame_skip: int, episodes: list[tuple[np.ndarray, np.ndarray]],
                      repeats: int) -> float:
    """Median seconds per control period for the engine alone to run the same physics steps.

    One `mujoco.rollout` call (C, one thread) per recorded episode replays it from its start state with
    its recorded controls, each held for frame_skip physics steps: no Python between control periods.
    """
    data = mujoco.MjData(model)
    jobs = []
    for state0, ctrl in episodes:
        control = np.repeat(ctrl, frame_skip, axis=0)[None]
        jobs.append((state0[None], control, np.empty((1, len(control[0]), len(state0)))))
    run = lambda: [rollout.rollout(model, data, s0, c, state=out) for s0, c, out in jobs]
    run()
    return _median_seconds(run, repeats) / sum(len(c) for _, c in episodes)


def interleaved_seconds(env: gym.Env, steps: int, repeats: int) -> tuple[float, float]:
    """(env.step() seconds, bare-engine seconds) per step, each the best of `repeats` rounds; every round
    times the env, then the engine alone on the episodes it just ran, so machine load hits both alike."""
    env_times, bare_times = [], []
    for _ in range(repeats):
        t_env, episodes = env_step_seconds(env, steps, 1)
        env_times.append(t_env)
        bare_times.append(bare_step_seconds(env.model, env.frame_skip, episodes, 1))
    return min(env_times), min(bare_times)


def reset_seconds(env: gym.Env, n: int, repeats: int) -> float:
    seeds = iter(range(10**9))

    def run() -> None:
        for _ in range(n):
            env.reset(seed=next(seeds))

    return _median_seconds(run, repeats) / n


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="env steps per timing run")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    rows = []
    for label, env_id, kwargs in [("Furuta-v0", "Furuta-v0", {}),
                                  ("Furuta-v0, default randomization", "Furuta-v0", {"randomization": "default"}),
                                  ("Furuta-v0, timestep=2 ms", "Furuta-v0", {"timestep": 0.002}),
                                  ("InvertedPendulum-v5", "InvertedPendulum-v5", {})]:
        env = gym.make(env_id, **kwargs).unwrapped
        t_env, t_bare = interleaved_seconds(env, args.steps, args.repeats)
        rows.append((label, env.frame_skip, 1 / t_env, 1 / t_bare, t_bare / t_env, (t_env - t_bare) * 1e6))
    print("| env | physics steps / env step | env.step() steps/s | bare-engine limit steps/s | env / bare | overhead per step (us) |")
    print("|---|---|---|---|---|---|")
    for label, fs, env_rate, bare_rate, ratio, overhead in rows:
        print(f"| {label} | {fs} | {env_rate:,.0f} | {bare_rate:,.0f} | {ratio:.0%} | {overhead:.1f} |")
    ip_overhead = rows[-1][5]
    print(f"\nFuruta-v0 overhead / InvertedPendulum-v5 overhead: {rows[0][5] / ip_overhead:.2f}")

    env = gym.make("Furuta-v0").unwrapped
    env_dr = gym.make("Furuta-v0", randomization="default").unwrapped
    t_nom, t_dr = reset_seconds(env, 500, args.repeats), reset_seconds(env_dr, 500, args.repeats)
    t_build = _median_seconds(furuta_gym.build_model, args.repeats)
    print("\n| reset | time per reset (us) |\n|---|---|")
    print(f"| nominal reset() | {t_nom * 1e6:.0f} |\n| randomized reset() (`default`) | {t_dr * 1e6:.0f} |")
    print(f"| build_model() (XML compile, for comparison) | {t_build * 1e6:.0f} |")


if __name__ == "__main__":
    main()
