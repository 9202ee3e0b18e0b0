"""``furuta-gym record EXCITATION.csv --rig SPEC --out log.csv``: play a command file open loop and log it.

EXCITATION.csv is a file of `furuta-gym sysid --excitations` (``t,voltage``, ``# experiment:``,
``# arm_travel:`` and instruction lines). First the arm is driven back to the centre and the pendulum
left to hang still (`furuta_gym.rig.settle`; `--no-recentre` skips it); a file sized for a wider arm
travel than the rig's soft limit is refused. It is played at `--rate` Hz (default 100: the command is taken at each sample
time, zero-order hold), each sample one COMMAND whose STATE reply carries the encoder counts of the
firmware tick that starts applying it. The log is the sysid format (``t,voltage,theta,alpha``, the
``# experiment:`` tag kept, so `furuta-gym sysid` knows a free decay) plus the rig's time and applied
command. `--time-scale X` paces X times faster than real time, for a virtual rig run with
``--speed X`` (``inf``: no pacing, each command right after the last reply, for a virtual rig run with
``--lockstep N``, N = ticks per sample); a real rig needs 1.

A rig with a latched fault is refused (named) unless `--clear-faults`; a rig not homed since power-up
needs `--home`. Exit status 0 for the whole file played, 3 if the rig stopped on a fault or for a rig
or link error (one line naming the device and the cause; the log written so far is kept).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from furuta_gym.rig import settle
from furuta_gym.rig.client import Rig, RigError, fault_names
from furuta_gym.rig.pacing import sleep_until
from furuta_gym.sim.params import FurutaParams
from furuta_gym.sim.sensors import count_resolution
from furuta_gym.sim.task import CONTROL_FREQ

from .runlog import FLUSH_ROWS, RunLog

EXTRA = ("t_rig_us", "applied_V", "mode")


def load_excitation(path: str | Path) -> tuple[np.ndarray, np.ndarray, dict[str, str], list[str]]:
    """(t [s], voltage [V], metadata, instruction lines) of a command file; ValueError names what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"excitation file {str(path)!r} does not exist")
    meta: dict[str, str] = {}
    notes: list[str] = []
    rows = []
    header = None
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        if line.startswith("#"):
            key, sep, value = line[1:].partition(":")
            if sep and key.strip().isidentifier():
                meta[key.strip()] = value.strip()
            else:
                notes.append(line[1:].strip())
            continue
        cells = [c.strip() for c in line.split(",")]
        if header is None:
            header = [c.lower() for c in cells]
            if "t" not in header or "voltage" not in header:
                raise ValueError(f"{path}: line {lineno}: header needs columns t,voltage, got {line!r}")
            ti, vi = header.index("t"), header.index("voltage")
            continue
        try:
            t, v = float(cells[ti]), float(cells[vi])
        except (ValueError, IndexError):
            raise ValueError(f"{path}: line {lineno}: expected numbers in t,voltage, got {line!r}") from None
        if not (math.isfinite(t) and math.isfinite(v)):
            raise ValueError(f"{path}: line {lineno}: non-finite value in {line!r}")
        rows.append((t, v))
    if len(rows) < 2:
        raise ValueError(f"{path}: needs at least two samples")
    data = np.array(rows)
    if np.any(np.diff(data[:, 0]) <= 0):
        raise ValueError(f"{path}: time is not increasing")
    return data[:, 0], data[:, 1], meta, notes


def resample(t: np.ndarray, voltage: np.ndarray, rate: float) -> np.ndarray:
    """The command at each sample of `rate` [Hz] from t[0] to t[-1] (zero-order hold of the file)."""
    if not rate > 0:
        raise ValueError(f"rate must be > 0 Hz, got {rate!r}")
    n = int(math.floor((t[-1] - t[0]) * rate + 1e-9)) + 1
    times = t[0] + np.arange(n) / rate
    return voltage[np.clip(np.searchsorted(t, times + 1e-12, side="right") - 1, 0, len(t) - 1)]


def record(
    excitation: str | Path,
    rig: Any,
    out: str | Path,
    rate: float = CONTROL_FREQ,
    time_scale: float = 1.0,
    before_start: Callable[[], object] | None = None,
    reply_timeout: float = 0.005,
    stall_timeout: float = 0.2,
    watchdog_ms: int = 100,
    home: bool = False,
    clear_faults: bool = False,
    recentre: bool = True,
    params: FurutaParams | str | None = None,
    settle_timeout: float = settle.STILL_TIMEOUT,
    progress: Callable[[str], object] | None = None,
) -> dict[str, Any]:
    """Play `excitation` on `rig` (a spec, `Rig` or Transport) and write the log `out`; returns a summary.

    recentre: first drive the arm back to the centre (count 0, `settle.recentre`, a gentle PD tuned on
    `params`, the nominal rig, default seed-rig) and wait until the pendulum hangs still (up to
    `settle_timeout` [s of rig time], `settle.wait_still`), so that each experiment starts where its
    excitation was sized for. before_start: called after that, right before the first command (the
    operator's step, if the file asks for one: hold the arm, release the pendulum). progress: called
    with a line at each phase and every 10 s of the excitation. A sample whose STATE does not come within reply_timeout [s] is commanded again until
    stall_timeout [s] (then RigError); its t_rig_us shows when it was taken. The rig is disabled at the
    end, on any error and on KeyboardInterrupt. home: zero the counts first (the arm at its centre mark);
    clear_faults: clear latched faults (else a rig that has one is a RigError naming it).
    """
    if not time_scale > 0:
        raise ValueError(f"time_scale must be > 0, got {time_scale!r}")
    t, voltage, meta, notes = load_excitation(excitation)
    v = resample(t, voltage, rate)
    if math.isinf(time_scale):  # no real time: wait as long as the (virtual) rig takes
        reply_timeout = max(reply_timeout, 1.0)
    client = rig if isinstance(rig, Rig) else Rig(rig, reply_timeout=reply_timeout)
    info = client.info
    assert info is not None
    mV = np.clip(np.round(v * 1000), -info.cmd_limit_mV, info.cmd_limit_mV).astype(int)
    q = count_resolution([info.theta_cpr, info.alpha_cpr])
    dt = 1.0 / rate
    period = dt / time_scale
    lost = late = 0
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    log = RunLog(
        out, EXTRA, {**meta, "source": "furuta-gym record", "rig": client.spec, "rate_hz": rate}, flush_every=FLUSH_ROWS
    )
    try:
        client.disable()
        travel = meta.get("arm_travel")
        limit = info.arm_limit_counts * count_resolution(info.theta_cpr)
        if travel is not None and not float(travel) < limit:
            raise ValueError(
                f"{excitation}: sized to keep the arm within {float(travel):.3g} rad, but {client.spec}'s soft arm "
                f"limit is {limit:.3g} rad; write the excitations for it: furuta-gym sysid --excitations DIR "
                f"--arm-limit {limit:.4g}"
            )
        settle.prepare(client, client.poll(), home, clear_faults, watchdog_ms, dt, time_scale)
        say = progress or (lambda line: None)
        if recentre:
            say("recentring the arm")
            settle.recentre(client, params, dt, time_scale)
            say("waiting for the pendulum to hang still")
            settle.wait_still(client, dt, time_scale, timeout=settle_timeout)
        if before_start is not None:
            before_start()
        every = max(1, int(round(10.0 * rate)))
        say(f"playing {len(mV) * dt:.1f} s of commands")
        client.enable()
        deadline = time.perf_counter()
        for k, cmd in enumerate(mV):
            if k and period > 0:  # (time_scale inf: no pacing, for a virtual rig in lockstep)
                deadline += period
                if sleep_until(deadline, min(0.0005, period / 4), client.absorb) > 0.1 * period:
                    late += 1
            end = time.perf_counter() + stall_timeout
            while (state := client.command(int(cmd), reply_timeout)) is None:  # lost: send again (new SEQ)
                if time.perf_counter() > end:
                    raise RigError(
                        f"{client.spec}: no STATE for sample {k} (t = {k * dt:.3f} s) within {stall_timeout * 1e3:g} ms"
                    )
            if state.faulted or not state.enabled:
                raise RigError(
                    f"{client.spec}: the rig stopped at t = {k * dt:.3f} s "
                    f"({'fault ' + str(fault_names(state.faults)) if state.faulted else 'disabled'})"
                )
            if state.echo_seq != client.seq:
                lost += 1
            if k and k % every == 0:
                say(f"t = {k * dt:.0f} of {len(mV) * dt:.1f} s")
            log.row(
                k * dt,
                cmd * 1e-3,
                state.theta_count * q[0],
                math.pi + state.alpha_count * q[1],
                state.t_us,
                state.applied_mV * 1e-3,
                state.mode,
            )
    finally:
        try:
            client.disable()
        finally:
            log.close()
            if not isinstance(rig, Rig):
                client.link.close()
    return {
        "samples": log.rows,
        "late": late,
        "lost_commands": lost,
        "counters": vars(client.counters),
        "experiment": meta.get("experiment"),
        "notes": notes,
        "out": str(out),
    }
