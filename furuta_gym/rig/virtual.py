"""A virtual rig: the firmware's C core (`FirmwareCore`, ctypes) driving the MuJoCo plant in real time.

    furuta-gym virtual-rig [--params PRESET|YAML] [--seed N] [--udp HOST:PORT] [--speed X] [--truth FILE]

The first stdout line is the rig spec to connect to (``serial:/dev/pts/N`` on a pty by default, or
``udp:HOST:PORT``); the host code talks to it exactly as to a board. Every firmware tick (tick_us,
1 ms by default) the loop

1. hands the bytes received since the last tick to the core (`fr_receive`),
2. reads the encoders as a board's counters do: theta_count = floor(theta / q), alpha_count =
   floor((alpha - pi) / q), q = 2 pi / encoder_cpr (count 0 = arm at its start, pendulum hanging),
3. runs `fr_tick` and sends its replies,
4. drives the amplifier with the output mV through the environments' actuator model
   (`furuta_gym.sim.actuator.drive`: clip, PWM levels, deadband, current and supply limits) and steps the
   MuJoCo plant (`build_model(params)`) over the tick.

Pacing: absolute perf_counter deadlines, a select() sleep, then a spin over the last `spin_us`; a late
loop runs the missed ticks at once (the plant and the firmware see the rig clock, tick k at k tick_us,
whatever the wall clock did), up to `max_catch_up_us`. A longer stall is this process not running (the
machine paused it: this VM does, for 40-190 ms every couple of minutes), which a board never does: the
rig clock (plant and firmware) stands still through it instead of replaying it as ticks without bytes,
which would trip the firmware's watchdog for a pause of the simulator, not of the host. Such stalls are
counted and listed (`RigLoop.stalls`, the operator's "state" and "stop" replies).

`speed` > 1 runs the rig clock that many times faster than the wall clock (the host must pace at the
same factor, `--time-scale` of `furuta-gym record`); `lockstep` N runs N ticks per host frame
instead, as fast as the host sends (`record --time-scale inf`).

Not part of the protocol (test and operator aids): `truth`, a CSV side file with the plant's true
state per tick (t_us, theta, alpha, theta_dot, alpha_dot, theta_count, alpha_count, applied_mV, mode,
faults); `corrupt_tx`, the fraction of transmitted chunks with one bit flipped; `motor_sign` -1, a
motor wired the wrong way round; and, for `VirtualRig` (the in-process handle that runs the loop in a
child process), `place()` and `hold_arm()`, an operator's hands on the plant (a placement also tells
the firmware core to forget its last counts: a board's encoders never jump), and `freeze_theta()`, an
arm encoder whose counts stop (a loose coupling, a cut signal wire).
"""

from __future__ import annotations

import gc
import json
import math
import os
import select
import socket
import subprocess
import sys
import time
import tty
from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np

from furuta_gym.sim.actuator import TORQUE
from furuta_gym.sysid.synth import ARM_HELD_ARMATURE

from . import protocol as P

#: Columns of the truth side file.
TRUTH_COLUMNS = (
    "t_us",
    "theta",
    "alpha",
    "theta_dot",
    "alpha_dot",
    "theta_count",
    "alpha_count",
    "applied_mV",
    "mode",
    "faults",
)


#: A loop that wakes this late [us] is a stall worth reporting (`RigLoop.stalls`): near the 50 ms watchdog.
STALL_US = 20_000


@dataclass
class VirtualRigConfig:
    """What the virtual rig simulates (all but `params` and `seed` are firmware or test options).

    params: the plant (preset, YAML path or FurutaParams); seed: the initial pendulum offset draw and
    the corruption stream; init_alpha: half-width of the uniform start offset from hanging [rad];
    speed: rig clock / wall clock; lockstep: N > 0 runs N ticks per chunk of bytes received instead of
    real time (see `RigLoop.run`); tick_us, watchdog_ms, arm_limit_rad, overspeed_rad_s: firmware
    configuration (None: `FirmwareConfig.from_params`' defaults); motor_sign: +1, or -1 for reversed motor leads;
    pwm_bits, deadband [V], latency [ticks]: the amplifier (`AmplifierConfig`; in series with the
    rig's own `deadband` and `delay`, `Plant`); spin_us: busy-wait
    before each deadline [us]; max_catch_up_us: the longest stall of this process replayed as missed
    ticks [us] (a longer one pauses the rig clock; None: replay every stall); corrupt_tx: fraction of
    transmitted chunks corrupted; truth: side file path; udp: "HOST:PORT" to serve over UDP instead of a pty;
    controller: an exported module's directory (`export --c`) linked into the firmware as its on-board
    controller, in a controller buffer of ctrl_capacity_bytes (None: `firmware.ONBOARD_CAPACITY_BYTES`), the
    buffer a host loads a controller blob into (CTRL_LOAD_*); ctrl_period_us: the period [us] a loaded
    controller must have (None: `firmware.ONBOARD_PERIOD_US`).
    """

    params: Any = "seed-rig"
    seed: int = 0
    init_alpha: float = 0.0
    speed: float = 1.0
    tick_us: int = 1000
    watchdog_ms: int = P.WATCHDOG_MS
    arm_limit_rad: float | None = None
    overspeed_rad_s: float | None = None
    motor_sign: int = 1
    pwm_bits: int | None = None
    deadband: float = 0.0
    latency: int = 0
    lockstep: int = 0
    spin_us: float = 150.0
    max_catch_up_us: int | None = 10_000
    corrupt_tx: float = 0.0
    truth: str | None = None
    udp: str | None = None
    controller: str | None = None
    ctrl_capacity_bytes: int | None = None
    ctrl_period_us: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed must be > 0, got {self.speed!r}")
        if not 0 <= self.corrupt_tx <= 1:
            raise ValueError(f"corrupt_tx must be in [0, 1], got {self.corrupt_tx!r}")
        if int(self.lockstep) != self.lockstep or self.lockstep < 0:
            raise ValueError(f"lockstep must be a whole number of ticks >= 0, got {self.lockstep!r}")
        if not self.init_alpha >= 0:
            raise ValueError(f"init_alpha must be >= 0 rad, got {self.init_alpha!r}")
        if self.motor_sign not in (1, -1):
            raise ValueError(f"motor_sign must be 1 or -1, got {self.motor_sign!r}")


class Plant:
    """The rig's plant, stepped one tick at a time: the environments' actuator state (`sim.plant.Actuation`:
    the amplifier options in series with the rig's own deadband and delay, as the env applies them) and
    their period step (`sim.plant.Plant`) at a period of one tick, with the board's encoder counters."""

    def __init__(
        self,
        params: Any,
        tick_s: float,
        pwm_bits: int | None = None,
        deadband: float = 0.0,
        latency: int = 0,
        motor_sign: int = 1,
    ) -> None:
        from furuta_gym.sim import plant
        from furuta_gym.sim.actuator import AmplifierConfig, drive, split_delay
        from furuta_gym.sim.model import DEFAULT_TIMESTEP, substeps
        from furuta_gym.sim.params import as_params

        self.params = as_params(params)
        amp = AmplifierConfig(pwm_bits, deadband, latency)
        self.nsub = substeps(tick_s, DEFAULT_TIMESTEP)
        self.physics = plant.Plant.build(self.params, DEFAULT_TIMESTEP, self.nsub)
        self.model, self.data = self.physics.model, self.physics.data
        #: the actuator state: whole ticks of the rig's delay through the delay line, the rest inside a tick
        self.actuation = plant.Actuation(1, tick_s, amp, amp.latency + split_delay(self.params.delay, tick_s)[0])
        self.actuation.reset(0, self.params, amp.latency, amp.deadband)
        self._armature = float(self.model.dof_armature[0])
        self._action, self._out = np.zeros(1), np.zeros((1, 4))
        self._theta_dot = self.physics.theta_dot
        self._counts_per_rad = self.params.encoder_cpr / (2 * math.pi)
        self.arm_held = False
        self.motor_sign = motor_sign
        self.frozen_theta: int | None = None
        self.place(0.0, math.pi)
        # compile (or load) the actuator kernel now, on scratch copies, not in the first real-time tick
        args = self.actuation.args
        scratch = (args[0], args[1].copy(), args[2], args[3].copy(), args[4].copy(), args[5])
        drive(np.zeros(1), np.zeros(1), *scratch, np.zeros((1, 4)))

    def place(self, theta: float, alpha: float) -> None:
        """Put the plant at rest at (theta, alpha) [rad] (an operator's hands)."""
        self.physics.place((theta, alpha), (0.0, 0.0))

    def hold_arm(self, held: bool) -> None:
        """Hold (or release) the arm still by hand: a huge rotor armature, motor torque not transmitted."""
        self.arm_held = bool(held)
        self.model.dof_armature[0] = ARM_HELD_ARMATURE if held else self._armature
        if held:
            self.data.qvel[0] = 0.0

    def freeze_theta(self, frozen: bool) -> None:
        """Stop (or restart) the arm encoder's counts where they are: a failed encoder, the arm still moving."""
        self.frozen_theta = math.floor(self.data.qpos[0] * self._counts_per_rad) if frozen else None

    def counts(self) -> tuple[int, int]:
        """The encoder counters: floor(theta / q), floor((alpha - pi) / q) (theta held while frozen)."""
        q = self.data.qpos
        theta = math.floor(q[0] * self._counts_per_rad) if self.frozen_theta is None else self.frozen_theta
        return theta, math.floor((q[1] - math.pi) * self._counts_per_rad)

    def step(self, applied_mV: int) -> None:
        """One tick of the plant with the amplifier input `applied_mV` [mV]."""
        self._action[0] = self.motor_sign * applied_mV * 1e-3 / self.params.V_cmd_max
        self.actuation.drive(self._action, self._theta_dot, self._out)
        if self.arm_held:  # the motor's torque is not transmitted
            self._out[0, TORQUE] = 0.0
        self.physics.period(self._out, self.actuation)

    def state(self) -> tuple[float, float, float, float]:
        """True (theta, alpha, theta_dot, alpha_dot)."""
        q, v = self.data.qpos, self.data.qvel
        return float(q[0]), float(q[1]), float(v[0]), float(v[1])


class _Link:
    """The rig's end of the host link: a pty master or a UDP socket (replies go to the last sender)."""

    def __init__(self, udp: str | None) -> None:
        if udp is None:
            self._fd, self._slave = os.openpty()
            tty.setraw(self._slave)
            os.set_blocking(self._fd, False)
            self.spec = f"serial:{os.ttyname(self._slave)}"
            self._sock = None
        else:
            host, _, port = udp.rpartition(":")
            if not host or not port.isdigit():
                raise ValueError(f"--udp must be HOST:PORT, got {udp!r}")
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.bind((host, int(port)))
            self._sock.setblocking(False)
            self._fd = self._sock.fileno()
            self._peer: Any = None
            self.spec = f"udp:{host}:{self._sock.getsockname()[1]}"

    def fileno(self) -> int:
        return self._fd

    def read(self) -> bytes:
        chunks = []
        while True:
            try:
                if self._sock is None:
                    chunk = os.read(self._fd, 4096)
                else:
                    chunk, self._peer = self._sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # pty: no host has it open (EIO)
                break
            if not chunk:
                break
            chunks.append(chunk)
        return b"".join(chunks)

    def write(self, data: bytes) -> None:
        try:
            if self._sock is None:
                os.write(self._fd, data)
            elif self._peer is not None:
                self._sock.sendto(data, self._peer)
        except (BlockingIOError, OSError):  # nobody reading: a board's UART drops it too
            pass

    def close(self) -> None:
        if self._sock is None:
            os.close(self._fd)
            os.close(self._slave)
        else:
            self._sock.close()


class RigLoop:
    """The virtual rig's real-time loop (run in the foreground by the CLI, in a child by `VirtualRig`)."""

    def __init__(self, config: VirtualRigConfig) -> None:
        from furuta_gym.sim.params import as_params

        from .firmware import ONBOARD_CAPACITY_BYTES, ONBOARD_PERIOD_US, FirmwareConfig, FirmwareCore

        self.config = c = config
        self.params = as_params(c.params)
        fw: dict[str, Any] = dict(watchdog_ms=c.watchdog_ms, tick_us=c.tick_us)
        if c.arm_limit_rad is not None:
            fw["arm_limit_rad"] = c.arm_limit_rad
        if c.overspeed_rad_s is not None:
            fw["overspeed_rad_s"] = c.overspeed_rad_s
        self.firmware_config = FirmwareConfig.from_params(self.params, **fw)
        cap = ONBOARD_CAPACITY_BYTES if c.ctrl_capacity_bytes is None else c.ctrl_capacity_bytes
        period = ONBOARD_PERIOD_US if c.ctrl_period_us is None else c.ctrl_period_us
        self.core = FirmwareCore(
            self.firmware_config, controller=c.controller, capacity_bytes=cap, ctrl_period_us=period
        )
        self.plant = Plant(self.params, c.tick_us * 1e-6, c.pwm_bits, c.deadband, c.latency, c.motor_sign)
        self._rng = np.random.default_rng(c.seed)
        self.plant.place(0.0, math.pi + self._rng.uniform(-c.init_alpha, c.init_alpha))
        self.link = _Link(c.udp)
        self.k = 0  # ticks run
        self._truth: list[str] | None = [",".join(TRUTH_COLUMNS)] if c.truth else None  # written by close()
        self.corrupted = 0
        self.overdue_ticks = 0  # ticks run late, to catch up after the loop woke late (a stall of this process)
        self.max_late_us = 0  # the latest a tick ran after its due time [us of wall clock]
        self.stalls: list[tuple[int, int]] = []  # (rig t_us, late_us) of the first 100 stalls > STALL_US
        self.paused_us = 0  # wall-clock time the rig clock stood still through stalls > max_catch_up_us

    def tick(self, rx: bytes) -> None:
        """Run one firmware tick on the rig clock: receive, read encoders, fr_tick, transmit, step the plant."""
        t_us = self.k * self.config.tick_us
        if rx:
            self.core.receive(rx, t_us)
        th, al = self.plant.counts()
        mV = self.core.tick(th, al, t_us)
        tx = self.core.transmit()
        if tx:
            if self.config.corrupt_tx and self._rng.random() < self.config.corrupt_tx:
                bad = bytearray(tx)
                bit = int(self._rng.integers(8 * len(bad)))
                bad[bit // 8] ^= 1 << (bit % 8)
                tx = bytes(bad)
                self.corrupted += 1
            self.link.write(tx)
        if self._truth is not None:
            s = self.plant.state()
            self._truth.append(
                f"{t_us},{s[0]!r},{s[1]!r},{s[2]!r},{s[3]!r},{th},{al},{mV},{self.core.mode},{self.core.faults}"
            )
        self.plant.step(mV)
        self.k += 1

    def run(self, control: bool = False, stop_after_s: float | None = None) -> None:
        """Tick in real time (times `speed`), or in lockstep, until `stop_after_s` [s of rig time] or, with
        `control`, until a "stop" request or EOF on stdin (operator requests: one JSON list per line,
        replies on stdout).

        Real time: tick k is due at t0 + k tick / speed; a loop that wakes late runs the due ticks at once
        and hands the received bytes to the last of them (as if they had arrived late). Lockstep (`lockstep`
        = N > 0): the rig clock stands still until bytes come, then runs N ticks, the last with the bytes,
        so every host frame advances the rig by exactly N ticks (deterministic, as fast as the host goes).
        """
        c = self.config
        tick_wall = c.tick_us * 1e-6 / c.speed
        spin = min(c.spin_us * 1e-6, tick_wall)
        self._ctl = sys.stdin.fileno() if control else None
        if self._ctl is not None:
            os.set_blocking(self._ctl, False)
        self._ctl_pending = b""
        fds: list[Any] = [self.link] + ([self._ctl] if self._ctl is not None else [])
        # A board has no garbage collector: collect once and freeze what exists, so that an automatic full
        # collection (~60 ms here with MuJoCo and NumPy loaded) never stalls the rig clock past the watchdog.
        gc.collect()
        gc.freeze()
        t0 = time.perf_counter()
        try:
            while stop_after_s is None or self.k * c.tick_us * 1e-6 < stop_after_s:
                if c.lockstep:
                    ready, _, _ = select.select(fds, [], [])
                    if not self._serve_control(ready):
                        return
                    rx = self.link.read()
                    if rx:
                        for _ in range(c.lockstep - 1):
                            self.tick(b"")
                        self.tick(rx)
                    continue
                due = t0 + self.k * tick_wall
                wait = due - spin - time.perf_counter()
                if wait > 0:
                    ready, _, _ = select.select(fds, [], [], wait)
                    if not self._serve_control(ready):
                        return
                    if self.link not in ready and time.perf_counter() < due - spin:
                        continue  # woken early by an operator request: sleep on
                elif self._ctl is not None:  # running late: still serve the operator
                    ready, _, _ = select.select([self._ctl], [], [], 0)
                    if not self._serve_control(ready):
                        return
                while (now := time.perf_counter()) < due:
                    pass
                behind = int((now - due) / tick_wall)  # ticks overdue besides this one
                if behind:
                    late_us = int((now - due) * 1e6)
                    self.max_late_us = max(self.max_late_us, late_us)
                    if late_us > STALL_US and len(self.stalls) < 100:
                        self.stalls.append((self.k * c.tick_us, late_us))
                    if c.max_catch_up_us is not None and late_us > c.max_catch_up_us:
                        t0 += now - due  # the rig clock stood still through the stall: this tick is due now
                        self.paused_us += late_us
                        behind = 0
                    self.overdue_ticks += behind
                for _ in range(behind):
                    self.tick(b"")
                self.tick(self.link.read())
        finally:
            self.close()

    def _serve_control(self, ready: list) -> bool:
        """Handle the operator requests on stdin, if it is among `ready`; False to stop."""
        if self._ctl is None or self._ctl not in ready:
            return True
        try:
            chunk = os.read(self._ctl, 4096)
        except BlockingIOError:
            return True
        if chunk == b"":
            return False
        self._ctl_pending += chunk
        while b"\n" in self._ctl_pending:
            line, self._ctl_pending = self._ctl_pending.split(b"\n", 1)
            if line.strip() and not self._control(json.loads(line)):
                return False
        return True

    def _control(self, request: list) -> bool:
        """Handle one operator request; False to stop."""
        op, *args = request
        reply: dict[str, Any] = {"ok": True}
        if op == "stop":
            self._reply({"ok": True, **self._loop_stats()})
            return False
        if op == "place":
            self.plant.place(*args)
            self.core.encoder_resync()
        elif op == "hold_arm":
            self.plant.hold_arm(*args)
        elif op == "freeze_theta":
            self.plant.freeze_theta(*args)
        elif op == "state":
            th, al = self.plant.counts()
            reply.update(
                dict(zip(("theta", "alpha", "theta_dot", "alpha_dot"), self.plant.state())),
                t_us=self.k * self.config.tick_us,
                theta_count=th,
                alpha_count=al,
                mode=self.core.mode,
                faults=self.core.faults,
                flags=self.core.flags,
                applied_mV=self.core.applied_mV,
                counters=self.core.counters,
                **self._loop_stats(),
            )
        else:
            reply = {"ok": False, "error": f"unknown operator request {op!r}"}
        self._reply(reply)
        return True

    def _loop_stats(self) -> dict[str, Any]:
        return dict(
            ticks=self.k,
            corrupted=self.corrupted,
            overdue_ticks=self.overdue_ticks,
            max_late_us=self.max_late_us,
            paused_us=self.paused_us,
            stalls=self.stalls,
        )

    @staticmethod
    def _reply(obj: dict) -> None:
        sys.stdout.write(json.dumps(obj) + "\n")
        sys.stdout.flush()

    def close(self) -> None:
        if self._truth is not None and self.config.truth:
            with open(self.config.truth, "w") as fh:
                fh.write("\n".join(self._truth) + "\n")
            self._truth = None
        self.link.close()


class VirtualRig:
    """A virtual rig in a child process (`furuta-gym virtual-rig --control`: no GIL shared with the host).

        with VirtualRig(params="seed-rig", truth="truth.csv") as rig:
            env = gymnasium.make("FurutaReal-v0", rig=rig.spec)
            rig.place(0.0, 3.0)   # the operator's hands (not part of the protocol)

    `spec` is the rig spec to connect to; `prefix` goes before the child's command line (e.g.
    ``["chrt", "-f", "10"]`` for a real-time scheduler, ``["nice", "-n", "10"]``).
    """

    def __init__(
        self,
        config: VirtualRigConfig | None = None,
        start_timeout: float = 60.0,
        prefix: Sequence[str] = (),
        **kwargs: Any,
    ) -> None:
        self.config = config if config is not None else VirtualRigConfig(**kwargs)
        self.start_timeout, self.prefix = start_timeout, list(prefix)
        self.spec: str | None = None
        self._proc: subprocess.Popen | None = None

    def argv(self) -> list[str]:
        """The child's command line."""
        c = self.config
        argv = [
            sys.executable,
            "-m",
            "furuta_gym.cli",
            "virtual-rig",
            "--control",
            "--params",
            str(c.params),
            "--seed",
            str(c.seed),
            "--speed",
            repr(c.speed),
            "--init-alpha",
            repr(c.init_alpha),
            "--watchdog-ms",
            str(c.watchdog_ms),
            "--tick-us",
            str(c.tick_us),
            "--deadband",
            repr(c.deadband),
            "--latency",
            str(c.latency),
            "--lockstep",
            str(c.lockstep),
            "--spin-us",
            repr(c.spin_us),
            "--max-catch-up-ms",
            "none" if c.max_catch_up_us is None else repr(c.max_catch_up_us / 1000),
            "--corrupt-tx",
            repr(c.corrupt_tx),
        ]
        if c.motor_sign < 0:
            argv.append("--reverse-motor")
        for flag, value in (
            ("--arm-limit", c.arm_limit_rad),
            ("--overspeed", c.overspeed_rad_s),
            ("--pwm-bits", c.pwm_bits),
            ("--truth", c.truth),
            ("--udp", c.udp),
            ("--controller", c.controller),
            ("--ctrl-capacity", c.ctrl_capacity_bytes),
            ("--ctrl-period-us", c.ctrl_period_us),
        ):
            if value is not None:
                argv += [flag, str(value)]
        return self.prefix + argv

    def start(self) -> "VirtualRig":
        if not isinstance(self.config.params, (str, os.PathLike)):
            raise ValueError("VirtualRig needs params as a preset name or a YAML path (it runs in a child process)")
        self._proc = subprocess.Popen(self.argv(), stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
        line = self._readline(self.start_timeout)
        if not line.startswith(("serial:", "udp:")):
            self.stop()
            raise RuntimeError(f"the virtual rig failed to start (first line {line.strip()!r}; see its stderr)")
        self.spec = line.strip()
        return self

    def _readline(self, timeout: float) -> str:
        assert self._proc is not None and self._proc.stdout is not None
        ready, _, _ = select.select([self._proc.stdout], [], [], timeout)
        return self._proc.stdout.readline() if ready else ""

    def _ask(self, *request: Any) -> dict[str, Any]:
        if self._proc is None or self._proc.poll() is not None:
            raise RuntimeError("the virtual rig is not running")
        assert self._proc.stdin is not None
        self._proc.stdin.write(json.dumps(list(request)) + "\n")
        self._proc.stdin.flush()
        line = self._readline(10.0)
        if not line:
            raise RuntimeError(f"the virtual rig did not answer {request[0]!r}")
        reply = json.loads(line)
        if not reply.get("ok"):
            raise ValueError(reply.get("error", reply))
        return reply

    def place(self, theta: float, alpha: float) -> None:
        """Put the arm and the pendulum at rest at (theta, alpha) [rad]."""
        self._ask("place", float(theta), float(alpha))

    def hold_arm(self, held: bool = True) -> None:
        """Hold the arm still by hand (free-decay experiments), or release it."""
        self._ask("hold_arm", bool(held))

    def freeze_theta(self, frozen: bool = True) -> None:
        """Stop (or restart) the arm encoder's counts: a failed encoder while the arm moves on."""
        self._ask("freeze_theta", bool(frozen))

    def state(self) -> dict[str, Any]:
        """The plant's true state and the firmware's now: t_us, theta, alpha, theta_dot, alpha_dot,
        theta_count, alpha_count, mode, faults, flags, applied_mV, counters, corrupted."""
        return self._ask("state")

    def stop(self) -> dict[str, Any]:
        """Stop the loop (the truth file is flushed and closed); returns its loop stats if it answered:
        ticks, corrupted, overdue_ticks (ticks run late to catch up), max_late_us, paused_us (the rig clock
        stood still), stalls ((t_us, late_us) of stalls > STALL_US)."""
        if self._proc is None:
            return {}
        proc, self._proc = self._proc, None
        out: dict[str, Any] = {}
        try:
            if proc.poll() is None:
                assert proc.stdin is not None and proc.stdout is not None
                proc.stdin.write(json.dumps(["stop"]) + "\n")
                proc.stdin.flush()
                ready, _, _ = select.select([proc.stdout], [], [], 10.0)
                if ready:
                    line = proc.stdout.readline()
                    out = json.loads(line) if line.strip() else {}
                proc.stdin.close()
            proc.wait(10.0)
        except (OSError, ValueError, subprocess.TimeoutExpired):
            proc.kill()
            proc.wait()
        finally:
            if proc.stdout is not None:
                proc.stdout.close()
        return out

    def __enter__(self) -> "VirtualRig":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def serve(config: VirtualRigConfig, control: bool = False, seconds: float | None = None) -> int:
    """Run a virtual rig of `config` in this process (`furuta-gym virtual-rig`): its spec on stdout, a line
    about it on stderr, then the loop (`control`: the stdin control channel; for `seconds` [s], None: until
    ^C); exit status 0."""
    loop = RigLoop(config)
    print(loop.link.spec, flush=True)
    print(
        f"virtual rig: {loop.params.encoder_cpr} counts/rev, firmware {asdict(loop.firmware_config)}, "
        f"speed x{config.speed:g}; ^C to stop",
        file=sys.stderr,
        flush=True,
    )
    try:
        loop.run(control, seconds)
    except KeyboardInterrupt:
        pass
    return 0
