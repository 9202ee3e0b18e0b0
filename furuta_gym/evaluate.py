"""Policy evaluation benchmark: the same seeded set of rigs for every policy.

    python -m furuta_gym.evaluate POLICY [--env Furuta-v0] [--episodes 100] [--nominal-episodes 10]
                                         [--seed 0] [--out DIR] [--no-video] [--vecnormalize STATS.pkl]
                                         [--algo ppo|sac|tqc] [--onnx-actions normalized|volts]

POLICY is what `furuta_gym.policies.load_policy` loads: an SB3 zip (PPO/SAC/TQC, detected from the
zip or `--algo`; VecNormalize statistics from `--vecnormalize` or a `vecnormalize.pkl` beside the
zip), an ONNX file, a built-in controller name ("lqr", "energy"), "module:factory", or "shipped" /
"shipped:NAME" for a policy shipped in `furuta_gym/shipped/NAME/`. Also `furuta-gym evaluate`.

The benchmark set: episode seeds are `np.random.SeedSequence(seed).generate_state(n)`; the
randomized set runs `env_id` with `randomization="default"` (a new rig per reset, drawn from the
episode seed), the nominal set runs the nominal rig. Both are fixed by `--seed`, so numbers compare
across policies and runs.

Per-episode metrics (from the true state in `info`, which the policy never sees):
    success            info["is_success"] on the final step
    time_to_upright    start of the final run of |alpha| < success_alpha that lasts to the end [s]
                       (successful episodes only)
    rms_alpha_deg      RMS of alpha over that run (balancing) [deg]
    arm_excursion      max |theta| over the episode [rad]
    mean_abs_voltage   mean |V_in| of the amplifier command [V]
    energy_mech_J      integral of |T theta_dot| dt, mechanical work of the motor [J]
    energy_elec_J      integral of |i (i R + K_T theta_dot)| dt, electrical input to the winding [J]
    failure            None, "arm_limit" (|theta| > theta_limit), "fell" (was upright but did not
                       hold, or left fall_alpha in balance) or "never_upright"
Outputs in --out: results.json, report.md, traces.png, perturbation.png, episode.gif (unless --no-video).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np

import furuta_gym  # noqa: F401  (registers the environments)

from .params import FurutaParams
from .policies import ALGOS, Policy, load_policy
from .rewards import wrap_angle

#: Parameter perturbations recorded per episode (rig value / nominal value).
PERTURBED = ("m2", "l2", "K_T", "B_theta", "Tf_theta", "Tf_alpha")


# --------------------------------------------------------------------------- benchmark
def episode_seeds(seed: int, n: int, stream: int) -> list[int]:
    """n episode seeds derived from the base seed; stream 0 = randomized set, 1 = nominal set."""
    return [int(s) for s in np.random.SeedSequence([seed, stream]).generate_state(n)] if n > 0 else []


@dataclass
class Episode:
    """One episode's record (see the module docstring for the metrics)."""

    set: str
    seed: int
    success: bool
    failure: str | None
    steps: int
    time_to_upright: float | None
    rms_alpha_deg: float | None
    arm_excursion: float
    mean_abs_voltage: float
    energy_mech_J: float
    energy_elec_J: float
    perturbation: dict[str, float]
    trace: dict[str, list[float]] = field(default_factory=dict, repr=False)


def run_episode(env: gym.Env, policy: Policy, seed: int, set_name: str, keep_trace: bool = False,
                frames: list[np.ndarray] | None = None, frame_every: int = 5) -> Episode:
    """Run one episode from `env.reset(seed=seed)`; append rendered frames to `frames` if given."""
    u: Any = env.unwrapped  # a FurutaEnv
    obs, info = env.reset(seed=seed)
    policy.reset()
    rig: FurutaParams = info["params"]
    nominal: FurutaParams = u.nominal_params
    success_alpha, dt = u.task.task.success_alpha, u.dt
    t, alpha, theta, volt, mech, elec = [], [], [], [], [], []
    k = 0
    while True:
        if frames is not None and k % frame_every == 0:
            frames.append(np.asarray(env.render()))
        obs, _, terminated, truncated, info = env.step(policy(obs))
        k += 1
        t.append(k * dt)
        alpha.append(float(wrap_angle(info["alpha"])))
        theta.append(info["theta"])
        volt.append(info["voltage"])
        mech.append(abs(info["torque"] * info["theta_dot"]) * dt)
        elec.append(abs(info["current"] * (info["current"] * rig.R + rig.K_T * info["theta_dot"])) * dt)
        if terminated or truncated:
            break
    a = np.abs(np.array(alpha))
    upright = a < success_alpha
    success = bool(info["is_success"])
    not_up = np.flatnonzero(~upright)
    run_start = int(not_up[-1] + 1) if len(not_up) else 0  # first step of the final upright run
    if success:
        failure = None
    elif info["out_of_limit"]:
        failure = "arm_limit"
    elif info["fallen"] or upright.any():
        failure = "fell"
    else:
        failure = "never_upright"
    balancing = a[run_start:] if success else np.array([])
    ep = Episode(
        set=set_name, seed=seed, success=success, failure=failure, steps=k,
        time_to_upright=round(run_start * dt, 6) if success else None,
        rms_alpha_deg=float(np.degrees(np.sqrt(np.mean(balancing**2)))) if len(balancing) else None,
        arm_excursion=float(np.max(np.abs(theta))), mean_abs_voltage=float(np.mean(np.abs(volt))),
        energy_mech_J=float(np.sum(mech)), energy_elec_J=float(np.sum(elec)),
        perturbation={name: getattr(rig, name) / getattr(nominal, name) for name in PERTURBED})
    if keep_trace:
        ep.trace = {"t": t, "alpha": alpha, "theta": theta, "voltage": volt}
    return ep


def _stat(values: Sequence[float | None], fn: Callable[[np.ndarray], float]) -> float | None:
    v = np.array([x for x in values if x is not None], dtype=float)
    return float(fn(v)) if len(v) else None


def summarize(episodes: Sequence[Episode]) -> dict[str, Any]:
    """Aggregate metrics of one set of episodes."""
    n = len(episodes)
    col = lambda name: [getattr(e, name) for e in episodes]
    return {
        "episodes": n,
        "success_rate": float(np.mean(col("success"))) if n else None,
        "time_to_upright_median_s": _stat(col("time_to_upright"), np.median),
        "time_to_upright_mean_s": _stat(col("time_to_upright"), np.mean),
        "rms_alpha_deg_mean": _stat(col("rms_alpha_deg"), np.mean),
        "arm_excursion_max_rad": _stat(col("arm_excursion"), np.max),
        "arm_excursion_median_rad": _stat(col("arm_excursion"), np.median),
        "mean_abs_voltage_V": _stat(col("mean_abs_voltage"), np.mean),
        "energy_mech_J_mean": _stat(col("energy_mech_J"), np.mean),
        "energy_elec_J_mean": _stat(col("energy_elec_J"), np.mean),
        "failures": {cause: sum(e.failure == cause for e in episodes) for cause in ("arm_limit", "never_upright", "fell")},
    }


def benchmark(policy: Policy, env_id: str = "Furuta-v0", episodes: int = 100, nominal_episodes: int = 10,
              seed: int = 0, randomization: str = "default", env_kwargs: dict[str, Any] | None = None,
              traces: int = 2) -> dict[str, Any]:
    """Run the randomized and nominal sets; return {"summary": {set: metrics}, "episodes": [...]}.

    The first `traces` episodes of each set keep their alpha/theta/voltage traces (for the plots).
    """
    if episodes < 0 or nominal_episodes < 0:
        raise ValueError(f"episode counts must be >= 0, got {episodes}, {nominal_episodes}")
    results: dict[str, list[Episode]] = {}
    for set_name, n, rand, stream in (("randomized", episodes, randomization, 0), ("nominal", nominal_episodes, None, 1)):
        env = gym.make(env_id, randomization=rand, **(env_kwargs or {}))
        results[set_name] = [run_episode(env, policy, s, set_name, keep_trace=i < traces)
                             for i, s in enumerate(episode_seeds(seed, n, stream))]
        env.close()
    return {"summary": {name: summarize(eps) for name, eps in results.items()},
            "episodes": [e for eps in results.values() for e in eps]}


# --------------------------------------------------------------------------- reports
_ROWS = (("success_rate", "success rate", "{:.1%}"), ("time_to_upright_median_s", "median time to upright [s]", "{:.2f}"),
         ("time_to_upright_mean_s", "mean time to upright [s]", "{:.2f}"),
         ("rms_alpha_deg_mean", "RMS alpha while balancing [deg]", "{:.3f}"),
         ("arm_excursion_max_rad", "max arm excursion [rad]", "{:.2f}"),
         ("arm_excursion_median_rad", "median arm excursion [rad]", "{:.2f}"),
         ("mean_abs_voltage_V", "mean abs command [V]", "{:.2f}"),
         ("energy_mech_J_mean", "mechanical energy, int abs(T theta_dot) [J]", "{:.3f}"),
         ("energy_elec_J_mean", "electrical energy, int abs(i (iR + K_T theta_dot)) [J]", "{:.3f}"))


def markdown(report: dict[str, Any]) -> str:
    """The summary as a Markdown table, one column per set."""
    sets = list(report["summary"])
    lines = [f"# Benchmark: {report['policy'].get('name') or report['policy'].get('path')} on {report['env']}", "",
             f"seed {report['seed']}, randomization `{report['randomization']}`", "",
             "| metric | " + " | ".join(f"{s} (n={report['summary'][s]['episodes']})" for s in sets) + " |",
             "|---|" + "---|" * len(sets)]
    for key, label, fmt in _ROWS:
        cells = [fmt.format(v) if (v := report["summary"][s][key]) is not None else "-" for s in sets]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    for cause in ("arm_limit", "never_upright", "fell"):
        lines.append(f"| failures: {cause} | " + " | ".join(str(report["summary"][s]["failures"][cause]) for s in sets) + " |")
    return "\n".join(lines) + "\n"


def plot(episodes: Sequence[Episode], out: Path) -> list[Path]:
    """traces.png (alpha, theta, voltage vs time) and perturbation.png (success vs rig factors)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    traced = [e for e in episodes if e.trace]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for e in traced:
        label = f"{e.set} seed {e.seed} ({'ok' if e.success else e.failure})"
        for ax, key in zip(axes, ("alpha", "theta", "voltage")):
            ax.plot(e.trace["t"], e.trace[key], lw=1, label=label)
    for ax, ylabel in zip(axes, ("alpha [rad]", "theta [rad]", "command V_in [V]")):
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    paths.append(out / "traces.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    randomized = [e for e in episodes if e.set == "randomized"]
    if randomized:
        fig, axes = plt.subplots(2, 3, figsize=(11, 6))
        ok = np.array([e.success for e in randomized])
        for ax, name in zip(axes.flat, PERTURBED):
            f = np.array([e.perturbation[name] for e in randomized])
            ax.scatter(f[ok], np.ones(ok.sum()), c="tab:green", s=12, label="success")
            ax.scatter(f[~ok], np.zeros((~ok).sum()), c="tab:red", s=12, label="failure")
            edges = np.quantile(f, np.linspace(0, 1, 6))
            centers, rates = [], []
            for lo, hi in zip(edges[:-1], edges[1:]):
                m = (f >= lo) & (f <= hi)
                if m.any():
                    centers.append((lo + hi) / 2)
                    rates.append(ok[m].mean())
            ax.plot(centers, rates, "k.-", label="success rate (quintiles)")
            ax.set_xlabel(f"{name} / nominal")
            ax.set_ylim(-0.1, 1.1)
            ax.grid(alpha=0.3)
        axes.flat[0].legend(fontsize=7)
        fig.tight_layout()
        paths.append(out / "perturbation.png")
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    return paths


def video(policy: Policy, env_id: str, seed: int, out: Path, env_kwargs: dict[str, Any] | None = None,
          fps: int = 20) -> Path:
    """episode.gif of the first nominal-set episode (MUJOCO_GL=egl for headless rendering)."""
    import imageio

    env = gym.make(env_id, render_mode="rgb_array", width=320, height=240, **(env_kwargs or {}))
    frames: list[Any] = []
    u: Any = env.unwrapped  # a FurutaEnv
    every = max(1, round(1.0 / (u.dt * fps)))
    run_episode(env, policy, episode_seeds(seed, 1, 1)[0], "nominal", frames=frames, frame_every=every)
    env.close()
    path = out / "episode.gif"
    imageio.mimsave(path, frames, duration=1000 / fps, loop=0)
    return path


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The benchmark's command-line options (shared by `python -m furuta_gym.evaluate` and `furuta-gym evaluate`)."""
    parser.add_argument("policy", help="SB3 .zip, .onnx, built-in controller (lqr, energy) or module:factory")
    parser.add_argument("--env", default="Furuta-v0", help="environment id (default Furuta-v0)")
    parser.add_argument("--episodes", type=int, default=100, help="randomized episodes (default 100)")
    parser.add_argument("--nominal-episodes", type=int, default=10, help="nominal-rig episodes (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the benchmark set (default 0)")
    parser.add_argument("--randomization", default="default", help="randomization of the randomized set")
    parser.add_argument("--out", default="benchmark", help="output directory (default ./benchmark)")
    parser.add_argument("--no-video", action="store_true", help="skip the GIF")
    parser.add_argument("--no-plots", action="store_true", help="skip the matplotlib figures")
    parser.add_argument("--vecnormalize", default=None, help="VecNormalize stats .pkl for an SB3 zip")
    parser.add_argument("--algo", default=None, choices=tuple(ALGOS), help="SB3 algorithm (default: from the zip)")
    parser.add_argument("--onnx-actions", default="normalized", choices=("normalized", "volts"))
    return parser


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register `furuta-gym evaluate`."""
    p = add_arguments(subparsers.add_parser("evaluate", help="run the policy evaluation benchmark",
                                            description=__doc__.split("\n")[0]))
    p.set_defaults(func=_command)
    return p


def _command(args: argparse.Namespace) -> int:
    run(args)
    return 0


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the benchmark of parsed arguments, write its files and print its table; return the report."""
    out = Path(args.out)
    probe = gym.make(args.env)
    policy, desc = load_policy(args.policy, probe, args.algo, args.vecnormalize, args.onnx_actions)
    probe.close()
    result = benchmark(policy, args.env, args.episodes, args.nominal_episodes, args.seed, args.randomization)
    out.mkdir(parents=True, exist_ok=True)
    report = {"policy": desc, "env": args.env, "seed": args.seed, "randomization": args.randomization,
              "episode_seeds": {"randomized": episode_seeds(args.seed, args.episodes, 0),
                                "nominal": episode_seeds(args.seed, args.nominal_episodes, 1)},
              "summary": result["summary"],
              "episodes": [{k: v for k, v in vars(e).items() if k != "trace"} for e in result["episodes"]]}
    (out / "results.json").write_text(json.dumps(report, indent=1))
    (out / "report.md").write_text(markdown(report))
    files = [out / "results.json", out / "report.md"]
    if not args.no_plots:
        files += plot(result["episodes"], out)
    if not args.no_video:
        files.append(video(policy, args.env, args.seed, out))
    print(markdown(report))
    print("wrote " + ", ".join(str(f) for f in files))
    return report


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(prog="python -m furuta_gym.evaluate", description=__doc__.split("\n")[0])
    return run(add_arguments(parser).parse_args(argv))


if __name__ == "__main__":
    main()
