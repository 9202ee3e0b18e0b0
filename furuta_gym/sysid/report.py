"""Reports of an identification: a text table and a PNG overlaying measured and simulated angles."""

from __future__ import annotations

from pathlib import Path

from furuta_gym.sim.yamlio import dump_yaml

from .columns import K_THETA, N_CONSTANTS
from .fit import NAMES, UNITS, Identification, is_arm_held, simulate_log, theta_rest_interval
from .known import torque_per_volt, torque_scale_name
from .signals import wrap_hanging


def _torque_line(result: Identification) -> str:
    base = result.base or result.params
    g = torque_per_volt(base)
    name = torque_scale_name(base)
    if result.torque_scale_source == "base":
        return (
            f"torque scale: not identified; every constant (and friction term) is relative to the base rig's "
            f"{name} = {g:.5g} N m/V (an error of x % there scales them all by x %); give --known m2=.. l21=.. l2=.. to "
            "identify it"
        )
    k, sd = result.torque_scale, result.torque_scale_std
    how = "given (--known)" if result.torque_scale_source == "known" else "identified from the known parts"
    ci = f" [{k - 1.96 * sd:.4g}, {k + 1.96 * sd:.4g}]" if sd else ""
    return f"torque scale {name} = {k * g:.5g} N m/V = {k:.4g}{ci} x the base's {g:.5g}, {how}"


def _rest_line(result: Identification) -> str:
    rest = theta_rest_interval(result.estimate)
    if rest is None:
        return "arm spring: none (K_theta = 0)"
    v, sd = rest
    return (
        f"arm spring: K_theta = {result.estimate.values[K_THETA]:.4g} N m/rad about theta_rest = T_cable / K_theta = "
        f"{v:.4g} rad [{v - 1.96 * sd:.4g}, {v + 1.96 * sd:.4g}]"
    )


def skip_words(result: Identification) -> str:
    """What `--skip` left out of each log, in words."""
    if isinstance(result.skip, str):
        each = ", ".join(f"{name} {s:.3g} s" for name, s in result.skips.items())
        return f"the detected start-up transient of each log ({each})"
    return f"the first {result.skip:g} s of every log"


def amplifier_record(result: Identification) -> dict[str, float]:
    """The identified amplifier input terms with their bootstrap stds: deadband [V], delay [s] (empty if
    neither was fitted)."""
    a = result.estimate.info.get("amplifier") or {}
    out = {}
    for name in ("deadband", "delay"):
        if a.get(f"{name}_fitted"):
            out[name], out[f"{name}_std"] = float(a[name]), float(a[f"{name}_std"])
    return out


def _amplifier_lines(result: Identification) -> list[str]:
    a = amplifier_record(result)
    lines = []
    for name, unit, f in (("deadband", "V", 1.0), ("delay", "ms", 1e3)):
        if name in a:
            v, sd = f * a[name], f * a[f"{name}_std"]
            lines.append(f"amplifier {name} = {v:.4g} {unit} [{v - 1.96 * sd:.4g}, {v + 1.96 * sd:.4g}]")
    per_log = result.estimate.info.get("per_log_bias")
    if per_log:
        k = result.torque_scale
        for log, (v, sd) in zip(result.logs, per_log):
            v, sd = k * v, k * sd
            lines.append(
                f"arm bias torque (T_cable) of {log.name} = {v:.4g} N m [{v - 1.96 * sd:.4g}, {v + 1.96 * sd:.4g}]"
            )
    return lines


def _noise_lines(result: Identification) -> list[str]:
    pn = result.process_noise
    if pn is None:
        return []
    lines = [
        f"process noise (arm torque the model leaves unexplained, encoder-noise part subtracted; "
        f"furuta_gym.sysid.noise): rms {pn.rms:.3g} N m, correlation time tau {pn.tau:.3g} s"
    ]
    for name, r in pn.logs.items():
        lines.append(
            f"  {name:24s} rms {r['rms']:.3g} N m, tau {r['tau']:.3g} s, mean {r['bias']:.3g} N m "
            f"(encoder-noise part {r['floor']:.2g} N m, {int(r['samples'])} samples with the arm moving)"
        )
    return lines


def identification_section(result: Identification) -> dict[str, object]:
    """The YAML's `identification` mapping (FurutaParams.from_yaml skips it): the process noise and the
    fitted amplifier terms' stds."""
    pn = result.process_noise
    out: dict[str, object] = {}
    if pn is not None:
        out["process_noise"] = pn.as_dict()
    amp = amplifier_record(result)
    if amp:
        out["amplifier"] = amp
    return out


def table(result: Identification) -> str:
    """Identified constants with 95 % intervals, torque scale, fit per log (valid measure marked), warnings."""
    est, ls = result.estimate, result.least_squares
    closed = [n for n, c in result.closed_loop.items() if c]
    why = f" (closed-loop or balanced logs: {', '.join(closed)})" if closed and "prediction" in est.method else ""
    skipped = f"; {skip_words(result)} left out" if result.skip else ""
    lines = [
        f"identified by {est.method}{why}{skipped}; least-squares start in brackets",
        "95 % CI: bootstrap over logs and their windows/segments (covers window-to-window model error, not only noise)",
        f"{'name':13s} {'value':>12s} {'95% CI':>26s}  {'unit':10s} {'[least sq.]':>12s}",
    ]
    for k, name in enumerate(NAMES):
        lo, hi = est.ci95()[name]
        known = name in result.known.constants
        start = (
            "known" if known else (f"{ls.values[k] * (result.torque_scale if k != 8 else 1):12.5g}" if ls else "failed")
        )
        lines.append(f"{name:13s} {est.values[k]:12.5g} [{lo:11.5g}, {hi:11.5g}]  {UNITS[name]:10s} {start:>12s}")
    lines.append(_rest_line(result))
    lines += _amplifier_lines(result)
    lines.append(_torque_line(result))
    lines += _noise_lines(result)
    if result.quality or result.kstep:
        lines.append(
            "fit per log, NRMSE fit % (100 = perfect): open-loop simulation of the whole log, and "
            "k-step-ahead prediction (state fitted to the previous 0.1 s, then the model alone; ceiling: "
            "what a perfect prediction scores against this log's encoder noise)"
        )
        for log in result.quality:
            q = result.quality[log]
            valid = result.open_loop_valid.get(log, True)
            ol = "  ".join(f"{a} {v:6.1f}" for a, v in q.items())
            tag = "valid" if valid else "NOT MEANINGFUL (closed loop: the simulation runs without the controller)"
            lines.append(f"  {log:24s} open-loop sim: {ol}  [{tag}]")
            for h, kq in result.kstep.get(log, {}).items():
                mark = "" if not valid else "  (open-loop sim is the stronger test here)"
                ceil = result.kstep_ceiling.get(log, {}).get(h, {})
                lines.append(
                    f"  {'':24s} {h:g} s ahead:    "
                    + "  ".join(
                        f"{a} {v:6.1f}" + (f" (ceiling {ceil[a]:.1f})" if a in ceil else "") for a, v in kq.items()
                    )
                    + (mark if h == max(result.kstep[log]) else "")
                )
    if result.sensitivity:
        cut = sorted(result.sensitivity)
        lines.append("derivative-filter sensitivity (estimate at each cutoff [Hz]):")
        lines.append(f"  {'name':13s} " + " ".join(f"{c:>11g}" for c in cut))
        for k, name in enumerate(NAMES[:N_CONSTANTS]):
            lines.append(f"  {name:13s} " + " ".join(f"{result.sensitivity[c][k]:11.5g}" for c in cut))
    if result.warnings:
        lines.append(f"warnings ({len(result.warnings)}):")
        lines += [f"  - {w}" for w in result.warnings]
    return "\n".join(lines)


def yaml_header(result: Identification) -> str:
    """YAML comment lines recording the fit (FurutaParams.from_yaml ignores them)."""
    est = result.estimate
    lines = [
        "# furuta-gym sysid: calibrated rig; lumped constants and friction identified from logs,",
        f"# by {est.method}; masses and lengths split from them (furuta_gym.sysid.split). 95 % intervals:",
    ]
    if result.skip:
        lines.insert(
            1,
            f"# {skip_words(result)} left out of the fit and its scores (--skip{' auto' if isinstance(result.skip, str) else ''})",
        )
    for name, (lo, hi) in est.ci95().items():
        k = NAMES.index(name)
        lines.append(f"#   {name} = {est.values[k]:.6g} [{lo:.6g}, {hi:.6g}] {UNITS[name]}")
    lines.append("# " + _rest_line(result))
    lines += ["# " + line for line in _amplifier_lines(result)]
    lines.append("# " + _torque_line(result))
    lines += ["# " + line for line in _noise_lines(result)]
    for log, q in result.quality.items():
        valid = "" if result.open_loop_valid.get(log, True) else " (not meaningful: closed loop)"
        lines.append(f"#   fit {log}: open-loop " + ", ".join(f"{a} {v:.1f} %" for a, v in q.items()) + valid)
        for h, kq in result.kstep.get(log, {}).items():
            ceil = result.kstep_ceiling.get(log, {}).get(h, {})
            lines.append(
                f"#     {h:g} s ahead: "
                + ", ".join(
                    f"{a} {v:.1f} %" + (f" (ceiling {ceil[a]:.1f} %)" if a in ceil else "") for a, v in kq.items()
                )
            )
    for w in result.warnings:
        lines.append(f"# warning: {w}")
    return "\n".join(lines) + "\n"


def rig_yaml(result: Identification) -> str:
    """The calibrated rig's YAML as `furuta-gym sysid --out` writes it: `yaml_header`, the FurutaParams,
    then the `identification` mapping (`identification_section`) where there is one."""
    record = identification_section(result)
    extra = dump_yaml({"identification": record}) if record else ""
    return yaml_header(result) + result.params.to_yaml() + extra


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
        if is_arm_held(log, result.params.encoder_cpr):
            row[0].text(0.5, 0.5, "arm held (free decay)", ha="center", va="center", transform=row[0].transAxes)
        else:
            row[0].plot(t, log.theta, "k", lw=1, label="measured")
            row[0].plot(t, sim[:, 0], "r--", lw=1, label="simulated")
        row[0].set_ylabel("theta [rad]")
        note = "" if result.open_loop_valid.get(log.name, True) else " (open loop: not meaningful, closed-loop log)"
        row[0].set_title(
            f"{log.name}: theta" + (f"  fit {q['theta']:.1f} %" if "theta" in q else "") + note, fontsize=9
        )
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
