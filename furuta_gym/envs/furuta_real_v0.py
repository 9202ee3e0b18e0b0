"""FurutaReal-v0: a simulated Furuta environment's real twin, run on a rig through its firmware."""

from __future__ import annotations

import atexit
import gc
import signal
import threading
import time
import weakref
from typing import Any, Generator

import gymnasium as gym
import numpy as np

from furuta_gym.rig import settle
from furuta_gym.rig.client import ControllerRefused, Rig, RigError, RigState, fault_names
from furuta_gym.rig.pacing import SPIN, sleep_until
from furuta_gym.rig.protocol import ONBOARD_SUPERVISION_MS, WATCHDOG_MS, Flag, FrameType, Mode
from furuta_gym.sim.actuator import AmplifierConfig, motor_torque
from furuta_gym.sim.sensors import count_resolution
from furuta_gym.sim.task import FurutaTask, action_space, observation_space, step_info

from .base import env_class

#: Angles of count 0 on the board: arm at its power-up position, pendulum hanging (alpha = pi).
COUNT_ZERO = np.array([0.0, np.pi])


class FurutaRealEnv(gym.Env):
    """
    ## Description
    The real twin of a simulated Furuta environment (`sim_env`, default `Furuta-v0`): the same action
    and observation spaces, estimator, scaling and episode rules, run on a rig that speaks the
    furuta-gym wire protocol (`firmware/PROTOCOL.md`) over serial or UDP. The task layer
    (`FurutaTask.finish_period_counts`) is fed the rig's encoder counts instead of the physics' true
    angles. Steps are paced at the control rate on absolute `time.perf_counter` deadlines (a short
    sleep, then a spin): `step(a)` sends the command at once, waits for the period's deadline, then
    samples the rig (POLL) for the next observation.

    ## Action Space
    `Box(-1, 1, (1,), float32)`, as the simulated env: V_in = a * V_cmd_max of the sim env's params, sent
    in mV, clamped to the firmware's `cmd_limit_mV`. A NaN or inf action disables the rig, then raises
    ValueError.

    ## Observation Space
    The simulated env's: `[cos theta, sin theta, cos alpha, sin alpha, theta_dot_est, alpha_dot_est]`
    (or `observation="angles"`) from theta = 2 pi count / theta_cpr and alpha = pi + 2 pi count /
    alpha_cpr (the board's count 0: the arm where it powered up, the pendulum hanging), the velocity by
    the same backward difference and low-pass filter (`sensors.estimate_from_counts`).

    ## Rewards
    The simulated env's reward, computed from the measured angles and estimated velocities.

    ## Starting State
    Making the env opens a session: a latched firmware fault found there is an error naming it unless
    `clear_faults=True` (then it is cleared, and listed in `info["cleared_faults"]` of the first reset);
    `home=True` zeroes the counts where the arm is now (its centre mark, the pendulum hanging still), and
    a rig not homed since power-up is an error; the firmware's polarity check runs once per power-up.
    `reset()` disables the rig (a fault latched since is an error, or cleared with `clear_faults`),
    recentres the arm gently (a PD torque limited
    to `recentre_torque` x the full torque, until |theta| < `recentre_tolerance`), waits until the
    pendulum hangs still (`settle_seconds` without moving more than `still_counts`; for a balance
    env, until an operator holds it within `init_alpha_range` of upright); the first `step` enables
    the rig (the pacing and the firmware's watchdog start there). Each
    stage has a timeout and raises `RigError` naming the rig.

    ## Episode End
    As the simulated env (measured angles): termination when |theta| > `theta_limit`, truncation at
    `episode_seconds`. Also terminated, with the rig disabled: a latched firmware fault (watchdog, arm
    limit; `info["faults"]`), the rig found disabled, or |theta| beyond the host-side `arm_limit`. The
    rig is disabled at every episode end, by `close()`, at interpreter exit (`atexit`) and on SIGINT /
    SIGTERM (the previous handler then runs).

    ## Info
    The simulated env's entries (the state ones measured, not true), plus `t_rig_us`, `applied_V`,
    `mode`, `faults`, timing (`period_error` [s] of this sample against its deadline,
    `missed_deadlines`, `lost_commands` (COMMANDs the rig did not echo), both counted since the env was
    made) and `counters` (the host's link counters and the rig's STATE counters).

    ## Arguments
    `gymnasium.make("FurutaReal-v0", rig="serial:/dev/ttyACM0", sim_env="Furuta-v0", **sim_kwargs)`:
    `rig` a rig spec, a `Rig` or a `Transport` (None: a virtual rig of the sim env's `params` is
    started, `furuta_gym.rig.virtual`, and stopped by `close()`); `sim_env` and its keyword arguments
    (`sim_kwargs`, a dict, and/or further keywords) fix the observation and episode settings;
    `watchdog_ms` (50); `arm_limit` [rad] (default the task's `theta_limit`); `reply_timeout` [s]
    (0.005) after which a sample's POLL is sent again, until `stall_timeout` (0.2); `deadline_tolerance`
    [s] (default a tenth of the period: a sample later than that is a missed deadline); `spin` [s]
    (0.0005) of busy-waiting before each deadline; `settle_seconds` (0.5), `still_counts` (2),
    `settle_timeout` (60), `recentre_tolerance` (0.1 rad),
    `recentre_torque` (0.25), `recentre_timeout` (15 s), `home` (False), `clear_faults` (False).

    ## Version History
    * v0: initial version (the twin of Furuta-v0 and FurutaBalance-v0).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        rig: Any = None,
        sim_env: str = "Furuta-v0",
        sim_kwargs: dict[str, Any] | None = None,
        *,
        watchdog_ms: int = WATCHDOG_MS,
        arm_limit: float | None = None,
        reply_timeout: float = 0.005,
        stall_timeout: float = 0.2,
        deadline_tolerance: float | None = None,
        spin: float = SPIN,
        settle_seconds: float = settle.STILL_SECONDS,
        still_counts: int = settle.STILL_COUNTS,
        settle_timeout: float = settle.STILL_TIMEOUT,
        recentre_tolerance: float = settle.TOLERANCE,
        recentre_torque: float = settle.TORQUE,
        recentre_timeout: float = settle.RECENTRE_TIMEOUT,
        home: bool = False,
        clear_faults: bool = False,
        **more_sim_kwargs: Any,
    ) -> None:
        kwargs = {**(sim_kwargs or {}), **more_sim_kwargs}
        sim_cls, registered = env_class(sim_env)
        sim = sim_cls.config(**{**registered, **kwargs})  # as the simulated env configures itself
        self.sim_env_id, self.sim_kwargs = sim_env, kwargs
        self.nominal_params = sim["params"]
        self.dt = sim["timestep"] * sim["frame_skip"]
        # the rig's own amplifier drives the motor: the task layer's actuator model stays at its defaults
        self.task = FurutaTask(
            1, self.dt, sim["task"], AmplifierConfig(), sim["sensors"], sim["reward"], sim["observation"]
        )
        self.observation_space = observation_space(sim["observation"], sim["task"].observe_command)
        self.action_space = action_space()
        cfg = self.task.task
        self.arm_limit = cfg.theta_limit if arm_limit is None else float(arm_limit)
        if not self.arm_limit > 0:
            raise ValueError(f"arm_limit must be > 0 rad, got {arm_limit!r}")
        self.reply_timeout, self.stall_timeout, self.spin = reply_timeout, stall_timeout, spin
        self.deadline_tolerance = 0.1 * self.dt if deadline_tolerance is None else deadline_tolerance
        self.settle_seconds, self.still_counts, self.settle_timeout = settle_seconds, still_counts, settle_timeout
        self.recentre_tolerance, self.recentre_torque = recentre_tolerance, recentre_torque
        self.recentre_timeout = recentre_timeout
        self.clear_faults = bool(clear_faults)
        self._cleared_at_start: list[str] = []
        self.virtual_rig = None
        if rig is None:  # a virtual rig of the sim env's params, started and stopped with this env
            from furuta_gym.rig.virtual import VirtualRig

            params = kwargs.get("params", "seed-rig")
            if not isinstance(params, str):
                raise ValueError("rig=None starts a virtual rig, which needs params as a preset name or YAML path")
            self.virtual_rig = VirtualRig(params=params).start()
            rig = self.virtual_rig.spec
        try:
            self.rig = rig if isinstance(rig, Rig) else Rig(rig, reply_timeout=reply_timeout)
        except BaseException:
            if self.virtual_rig is not None:
                self.virtual_rig.stop()
            raise
        info = self.rig.info
        assert info is not None
        self.resolution = count_resolution([info.theta_cpr, info.alpha_cpr])
        self._cmd_limit = info.cmd_limit_mV
        self._closed = False
        self._install_safety()
        try:
            self._prepare(bool(home), watchdog_ms)
        except BaseException:
            self.close()
            raise
        self._counts = np.zeros((1, 2), np.int64)
        self._act = np.zeros((1, 4))
        self.missed_deadlines, self.lost_commands = 0, 0
        self._deadline = 0.0
        self._last_seq = -1
        self._running = self._enabled = False
        self._warm_up()

    def _prepare(self, home: bool, watchdog_ms: int) -> None:
        """Latched faults (refused, or cleared on request), homing, the watchdog, the polarity check."""
        self.rig.disable()
        self._cleared_at_start = settle.prepare(
            self.rig,
            self._sample(),
            home,
            self.clear_faults,
            watchdog_ms,
            self.dt,
            stall_timeout=self.stall_timeout,
            hint=" ({option}=True)",
        )

    def _warm_up(self) -> None:
        """Run a period's computation once, with the rig disabled, so that the first step does not load (or,
        after an edit, compile: ~0.8 s) the numba kernels between its COMMAND and the next, which would trip
        the watchdog. The task's state is started again by reset()."""
        self.task.reset_counts(0, self._counts[0], self.resolution, COUNT_ZERO)
        motor_torque(0.0, 0.0, self.nominal_params)
        self.task.finish_period_counts(self._counts, self.resolution, COUNT_ZERO, self._act)

    # ------------------------------------------------------------------ safety
    def _install_safety(self) -> None:
        ref = weakref.ref(self)

        def _atexit() -> None:
            env = ref()
            if env is not None:
                env._emergency_disable()

        self._atexit = _atexit
        atexit.register(self._atexit)
        self._old_handlers: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                old = signal.getsignal(sig)
                self._old_handlers[sig] = old

                def handler(signum: int, frame: Any, old: Any = old) -> None:
                    env = ref()
                    if env is not None:
                        env._emergency_disable()
                    if callable(old):
                        old(signum, frame)
                    elif signum == signal.SIGINT:
                        raise KeyboardInterrupt
                    else:
                        raise SystemExit(128 + signum)

                signal.signal(sig, handler)

    def _emergency_disable(self) -> None:
        """Send DISABLE now without waiting (signal handlers, atexit); never raises."""
        if self._closed:
            return
        try:
            self.rig.send(FrameType.DISABLE)
        except Exception:  # noqa: BLE001 (nothing more can be done; the watchdog is the last line)
            pass

    def _disable(self) -> None:
        self._running = False
        self.rig.disable()

    # ------------------------------------------------------------------ pacing and sampling
    def _sleep_until(self, deadline: float) -> float:
        """Wait for `deadline`, reading the link meanwhile; returns the lateness [s]."""
        return sleep_until(deadline, self.spin, self.rig.absorb)

    def _sample(self) -> RigState:
        """POLL for a STATE, again every reply_timeout while none comes (a lost frame either way), for up to
        stall_timeout; RigError, with the rig disabled, if none comes by then (a stalled rig or link)."""
        end = time.perf_counter() + self.stall_timeout
        while True:
            state = self.rig.poll(self.reply_timeout)
            if state is not None:
                return state
            if time.perf_counter() > end:
                break
        self._disable()
        raise RigError(
            f"{self.rig.spec}: no STATE within {self.stall_timeout * 1e3:g} ms "
            f"(POLLed every {self.reply_timeout * 1e3:g} ms); rig disabled"
        )

    def _angles(self, counts: tuple[int, int]) -> tuple[float, float]:
        return float(counts[0] * self.resolution[0]), float(np.pi + counts[1] * self.resolution[1])

    def _mV(self, a: float) -> int:
        return int(np.clip(round(a * self.nominal_params.V_cmd_max * 1000), -self._cmd_limit, self._cmd_limit))

    # ------------------------------------------------------------------ Gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._disable()
        state = self._sample()
        cleared, self._cleared_at_start = self._cleared_at_start, []
        if state.faulted:
            cleared = cleared + settle.clear_or_refuse(self.rig, state, self.clear_faults, " ({option}=True)")
        cfg = self.task.task
        hanging = cfg.start == "hanging"
        for _ in range(3):  # recentre, settle; again if the arm drifted off centre meanwhile
            if hanging and abs(self._angles((state.theta_count, state.alpha_count))[0]) >= self.recentre_tolerance:
                settle.recentre(
                    self.rig,
                    self.nominal_params,
                    self.dt,
                    tolerance=self.recentre_tolerance,
                    torque=self.recentre_torque,
                    timeout=self.recentre_timeout,
                    stall_timeout=self.stall_timeout,
                )
            state = settle.wait_still(
                self.rig,
                self.dt,
                seconds=self.settle_seconds,
                still_counts=self.still_counts,
                timeout=self.settle_timeout,
                upright_within=None if hanging else cfg.init_alpha_range,
                stall_timeout=self.stall_timeout,
            )
            if not hanging or abs(self._angles((state.theta_count, state.alpha_count))[0]) < self.recentre_tolerance:
                break
        else:
            raise RigError(f"{self.rig.spec}: the arm does not stay within {self.recentre_tolerance} rad of centre")
        # The rig is disabled here, so a pause is safe: collect once and freeze what exists, so that Python's
        # cyclic collector never walks the setup's objects (torch, MuJoCo: ~0.1 s here) inside the episode,
        # where a pause that long would trip the 50 ms watchdog.
        gc.collect()
        gc.freeze()
        self._counts[0] = state.theta_count, state.alpha_count
        obs = self.task.reset_counts(0, self._counts[0], self.resolution, COUNT_ZERO)
        self._running, self._enabled = True, False
        theta, alpha = self._angles(self._counts[0])
        return obs, {
            "theta": theta,
            "alpha": alpha,
            "theta_dot": 0.0,
            "alpha_dot": 0.0,
            "time": 0.0,
            "cleared_faults": cleared,
            "t_rig_us": state.t_us,
            "params": self.nominal_params,
        }

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._running:
            raise RuntimeError("call reset() before step() (the episode ended or the rig was disabled)")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (1,) or not np.isfinite(a[0]):
            self._disable()
            raise ValueError(f"action must be one finite number, got {np.asarray(action).tolist()}; rig disabled")
        a_clip = float(np.clip(a[0], -1.0, 1.0))
        mV = self._mV(a_clip)
        if not self._enabled:  # the first step enables the rig (so the watchdog starts with the commands)
            self.rig.enable()
            self._enabled = True
            self._deadline = time.perf_counter()
        self._last_seq = self.rig.send(FrameType.COMMAND, command_mV=mV)
        self._deadline += self.dt
        late = self._sleep_until(self._deadline)
        if late > self.deadline_tolerance:
            self.missed_deadlines += 1
            if late > self.dt:  # do not try to catch up: start the schedule again from now
                self._deadline = time.perf_counter()
        state = self._sample()
        if state.echo_seq != self._last_seq:
            self.lost_commands += 1
        self._counts[0] = state.theta_count, state.alpha_count
        V = state.applied_mV * 1e-3
        theta_dot = float(self.task.encoders.velocity[0, 0])
        current, torque = motor_torque(V, theta_dot, self.nominal_params)
        self._act[0] = a_clip, V, float(current), float(torque)
        obs, values, flags = self.task.finish_period_counts(self._counts, self.resolution, COUNT_ZERO, self._act)
        reward, terminated, truncated, info = step_info(values, flags)
        info["time"] = self.task.steps[0] * self.dt
        reason = None
        if state.faulted or state.faults:
            reason = f"fault {fault_names(state.faults)}"
        elif not state.enabled:
            reason = "rig disabled"
        elif abs(info["theta"]) > self.arm_limit:
            reason = f"|theta| {abs(info['theta']):.3f} rad beyond the host arm limit {self.arm_limit:.3f} rad"
        if reason is not None:
            terminated, truncated = True, False
        if terminated or truncated:
            self._disable()
        info.update(
            t_rig_us=state.t_us,
            applied_V=V,
            mode=state.mode,
            faults=fault_names(state.faults),
            stop_reason=reason,
            period_error=late,
            missed_deadlines=self.missed_deadlines,
            lost_commands=self.lost_commands,
            counters=self.counters(),
        )
        return obs[0], float(reward), bool(terminated), bool(truncated), info

    # ------------------------------------------------------------------ on-board control
    def check_controller(self, ctrl_id: dict[str, int]) -> dict[str, Any]:
        """CTRL_CHECK of the board's controller against `ctrl_id` (`furuta_gym.rig.firmware.controller_id`);
        the board's CTRL_INFO, or `ControllerRefused` naming the reason. Also refused here: a controller of
        another period than this env's."""
        period_us = int(round(self.dt * 1e6))
        if ctrl_id.get("period_us") != period_us:
            raise ControllerRefused(
                f"{self.rig.spec}: the controller's period is {ctrl_id.get('period_us')} us, {self.sim_env_id}'s "
                f"{period_us} us (CTRL_PERIOD)",
                "CTRL_PERIOD",
                dict(ctrl_id),
            )
        return self.rig.check_controller(**ctrl_id)

    def run_on_board(
        self, supervision_ms: int = ONBOARD_SUPERVISION_MS, heartbeat: float | None = None
    ) -> Generator[tuple[np.ndarray, float, bool, bool, dict[str, Any]], None, None]:
        """After `reset()` and a passing `check_controller`: the episode run by the board's controller.

        Enables the rig and sends RUN_CONTROLLER; then sends a POLL every `heartbeat` [s] (default
        supervision_ms / 10) and yields, for each control tick's TELEMETRY, (obs, reward, terminated,
        truncated, info) as `step` would for the sample of that tick, computed by this env's task from
        the counts the board's controller read (the first: the episode's start, reward 0). info adds
        `action` (the board's command / V_cmd_max), `compute_us`, `obs_board` (the board's observation),
        `lost_telemetry` (control ticks whose TELEMETRY did not come) and `period_error` [s] in rig time
        (t_rig_us step minus the period); `missed_deadlines` counts steps more than `deadline_tolerance`
        late in rig time. The episode ends as `step`'s (the task's limits and length, a fault, the rig no
        longer enabled on board, the host arm limit), and with a `RigError` if no TELEMETRY comes for
        max(stall_timeout, 2 supervision_ms); the rig is disabled at the end.
        """
        if not self._running:
            raise RuntimeError("call reset() before run_on_board() (the episode ended or the rig was disabled)")
        hb = supervision_ms / 10000 if heartbeat is None else float(heartbeat)
        if not hb > 0:
            raise ValueError(f"heartbeat must be > 0 s, got {heartbeat!r}")
        stall = max(self.stall_timeout, 2e-3 * supervision_ms)
        V_max = self.nominal_params.V_cmd_max
        n_obs = int(np.prod(self.observation_space.shape or (0,)))
        self.rig.enable()
        self._enabled = True
        self.rig.run_controller(supervision_ms)
        faults_seen = len(self.rig.faults_seen)
        last: tuple[np.ndarray, dict[str, Any]] | None = None
        last_t: int | None = None
        last_tick = 0
        a_prev = V_prev = 0.0
        next_hb = last_rx = time.perf_counter()
        self.missed_deadlines = 0
        lost = 0
        try:
            while True:
                now = time.perf_counter()
                if now >= next_hb:
                    self.rig.heartbeat()
                    next_hb = now + hb
                self.rig.absorb(max(0.0, min(hb, next_hb - now)))
                frames = self.rig.take_telemetry()
                if frames:
                    last_rx = time.perf_counter()
                for frame, t_host in frames:
                    f = frame.fields
                    counts = (f["theta_count"], f["alpha_count"])
                    V = f["applied_mV"] * 1e-3
                    a = V / V_max
                    late = 0.0
                    if last_t is None:
                        self._counts[0] = counts
                        obs = self.task.reset_counts(0, self._counts[0], self.resolution, COUNT_ZERO)
                        theta, alpha = self._angles(counts)
                        info: dict[str, Any] = {
                            "theta": theta,
                            "alpha": alpha,
                            "theta_dot": 0.0,
                            "alpha_dot": 0.0,
                            "time": 0.0,
                            "reward": 0.0,
                        }
                        reward, flags = 0.0, [False, False]
                    else:
                        gap = (f["ctrl_tick"] - last_tick) & 0xFFFF
                        lost += gap - 1
                        late = ((f["t_us"] - last_t) & 0xFFFFFFFF) * 1e-6 - self.dt * gap
                        if late > self.deadline_tolerance:
                            self.missed_deadlines += 1
                        self._counts[0] = counts
                        theta_dot = float(self.task.encoders.velocity[0, 0])
                        current, torque = motor_torque(V_prev, theta_dot, self.nominal_params)
                        self._act[0] = a_prev, V_prev, float(current), float(torque)
                        obs_b, values, flags_b = self.task.finish_period_counts(
                            self._counts, self.resolution, COUNT_ZERO, self._act
                        )
                        obs = obs_b[0]
                        reward, term, trunc, info = step_info(values, flags_b)
                        info["time"] = self.task.steps[0] * self.dt
                        flags = [term, trunc]
                    last_t, last_tick = f["t_us"], f["ctrl_tick"]
                    a_prev, V_prev = float(np.clip(a, -1.0, 1.0)), V
                    terminated, truncated = bool(flags[0]), bool(flags[1])
                    reason = None
                    if f["faults"]:
                        reason = f"fault {fault_names(f['faults'])}"
                    elif abs(info["theta"]) > self.arm_limit:
                        reason = (
                            f"|theta| {abs(info['theta']):.3f} rad beyond the host arm limit {self.arm_limit:.3f} rad"
                        )
                    if reason is not None:
                        terminated, truncated = True, False
                    info.update(
                        t_rig_us=f["t_us"],
                        applied_V=V,
                        action=a,
                        compute_us=f["compute_us"],
                        obs_board=np.array([f[f"obs{i}"] for i in range(n_obs)], np.float32),
                        mode=f["mode"],
                        faults=fault_names(f["faults"]),
                        stop_reason=reason,
                        period_error=late,
                        missed_deadlines=self.missed_deadlines,
                        lost_commands=0,
                        lost_telemetry=lost,
                        host_time=t_host,
                        counters=self.counters(),
                    )
                    last = np.asarray(obs, np.float32), info
                    yield last[0], reward, terminated, truncated, info
                    if terminated or truncated:
                        return
                s_ = self.rig.last_state
                stopped = None
                if len(self.rig.faults_seen) > faults_seen:
                    stopped = f"fault {fault_names(self.rig.faults_seen[-1][0])}"
                elif s_ is not None and not frames and (not s_.enabled or not s_.flags & Flag.ON_BOARD):
                    if time.perf_counter() - s_.host_time < hb:  # a STATE since the controller stopped
                        stopped = f"rig {Mode(s_.mode).name.lower()}, not on board (faults {fault_names(s_.faults)})"
                if stopped is not None:  # the board stopped its loop (a fault latched at a tick without TELEMETRY)
                    if last is None:
                        raise RigError(f"{self.rig.spec}: the on-board controller stopped at once: {stopped}")
                    s_ = self.rig.last_state
                    bits = s_.faults if s_ is not None else 0
                    if len(self.rig.faults_seen) > faults_seen:
                        bits |= self.rig.faults_seen[-1][0]
                    end = {**last[1], "stop_reason": stopped, "faults": fault_names(bits)}
                    end["mode"] = s_.mode if s_ is not None else end["mode"]
                    yield last[0], 0.0, True, False, end
                    return
                if time.perf_counter() - last_rx > stall:
                    raise RigError(f"{self.rig.spec}: no TELEMETRY within {stall * 1e3:g} ms on board; rig disabled")
        finally:
            self._disable()

    def counters(self) -> dict[str, int]:
        """The host's link counters and the rig's (from its last STATE, prefixed rig_)."""
        out = dict(vars(self.rig.counters))
        s = self.rig.last_state
        if s is not None:
            out.update(rig_crc_errors=s.crc_errors, rig_bad_frames=s.bad_frames, rig_stale_frames=s.stale_frames)
        return out

    def close(self) -> None:
        if self._closed:
            return
        try:
            self.rig.close()
        finally:
            self._closed = True
            if self.virtual_rig is not None:
                self.virtual_rig.stop()
            atexit.unregister(self._atexit)
            if threading.current_thread() is threading.main_thread():
                for sig, old in self._old_handlers.items():
                    signal.signal(sig, old)
        super().close()
