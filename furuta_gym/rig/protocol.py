"""The rig wire protocol, version 1 (the normative text is firmware/PROTOCOL.md).

    frame = A5 5A | LEN u8 | TYPE u8 | SEQ u16 | PAYLOAD[LEN] | CRC u16        (little-endian)
    CRC-16/CCITT-FALSE over LEN..PAYLOAD; LEN <= 48 and must equal TYPE's payload size.

`encode` builds a frame from named fields, `decode` parses one whole frame, and `Decoder` parses a
byte stream: it hunts for SYNC, counts and drops frames with a bad CRC, an unknown type or a wrong
length (rescanning the bytes after the bad frame's SYNC, so a good frame right behind a truncated one
is kept), and optionally drops replayed sequence numbers. Its behaviour and counters are the same as
the firmware core's parser (fr_frame.c) on the same bytes; tests/test_rig_protocol.py checks that.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

PROTOCOL_VERSION = 1
SYNC = b"\xa5\x5a"
HEADER_SIZE = 6
CRC_SIZE = 2
MAX_PAYLOAD = 48
MAX_FRAME = HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE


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
    # rig -> host
    HELLO_REPLY = 0x81
    STATE = 0x82
    FAULT = 0x83
    NACK = 0x84

    @property
    def from_host(self) -> bool:
        return self < 0x80


HOST_TYPES = frozenset(t for t in FrameType if t.from_host)
RIG_TYPES = frozenset(t for t in FrameType if not t.from_host)


class Mode(enum.IntEnum):
    DISABLED = 0
    ENABLED = 1
    FAULT = 2


class Fault(enum.IntFlag):
    WATCHDOG = 0x01
    ARM_LIMIT = 0x02
    BAD_COMMAND = 0x04  # reserved
    ENCODER = 0x08  # reserved
    CONFIG = 0x10  # the firmware was initialised with an invalid configuration


class NackReason(enum.IntEnum):
    FAULTED = 1
    BAD_VALUE = 2
    NOT_WHILE_ENABLED = 3
    VERSION = 4
    ARM_LIMIT = 5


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
    FrameType.HELLO_REPLY: (
        "<HHIIhiHHH",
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
        ),
    ),
    FrameType.STATE: (
        "<HIiihBBHHH",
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
        ),
    ),
    FrameType.FAULT: ("<BI", ("faults", "t_us")),
    FrameType.NACK: ("<BB", ("refused_type", "reason")),
}
PAYLOAD_SIZES = {t: struct.calcsize(fmt) for t, (fmt, _) in LAYOUTS.items()}


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0)."""
    crc = 0xFFFF
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[(crc >> 8) ^ byte]
    return crc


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
    return SYNC + body + struct.pack("<H", crc16(body))


def encode(type_: FrameType | int, seq: int, **fields: int) -> bytes:
    """A frame of `type_` with its payload fields given by name (see `LAYOUTS`)."""
    t = _frame_type(type_)
    fmt, names = LAYOUTS[t]
    if set(fields) != set(names):
        missing, extra = sorted(set(names) - set(fields)), sorted(set(fields) - set(names))
        raise ValueError(f"{t.name} takes fields {list(names)}; missing {missing}, unexpected {extra}")
    values = [fields[n] for n in names]
    for name, value in zip(names, values):
        if not isinstance(value, int) or isinstance(value, bool):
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
    crc = struct.unpack_from("<H", frame, HEADER_SIZE + length)[0]
    if crc != crc16(frame[2 : HEADER_SIZE + length]):
        raise ValueError(
            f"CRC mismatch: frame says {crc:#06x}, bytes give {crc16(frame[2 : HEADER_SIZE + length]):#06x}"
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


class Decoder:
    """Streaming frame decoder with counters; resynchronises after garbage.

    accept: the frame types it passes (default: every type; `RIG_TYPES` on the host side,
        `HOST_TYPES` to mirror the firmware). A good frame of another type counts as a bad frame.
    check_seq: drop (and count as stale) a frame whose SEQ is not newer than the last passed one.
        The rig's counter restarts at 0 when it powers up: call `reset_seq()` before each HELLO.
    flush(): call it when the link has been idle (> 2 ms) with `pending` bytes, as the firmware does.
    """

    def __init__(self, accept: Iterable[int] | None = None, check_seq: bool = False) -> None:
        self.accept = frozenset(FrameType(t) for t in (FrameType if accept is None else accept))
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
            if isinstance(verdict, Frame):
                del self._buf[: HEADER_SIZE + PAYLOAD_SIZES[verdict.type] + CRC_SIZE]
                self.counters.frames += 1
                if self.check_seq and self._last_seq is not None and not seq_newer(verdict.seq, self._last_seq):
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
        size = HEADER_SIZE + b[2] + CRC_SIZE
        if n < size:
            return None
        if crc16(b[2 : size - 2]) != b[size - 2] | b[size - 1] << 8:
            return "crc_errors"
        t = b[3]
        if t not in self.accept or PAYLOAD_SIZES[FrameType(t)] != b[2]:
            return "bad_frames"
        seq = b[4] | b[5] << 8
        return Frame(FrameType(t), seq, decode_payload(t, bytes(b[HEADER_SIZE : size - 2])))
