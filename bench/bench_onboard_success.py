"""The shipped policy on board on randomized virtual rigs, against the same policy simulated on the same rigs.

    PYTHONPATH=. python bench/bench_onboard_success.py [--rigs 20] [--first 0] [--seconds 10] [--out DIR]
        [--sim-start reset|still|logged] [--sim-only] [--logs DIR ...]

Rig i (i = first..first+rigs-1) is `PRESETS["default"].sample_params(FurutaParams(), default_rng(i))`: the default
randomization's physical parameters (the variation part, latency, deadband, encoder offsets and noise,
is not drawn: the virtual rig has its own encoders and amplifier model). On board: a virtual rig of
those params (a YAML file), `deploy` on board (the shipped policy exported to C, its controller blob
loaded over the wire) for `--seconds`; the virtual rig starts hanging still at theta = 0. Simulated:
`Furuta-v0` with `params` = that rig and `episode_seconds` = `--seconds`, the shipped policy
(`load_policy`), reset seed i; `--sim-start reset` starts it at the env's reset draw (alpha = pi +
U(-0.05, 0.05) rad, theta and both velocities N(0, 0.01)), `--sim-start still` as the virtual rig
starts (`init_alpha_range` = `init_noise_std` = 0: hanging still at theta = 0), `--sim-start logged`
(with `--sim-only --logs DIR ...`) at the angles of the first row of an on-board run's `rig{i}.csv` (the
counts the board's first control tick read, after the host's recentring), both velocities 0.
`--sim-only`: the simulated side only. Success, both: |alpha| < 0.1 rad over the last 2 s
(deploy's final upright run >= 2 s; the sim episode's measured alpha the same way). 95 % Wilson
intervals.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from furuta_gym.deploy.deploy import deploy
from furuta_gym.rig.client import RigError
from furuta_gym.rig.virtual import VirtualRig
from furuta_gym.rl.export_c import export_c
from furuta_gym.sim.params import FurutaParams
from furuta_gym.sim.randomization import PRESETS

UPRIGHT_S, ALPHA = 2.0, 0.1


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return c - h, c + h


#: `--sim-start`: the simulated episode's start-state options (`Furuta-v0` kwargs)
SIM_STARTS: dict[str, dict[str, Any]] = {
    "reset": {},
    "still": {"init_alpha_range": 0.0, "init_noise_std": 0.0},
    "logged": {},
}


def logged_start(path: Path) -> np.ndarray:
    """[theta, alpha] [rad] of the first row of a `deploy` log (the controller's first reading)."""
    with open(path) as f:
        rows = csv.DictReader(line for line in f if not line.startswith("#"))
        first = next(rows, None)
    if first is None or not first.get("theta") or not first.get("alpha"):
        raise ValueError(f"{path}: no row with theta and alpha")
    return np.array([float(first["theta"]), float(first["alpha"])])


def sim_env(params: FurutaParams, seconds: float, start: str = "reset", qpos: np.ndarray | None = None) -> Any:
    """`Furuta-v0` on `params` for `seconds` [s], started as `start` says (a key of `SIM_STARTS`;
    "logged": at `qpos` = [theta, alpha] [rad], both velocities 0, after the reset's usual draws)."""
    import gymnasium as gym

    if start not in SIM_STARTS:
        raise ValueError(f"start must be one of {sorted(SIM_STARTS)}, got {start!r}")
    if (start == "logged") != (qpos is not None):
        raise ValueError(f"qpos is for start 'logged' only (and it needs one), got start {start!r}, qpos {qpos!r}")
    env: Any = gym.make("Furuta-v0", params=params, episode_seconds=seconds, **SIM_STARTS[start])
    if qpos is not None:
        q0 = np.array(qpos, dtype=float)
        if q0.shape != (2,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"qpos must be [theta, alpha], finite, got {qpos!r}")
        task = env.unwrapped.task
        drawn = task.initial_state

        def initial_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
            drawn(rng)  # the same draws as a reset, so the later noise draws are too
            return q0.copy(), np.zeros(2)

        task.initial_state = initial_state
    return env


def sim_success(
    params: FurutaParams, seconds: float, seed: int, start: str = "reset", qpos: np.ndarray | None = None
) -> bool:
    """The shipped policy's success in `sim_env(params, seconds, start, qpos)` from reset seed `seed`."""
    from furuta_gym.benchmark.policies import load_policy

    env = sim_env(params, seconds, start, qpos)
    policy, _ = load_policy("shipped", env)
    obs, _ = env.reset(seed=seed)
    alphas = []
    while True:
        obs, _, term, trunc, info = env.step(policy(obs))
        alphas.append(info["alpha"])
        if term or trunc:
            break
    env.close()
    if term:  # a termination (the arm limit) is a failure
        return False
    n = int(round(UPRIGHT_S * len(alphas) / seconds))  # truncated at `seconds`: len(alphas) periods
    wrapped = (np.array(alphas[-n:]) + np.pi) % (2 * np.pi) - np.pi
    return bool(np.all(np.abs(wrapped) < ALPHA))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rigs", type=int, default=20)
    ap.add_argument("--first", type=int, default=0, help="the first rig's index (to continue a run)")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--sim-start", choices=sorted(SIM_STARTS), default="reset", help="the simulated start")
    ap.add_argument("--sim-only", action="store_true", help="the simulated side only")
    ap.add_argument("--logs", type=Path, nargs="+", default=[], help="on-board runs' --out (--sim-start logged)")
    a = ap.parse_args()
    if a.sim_start == "logged" and not (a.sim_only and a.logs):
        ap.error("--sim-start logged needs --sim-only and --logs")
    out = a.out or Path(tempfile.mkdtemp(prefix="bench-onboard-success-"))
    out.mkdir(parents=True, exist_ok=True)
    module = out / "shipped_c"
    if not a.sim_only:
        export_c("shipped", module)
    rows = []
    for i in range(a.first, a.first + a.rigs):
        params = PRESETS["default"].sample_params(FurutaParams(), np.random.default_rng(i))
        yaml = out / f"rig{i}.yaml"
        params.to_yaml(yaml)
        qpos = None
        if a.sim_start == "logged":
            logs = [d / f"rig{i}.csv" for d in a.logs if (d / f"rig{i}.csv").exists()]
            if not logs:
                raise ValueError(f"no rig{i}.csv in --logs {[str(d) for d in a.logs]}")
            qpos = logged_start(logs[0])
        sim_ok = sim_success(params, a.seconds, i, a.sim_start, qpos)
        if a.sim_only:
            rows.append({"rig": i, "sim": sim_ok, **({"start": qpos.tolist()} if qpos is not None else {})})
            print(json.dumps(rows[-1]), flush=True)
            continue
        errors: list[str] = []
        s = None
        for _ in range(2):  # a rig or link error (the host's setup on a loaded machine): listed, tried once more
            try:
                with VirtualRig(params=str(yaml), seed=i) as vr:
                    s = deploy("shipped", vr.spec, a.seconds, out / f"rig{i}.csv", home=True, on_board=module)
                break
            except RigError as exc:
                errors.append(str(exc))
        if s is None:
            rows.append({"rig": i, "sim": sim_ok, "on_board": False, "errors": errors})
            print(json.dumps(rows[-1]), flush=True)
            continue
        board_ok = s["final_upright_s"] >= UPRIGHT_S and not s["faults"] and s["stop_reason"] == "end of episode"
        rows.append(
            {
                "rig": i,
                "sim": sim_ok,
                "on_board": board_ok,
                "final_upright_s": s["final_upright_s"],
                "stop": s["stop_reason"],
                "controller": s["controller"],
                "faults": s["faults"],
                "missed": s["missed_deadlines"],
                "errors": errors,
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    n = len(rows)
    for key in ("sim",) if a.sim_only else ("sim", "on_board"):
        k = sum(r[key] for r in rows)
        lo, hi = wilson(k, n)
        print(f"{key}: {k}/{n} = {100 * k / n:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]")
    if not a.sim_only:
        print("agree on", sum(r["sim"] == r["on_board"] for r in rows), "of", n, "rigs")


if __name__ == "__main__":
    main()
