"""The host's client of a rig: handshake, version check, command/state exchange, link counters.

    with Rig("serial:/dev/ttyACM0") as rig:        # or "udp:127.0.0.1:5005", or a Transport
        rig.enable()
        state = rig.command(1500)                   # 1.5 V of amplifier command; the STATE reply
        rig.disable()

The handshake opens a session (protocol v2: the rig takes commands only in one). `home()` zeroes the
counts at the arm's centre mark (the firmware refuses ENABLE until a ZERO since power-up), and the first
ENABLE after power-up runs the firmware's polarity check (`check_polarity`). `disable()` returns once
the rig reports DISABLED or FAULT: a moving arm is braked to standstill first (the quick stop).

Every good host frame gets exactly one reply (firmware/PROTOCOL.md). The client sends, then waits up
to `reply_timeout` for it; a reply that does not come counts as a dropped frame (`counters`) and the
request returns None, never blocks the control loop. Replies that arrive later are drained and
counted as late before the next request. FAULT frames are recorded in `faults_seen` whenever they come.
Errors name the rig spec: `RigError` for a device that is silent, speaks something else, or speaks
another protocol version, and for refused requests.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, cast

from . import protocol as P
from .transport import Transport, open_transport

#: A partial frame held this long with no new byte is flushed [s] (the firmware's idle flush: 2 ms).
IDLE_FLUSH = 0.002
#: The least a configuration request (ENABLE, CLEAR_FAULT, SET_WATCHDOG, ZERO) waits for its reply [s].
SETUP_TIMEOUT = 0.1
#: CTRL_LOAD_CHUNKs sent ahead of the board's last ACK (its reply queue holds 8).
LOAD_WINDOW = 4
#: How long `disable` waits for a quick stop to reach standstill [s] (the firmware cuts it at stop_timeout_ms).
STOP_WAIT = 10.0

_NACK_HINTS = {
    "NO_SESSION": "no session: the rig was reset or another host said HELLO; reconnect",
    "NOT_HOMED": "the rig is not homed since power-up: put the arm at its centre mark, the pendulum hanging "
    "still, and home it (--home)",
    "ARM_LIMIT": "the arm is beyond its limit: turn it back towards the centre by hand",
    "NOT_WHILE_ENABLED": "not while enabled or braking",
}


class RigError(RuntimeError):
    """The rig is silent, is not a furuta-gym rig, speaks another protocol version, or refused a request."""


class ControllerRefused(RigError):
    """The board refused an on-board controller (CTRL_CHECK, or a load: CTRL_LOAD_*): `reason` names why (a
    `NackReason` name: NO_CONTROLLER, CTRL_PERIOD, CTRL_RESOLUTION, CTRL_TOO_BIG, CTRL_WEIGHTS, CTRL_SELFTEST,
    CTRL_CRC, CTRL_FORMAT, CTRL_LOAD_ORDER, CTRL_RUNNING, NOT_WHILE_ENABLED); `info` is the board's CTRL_INFO
    (its controller, its buffer, the self-test error) or the NACK."""

    def __init__(self, message: str, reason: str, info: dict[str, Any]) -> None:
        super().__init__(message)
        self.reason, self.info = reason, info


#: The identity of a controller in CTRL_CHECK / CTRL_INFO.
CTRL_ID_FIELDS = ("period_us", "theta_cpr", "alpha_cpr", "weights_bytes", "weights_crc32")


@dataclass(frozen=True)
class RigInfo:
    """The HELLO_REPLY: what the firmware is and how it is configured (counts per revolution, limits)."""

    spec: str
    protocol_version: int
    firmware_version: int
    theta_cpr: int
    alpha_cpr: int
    cmd_limit_mV: int
    arm_limit_counts: int
    watchdog_ms: int
    tick_us: int
    flags: int = 0

    @property
    def homed(self) -> bool:
        return bool(self.flags & P.Flag.HOMED)

    @property
    def firmware(self) -> str:
        return f"{self.firmware_version >> 8}.{self.firmware_version & 0xFF}"


@dataclass(frozen=True)
class RigState:
    """A STATE reply, with the host's perf_counter time of its arrival [s]."""

    echo_seq: int
    t_us: int
    theta_count: int
    alpha_count: int
    applied_mV: int
    mode: int
    faults: int
    crc_errors: int
    bad_frames: int
    stale_frames: int
    flags: int = 0
    host_time: float = 0.0

    @property
    def enabled(self) -> bool:
        return self.mode == P.Mode.ENABLED

    @property
    def faulted(self) -> bool:
        return self.mode == P.Mode.FAULT

    @property
    def stopping(self) -> bool:
        """The quick stop: braking to standstill (then FAULT or DISABLED)."""
        return self.mode == P.Mode.STOPPING

    @property
    def homed(self) -> bool:
        return bool(self.flags & P.Flag.HOMED)

    @property
    def polarity_ok(self) -> bool:
        return bool(self.flags & P.Flag.POLARITY_OK)

    @property
    def probing(self) -> bool:
        return bool(self.flags & P.Flag.PROBING)


@dataclass
class LinkCounters:
    """Host-side link counters: sent frames, replies that never came (dropped) or came too late (late),
    NACKs, FAULT frames; the decoder's CRC errors, bad frames and garbage bytes (rig -> host)."""

    sent: int = 0
    replies: int = 0
    dropped: int = 0
    late: int = 0
    nacks: int = 0
    fault_frames: int = 0
    crc_errors: int = 0
    bad_frames: int = 0
    garbage_bytes: int = 0


def fault_names(bits: int) -> list[str]:
    """Names of the set fault bits ("watchdog", "arm_limit", "encoder", "overspeed", ...)."""
    # cast: typeshed types Flag.name as str | None (composite values), but iterating the class gives only named members
    return [cast(str, f.name).lower() for f in P.Fault if bits & f]


@dataclass
class Rig:
    """A connected rig. `transport` is a rig spec ("serial:PATH", "udp:HOST:PORT") or a `Transport`.

    reply_timeout [s]: how long a request waits for its reply; connect_timeout [s]: how long `connect`
    (called by the constructor unless connect=False) keeps saying HELLO.
    """

    transport: Transport | str
    reply_timeout: float = 0.02
    connect_timeout: float = 2.0
    connect: bool = True
    info: RigInfo | None = field(default=None, init=False)
    last_state: RigState | None = field(default=None, init=False)
    faults_seen: list[tuple[int, int]] = field(default_factory=list, init=False)  # (faults, t_us)
    #: TELEMETRY frames (on-board control) not yet taken, with the host's perf_counter time of arrival [s]
    telemetry: list[tuple[P.Frame, float]] = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        self.link = open_transport(self.transport) if isinstance(self.transport, str) else self.transport
        self.spec = self.link.spec
        self.counters = LinkCounters()
        self._decoder = P.Decoder(accept=P.RIG_TYPES)
        self._seq = 0
        self._pending: list[P.Frame] = []
        self._unanswered = 0  # `send`s whose reply has not been taken
        self._last_rx = 0.0
        if self.connect:
            try:
                self.hello()
            except BaseException:
                self.link.close()
                raise

    # ---------------------------------------------------------------------------- frames
    @property
    def seq(self) -> int:
        """SEQ of the last frame sent."""
        return self._seq

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFF
        return self._seq

    def _write(self, type_: P.FrameType, **fields: Any) -> int:
        seq = self._next_seq()
        self.link.write(P.encode(type_, seq, **fields))
        self.counters.sent += 1
        return seq

    def send(self, type_: P.FrameType, **fields: int) -> int:
        """Send one frame now without waiting for its reply; returns its SEQ. The reply is taken (and
        counted, or counted as dropped if it has not come) by the next `request`."""
        self._unanswered += 1
        return self._write(type_, **fields)

    def absorb(self, timeout: float) -> None:
        """Read what arrives within `timeout` [s] (returns at the first bytes) into the reply queue."""
        self._feed(self.link.read(timeout))

    def _feed(self, data: bytes) -> None:
        # a partial frame held while the link is idle for IDLE_FLUSH (a bogus header from noise) is flushed,
        # so a good frame it swallowed is still taken (protocol.Decoder.flush, as the firmware does)
        now = time.perf_counter()
        if data:
            self._last_rx = now
            frames = self._decoder.feed(data)
        elif self._decoder.pending and now - self._last_rx > IDLE_FLUSH:
            frames = self._decoder.flush()
        else:
            frames = []
        for frame in frames:
            if frame.type == P.FrameType.FAULT:
                self.counters.fault_frames += 1
                self.faults_seen.append((frame["faults"], frame["t_us"]))
            elif frame.type == P.FrameType.TELEMETRY:  # not a reply: one per on-board control tick
                self.telemetry.append((frame, now))
            else:
                self._pending.append(frame)
        c = self._decoder.counters
        self.counters.crc_errors, self.counters.bad_frames, self.counters.garbage_bytes = (
            c.crc_errors,
            c.bad_frames,
            c.garbage_bytes,
        )

    def drain(self) -> list[P.Frame]:
        """Read what has arrived without waiting; returns (and forgets) the replies not yet taken."""
        self._feed(self.link.read(0.0))
        out, self._pending = self._pending, []
        return out

    def wait_reply(self, timeout: float | None = None) -> P.Frame | None:
        """The next reply (HELLO_REPLY, STATE or NACK) within `timeout` [s] (default reply_timeout), or None."""
        deadline = time.perf_counter() + (self.reply_timeout if timeout is None else timeout)
        while not self._pending:
            left = deadline - time.perf_counter()
            if left <= 0:
                return None
            # while a partial frame is held, wake after IDLE_FLUSH of silence to flush it (it may have
            # swallowed the reply: a corrupted LEN), instead of at the end of the wait
            self._feed(self.link.read(min(left, IDLE_FLUSH * 1.5) if self._decoder.pending else left))
        return self._pending.pop(0)

    def request(self, type_: P.FrameType, timeout: float | None = None, **fields: int) -> P.Frame | None:
        """Send a frame and wait for its reply; None (counted as dropped) if none came in time.

        Replies still unread are drained first: those of `send`s are counted as replies (the `send`s
        without one as dropped), the others as late.
        """
        self._take_pending()
        self._write(type_, **fields)
        reply = self.wait_reply(timeout)
        if reply is None:
            self.counters.dropped += 1
            return None
        self.counters.replies += 1
        self._note(reply)
        return reply

    def _take_pending(self) -> None:
        """Drain the replies not yet taken: those of `send`s count as replies (the `send`s without one as
        dropped), the others as late; STATEs update `last_state`."""
        frames = self.drain()
        acks = min(len(frames), self._unanswered)
        c = self.counters
        c.replies += acks
        c.dropped += self._unanswered - acks
        c.late += len(frames) - acks
        self._unanswered = 0
        for frame in frames:
            self._note(frame)

    def heartbeat(self) -> int:
        """Take the replies that came, then send a POLL without waiting for its STATE (the next heartbeat or
        request takes it): on-board control's sign of life. Returns its SEQ."""
        self._take_pending()
        return self.send(P.FrameType.POLL)

    def _note(self, frame: P.Frame) -> None:
        if frame.type == P.FrameType.STATE:
            self.last_state = RigState(**frame.fields, host_time=time.perf_counter())
        elif frame.type == P.FrameType.NACK:
            self.counters.nacks += 1

    def _state(self, frame: P.Frame | None) -> RigState | None:
        return self.last_state if frame is not None and frame.type == P.FrameType.STATE else None

    # ---------------------------------------------------------------------------- handshake
    def hello(self) -> RigInfo:
        """HELLO until HELLO_REPLY (resending every 0.2 s) within connect_timeout; checks the protocol version."""
        start = time.perf_counter()
        while True:
            left = self.connect_timeout - (time.perf_counter() - start)
            if left <= 0:
                break
            self._write(P.FrameType.HELLO, protocol_version=P.PROTOCOL_VERSION)
            deadline = time.perf_counter() + min(0.2, left)
            while (left := deadline - time.perf_counter()) > 0:
                reply = self.wait_reply(left)
                if reply is None:
                    break
                if reply.type == P.FrameType.NACK and reply["refused_type"] == P.FrameType.HELLO:
                    raise RigError(
                        f"{self.spec}: the rig refused host protocol version {P.PROTOCOL_VERSION} "
                        f"(NACK {P.NackReason(reply['reason']).name}); update the firmware or furuta-gym"
                    )
                if reply.type == P.FrameType.HELLO_REPLY:
                    return self._accept_hello(reply)
        v1 = self._probe_v1()
        if v1 is not None:
            raise RigError(
                f"{self.spec}: the rig runs firmware protocol v1{v1}; this host speaks protocol "
                f"{P.PROTOCOL_VERSION}: flash the firmware of this furuta-gym (furuta-gym firmware sketch)"
            )
        c = self.counters
        if c.crc_errors or c.bad_frames or c.garbage_bytes:
            raise RigError(
                f"{self.spec}: no valid reply to HELLO within {self.connect_timeout:g} s, only "
                f"{c.garbage_bytes} unframed bytes, {c.crc_errors} CRC errors and {c.bad_frames} bad "
                f"frames: not a furuta-gym rig, or the wrong baud rate"
            )
        raise RigError(
            f"{self.spec}: no reply to HELLO within {self.connect_timeout:g} s: is the furuta-gym "
            f"firmware running on this device (right port, powered, flashed)?"
        )

    def _probe_v1(self) -> str | None:
        """Ask in protocol v1 framing whether a v1 rig listens: " (firmware X.Y)" if one answers, else None."""
        self.link.write(P.encode_v1(P.FrameType.HELLO, self._next_seq(), b"\x01\x00"))
        deadline, data = time.perf_counter() + 0.2, b""
        while (left := deadline - time.perf_counter()) > 0:
            data += self.link.read(left)
            for type_, _, payload in P.find_v1_frames(data):
                if type_ == P.FrameType.HELLO_REPLY and len(payload) >= 4:
                    fw = payload[2] | payload[3] << 8
                    return f" (firmware {fw >> 8}.{fw & 0xFF})"
        return None

    def _accept_hello(self, reply: P.Frame) -> RigInfo:
        f = reply.fields
        if f["protocol_version"] != P.PROTOCOL_VERSION:
            raise RigError(
                f"{self.spec}: the rig speaks protocol version {f['protocol_version']}, this host "
                f"speaks {P.PROTOCOL_VERSION}; update the firmware or furuta-gym"
            )
        self._seq = (f["next_seq"] - 1) & 0xFFFF
        self.info = RigInfo(self.spec, **{k: f[k] for k in RigInfo.__dataclass_fields__ if k != "spec"})
        self.counters.replies += 1
        return self.info

    # ---------------------------------------------------------------------------- requests
    def poll(self, timeout: float | None = None) -> RigState | None:
        """A STATE without commanding (does not feed the watchdog); None if it did not come."""
        return self._state(self.request(P.FrameType.POLL, timeout))

    def command(self, mV: int, timeout: float | None = None) -> RigState | None:
        """Command the amplifier input [mV] (clamped by the firmware); its STATE (the one echoing its SEQ:
        a late reply to an earlier frame is skipped and counted late), or None."""
        end = time.perf_counter() + (self.reply_timeout if timeout is None else timeout)
        reply = self.request(P.FrameType.COMMAND, timeout, command_mV=int(mV))
        while reply is not None and reply.type == P.FrameType.STATE and reply["echo_seq"] != self._seq:
            self.counters.replies -= 1
            self.counters.late += 1
            reply = self.wait_reply(max(0.0, end - time.perf_counter()))
            if reply is None:
                self.counters.dropped += 1
            else:
                self.counters.replies += 1
                self._note(reply)
        return self._state(reply)

    def _checked(self, type_: P.FrameType, timeout: float | None = None, **fields: int) -> RigState:
        """A request whose refusal or silence is an error (not time-critical: waits at least SETUP_TIMEOUT)."""
        timeout = max(self.reply_timeout, SETUP_TIMEOUT) if timeout is None else timeout
        for _ in range(3):
            reply = self.request(type_, timeout, **fields)
            if reply is not None:
                return self._accepted(type_, reply)
        raise RigError(f"{self.spec}: no reply to {type_.name} (3 tries)")

    def _accepted(self, type_: P.FrameType, reply: P.Frame) -> RigState:
        """The STATE answering a `type_` request; RigError if the rig refused it (NACK) or answered otherwise."""
        if reply.type == P.FrameType.NACK:
            reason = P.NackReason(reply["reason"]).name
            faults: Any = None
            if reason == "FAULTED":  # the latched faults as they are now (the last STATE may predate them)
                now = self.poll(max(self.reply_timeout, SETUP_TIMEOUT))
                faults = fault_names(now.faults) if now is not None else "unknown (no STATE)"
            hint = (f"; latched faults {faults}, send CLEAR_FAULT first" if reason == "FAULTED" else "") or (
                f": {_NACK_HINTS[reason]}" if reason in _NACK_HINTS else ""
            )
            raise RigError(f"{self.spec}: the rig refused {type_.name} ({reason}{hint})")
        state = self._state(reply)
        if state is None:
            raise RigError(f"{self.spec}: unexpected {reply.type.name} in reply to {type_.name}")
        return state

    def enable(self) -> RigState:
        """Enable the output (RigError if refused: a latched fault, or the arm beyond its limit).

        The firmware's watchdog starts with the ENABLE, so a lost reply is not waited for long: after
        reply_timeout a POLL asks whether the ENABLE took (a second ENABLE only if it did not), and the
        caller's first COMMAND can follow well within the watchdog.
        """
        for _ in range(3):
            reply = self.request(P.FrameType.ENABLE, self.reply_timeout)
            if reply is not None:
                return self._accepted(P.FrameType.ENABLE, reply)
            state = self.poll(self.reply_timeout)
            if state is not None and state.enabled:
                return state
        self.disable()  # an ENABLE may have taken unseen: leave the output off, not to the watchdog alone
        raise RigError(f"{self.spec}: no reply to ENABLE (3 tries, each followed by a POLL); DISABLE sent")

    def disable(self, tries: int = 3, stop_wait: float = STOP_WAIT) -> bool:
        """Disable the output (always accepted; a moving arm is braked to standstill first); True once a STATE
        shows DISABLED or FAULT, waiting up to `stop_wait` [s] for a quick stop. Never raises on a link error."""
        for _ in range(tries):
            try:
                state = self._state(self.request(P.FrameType.DISABLE))
            except (OSError, ValueError):
                continue
            if state is None or state.enabled:
                continue
            end, unanswered = time.perf_counter() + stop_wait, 0
            while state.stopping and time.perf_counter() < end and unanswered < 20:
                try:
                    now = self.poll(max(self.reply_timeout, 0.01))
                except (OSError, ValueError):
                    return False
                unanswered = 0 if now is not None else unanswered + 1
                state = now or state
            return not state.stopping
        return False

    def clear_fault(self) -> RigState:
        return self._checked(P.FrameType.CLEAR_FAULT)

    def zero(self) -> RigState:
        """Zero both encoder counts (only while disabled, never beyond the arm limit): homes the rig."""
        return self._checked(P.FrameType.ZERO)

    home = zero

    def check_polarity(self, timeout: float = 2.0) -> RigState:
        """Run the firmware's polarity check (the first ENABLE since power-up: a small command must move the
        arm forwards) if it has not passed, and disable again; RigError naming a POLARITY or ENCODER fault."""
        state = self.poll(max(self.reply_timeout, SETUP_TIMEOUT))
        if state is not None and state.polarity_ok:
            return state
        state = self._checked(P.FrameType.ENABLE)  # the watchdog waits for the check's end: no hurry here
        end = time.perf_counter() + timeout
        while state.enabled and state.probing and time.perf_counter() < end:
            state = self.poll(max(self.reply_timeout, 0.01)) or state
        self.disable()
        if state.faulted or not state.polarity_ok:
            now = self.poll(max(self.reply_timeout, SETUP_TIMEOUT)) or state
            raise RigError(
                f"{self.spec}: the polarity check failed (faults {fault_names(now.faults)}): a small positive "
                "command must turn the arm counter-clockwise seen from above with theta counting up; check the "
                "motor leads and the encoder direction (THETA_REVERSE), then clear the fault"
            )
        return state

    # ---------------------------------------------------------------------------- on-board control
    def check_controller(self, **ctrl_id: int) -> dict[str, Any]:
        """CTRL_CHECK: ask the board whether its controller is the one described (`CTRL_ID_FIELDS`: period_us,
        theta_cpr, alpha_cpr, weights_bytes, weights_crc32) and let it run its self-test; the CTRL_INFO
        fields if it passed, else `ControllerRefused` naming the reason and both sides' values."""
        if set(ctrl_id) != set(CTRL_ID_FIELDS):
            raise ValueError(f"check_controller takes {list(CTRL_ID_FIELDS)}, got {sorted(ctrl_id)}")
        reply = None
        for _ in range(3):
            reply = self.request(P.FrameType.CTRL_CHECK, max(self.reply_timeout, SETUP_TIMEOUT), **ctrl_id)
            if reply is not None:
                break
        if reply is None:
            raise RigError(f"{self.spec}: no reply to CTRL_CHECK (3 tries)")
        if reply.type == P.FrameType.NACK:
            raise RigError(f"{self.spec}: the rig refused CTRL_CHECK ({P.NackReason(reply['reason']).name})")
        if reply.type != P.FrameType.CTRL_INFO:
            raise RigError(f"{self.spec}: unexpected {reply.type.name} in reply to CTRL_CHECK")
        info = dict(reply.fields)
        if info["verdict"] == 0:
            return info
        reason = P.NackReason(info["verdict"]).name
        board = {k: info[k] for k in CTRL_ID_FIELDS}
        detail = {
            "NO_CONTROLLER": "the firmware holds no on-board controller (build it with the exported module linked)",
            "CTRL_TOO_BIG": f"weights of {ctrl_id['weights_bytes']} bytes (the board's controller: "
            f"{info['weights_bytes']}) exceed the board's controller buffer of {info['capacity_bytes']} bytes",
            "CTRL_PERIOD": f"period {ctrl_id['period_us']} us; the board's controller runs at {info['period_us']} us, "
            "which must be the host's and a whole number of firmware ticks",
            "CTRL_RESOLUTION": f"encoders of {ctrl_id['theta_cpr']}/{ctrl_id['alpha_cpr']} counts/rev expected; the "
            f"board has {self.info.theta_cpr if self.info else '?'}/{self.info.alpha_cpr if self.info else '?'} "
            f"(its controller expects {info['theta_cpr']}/{info['alpha_cpr']})",
            "CTRL_WEIGHTS": f"weights {ctrl_id['weights_bytes']} bytes CRC-32 {ctrl_id['weights_crc32']:#010x}; the "
            f"board's controller is another: {info['weights_bytes']} bytes CRC-32 {info['weights_crc32']:#010x}",
            "CTRL_SELFTEST": f"the board's self-test error is {info['selftest_error']:.3g} (at most 1e-5 passes)",
        }.get(reason, "")
        raise ControllerRefused(
            f"{self.spec}: the rig refused the controller ({reason}: {detail})", reason, board | info
        )

    def load_controller(self, blob: bytes, window: int = LOAD_WINDOW, tries: int = 20) -> dict[str, Any]:
        """Load a controller blob (`furuta_gym.rl.export_c.controller_blob`) into the board's buffer:
        CTRL_LOAD_BEGIN, the chunks (`window` ahead of the bytes the board has ACKed, resent from there when
        an ACK does not come), CTRL_LOAD_END with the blob's CRC-32. Returns the board's CTRL_INFO for the loaded
        controller (verdict 0: its self-test passed); `ControllerRefused` naming the reason otherwise (a load
        while enabled or while the controller runs, a blob larger than the buffer, another period or
        resolution than the board's, a bad CRC, a failed self-test, a blob it cannot evaluate)."""
        import zlib

        blob = bytes(blob)
        if not blob:
            raise ValueError("load_controller needs a non-empty blob")
        if not (isinstance(window, int) and 1 <= window <= 6):
            raise ValueError(f"window must be 1..6 chunks (the board's reply queue), got {window!r}")
        timeout = max(self.reply_timeout, SETUP_TIMEOUT)
        n, crc = len(blob), zlib.crc32(blob) & 0xFFFFFFFF
        ack = self._load_request(P.FrameType.CTRL_LOAD_BEGIN, n, timeout, tries, total_bytes=n)
        acked, stalls = ack["received"], 0
        while acked < n:
            offsets = range(acked, min(n, acked + window * P.CHUNK_DATA), P.CHUNK_DATA)
            self._take_pending()
            for off in offsets:
                self._write(P.FrameType.CTRL_LOAD_CHUNK, offset=off, data=blob[off : off + P.CHUNK_DATA])
            before = acked
            for _ in offsets:
                reply = self.wait_reply(timeout if acked == before else self.reply_timeout)
                if reply is None:
                    break
                self.counters.replies += 1
                self._note(reply)
                if reply.type == P.FrameType.NACK:
                    self._refuse_load(reply, n)
                if reply.type == P.FrameType.CTRL_LOAD_ACK:
                    acked = max(acked, reply["received"])
            stalls = 0 if acked > before else stalls + 1
            if stalls >= tries:
                raise RigError(f"{self.spec}: the controller load stalled at byte {acked} of {n} ({tries} tries)")
        info = self._load_request(P.FrameType.CTRL_LOAD_END, n, timeout, tries, crc32=crc)
        if info["verdict"] != 0:
            reason = P.NackReason(info["verdict"]).name
            detail = {
                "CTRL_PERIOD": f"the blob's period is not the board's {info['period_us']} us",
                "CTRL_RESOLUTION": f"the blob's encoder resolution is not the board's {info['theta_cpr']}/"
                f"{info['alpha_cpr']} counts/rev",
                "CTRL_CRC": f"the board's CRC-32 of the {n} bytes is not {crc:#010x} (corrupted in transit)",
                "CTRL_SELFTEST": f"the board's self-test error is {info['selftest_error']:.3g} (at most 1e-5 passes)",
                "CTRL_FORMAT": "the board cannot evaluate this blob (not an MLP blob of this firmware's format)",
            }.get(reason, "")
            raise ControllerRefused(
                f"{self.spec}: the rig refused the controller load ({reason}: {detail})", reason, info
            )
        return info

    def _load_request(self, type_: P.FrameType, n: int, timeout: float, tries: int, **fields: int) -> dict[str, Any]:
        """BEGIN (its LOAD_ACK) or END (its CTRL_INFO) of a load, resent on silence; a NACK is refused by name."""
        want = P.FrameType.CTRL_LOAD_ACK if type_ == P.FrameType.CTRL_LOAD_BEGIN else P.FrameType.CTRL_INFO
        for _ in range(tries):
            reply = self.request(type_, timeout, **fields)
            if reply is None:
                continue
            if reply.type == P.FrameType.NACK:
                self._refuse_load(reply, n)
            if reply.type == want:
                return dict(reply.fields)
        raise RigError(f"{self.spec}: no reply to {type_.name} ({tries} tries)")

    def _refuse_load(self, reply: P.Frame, n: int) -> None:
        reason = P.NackReason(reply["reason"]).name
        detail = {
            "NO_CONTROLLER": "this firmware cannot load controllers (no loader built in)",
            "CTRL_TOO_BIG": f"a blob of {n} bytes exceeds the board's controller buffer",
            "NOT_WHILE_ENABLED": "not while the rig is enabled: disable it first",
            "CTRL_RUNNING": "not while the board's controller runs: stop it first",
            "CTRL_LOAD_ORDER": "the load lost its place (another host or a reset): load again",
        }.get(reason, "")
        raise ControllerRefused(
            f"{self.spec}: the rig refused {P.FrameType(reply['refused_type']).name} ({reason}: {detail})",
            reason,
            dict(reply.fields),
        )

    def run_controller(self, supervision_ms: int) -> RigState:
        """RUN_CONTROLLER: the board's (checked) controller writes the command from its next tick; host silence
        for supervision_ms [ms] (10..1000) then stops the rig (supervision fault)."""
        if not P.SUPERVISION_MIN_MS <= int(supervision_ms) <= P.SUPERVISION_MAX_MS:
            raise ValueError(
                f"supervision_ms must be in {P.SUPERVISION_MIN_MS}..{P.SUPERVISION_MAX_MS}, got {supervision_ms!r}"
            )
        return self._checked(P.FrameType.RUN_CONTROLLER, supervision_ms=int(supervision_ms))

    def stop_controller(self) -> RigState:
        """STOP_CONTROLLER: back to host commands (output 0, still enabled; the watchdog counts from now)."""
        return self._checked(P.FrameType.STOP_CONTROLLER)

    def take_telemetry(self) -> list[tuple[P.Frame, float]]:
        """Read what has arrived without waiting; the TELEMETRY frames not yet taken (and forget them)."""
        self._feed(self.link.read(0.0))
        out, self.telemetry = self.telemetry, []
        return out

    def set_watchdog(self, ms: int) -> RigState:
        """The command timeout [ms] (10..100; only while disabled)."""
        return self._checked(P.FrameType.SET_WATCHDOG, timeout_ms=int(ms))

    def close(self) -> None:
        """Disable (best effort) and close the link."""
        try:
            self.disable()
        finally:
            self.link.close()

    def __enter__(self) -> "Rig":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
