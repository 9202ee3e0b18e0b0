"""The rig wire protocol's Python side: codec, streaming Decoder, shared vectors (firmware/tests/vectors.json)."""

from __future__ import annotations

import binascii
import json
import random
from pathlib import Path

import pytest

from furuta_gym.rig import protocol as P

VECTORS = json.loads((Path(P.__file__).resolve().parents[1] / "firmware" / "tests" / "vectors.json").read_text())
ACCEPT = {"host": P.HOST_TYPES, "rig": P.RIG_TYPES, "all": None}


def _crc32c_bitwise(data: bytes) -> int:
    """CRC-32C one bit at a time from its definition (reflected poly 0x82F63B78), independent of the tables."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0x82F63B78 & -(crc & 1))
    return crc ^ 0xFFFFFFFF


def test_crc_check_values_and_independent_implementations():
    # "123456789" and RFC 3720's (iSCSI) 32 zero and 32 0xFF bytes
    assert [v["crc"] for v in VECTORS["crc32c"]] == [0xE3069283, 0, 0x8A9136AA, 0x62A8AB43]
    for v in VECTORS["crc32c"]:
        assert P.crc32c(bytes.fromhex(v["data_hex"])) == v["crc"]
    for v in VECTORS["crc16"]:
        assert P.crc16(bytes.fromhex(v["data_hex"])) == v["crc"]
    rng = random.Random(1)
    for _ in range(200):  # binascii.crc_hqx is CRC-16/XMODEM's poly; with init 0xFFFF it is CCITT-FALSE
        data = rng.randbytes(rng.randrange(0, 60))
        assert P.crc16(data) == binascii.crc_hqx(data, 0xFFFF)
        assert P.crc32c(data) == _crc32c_bitwise(data)


def test_layouts_match_payload_sizes_and_the_48_byte_limit():
    assert P.PROTOCOL_VERSION == VECTORS["protocol_version"] == 2
    assert set(P.LAYOUTS) == set(P.FrameType)
    assert P.PAYLOAD_SIZES[P.FrameType.STATE] == 25 and P.PAYLOAD_SIZES[P.FrameType.HELLO_REPLY] == 25
    assert max(P.PAYLOAD_SIZES.values()) <= P.MAX_PAYLOAD


@pytest.mark.parametrize("v", VECTORS["frames"], ids=lambda v: v["name"])
def test_frame_vectors_encode_and_decode(v):
    frame = bytes.fromhex(v["hex"])
    assert P.encode(v["type"], v["seq"], **v["fields"]) == frame
    f = P.decode(frame)
    assert (f.type, f.seq, dict(f.fields)) == (P.FrameType[v["type_name"]], v["seq"], v["fields"])
    assert f.encode() == frame
    assert P.Decoder().feed(frame) == [f]


@pytest.mark.parametrize("v", VECTORS["streams"], ids=lambda v: v["name"])
def test_stream_vectors_in_any_chunking(v):
    data = bytes.fromhex(v["hex"])
    for chunk in range(1, len(data) + 1):
        d = P.Decoder(accept=ACCEPT[v["accept"]])
        frames = [f for i in range(0, len(data), chunk) for f in d.feed(data[i : i + chunk])]
        if v["flush"]:
            frames += d.flush()
        assert [[int(f.type), f.seq] for f in frames] == v["frames"]
        c = d.counters
        assert (c.crc_errors, c.bad_frames, c.garbage_bytes, c.frames + c.v1_hellos, c.v1_hellos) == (
            v["crc_errors"],
            v["bad_frames"],
            v["garbage_bytes"],
            len(v["frames"]),
            v["v1_hellos"],
        ), chunk


@pytest.mark.parametrize(
    "frame, message",
    [
        (b"\xa5\x5a\x00", "at least 10 bytes"),
        (b"\xa5\x5b\x00\x08\x00\x00\x00\x00\x00\x00", "SYNC"),
        (bytes([0xA5, 0x5A, 49, 4, 0, 0]) + bytes(53), "LEN 49"),
        (P.encode(P.FrameType.POLL, 1) + b"\x00", "11 bytes"),
        (P.encode(P.FrameType.POLL, 1)[:-1] + b"\x00", "CRC mismatch"),
        (P.encode_raw(0x0F, 1), "unknown frame type 15"),
        (P.encode_raw(P.FrameType.COMMAND, 1, b"\x01"), "COMMAND payload must be 2 bytes, got 1"),
    ],
)
def test_decode_names_what_is_wrong(frame, message):
    with pytest.raises(ValueError, match=message):
        P.decode(frame)


@pytest.mark.parametrize(
    "args, fields, message",
    [
        ((P.FrameType.COMMAND, 1), {}, r"missing \['command_mV'\]"),
        ((P.FrameType.POLL, 1), {"x": 1}, r"unexpected \['x'\]"),
        ((P.FrameType.COMMAND, 1), {"command_mV": 40000}, "out of range"),
        ((P.FrameType.COMMAND, 1), {"command_mV": 1.5}, "must be an int"),
        ((P.FrameType.COMMAND, 70000), {"command_mV": 1}, "seq must be in 0..65535"),
        ((0x42, 1), {}, "unknown frame type"),
    ],
)
def test_encode_names_what_is_wrong(args, fields, message):
    with pytest.raises(ValueError, match=message):
        P.encode(*args, **fields)


def test_seq_newer_is_an_int16_window_that_wraps():
    assert P.seq_newer(1, 0) and P.seq_newer(0, 0xFFFF) and P.seq_newer(0x7FFF, 0)
    assert not P.seq_newer(0, 0) and not P.seq_newer(0, 1) and not P.seq_newer(0x8000, 0)


def _good_frame(rng: random.Random, seq: int) -> bytes:
    kind = rng.randrange(3)
    if kind == 0:
        return P.encode(
            P.FrameType.STATE,
            seq,
            echo_seq=rng.randrange(65536),
            t_us=rng.randrange(2**32),
            theta_count=rng.randrange(-(2**31), 2**31),
            alpha_count=rng.randrange(-(2**31), 2**31),
            applied_mV=rng.randrange(-10000, 10001),
            mode=rng.randrange(4),
            faults=rng.randrange(256),
            crc_errors=0,
            bad_frames=0,
            stale_frames=0,
            flags=rng.randrange(16),
        )
    if kind == 1:
        return P.encode(P.FrameType.FAULT, seq, faults=rng.randrange(1, 4), t_us=rng.randrange(2**32))
    return P.encode(P.FrameType.NACK, seq, refused_type=2, reason=rng.randrange(1, 6))


def _injection(rng: random.Random, kind: int, seq: int, last_seq: int, next_frame: bytes) -> tuple[bytes, str]:
    """One bad thing on the link, and the counter it must raise."""
    if kind == 0:
        junk = rng.randbytes(rng.randrange(1, 120))
        if rng.random() < 0.5:  # a bogus header (LEN 0..63) from line noise
            junk = P.SYNC + bytes([rng.randrange(64)]) + junk
        return junk, "any"
    if kind == 3:  # a replay: a whole, CRC-good frame with an old SEQ
        return _good_frame(rng, (last_seq - rng.randrange(0, 32768)) & 0xFFFF), "stale_frames"
    frame = bytearray(_good_frame(rng, seq))
    if kind == 1:  # truncated; bytes cut that equal the next frame's first bytes leave the frame whole
        n = rng.randrange(1, len(frame))
        while len(frame) - n <= 2 and next_frame.startswith(bytes(frame[n:])):
            n -= 1
        return bytes(frame[:n]), "any"
    i = rng.randrange(2, len(frame))  # one flipped bit after SYNC: LEN, TYPE, SEQ, payload or CRC
    frame[i] ^= 1 << rng.randrange(8)
    return bytes(frame), "any"


def test_decoder_fuzz_drops_and_counts_bad_input_and_recovers():
    """5000 seeded injections of random bytes, truncated frames, flipped bits and replayed SEQs, each
    followed by a good frame: no injected frame comes out, every injection is counted, and the good frame
    comes out (at once, or at the flush after an idle link when a bogus header held it)."""
    rng = random.Random(20261215)
    d = P.Decoder(accept=P.RIG_TYPES, check_seq=True)
    seq, held = 0, 0
    for i in range(5000):
        kind = i % 4
        good = _good_frame(rng, (seq + 1) & 0xFFFF)
        junk, counter = _injection(rng, kind, seq, seq, good)
        before = dict(vars(d.counters))
        out = d.feed(junk)
        assert out == [], (i, kind, junk.hex())
        seq = (seq + 1) & 0xFFFF
        out = d.feed(good)
        flushes = 0
        while not out and d.pending and flushes < 10:
            out, flushes = d.flush(), flushes + 1
        held += flushes > 0
        assert out == [P.decode(good)], (i, kind, junk.hex())
        after = vars(d.counters)
        if counter == "stale_frames":
            assert after["stale_frames"] == before["stale_frames"] + 1
        else:
            bad = ("crc_errors", "bad_frames", "garbage_bytes")
            assert sum(after[k] for k in bad) > sum(before[k] for k in bad), (i, kind, junk.hex())
    assert d.counters.stale_frames == 1250
    assert 0 < held < 500


def test_decoder_results_do_not_depend_on_how_the_stream_is_cut():
    rng = random.Random(7)
    stream = b"".join(
        rng.choice(
            [_good_frame(rng, k), rng.randbytes(rng.randrange(1, 30)), _good_frame(rng, k)[: rng.randrange(1, 20)]]
        )
        for k in range(400)
    )
    reference = P.Decoder()
    frames = reference.feed(stream)
    assert len(frames) > 100
    for trial in range(5):
        d, got, i = P.Decoder(), [], 0
        while i < len(stream):
            n = rng.randrange(1, 80) if trial else 1
            got += d.feed(stream[i : i + n])
            i += n
        assert got == frames and vars(d.counters) == vars(reference.counters)


def test_decoder_accept_and_reset_seq():
    state = P.encode(P.FrameType.FAULT, 5, faults=1, t_us=0)
    host = P.Decoder(accept=P.HOST_TYPES)
    assert host.feed(state) == [] and host.counters.bad_frames == 1
    d = P.Decoder(check_seq=True)
    assert len(d.feed(state)) == 1 and d.feed(state) == [] and d.counters.stale_frames == 1
    d.reset_seq()
    assert len(d.feed(state)) == 1
    with pytest.raises(ValueError):
        P.Decoder(accept=[0x42])


def test_every_one_and_two_bit_error_and_random_three_to_five_bit_errors_are_detected():
    """CRC-32C's Hamming distance is 6 at these lengths (Koopman): every error of 1..5 bits in a frame is
    detected. Exhaustive for 1 and 2 bits in the longest and the shortest host frame, 20000 random 3..5
    bit errors in a STATE."""
    rng = random.Random(5)
    state = P.encode(P.FrameType.STATE, 7, **{k: v for k, v in VECTORS["frames"][12]["fields"].items()})
    for frame in (state, P.encode(P.FrameType.POLL, 3)):
        body, crc = frame[2:-4], int.from_bytes(frame[-4:], "little")
        bits = 8 * (len(frame) - 2)

        def ok(flips: tuple[int, ...], frame: bytes = frame) -> bool:
            b = bytearray(frame[2:])
            for f in flips:
                b[f // 8] ^= 1 << (f % 8)
            return P.crc32c(bytes(b[:-4])) == int.from_bytes(b[-4:], "little")

        assert P.crc32c(body) == crc
        assert not any(ok((i,)) for i in range(bits))
        assert not any(ok((i, j)) for i in range(bits) for j in range(i + 1, bits))
    bits = 8 * (len(state) - 2)
    for _ in range(20000):
        flips = tuple(rng.sample(range(bits), rng.randrange(3, 6)))
        b = bytearray(state[2:])
        for f in flips:
            b[f // 8] ^= 1 << (f % 8)
        assert P.crc32c(bytes(b[:-4])) != int.from_bytes(b[-4:], "little")
