"""``furuta-gym deploy POLICY --rig SPEC --seconds S --log run.csv``: run a policy on a rig.

POLICY is anything `furuta_gym.benchmark.evaluate.load_policy` accepts (ONNX, SB3 zip, ``lqr``, ``energy``,
``shipped``). The rig runs `FurutaReal-v0`, the twin of `--sim-env` (the env the policy was trained
on) with `--env-kwargs`; the episode is `--seconds` long. The log is in the sysid format
(``t,voltage,theta,alpha``: nominal sample time, the command sent after the sample [V], measured
angles [rad]) plus the estimates, the action, the rig's time and applied command, timing and flags.

On board (the default for an SB3 actor on a firmware with on-board control; `--host-loop` for the host
loop): the CLI exports POLICY to C (`export --c`, into `--c-dir`), the host loads its controller blob into
the board (CTRL_LOAD_*: chunks, a CRC-32, the board's self-test; a firmware with no loader must hold the
module linked, the virtual rig: `virtual-rig --controller DIR`); the board checks it (CTRL_CHECK: period,
encoder resolution, size, CRC-32, its self-test), runs it from its own tick, and
reports every control tick (TELEMETRY), which is logged in the same columns: `t_rig_us` the board's
clock, `period_error` and `missed` in rig time, `voltage`/`action` the board's command (its mV /
V_cmd_max), `t_host` when the host received it. Host silence for `--supervision-ms` stops the rig
(the supervision fault).

A rig with a latched fault is refused (named) unless `--clear-faults`; a rig not homed since power-up
needs `--home` (the arm at its centre mark). Exit status: 0 for a run to its end with no fault, 3 for a
run that ended in a fault (named on the last line) and for a rig or link error (one line naming the
device and the cause; the log written so far is kept), 130 for ^C (`furuta_gym.cli.EXIT_CODES`).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from furuta_gym.rig.protocol import ONBOARD_FIRMWARE, ONBOARD_SUPERVISION_MS, WATCHDOG_MS

#: Columns after t,voltage,theta,alpha.
EXTRA = (
    "theta_dot_est",
    "alpha_dot_est",
    "action",
    "applied_V",
    "t_rig_us",
    "t_host",
    "period_error",
    "missed",
    "mode",
    "faults",
    "reward",
    "upright",
)


#: Exit status of a run that ended in a latched fault (`furuta_gym.cli.EXIT_DEVICE`).
EXIT_FAULT = 3


def _quiet_torch() -> None:
    """One intra-op thread for an SB3 policy: thread wake-ups cost more than the tiny matmuls."""
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def deploy(
    policy_spec: str,
    rig: Any,
    seconds: float,
    log_path: str | Path | None = None,
    sim_env: str = "Furuta-v0",
    sim_kwargs: dict[str, Any] | None = None,
    watchdog_ms: int = WATCHDOG_MS,
    home: bool = False,
    clear_faults: bool = False,
    on_board: str | Path | None = None,
    supervision_ms: int = ONBOARD_SUPERVISION_MS,
    on_board_fallback: bool = False,
    **policy_kwargs: Any,
) -> dict[str, Any]:
    """Run `policy_spec` on `rig` for one episode of `seconds`; returns the summary (see `format_summary`).

    home: zero the counts first (the arm at its centre mark); clear_faults: clear latched faults (else a
    rig that has one is a RigError naming it). on_board: the directory of `policy_spec` exported to C
    (`export --c`): its controller blob is loaded into the board (CTRL_LOAD_*; a firmware with no loader must
    hold the module linked), checked (CTRL_CHECK; `ControllerRefused` names a refusal) and run with host
    silence of supervision_ms [ms] as its stop. on_board_fallback: a firmware older than on-board control
    (`ONBOARD_FIRMWARE`) runs the host loop instead, with a one-line note."""
    from furuta_gym.benchmark.policies import load_policy
    from furuta_gym.envs.base import env_class
    from furuta_gym.envs.furuta_real_v0 import FurutaRealEnv
    from furuta_gym.rig.client import ControllerRefused, fault_names

    from .runlog import FLUSH_ROWS, RunLog

    if not seconds > 0:
        raise ValueError(f"seconds must be > 0, got {seconds!r}")
    kwargs: dict[str, Any] = {**(sim_kwargs or {}), "episode_seconds": float(seconds)}
    sim_cls, registered = env_class(sim_env)
    success_seconds = sim_cls.config(**{**registered, **(sim_kwargs or {})})["task"].success_seconds
    if success_seconds > seconds:  # a deployment shorter than the success window judges the whole run
        kwargs["success_seconds"] = float(seconds)
    ctrl_id = None
    blob = None
    ctrl_source = None  # on board: "loaded" over the wire, or "linked" into the firmware
    if on_board is not None:
        from furuta_gym.rig.firmware import controller_blob, controller_id

        ctrl_id = controller_id(on_board)
        blob = controller_blob(on_board)
    env = FurutaRealEnv(rig, sim_env, kwargs, watchdog_ms=watchdog_ms, home=home, clear_faults=clear_faults)
    log = None
    compute_us: list[int] = []
    rows: list[tuple[float, float, float, float]] = []  # (t_host, alpha, period_error, t_rig_us)
    stop_reason: str | None = None
    info: dict[str, Any] = {}
    faults: set[str] = set()
    try:
        fw = env.rig.info.firmware_version if env.rig.info is not None else 0
        if ctrl_id is not None and on_board_fallback and fw < ONBOARD_FIRMWARE:
            print(
                f"note: firmware {fw >> 8}.{fw & 0xFF} has no on-board control (needs "
                f"{ONBOARD_FIRMWARE >> 8}.{ONBOARD_FIRMWARE & 0xFF}): running the host loop",
                file=sys.stderr,
            )
            ctrl_id = None
        if ctrl_id is not None:  # before anything moves: a refusal names its reason
            ctrl_source = "linked"
            if blob is not None:
                try:
                    env.rig.load_controller(blob[0])
                    ctrl_id, ctrl_source = blob[1], "loaded"
                except ControllerRefused as exc:
                    if exc.reason != "NO_CONTROLLER":
                        raise
                    # a firmware that cannot load controllers: its linked module must be this one
            env.check_controller(ctrl_id)
        else:
            policy, desc = load_policy(policy_spec, env, **policy_kwargs)
            _quiet_torch()
            shape = env.observation_space.shape
            if shape is None:
                raise ValueError(f"{sim_env}: the observation space has no shape; deploy needs a Box observation")
            obs0 = np.zeros(shape, np.float32)
            for _ in range(20):  # warm up (first calls allocate, compile, page in) before the rig is enabled
                policy(obs0)
            policy.reset()
        if log_path is not None:
            log = RunLog(
                log_path,
                EXTRA,
                {
                    "source": "furuta-gym deploy",
                    "policy": policy_spec,
                    "rig": env.rig.spec,
                    "sim_env": sim_env,
                    "sim_kwargs": json.dumps(sim_kwargs or {}),
                    "loop": "on board" if ctrl_id is not None else "host",
                },
                flush_every=FLUSH_ROWS,
            )
        cfg = env.task.task
        if cfg.start == "upright":  # the operator's part of the reset: say it, or the wait looks like a hang
            print(
                f"hold the pendulum within {cfg.init_alpha_range:g} rad of upright, still, until the run starts "
                f"(timeout {env.settle_timeout:g} s)",
                file=sys.stderr,
                flush=True,
            )
        obs, info = env.reset()  # it also freezes the garbage collector's view of the setup
        V_max, dt = env.nominal_params.V_cmd_max, env.dt
        k, t_host0 = 0, time.perf_counter()
        info = {
            **info,
            "theta_dot": 0.0,
            "alpha_dot": 0.0,
            "applied_V": 0.0,
            "period_error": 0.0,
            "missed_deadlines": 0,
            "mode": 0,
            "faults": [],
            "reward": 0.0,
        }
        if ctrl_id is not None:  # on board: one row per control tick's TELEMETRY
            ticks = env.run_on_board(supervision_ms)
            for _obs, _, terminated, truncated, tick in ticks:
                info = {**info, **tick}
                if log is not None:
                    _log_row(log, k * dt, info["applied_V"], info, info["action"], info["host_time"] - t_host0)
                rows.append((info["t_rig_us"] * 1e-6, info["alpha"], info["period_error"], info["t_rig_us"]))
                compute_us.append(int(info["compute_us"]))
                faults.update(info["faults"])
                k += 1
                if terminated or truncated:
                    stop_reason = info["stop_reason"] or (
                        "arm limit" if info.get("out_of_limit") else "end of episode" if truncated else "terminated"
                    )
                    break
            ticks.close()  # disables the rig
        while ctrl_id is None:  # the host loop
            a = float(np.asarray(policy(obs), dtype=float).reshape(-1)[0])
            t_host = time.perf_counter() - t_host0
            if log is not None:
                _log_row(log, k * dt, (a if np.isfinite(a) else 0.0) * V_max, info, a, t_host)
            rows.append((t_host, info["alpha"], info["period_error"], info["t_rig_us"]))
            obs, _, terminated, truncated, info = env.step(np.array([a], np.float32))
            k += 1
            faults.update(info["faults"])
            if terminated or truncated:  # the last sample too (the summary counts the states after each step)
                rows.append((time.perf_counter() - t_host0, info["alpha"], info["period_error"], info["t_rig_us"]))
                stop_reason = info["stop_reason"] or (
                    "arm limit" if info["out_of_limit"] else "end of episode" if truncated else "terminated"
                )
                break
    except KeyboardInterrupt:
        stop_reason = "interrupted"
    except (OSError, RuntimeError) as exc:  # a pulled cable, a stalled rig: the log so far is kept
        stop_reason = f"error: {exc}"
        raise
    finally:
        try:
            env.close()  # disables the rig
        finally:
            if log is not None:
                if info and stop_reason is not None and "t_rig_us" in info and rows and ctrl_id is None:
                    _log_row(log, k * env.dt, 0.0, info, 0.0, time.perf_counter() - t_host0)
                log.close()
    faults.update(fault_names(env.rig.last_state.faults) if env.rig.last_state is not None else [])
    summary = summarize(rows, env.dt, env.task.task.success_alpha, stop_reason, info, sorted(faults), log_path)
    summary["loop"] = "host"
    if ctrl_id is not None:
        c = np.array(compute_us or [0], float)
        summary.update(
            loop="on board",
            controller=ctrl_source,
            lost_telemetry=int(info.get("lost_telemetry", 0)),
            compute_p50_us=float(np.percentile(c, 50)),
            compute_p99_us=float(np.percentile(c, 99)),
            compute_max_us=float(c.max()),
        )
    return summary


def _log_row(log: Any, t: float, voltage: float, info: dict[str, Any], action: float, t_host: float) -> None:
    log.row(
        t,
        voltage,
        info["theta"],
        info["alpha"],
        info["theta_dot"],
        info["alpha_dot"],
        action,
        info["applied_V"],
        info["t_rig_us"],
        t_host,
        info["period_error"],
        info["missed_deadlines"],
        info["mode"],
        "|".join(info["faults"]),
        info.get("reward", 0.0),
        int(abs(_wrap(info["alpha"])) < 0.1),
    )


_Angle = TypeVar("_Angle", float, np.ndarray)


def _wrap(a: _Angle) -> _Angle:
    return (a + np.pi) % (2 * np.pi) - np.pi


def summarize(
    rows: list[tuple[float, float, float, float]],
    dt: float,
    success_alpha: float,
    stop_reason: str | None,
    info: dict[str, Any],
    faults: list[str],
    log_path: str | Path | None,
) -> dict[str, Any]:
    """Upright time, final upright run, sample-period percentiles, missed deadlines, faults and counters."""
    r = np.array(rows, dtype=float).reshape(-1, 4)
    up = np.abs(_wrap(r[1:, 1])) < success_alpha if len(r) > 1 else np.zeros(0, bool)
    not_up = np.flatnonzero(~up)
    final_run = (len(up) - (not_up[-1] + 1 if len(not_up) else 0)) * dt
    periods = np.diff(r[1:, 0]) if len(r) > 2 else np.zeros(1)
    errors = r[1:, 2] if len(r) > 1 else np.zeros(1)
    return {
        "steps": max(len(r) - 1, 0),
        "seconds": max(len(r) - 1, 0) * dt,
        "stop_reason": stop_reason,
        "upright_s": float(up.sum() * dt),
        "final_upright_s": float(final_run),
        "period_p50_ms": float(np.percentile(periods, 50) * 1e3),
        "period_p99_ms": float(np.percentile(periods, 99) * 1e3),
        "period_error_p99_ms": float(np.percentile(errors, 99) * 1e3),
        "period_error_max_ms": float(np.max(errors) * 1e3),
        "missed_deadlines": int(info.get("missed_deadlines", 0)),
        "lost_commands": int(info.get("lost_commands", 0)),
        "faults": faults,
        "counters": info.get("counters", {}),
        "log": str(log_path) if log_path else None,
    }


def format_summary(s: dict[str, Any]) -> str:
    c = s["counters"]
    return "\n".join(
        [
            f"ran {s['steps']} steps ({s['seconds']:.2f} s); stopped: {s['stop_reason']}",
            f"upright (|alpha| < 0.1 rad): {s['upright_s']:.2f} s in all, {s['final_upright_s']:.2f} s at the end",
            f"period p50 {s['period_p50_ms']:.3f} ms, p99 {s['period_p99_ms']:.3f} ms; deadline error p99 "
            f"{s['period_error_p99_ms']:.3f} ms, max {s['period_error_max_ms']:.3f} ms; missed deadlines "
            f"{s['missed_deadlines']}",
            f"faults: {', '.join(s['faults']) or 'none'}; lost commands {s['lost_commands']}; link: "
            + ", ".join(f"{k} {v}" for k, v in c.items()),
            *(
                [
                    f"on board (controller {s.get('controller')}): periods and deadlines in rig time; compute p50 {s['compute_p50_us']:.0f} us, p99 "
                    f"{s['compute_p99_us']:.0f} us, max {s['compute_max_us']:.0f} us; lost telemetry {s['lost_telemetry']}"
                ]
                if s.get("loop") == "on board"
                else []
            ),
            *([f"wrote {s['log']}"] if s["log"] else []),
        ]
    )
