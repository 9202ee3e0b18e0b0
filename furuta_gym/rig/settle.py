"""Bring a rig to its starting state between experiments: the arm back at the centre, the pendulum still.

`recentre` enables the rig and drives the arm to count 0 (where the board powered up, the centre of
the firmware's soft limit) with a gentle PD whose torque is limited to `torque` x the rig's full
torque, then disables it. `wait_still` polls the disabled rig until the pendulum hangs still. Both
sample every `period` [s] of rig time, paced `time_scale` times faster than real time (inf: no
pacing, for a virtual rig in lockstep), and raise `RigError` naming the rig when they time out, on a
fault, or (given `stall_timeout`) when no STATE comes for that long; the rig is left disabled on every
exit. `furuta-gym record` and FurutaReal-v0's `reset` both use them.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from furuta_gym.sim.controllers import torque_to_action
from furuta_gym.sim.params import FurutaParams, as_params
from furuta_gym.sim.rewards import wrap_angle
from furuta_gym.sim.sensors import count_resolution

from .client import Rig, RigError, RigState, fault_names
from .pacing import sleep_until

#: The arm counts as centred within this [rad] of count 0.
TOLERANCE = 0.1
#: `recentre`'s torque limit, a fraction of the rig's full torque, and its timeout [s].
TORQUE, RECENTRE_TIMEOUT = 0.25, 15.0
#: `wait_still`: the pendulum still for this long [s], within this many counts, before this timeout [s].
STILL_SECONDS, STILL_COUNTS, STILL_TIMEOUT = 0.5, 2, 60.0


def _loop(
    rig: Rig,
    what: str,
    period: float,
    time_scale: float,
    timeout: float,
    done: Callable[[list[RigState]], bool],
    control: Callable[[list[RigState]], int] | None = None,
    stall_timeout: float | None = None,
) -> RigState:
    """Sample every `period` [s of rig time] (COMMAND `control(history)` [mV], else POLL) until
    `done(history)`; RigError after `timeout` [s of rig time], on a fault, or after `stall_timeout` [s]
    (None: no limit) without a STATE."""
    if not (period > 0 and time_scale > 0 and timeout > 0):
        raise ValueError(f"need period, time_scale, timeout > 0, got {period!r}, {time_scale!r}, {timeout!r}")
    if stall_timeout is not None and not stall_timeout > 0:
        raise ValueError(f"stall_timeout must be > 0 s or None, got {stall_timeout!r}")
    history: list[RigState] = []
    wall = period / time_scale
    deadline = last_state = time.perf_counter()
    timeout_s = 1.0 if math.isinf(time_scale) else max(rig.reply_timeout, 0.005)
    for k in range(int(math.ceil(timeout / period)) + 1):
        if k and wall > 0:
            deadline += wall
            sleep_until(deadline, min(0.0005, wall / 4), rig.absorb)
        cmd = control(history) if control is not None and history else 0
        state = rig.command(cmd, timeout_s) if control is not None else rig.poll(timeout_s)
        if state is None:
            if stall_timeout is not None and time.perf_counter() - last_state > stall_timeout:
                rig.disable()
                raise RigError(
                    f"{rig.spec}: no STATE within {stall_timeout * 1e3:g} ms "
                    f"(asked every {period * 1e3:g} ms) while {what}; rig disabled"
                )
            continue
        last_state = time.perf_counter()
        if state.faulted or state.faults:
            rig.disable()
            raise RigError(f"{rig.spec}: fault {fault_names(state.faults)} while {what}; rig disabled")
        history.append(state)
        if done(history):
            return state
    rig.disable()
    raise RigError(f"{rig.spec}: timed out after {timeout:g} s {what}; rig disabled")


def _angles(rig: Rig, s: RigState) -> tuple[float, float]:
    assert rig.info is not None
    return (
        s.theta_count * count_resolution(rig.info.theta_cpr),
        math.pi + s.alpha_count * count_resolution(rig.info.alpha_cpr),
    )


def recentre(
    rig: Rig,
    params: FurutaParams | str | None = None,
    period: float = 0.01,
    time_scale: float = 1.0,
    tolerance: float = TOLERANCE,
    torque: float = TORQUE,
    timeout: float = RECENTRE_TIMEOUT,
    stall_timeout: float | None = None,
) -> RigState:
    """Drive the arm within `tolerance` [rad] of count 0 and hold it there 0.2 s, then disable the rig.

    PD at a 1 Hz closed loop on `params`' C1 (the nominal rig), its torque limited to `torque` x
    `params.torque_max`; returns the last STATE. Does nothing (beyond one POLL) if the arm is centred.
    `stall_timeout` [s]: see `_loop`.
    """
    p = as_params(params)
    if not (0 < torque <= 1 and tolerance > 0):
        raise ValueError(f"need 0 < torque <= 1 and tolerance > 0 rad, got {torque!r}, {tolerance!r}")
    assert rig.info is not None
    state = rig.poll(max(rig.reply_timeout, 0.05))
    if state is None:
        raise RigError(f"{rig.spec}: no STATE to recentre the arm from")
    if abs(_angles(rig, state)[0]) < tolerance:
        return state
    t_max = torque * p.torque_max
    w = 2 * math.pi * 1.0
    kp, kd = p.C1 * w**2, 2 * p.C1 * w
    n_still = max(2, int(round(0.2 / period)))
    limit = rig.info.cmd_limit_mV

    def control(h: list[RigState]) -> int:
        theta = _angles(rig, h[-1])[0]
        theta_dot = (theta - _angles(rig, h[-2])[0]) / period if len(h) > 1 else 0.0
        tq = float(np.clip(-kp * theta - kd * theta_dot, -t_max, t_max))
        a = float(torque_to_action(p, tq, theta_dot)[0])
        return int(np.clip(round(a * p.V_cmd_max * 1000), -limit, limit))

    def near(h: list[RigState]) -> bool:
        return len(h) >= n_still and all(abs(_angles(rig, s)[0]) < tolerance for s in h[-n_still:])

    try:
        rig.enable()
    except RigError as exc:
        if "ARM_LIMIT" in str(exc):
            raise RigError(
                f"{rig.spec}: the arm is beyond the firmware's soft limit, where the rig cannot be enabled; "
                "turn it back towards the centre by hand"
            ) from None
        raise
    try:
        return _loop(rig, "recentring the arm", period, time_scale, timeout, near, control, stall_timeout)
    finally:
        rig.disable()


def wait_still(
    rig: Rig,
    period: float = 0.01,
    time_scale: float = 1.0,
    seconds: float = STILL_SECONDS,
    still_counts: int = STILL_COUNTS,
    hanging_within: float | None = 0.1,
    timeout: float = STILL_TIMEOUT,
    upright_within: float | None = None,
    stall_timeout: float | None = None,
) -> RigState:
    """POLL the (disabled) rig until the pendulum hangs within `hanging_within` [rad] of hanging (or,
    given `upright_within` [rad], is held within that of upright; both None: anywhere, for a rig not
    homed yet) and neither encoder moved more than `still_counts` counts over `seconds` [s]; returns
    that STATE. `stall_timeout` [s]: see `_loop`."""
    n = max(2, int(round(seconds / period)))
    target, within = (math.pi, hanging_within) if upright_within is None else (0.0, upright_within)
    what = (
        f"waiting for the pendulum to be held within {upright_within} rad of upright"
        if upright_within is not None
        else "waiting for the pendulum to hang still"
    )

    def still(h: list[RigState]) -> bool:
        if len(h) < n:
            return False
        counts = np.array([(s.theta_count, s.alpha_count) for s in h[-n:]])
        near = within is None or abs(wrap_angle(_angles(rig, h[-1])[1] - target)) < within
        return near and bool(np.all(np.ptp(counts, axis=0) <= still_counts))

    return _loop(rig, what, period, time_scale, timeout, still, stall_timeout=stall_timeout)


def home(
    rig: Rig,
    period: float = 0.01,
    time_scale: float = 1.0,
    seconds: float = STILL_SECONDS,
    still_counts: int = STILL_COUNTS,
    timeout: float = STILL_TIMEOUT,
    stall_timeout: float | None = None,
) -> RigState:
    """Zero the (disabled) rig's counts where it rests: first wait until neither encoder moved more than
    `still_counts` counts over `seconds` [s] (a swinging pendulum would put its zero off hanging), then
    HOME. RigError naming the rig after `timeout` [s]; returns the last STATE before homing."""
    state = wait_still(rig, period, time_scale, seconds, still_counts, None, timeout, stall_timeout=stall_timeout)
    rig.home()
    return state


def clear_or_refuse(rig: Rig, state: RigState, clear_faults: bool, hint: str = "") -> list[str]:
    """The names of `state`'s latched faults, cleared on the rig if `clear_faults`; else RigError naming
    them (`hint`: see `prepare`)."""
    names = fault_names(state.faults)
    if not clear_faults:
        raise RigError(
            f"{rig.spec}: the rig has latched fault(s) {', '.join(names)}: find and fix the cause, "
            f"then run again with --clear-faults{hint.format(option='clear_faults')}"
        )
    rig.clear_fault()
    return names


def prepare(
    rig: Rig,
    state: RigState | None,
    home_now: bool,
    clear_faults: bool,
    watchdog_ms: int,
    period: float = 0.01,
    time_scale: float = 1.0,
    stall_timeout: float | None = None,
    hint: str = "",
) -> list[str]:
    """Before a run on the disabled rig whose last STATE is `state`: refuse its latched faults by name
    unless `clear_faults` (then clear them), `home` it where it rests (`home_now`) or refuse a rig not
    homed since power-up, set the watchdog [ms] and run the polarity check. Returns the names of the
    faults cleared. `hint`: how the caller spells the options beside `--clear-faults` / `--home`, a
    format string of `option` (e.g. " ({option}=True)")."""
    cleared = clear_or_refuse(rig, state, clear_faults, hint) if state is not None and state.faulted else []
    if home_now:
        home(rig, period, time_scale, stall_timeout=stall_timeout)
    elif (latest := rig.poll(0.1) or state) is not None and not latest.homed:
        raise RigError(
            f"{rig.spec}: the rig is not homed since power-up (count 0 is wherever the board started): "
            f"put the arm at its centre mark, the pendulum hanging still, and pass --home{hint.format(option='home')}"
        )
    rig.set_watchdog(watchdog_ms)
    rig.check_polarity()
    return cleared
