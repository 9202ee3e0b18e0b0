"""Reports of an identification: a text table and a PNG overlaying measured and simulated angles."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .fit import NAMES, UNITS, Identification, is_arm_held, simulate_log
from .signals import wrap_hanging


def table(result: Identification) -> str:
    """Identified constants with 95 % confidence intervals, then NRMSE fit [%] per log and angle."""
    est, ls = result.estimate, result.least_squares
    lines = [f"identified by {est.method} (least-squares start in brackets); 95 % CI from the residuals",
             f"{'name':13s} {'value':>12s} {'95% CI':>26s}  {'unit':10s} {'[least sq.]':>12s}"]
    for k, name in enumerate(NAMES):
        lo, hi = est.ci95()[name]
        lines.append(f"{name:13s} {est.values[k]:12.5g} [{lo:11.5g}, {hi:11.5g}]  {UNITS[name]:10s} "
                     f"{ls.values[k]:12.5g}")
    if result.quality:
        lines.append("fit quality (open-loop simulation of each whole log), NRMSE fit %:")
        for log, q in result.quality.items():
            lines.append(f"  {log:24s} " + "  ".join(f"{a} {v:6.1f}" for a, v in q.items()))
    return "\n".join(lines)


def yaml_header(result: Identification) -> str:
    """YAML comment lines recording the fit (FurutaParams.from_yaml ignores them)."""
    est = result.estimate
    lines = ["# furuta-gym sysid: calibrated rig; lumped constants and friction identified from logs,",
             "# masses and lengths split from them (furuta_gym.sysid.split). 95 % confidence intervals:"]
    for name, (lo, hi) in est.ci95().items():
        k = NAMES.index(name)
        lines.append(f"#   {name} = {est.values[k]:.6g} [{lo:.6g}, {hi:.6g}] {UNITS[name]}")
    for log, q in result.quality.items():
        lines.append(f"#   fit {log}: " + ", ".join(f"{a} {v:.1f} %" for a, v in q.items()))
    return "\n".join(lines) + "\n"


def plot(result: Identification, path: str | Path) -> Path:
    """PNG: per log, measured vs simulated theta and alpha (from hanging) against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    logs = result.logs
    fig, axes = plt.subplots(len(logs), 2, figsize=(12, 2.6 * len(logs)), squeeze=False)
    for row, log in zip(axes, logs):
        sim = simulate_log(result.params, log, result.alpha_offset)
        q = result.quality.get(log.name, {})
        t = log.t - log.t[0]
        if is_arm_held(log):
            row[0].text(0.5, 0.5, "arm held (free decay)", ha="center", va="center", transform=row[0].transAxes)
        else:
            row[0].plot(t, log.theta, "k", lw=1, label="measured")
            row[0].plot(t, sim[:, 0], "r--", lw=1, label="simulated")
        row[0].set_ylabel("theta [rad]")
        row[0].set_title(f"{log.name}: theta" + (f"  fit {q['theta']:.1f} %" if "theta" in q else ""), fontsize=9)
        row[1].plot(t, wrap_hanging(log.alpha), "k", lw=1, label="measured")
        row[1].plot(t, wrap_hanging(sim[:, 1]), "r--", lw=1, label="simulated")
        row[1].set_ylabel("alpha - pi [rad]")
        row[1].set_title(f"{log.name}: alpha" + (f"  fit {q['alpha']:.1f} %" if "alpha" in q else ""), fontsize=9)
        row[1].legend(fontsize=8, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
