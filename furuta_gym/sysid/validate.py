"""Validation of a calibrated rig on logs it was not fitted to: k-step-ahead prediction fit per log.

`validate(params, logs)` scores the rig's model (the prediction-error fit's, `shooting`) on each log
the way `identify` scores the fitted ones (`pem.kstep_fit`: the state at t0 - observe fitted to the
samples in [t0 - observe, t0] only, then the model alone with the logged command), but over every
start `stride` s apart instead of a sample of them, beside the log's noise ceiling
(`pem.kstep_ceiling`), and gives the median over the logs. As in MATLAB's `compare`, a model is
judged on data not used to build it. With `replica` seeds, each log whose ``# controller:`` line
names a known controller is also replayed in closed loop (`replica.replica_log`: the rig, its
process noise, the log's controller and references) and the same model scored on the replicas: the
fair reference for an unstable plant under feedback (the median over the seeds per log).
`plot_validation` draws what the scores summarize: the logged angles against time beside each
horizon's predictions, and beside the log's closed-loop replica (matplotlib, Agg backend).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from furuta_gym.sim.params import FurutaParams, as_params
from furuta_gym.sim.randomization import ProcessNoise

from . import noise, pem, replica
from .columns import ALPHA_OFFSET
from .fit import is_arm_held, skip_start, start_skips
from .logs import Log
from .signals import DEFAULT_CUTOFF, nrmse_fit

#: Spacing of the k-step starts [s].
DEFAULT_STRIDE = 0.02


def rig_values(params: FurutaParams, alpha_offset: float = 0.0) -> np.ndarray:
    """NAMES-ordered values (`fit.NAMES`) of a rig in its own torque units (torque scale 1)."""
    p = params
    return np.array(
        [p.C1, p.C2, p.C3, p.C4, p.B_theta, p.Tf_theta, p.B_alpha, p.Tf_alpha, alpha_offset]
        + [p.K_theta, p.K_theta * p.theta_rest]
    )


def validate(
    params: FurutaParams | str,
    logs: Sequence[Log],
    horizons: Sequence[float] = pem.HORIZONS,
    stride: float = DEFAULT_STRIDE,
    alpha_offset: float = 0.0,
    skip: float | str = 0.0,
    cutoff: float = DEFAULT_CUTOFF,
    max_starts: int | None = None,
    replicas: int = 0,
    process_noise: ProcessNoise | str | None = None,
    cpr: int | None = None,
    bias: bool = False,
) -> dict[str, Any]:
    """k-step fit [%] of `params` on each of `logs` and the median over them, with noise ceilings.

    alpha_offset [rad]: true minus logged pendulum angle (the fit's `alpha_offset`); skip [s]: left
    out at the start of every log, or "auto" (each log's detected start-up transient; "skips": the
    seconds left out of each); max_starts: at most this many starts per log, spread evenly (None:
    every one); replicas: closed-loop replicas per log (0: none) with `process_noise` (None: none;
    "log": each log's own, `noise.estimate` of the rig on that log, e.g. another session's),
    encoders of `cpr` counts/rev (default the rig's); bias: the k-step observer also fits a constant arm
    torque per start (`pem.kstep_fit`), on the log and on its replicas. Returns {"logs": {name: {"starts", "kstep",
    "ceiling"[, "replica": {"kstep", "seeds"} or {"error"}]}},
    "median": {"kstep", "ceiling"}, "horizons", "stride", "skip", "skips", "alpha_offset"}; kstep and ceiling
    map horizon [s] -> angle -> %.
    """
    if not logs:
        raise ValueError("validate needs at least one log")
    if isinstance(process_noise, str) and process_noise != LOG_NOISE:
        raise ValueError(f"process_noise must be a ProcessNoise, None or {LOG_NOISE!r}, got {process_noise!r}")
    if not (np.isfinite(stride) and stride > 0):
        raise ValueError(f"stride must be a number of seconds > 0, got {stride!r}")
    p = as_params(params)
    skips = dict(zip((log.name for log in logs), start_skips(logs, skip)))
    logs = skip_start(logs, skip)
    values = rig_values(p, alpha_offset)
    out: dict[str, Any] = {"logs": {}, "skips": skips}
    for log in logs:
        held = is_arm_held(log, p.encoder_cpr)
        kw: dict[str, Any] = dict(held=held, stride=stride, max_starts=max_starts, cutoff=cutoff)
        win, _ = pem._kstep_windows(log, p, max(horizons), held, pem.OBSERVE, stride, max_starts, cutoff)
        out["logs"][log.name] = {
            "starts": len(win),
            "kstep": pem.kstep_fit(values, p, log, horizons, bias=bias, **kw),
            "ceiling": pem.kstep_ceiling(p, log, horizons, **kw),
        }
        if replicas:
            pn = _own_noise(p, log, values, held, cutoff) if process_noise == LOG_NOISE else process_noise
            if isinstance(pn, str):  # no noise estimated on the log: no replicas to run
                rep: dict[str, Any] = {"error": pn}
            else:
                rep = _replica(p, log, values, horizons, replicas, pn, cpr, dict(kw, bias=bias))
                if pn is not None:
                    rep["process_noise"] = {"rms": pn.rms, "tau": pn.tau}
            out["logs"][log.name]["replica"] = rep
    med: dict[str, Any] = {}
    if replicas and all("kstep" in r.get("replica", {}) for r in out["logs"].values()):
        med["replica"] = {
            float(h): {
                a: float(np.median([r["replica"]["kstep"][float(h)][a] for r in out["logs"].values()]))
                for a in out["logs"][logs[0].name]["kstep"][float(h)]
            }
            for h in horizons
        }
    for what in ("kstep", "ceiling"):
        med[what] = {}
        for h in horizons:
            angles = out["logs"][logs[0].name][what][float(h)]
            med[what][float(h)] = {
                a: float(np.median([r[what][float(h)][a] for r in out["logs"].values()])) for a in angles
            }
    out.update(median=med, horizons=[float(h) for h in horizons], stride=stride, skip=skip, alpha_offset=alpha_offset)
    if bias:
        out["observer_bias"] = True
    if replicas:
        out["replica_noise"] = LOG_NOISE if process_noise == LOG_NOISE else "fitted"
    return out


#: `validate`'s process_noise for each log's own estimate.
LOG_NOISE = "log"


def _own_noise(p: FurutaParams, log: Log, values: np.ndarray, held: bool, cutoff: float) -> ProcessNoise | str:
    """The arm torque the rig leaves unexplained on `log` itself (`noise.estimate`), or why there is none."""
    try:
        est = noise.estimate([log], p, values, [held], cutoff)
    except ValueError as exc:
        return f"no process noise estimated on the log: {exc}"
    return ProcessNoise(est.rms, est.tau) if np.isfinite(est.tau) and est.rms > 0 else ProcessNoise()


def _replica(
    p: FurutaParams,
    log: Log,
    values: np.ndarray,
    horizons: Sequence[float],
    seeds: int,
    process_noise: ProcessNoise | None,
    cpr: int | None,
    kw: dict[str, Any],
) -> dict[str, Any]:
    """The model's k-step fit on `seeds` closed-loop replicas of `log` (median per horizon and angle)."""
    try:
        controller = replica.controller_of(log)
        if controller is None:
            return {"error": "the log names no controller (# controller: line)"}
        runs = [
            pem.kstep_fit(
                values,
                p,
                replica.replica_log(p, log, controller, process_noise, values[ALPHA_OFFSET], cpr, s),
                horizons,
                **kw,
            )
            for s in range(seeds)
        ]
    except ValueError as exc:
        return {"error": str(exc)}
    kstep = {
        float(h): {a: float(np.median([r[float(h)][a] for r in runs])) for a in runs[0][float(h)]} for h in horizons
    }
    return {"kstep": kstep, "seeds": seeds}


def table(result: dict[str, Any]) -> str:
    """Text table of `validate`'s result: one row per log and horizon, then the median."""
    lines = [
        f"k-step-ahead prediction fit, NRMSE % (100 = perfect), every start {result['stride']:g} s apart "
        f"(state fitted to the previous {pem.OBSERVE:g} s, then the model alone); ceiling: a perfect "
        "prediction against the log's encoder noise"
    ]
    if result.get("skip") == "auto":
        lines.append(
            "start-up transient left out (--skip auto): "
            + ", ".join(f"{name} {s:.3g} s" for name, s in result["skips"].items())
        )
    rows = [(name, r["kstep"], r["ceiling"], f" ({r['starts']} starts)") for name, r in result["logs"].items()]
    rows.append(("median", result["median"]["kstep"], result["median"]["ceiling"], ""))
    reps = {name: r.get("replica") for name, r in result["logs"].items()}
    reps["median"] = {"kstep": result["median"]["replica"]} if "replica" in result["median"] else None
    for name, ks, ceil, extra in rows:
        rep = reps.get(name) or {}
        for i, h in enumerate(result["horizons"]):
            cells = "  ".join(
                f"{a} {v:7.1f} (ceiling {ceil[h][a]:.1f}"
                + (f", replica {rep['kstep'][h][a]:.1f}" if "kstep" in rep else "")
                + ")"
                for a, v in ks[h].items()
            )
            lines.append(f"  {name if i == 0 else '':24s} {h:g} s ahead: {cells}{extra if i == 0 else ''}")
        if "error" in rep:
            lines.append(f"  {'':24s} no closed-loop replica: {rep['error']}")
        elif result.get("replica_noise") == LOG_NOISE and "process_noise" in rep:
            pn = rep["process_noise"]
            lines.append(f"  {'':24s} replica process noise, the log's own: {pn['rms']:.3g} N m, tau {pn['tau']:.3g} s")
    if any(reps.values()):
        lines.append(
            "replica: the same model scored on closed-loop replicas of the log (the rig, its process noise, the "
            "log's controller and references; median over seeds)"
        )
    return "\n".join(lines)


def write_json(result: dict[str, Any], path: str | Path) -> Path:
    """`result` as JSON (horizons as strings)."""
    path = Path(path)
    path.write_text(json.dumps(result, indent=2, sort_keys=True, default=float) + "\n")
    return path


def plot_dir(path: str | Path) -> Path:
    """`path` as a directory for the plots, made if missing; ValueError naming it if it cannot be."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError, PermissionError, OSError) as exc:
        raise ValueError(f"plots directory {str(path)!r} cannot be used: {exc.strerror or exc}") from None
    if not path.is_dir():
        raise ValueError(f"plots directory {str(path)!r} is not a directory")
    return path


def plot_validation(
    params: FurutaParams | str,
    logs: Sequence[Log],
    directory: str | Path,
    horizons: Sequence[float] = pem.HORIZONS,
    stride: float = DEFAULT_STRIDE,
    alpha_offset: float = 0.0,
    skip: float | str = 0.0,
    cutoff: float = DEFAULT_CUTOFF,
    max_starts: int | None = None,
    replica_plot: bool = False,
    process_noise: ProcessNoise | str | None = None,
    cpr: int | None = None,
) -> list[Path]:
    """PNGs of `validate`'s evidence in `directory`; returns the paths written.

    Per log, NAME_kstep.png: theta and alpha [rad] against time [s], logged and predicted `h` s ahead
    for each horizon (the prediction made at t - h from the log up to then; the whole log and a 2 s
    excerpt from its middle; y limits at the logged range, so a diverging prediction leaves the
    plot). With `replica_plot`, NAME_replica.png: the logged angles beside the closed-loop replica's
    (`replica.replica_log`, seed 0, the same as `validate`'s first; `process_noise` as there), where the
    log names its controller.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = plot_dir(directory)
    p = as_params(params)
    values = rig_values(p, alpha_offset)
    written: list[Path] = []
    for log in skip_start(logs, skip):
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", log.name) or "log"
        held = is_arm_held(log, p.encoder_cpr)
        pred = pem.kstep_predictions(values, p, log, horizons, held, pem.OBSERVE, stride, max_starts, cutoff)
        angles = ("alpha",) if held else ("theta", "alpha")
        mid = 0.5 * (log.t[0] + log.t[-1])
        fig, axes = plt.subplots(len(angles), 2, figsize=(15, 3.2 * len(angles)), squeeze=False)
        for i, a in enumerate(angles):
            y = np.unwrap(log.alpha) if a == "alpha" else log.theta
            lo, hi = float(y.min()), float(y.max())
            pad = 0.15 * max(hi - lo, 1e-3)
            for j, (t0, t1) in enumerate(((log.t[0], log.t[-1]), (mid - 1.0, mid + 1.0))):
                ax = axes[i, j]
                ax.plot(log.t, y, color="k", lw=1.0, label="logged")
                for h, q in pred.items():
                    fit = nrmse_fit(q[a], q[f"{a}_predicted"])
                    ax.plot(q["t"], q[f"{a}_predicted"], lw=0.8, label=f"{h:g} s ahead (fit {fit:.1f} %)")
                ax.set_xlim(t0, t1)
                ax.set_ylim(lo - pad, hi + pad)
                ax.set_ylabel(f"{a} [rad]")
                ax.grid(alpha=0.3)
            axes[i, 0].legend(fontsize=7, loc="upper right")
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
        axes[0, 0].set_title(f"{log.name}: k-step-ahead predictions, every start {stride:g} s apart")
        axes[0, 1].set_title("2 s from the middle")
        fig.tight_layout()
        written.append(out_dir / f"{stem}_kstep.png")
        fig.savefig(written[-1], dpi=90)
        plt.close(fig)
        controller = replica.controller_of(log) if replica_plot else None
        if controller is None:
            continue
        pn = _own_noise(p, log, values, held, cutoff) if process_noise == LOG_NOISE else process_noise
        if isinstance(pn, str):
            continue  # no noise estimated on the log: `validate` reports why
        try:
            rep = replica.replica_log(p, log, controller, pn, values[ALPHA_OFFSET], cpr, 0)
        except ValueError:
            continue  # the replica fell: `validate` reports why
        fig, axes = plt.subplots(len(angles), 1, figsize=(15, 3.0 * len(angles)), squeeze=False)
        for i, a in enumerate(angles):
            logged = np.unwrap(log.alpha) if a == "alpha" else log.theta
            copy = np.unwrap(rep.alpha) if a == "alpha" else rep.theta
            ax = axes[i, 0]
            ax.plot(log.t, logged, color="k", lw=1.0, label="logged")
            ax.plot(rep.t, copy, color="tab:red", lw=0.8, label="closed-loop replica (seed 0)")
            ax.set_ylabel(f"{a} [rad]")
            ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=7, loc="upper right")
        axes[0, 0].set_title(
            f"{log.name}: the log beside its closed-loop replica (the rig, "
            f"{f'process noise {pn.rms:.3g} N m, {pn.tau:.3g} s, ' if pn is not None and pn.rms > 0 else ''}"
            "the log's controller and references)"
        )
        axes[-1, 0].set_xlabel("t [s]")
        fig.tight_layout()
        written.append(out_dir / f"{stem}_replica.png")
        fig.savefig(written[-1], dpi=90)
        plt.close(fig)
    return written
