"""The rig wire protocol, version 2 (the normative text is firmware/PROTOCOL.md).

    frame = A5 5A | LEN u8 | TYPE u8 | SEQ u16 | PAYLOAD[LEN] | CRC u32        (little-endian)
    CRC-32C (Castagnoli) over LEN..PAYLOAD; LEN <= 48 and must equal TYPE's payload size.

`encode` builds a frame from named fields, `decode` parses one whole frame, and `Decoder` parses a
byte stream: it hunts for SYNC, counts and drops frames with a bad CRC, an unknown type or a wrong
length (rescanning the bytes after the bad frame's SYNC, so a good frame right behind a truncated one
is kept), and optionally drops replayed sequence numbers. Its behaviour and counters are the same as
the firmware core's parser (fr_frame.c) on the same bytes; tests/test_rig_protocol.py checks that.
"""

from __future__ import annotations

import enum
import re
import struct
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

PROTOCOL_VERSION = 2
SYNC = b"\xa5\x5a"
HEADER_SIZE = 6
CRC_SIZE = 4
MAX_PAYLOAD = 48
MAX_FRAME = HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE
#: The command watchdog [ms]: the firmware's bounds (fr_core.h FR_WATCHDOG_MIN_MS / _MAX_MS) and the hosts' default.
WATCHDOG_MIN_MS, WATCHDOG_MAX_MS, WATCHDOG_MS = 10, 100, 50
#: On-board control: host silence [ms] after which the board stops the rig (supervision fault); longer than
#: the host stalls a loaded VM shows (40-250 ms), as the loop no longer depends on the host.
ONBOARD_SUPERVISION_MS = 500
#: The first firmware version (HELLO_REPLY.firmware_version, major << 8 | minor) with on-board control.
ONBOARD_FIRMWARE = 0x0200


class FrameType(enum.IntEnum):
    # host -> rig
    HELLO = 0x01
    ENABLE = 0x02
    DISABLE = 0x03
    COMMAND = 0x04
    ZERO = 0x05
    SET_WATCHDOG = 0x06
    CLEAR_FAULT = 0x07
    POLL = 0x08
    CTRL_CHECK = 0x09  # the board's verdict on a controller (on-board control)
    RUN_CONTROLLER = 0x0A
    STOP_CONTROLLER = 0x0B
    CTRL_LOAD_BEGIN = 0x0C  # loading a controller blob over the wire
    CTRL_LOAD_CHUNK = 0x0D
    CTRL_LOAD_END = 0x0E
    # rig -> host
    HELLO_REPLY = 0x81
    STATE = 0x82
    FAULT = 0x83
    NACK = 0x84
    CTRL_INFO = 0x85
    TELEMETRY = 0x86
    CTRL_LOAD_ACK = 0x87

    @property
    def from_host(self) -> bool:
        return self < 0x80


HOST_TYPES = frozenset(t for t in FrameType if t.from_host)
RIG_TYPES = frozenset(t for t in FrameType if not t.from_host)


class Mode(enum.IntEnum):
    DISABLED = 0
    ENABLED = 1
    FAULT = 2
    STOPPING = 3  # the quick stop: braking to standstill, then FAULT or DISABLED


class Fault(enum.IntFlag):
    WATCHDOG = 0x01  # no COMMAND for watchdog_ms while enabled
    ARM_LIMIT = 0x02  # |theta| beyond the limit, or its stopping distance would reach it
    SUPERVISION = 0x04  # on-board control: no host frame for supervision_ms
    ENCODER = 0x08  # counts jumped beyond physical speed, froze under a large command, or did not move
    CONFIG = 0x10  # the firmware was initialised with an invalid configuration
    OVERSPEED = 0x20  # |theta speed| beyond the overspeed limit
    POLARITY = 0x40  # the polarity check moved the arm the wrong way
    BRAKE = 0x80  # the quick stop sped the arm up or timed out


class Flag(enum.IntFlag):
    SESSION = 0x01  # a HELLO of this version opened a session
    HOMED = 0x02  # a ZERO was accepted since power-up
    POLARITY_OK = 0x04  # the polarity check passed since power-up
    PROBING = 0x08  # the polarity check is running
    ON_BOARD = 0x10  # the board's controller writes the command


class NackReason(enum.IntEnum):
    FAULTED = 1
    BAD_VALUE = 2
    NOT_WHILE_ENABLED = 3  # enabled or stopping
    VERSION = 4
    ARM_LIMIT = 5
    NO_SESSION = 6  # no HELLO of this protocol version opened a session
    NOT_HOMED = 7  # no ZERO since power-up
    NO_CONTROLLER = 8  # the firmware holds no on-board controller
    CTRL_PERIOD = 9  # the controller's period is not the board's, or not a whole number of ticks
    CTRL_RESOLUTION = 10  # the controller's encoder resolution is not the board's
    CTRL_TOO_BIG = 11  # the controller's weights exceed the board's controller buffer
    CTRL_WEIGHTS = 12  # the weights (size, CRC-32) differ from the board's controller
    CTRL_SELFTEST = 13  # the board's self-test of the controller failed
    CTRL_RUNNING = 14  # COMMAND or CTRL_CHECK while the board's controller runs
    CTRL_NOT_CHECKED = 15  # RUN_CONTROLLER before a passing CTRL_CHECK
    NOT_ENABLED = 16  # RUN_CONTROLLER outside ENABLED (or in the polarity check)
    CTRL_LOAD_ORDER = 17  # a chunk or END with no load in progress, a chunk past the blob, END before its end
    CTRL_CRC = 18  # the loaded blob's CRC-32 is not the one CTRL_LOAD_END names
    CTRL_FORMAT = 19  # the loaded blob is not a controller the firmware evaluates


#: Observation floats in a TELEMETRY frame (fr_frame.h FR_TELEMETRY_OBS).
TELEMETRY_OBS = 7
#: Blob bytes in a CTRL_LOAD_CHUNK (fr_frame.h FR_CHUNK_DATA; the last chunk zero-padded).
CHUNK_DATA = 40
#: RUN_CONTROLLER's supervision timeout [ms]: the firmware's bounds (fr_core.h FR_SUPERVISION_MIN_MS / _MAX_MS).
SUPERVISION_MIN_MS, SUPERVISION_MAX_MS = 10, 1000

# Payload layout of each type: struct format (little-endian) and field names, in wire order.
LAYOUTS: dict[FrameType, tuple[str, tuple[str, ...]]] = {
    FrameType.HELLO: ("<H", ("protocol_version",)),
    FrameType.ENABLE: ("<", ()),
    FrameType.DISABLE: ("<", ()),
    FrameType.COMMAND: ("<h", ("command_mV",)),
    FrameType.ZERO: ("<", ()),
    FrameType.SET_WATCHDOG: ("<H", ("timeout_ms",)),
    FrameType.CLEAR_FAULT: ("<", ()),
    FrameType.POLL: ("<", ()),
    FrameType.CTRL_CHECK: ("<IIIII", ("period_us", "theta_cpr", "alpha_cpr", "weights_bytes", "weights_crc32")),
    FrameType.RUN_CONTROLLER: ("<H", ("supervision_ms",)),
    FrameType.STOP_CONTROLLER: ("<", ()),
    FrameType.CTRL_LOAD_BEGIN: ("<I", ("total_bytes",)),
    FrameType.CTRL_LOAD_CHUNK: ("<I40s", ("offset", "data")),
    FrameType.CTRL_LOAD_END: ("<I", ("crc32",)),
    FrameType.HELLO_REPLY: (
        "<HHIIhiHHHB",
        (
            "protocol_version",
            "firmware_version",
            "theta_cpr",
            "alpha_cpr",
            "cmd_limit_mV",
            "arm_limit_counts",
            "watchdog_ms",
            "tick_us",
            "next_seq",
            "flags",
        ),
    ),
    FrameType.STATE: (
        "<HIiihBBHHHB",
        (
            "echo_seq",
            "t_us",
            "theta_count",
            "alpha_count",
            "applied_mV",
            "mode",
            "faults",
            "crc_errors",
            "bad_frames",
            "stale_frames",
            "flags",
        ),
    ),
    FrameType.FAULT: ("<BI", ("faults", "t_us")),
    FrameType.NACK: ("<BB", ("refused_type", "reason")),
    FrameType.CTRL_INFO: (
        "<BIIIIIIf",
        (
            "verdict",
            "period_us",
            "theta_cpr",
            "alpha_cpr",
            "weights_bytes",
            "weights_crc32",
            "capacity_bytes",
            "selftest_error",
        ),
    ),
    FrameType.TELEMETRY: (
        "<IiihHBBH7f",
        ("t_us", "theta_count", "alpha_count", "applied_mV", "compute_us", "mode", "faults", "ctrl_tick")
        + tuple(f"obs{i}" for i in range(TELEMETRY_OBS)),
    ),
    FrameType.CTRL_LOAD_ACK: ("<II", ("received", "total_bytes")),
}
PAYLOAD_SIZES = {t: struct.calcsize(fmt) for t, (fmt, _) in LAYOUTS.items()}


def _crc16_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        table.append(crc)
    return tuple(table)


def _crc32c_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x82F63B78 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_CRC16_TABLE, _CRC32C_TABLE = _crc16_table(), _crc32c_table()


def crc32c(data: bytes | bytearray) -> int:
    """CRC-32C (Castagnoli: poly 0x1EDC6F41 reflected, init and xorout 0xFFFFFFFF); "123456789" -> 0xE3069283."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc = (crc >> 8) ^ _CRC32C_TABLE[(crc ^ byte) & 0xFF]
    return crc ^ 0xFFFFFFFF


def crc16(data: bytes | bytearray) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0): protocol v1's frame check."""
    crc = 0xFFFF
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC16_TABLE[(crc >> 8) ^ byte]
    return crc


#: Protocol v1 framing (CRC-16 trailer), kept only to refuse a v1 rig or host with a clear error.
V1_CRC_SIZE = 2


def encode_v1(type_: int, seq: int, payload: bytes = b"") -> bytes:
    """A protocol v1 frame (CRC-16/CCITT-FALSE trailer) around `payload`."""
    body = struct.pack("<BBH", len(payload), type_, seq) + bytes(payload)
    return SYNC + body + struct.pack("<H", crc16(body))


def find_v1_frames(data: bytes) -> list[tuple[int, int, bytes]]:
    """(type, seq, payload) of every CRC-16-good protocol v1 frame in `data` (a v1 rig's replies)."""
    out, i = [], data.find(SYNC)
    while 0 <= i <= len(data) - 8:
        n = data[i + 2]
        end = i + HEADER_SIZE + n + V1_CRC_SIZE
        if n <= MAX_PAYLOAD and end <= len(data):
            body = data[i + 2 : end - 2]
            if crc16(body) == data[end - 2] | data[end - 1] << 8:
                out.append((data[i + 3], data[i + 4] | data[i + 5] << 8, bytes(data[i + HEADER_SIZE : end - 2])))
                i = data.find(SYNC, end)
                continue
        i = data.find(SYNC, i + 1)
    return out


def is_v1_hello(b: bytes | bytearray) -> bool:
    """Whether `b` starts with a protocol v1 HELLO of version 1 (what the firmware refuses in v1 framing)."""
    return (
        len(b) >= 10
        and b[:2] == SYNC
        and b[2] == 2
        and b[3] == FrameType.HELLO
        and b[6] | b[7] << 8 == 1
        and crc16(b[2:8]) == b[8] | b[9] << 8
    )


@dataclass(frozen=True)
class Frame:
    """One decoded frame: its type, sequence number and payload fields by name."""

    type: FrameType
    seq: int
    fields: Mapping[str, int] = field(default_factory=dict)

    def __getitem__(self, name: str) -> int:
        return self.fields[name]

    def encode(self) -> bytes:
        return encode(self.type, self.seq, **self.fields)


def _frame_type(type_: Any) -> FrameType:
    try:
        return FrameType(type_)
    except ValueError:
        raise ValueError(f"unknown frame type {type_!r}; known: {[t.name for t in FrameType]}") from None


def encode_raw(type_: int, seq: int, payload: bytes = b"") -> bytes:
    """A frame around `payload` bytes, with no check of type or length against the layouts."""
    if not 0 <= type_ <= 0xFF:
        raise ValueError(f"frame type must be a byte, got {type_!r}")
    if not 0 <= seq <= 0xFFFF:
        raise ValueError(f"seq must be in 0..65535, got {seq!r}")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds the {MAX_PAYLOAD}-byte maximum")
    body = struct.pack("<BBH", len(payload), type_, seq) + bytes(payload)
    return SYNC + body + struct.pack("<I", crc32c(body))


def encode(type_: FrameType | int, seq: int, **fields: Any) -> bytes:
    """A frame of `type_` with its payload fields given by name (see `LAYOUTS`)."""
    t = _frame_type(type_)
    fmt, names = LAYOUTS[t]
    if set(fields) != set(names):
        missing, extra = sorted(set(names) - set(fields)), sorted(set(fields) - set(names))
        raise ValueError(f"{t.name} takes fields {list(names)}; missing {missing}, unexpected {extra}")
    values = [fields[n] for n in names]
    codes = "".join(ch if ch == "s" else ch * int(n or 1) for n, ch in re.findall(r"(\d*)([a-zA-Z])", fmt[1:]))
    for name, value, code in zip(names, values, codes):
        if code == "s":  # a byte string (CTRL_LOAD_CHUNK's data), zero-padded to its size
            if not isinstance(value, (bytes, bytearray)) or len(value) > CHUNK_DATA:
                raise ValueError(f"{t.name}.{name} must be at most {CHUNK_DATA} bytes, got {value!r:.60}")
        elif code == "f":  # a float field (CTRL_INFO, TELEMETRY)
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ValueError(f"{t.name}.{name} must be a number, got {value!r}")
        elif not isinstance(value, int) or isinstance(value, bool):
            raise ValueError(f"{t.name}.{name} must be an int, got {value!r}")
    try:
        payload = struct.pack(fmt, *values)
    except struct.error as exc:
        raise ValueError(f"{t.name} field out of range ({dict(zip(names, values))}): {exc}") from None
    return encode_raw(int(t), seq, payload)


def decode_payload(type_: FrameType | int, payload: bytes) -> dict[str, int]:
    """The named fields of a payload of `type_`; ValueError if its size does not match."""
    t = _frame_type(type_)
    fmt, names = LAYOUTS[t]
    if len(payload) != PAYLOAD_SIZES[t]:
        raise ValueError(f"{t.name} payload must be {PAYLOAD_SIZES[t]} bytes, got {len(payload)}")
    return dict(zip(names, struct.unpack(fmt, payload)))


def decode(frame: bytes) -> Frame:
    """Parse exactly one whole frame; ValueError naming what is wrong otherwise."""
    frame = bytes(frame)
    if len(frame) < HEADER_SIZE + CRC_SIZE:
        raise ValueError(f"a frame has at least {HEADER_SIZE + CRC_SIZE} bytes, got {len(frame)}")
    if frame[:2] != SYNC:
        raise ValueError(f"frame does not start with SYNC a5 5a: {frame[:2].hex(' ')}")
    length = frame[2]
    if length > MAX_PAYLOAD:
        raise ValueError(f"LEN {length} exceeds the {MAX_PAYLOAD}-byte maximum")
    if len(frame) != HEADER_SIZE + length + CRC_SIZE:
        raise ValueError(f"LEN {length} means a {HEADER_SIZE + length + CRC_SIZE}-byte frame, got {len(frame)} bytes")
    crc = struct.unpack_from("<I", frame, HEADER_SIZE + length)[0]
    if crc != crc32c(frame[2 : HEADER_SIZE + length]):
        raise ValueError(
            f"CRC mismatch: frame says {crc:#010x}, bytes give {crc32c(frame[2 : HEADER_SIZE + length]):#010x}"
        )
    t = _frame_type(frame[3])
    seq = struct.unpack_from("<H", frame, 4)[0]
    return Frame(t, seq, decode_payload(t, frame[HEADER_SIZE : HEADER_SIZE + length]))


def seq_newer(seq: int, last: int) -> bool:
    """Whether uint16 `seq` is newer than `last`: int16(seq - last) > 0."""
    return 0 < ((seq - last) & 0xFFFF) < 0x8000


@dataclass
class DecoderCounters:
    frames: int = 0  # good frames (stale ones included)
    crc_errors: int = 0  # complete frames whose CRC did not match
    bad_frames: int = 0  # LEN > 48, unknown or not-accepted type, or LEN not the type's size (CRC good)
    garbage_bytes: int = 0  # bytes skipped while hunting for SYNC
    stale_frames: int = 0  # good frames dropped because their SEQ was not newer (check_seq only)
    v1_hellos: int = 0  # protocol v1 HELLOs (host types accepted only), passed on as `V1_HELLO` frames


class Decoder:
    """Streaming frame decoder with counters; resynchronises after garbage.

    accept: the frame types it passes (default: every type; `RIG_TYPES` on the host side,
        `HOST_TYPES` to mirror the firmware). A good frame of another type counts as a bad frame.
    check_seq: drop (and count as stale) a frame whose SEQ is not newer than the last passed one, except a
        HELLO (passed, the window kept) and a DISABLE (always passed; it moves the window when newer).
        The rig's counter restarts at 0 when it powers up: call `reset_seq()` before each HELLO.
    flush(): call it when the link has been idle (> 2 ms) with `pending` bytes, as the firmware does.
    A decoder of host types only (the firmware's view) also recognises a protocol v1 HELLO of version 1
    (10 bytes, CRC-16) and passes it on as a HELLO frame with protocol_version 1 (`counters.v1_hellos`).
    """

    def __init__(self, accept: Iterable[int] | None = None, check_seq: bool = False) -> None:
        self.accept = frozenset(FrameType(t) for t in (FrameType if accept is None else accept))
        # a decoder of host frames recognises a protocol v1 HELLO, as the firmware's parser does
        self._v1_hello = FrameType.HELLO in self.accept and not (self.accept & RIG_TYPES)
        self.check_seq = check_seq
        self.counters = DecoderCounters()
        self._buf = bytearray()
        self._last_seq: int | None = None

    def reset_seq(self) -> None:
        """Forget the last sequence number (the next frame is accepted whatever its SEQ)."""
        self._last_seq = None

    @property
    def pending(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[Frame]:
        """Parse `data` (appended to any held partial frame); returns the good frames, in order."""
        out: list[Frame] = []
        # The verdict on the held bytes depends only on their prefix, so scanning the whole chunk gives
        # the same frames and counters as the firmware's byte-at-a-time parser.
        self._buf += data
        while self._buf:
            verdict = self._scan()
            if verdict is None:
                break
            if verdict == "garbage_bytes":  # skip to the next SYNC byte candidate at once
                skip = self._buf.find(SYNC[0], 1)
                skip = len(self._buf) if skip < 0 else skip
                self.counters.garbage_bytes += skip
                del self._buf[:skip]
                continue
            if verdict == "v1_hello":
                self.counters.v1_hellos += 1
                out.append(Frame(FrameType.HELLO, self._buf[4] | self._buf[5] << 8, {"protocol_version": 1}))
                del self._buf[:10]
                continue
            if isinstance(verdict, Frame):
                del self._buf[: HEADER_SIZE + PAYLOAD_SIZES[verdict.type] + CRC_SIZE]
                self.counters.frames += 1
                if verdict.type == FrameType.HELLO:  # exempt from the check; does not move the window
                    out.append(verdict)
                    continue
                if self.check_seq and self._last_seq is not None and not seq_newer(verdict.seq, self._last_seq):
                    if verdict.type == FrameType.DISABLE:  # always acted on
                        out.append(verdict)
                        continue
                    self.counters.stale_frames += 1
                    continue
                self._last_seq = verdict.seq
                out.append(verdict)
                continue
            setattr(self.counters, verdict, getattr(self.counters, verdict) + 1)
            del self._buf[0]  # rescan from the byte after this frame's first SYNC byte
        return out

    def flush(self) -> list[Frame]:
        """The link went idle with a partial frame held: count it (`bad_frames` once SYNC was seen,
        else `garbage_bytes`), drop its first byte and scan the rest again; returns the good frames
        that the partial one had swallowed. Same as the firmware's fr_parser_flush."""
        if not self._buf:
            return []
        if len(self._buf) >= 2:
            self.counters.bad_frames += 1
        else:
            self.counters.garbage_bytes += 1
        del self._buf[0]
        return self.feed(b"")

    def _scan(self) -> Frame | str | None:
        """Classify the held bytes: None (need more), a counter name (drop one byte) or a Frame."""
        b, n = self._buf, len(self._buf)
        if b[0] != SYNC[0] or (n >= 2 and b[1] != SYNC[1]):
            return "garbage_bytes"
        if n < 3:
            return None
        if b[2] > MAX_PAYLOAD:
            return "bad_frames"
        if self._v1_hello and is_v1_hello(b):
            return "v1_hello"
        size = HEADER_SIZE + b[2] + CRC_SIZE
        if n < size:
            return None
        if crc32c(b[2 : size - CRC_SIZE]) != int.from_bytes(b[size - CRC_SIZE : size], "little"):
            return "crc_errors"
        t = b[3]
        if t not in self.accept or PAYLOAD_SIZES[FrameType(t)] != b[2]:
            return "bad_frames"
        seq = b[4] | b[5] << 8
        return Frame(FrameType(t), seq, decode_payload(t, bytes(b[HEADER_SIZE : size - CRC_SIZE])))
