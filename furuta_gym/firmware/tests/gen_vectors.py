"""Shared protocol test vectors: writes vectors.json (from furuta_gym.rig.protocol, then frozen) and
vectors.h (from vectors.json, for the C unit tests).

    python firmware/tests/gen_vectors.py          # rewrite vectors.h from vectors.json
    python firmware/tests/gen_vectors.py --json   # also regenerate vectors.json (review the diff!)

vectors.json is the reference both sides are checked against; regenerate it only on a protocol change.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
JSON_PATH, HEADER_PATH = HERE / "vectors.json", HERE / "vectors.h"

GOOD = [  # name, type, seq, fields
    ("hello", "HELLO", 0, {"protocol_version": 2}),
    ("hello_v3", "HELLO", 7, {"protocol_version": 3}),
    ("enable", "ENABLE", 1, {}),
    ("disable_seq_max", "DISABLE", 0xFFFF, {}),
    ("command_pos", "COMMAND", 2, {"command_mV": 1234}),
    ("command_neg", "COMMAND", 0x8000, {"command_mV": -10000}),
    ("command_min", "COMMAND", 0x1234, {"command_mV": -32768}),
    ("zero", "ZERO", 3, {}),
    ("set_watchdog", "SET_WATCHDOG", 4, {"timeout_ms": 50}),
    ("clear_fault", "CLEAR_FAULT", 5, {}),
    ("poll", "POLL", 6, {}),
    ("hello_reply", "HELLO_REPLY", 0, {"protocol_version": 2, "firmware_version": 0x0200, "theta_cpr": 4096,
                                        "alpha_cpr": 8192, "cmd_limit_mV": 10000, "arm_limit_counts": 2560,
                                        "watchdog_ms": 50, "tick_us": 1000, "next_seq": 43, "flags": 3}),
    ("state", "STATE", 513, {"echo_seq": 42, "t_us": 0xDEADBEEF, "theta_count": -123456, "alpha_count": 2048,
                             "applied_mV": -2500, "mode": 1, "faults": 0, "crc_errors": 3, "bad_frames": 65535,
                             "stale_frames": 1, "flags": 7}),
    ("state_fault", "STATE", 0xFFFF, {"echo_seq": 0, "t_us": 1, "theta_count": -2147483648,
                                      "alpha_count": 2147483647, "applied_mV": 0, "mode": 3, "faults": 0xA3,
                                      "crc_errors": 0, "bad_frames": 0, "stale_frames": 0, "flags": 0}),
    ("fault", "FAULT", 9, {"faults": 1, "t_us": 52000}),
    ("nack", "NACK", 10, {"refused_type": 2, "reason": 1}),
    ("ctrl_load_begin", "CTRL_LOAD_BEGIN", 11, {"total_bytes": 70532}),
    ("ctrl_load_end", "CTRL_LOAD_END", 12, {"crc32": 0xCBF43926}),
    ("ctrl_load_ack", "CTRL_LOAD_ACK", 13, {"received": 40, "total_bytes": 0xFFFFFFFF}),
]


def _streams(P) -> list[dict]:
    cmd = P.encode(P.FrameType.COMMAND, 20, command_mV=500)
    poll = P.encode(P.FrameType.POLL, 21)
    flipped = bytearray(cmd)
    flipped[-1] ^= 0x10
    v1_hello = P.encode_v1(P.FrameType.HELLO, 9, b"\x01\x00")
    v1_hello_v2 = P.encode_v1(P.FrameType.HELLO, 9, b"\x02\x00")  # a v1 frame of another version: not recognised
    audit_cut = bytes.fromhex("a55a0204da02a5a55aa5")  # a cut COMMAND that CRC-16 took as -10000 mV
    bad_len = P.encode_raw(P.FrameType.COMMAND, 22, b"\x01\x02\x03")
    unknown = P.encode_raw(0x09, 23, b"")
    too_long = bytes([0xA5, 0x5A, 49, 0x04, 0, 0])
    state = P.encode(P.FrameType.STATE, 5, **GOOD[12][3])
    out = [
        ("garbage_then_frame", "host", b"\x00\xff\xa5\x11\x5a" + cmd, ),
        ("flipped_crc_then_frame", "host", bytes(flipped) + poll),
        ("truncated_then_frame", "host", cmd[:5] + poll),
        ("len_mismatch", "host", bad_len + poll),
        ("unknown_type", "host", unknown + poll),
        ("len_too_long", "host", too_long + poll),
        ("longest_frame_bad_crc_then_frame", "host", bytes([0xA5, 0x5A, 48, 0x04, 1, 0]) + bytes(range(50)) + poll),
        ("rig_type_to_host_parser", "host", state + poll),
        ("host_parser_rig_stream", "rig", cmd + state),
        ("two_frames_split_anywhere", "all", cmd + state),
        ("bogus_header_swallows_frame+flush", "host", bytes([0xA5, 0x5A, 0x30, 0x04, 0, 0]) + poll),
        ("truncated_at_end+flush", "host", cmd[:7]),
        ("lone_sync_byte+flush", "host", poll + b"\xa5"),
        ("v1_hello_then_frame", "host", v1_hello + poll),
        ("v1_hello_other_version+flush", "host", v1_hello_v2 + poll),
        ("v1_hello_to_rig_parser", "rig", v1_hello + state),
        ("audit_cut_command+flush", "host", audit_cut + poll),
    ]
    streams = []
    for name, accept, data in out:
        types = {"host": P.HOST_TYPES, "rig": P.RIG_TYPES, "all": None}[accept]
        d = P.Decoder(accept=types)
        frames = d.feed(data)
        if name.endswith("+flush"):
            frames += d.flush()
        c = d.counters
        streams.append({"name": name, "accept": accept, "hex": data.hex(), "flush": name.endswith("+flush"),
                        "frames": [[int(f.type), f.seq] for f in frames], "crc_errors": c.crc_errors,
                        "bad_frames": c.bad_frames, "garbage_bytes": c.garbage_bytes, "v1_hellos": c.v1_hellos})
    return streams


def make_json() -> dict:
    from furuta_gym.rig import protocol as P

    good = [{"name": n, "type": int(P.FrameType[t]), "type_name": t, "seq": s, "fields": f,
             "hex": P.encode(P.FrameType[t], s, **f).hex()} for n, t, s, f in GOOD]
    return {"protocol_version": P.PROTOCOL_VERSION,
            "crc32c": [{"data_hex": b"123456789".hex(), "crc": 0xE3069283}, {"data_hex": "", "crc": 0},
                       {"data_hex": "00" * 32, "crc": 0x8A9136AA}, {"data_hex": "ff" * 32, "crc": 0x62A8AB43}],
            "crc16": [{"data_hex": b"123456789".hex(), "crc": 0x29B1}, {"data_hex": "", "crc": 0xFFFF}],
            "frames": good, "streams": _streams(P)}


def _bytes_c(hexstr: str) -> str:
    data = bytes.fromhex(hexstr)
    return "{" + ", ".join(f"0x{b:02x}" for b in data) + "}" if data else "{0}"


def make_header(vectors: dict) -> str:
    accept = {"host": "FR_ACCEPT_HOST", "rig": "FR_ACCEPT_RIG", "all": "FR_ACCEPT_HOST | FR_ACCEPT_RIG"}
    lines = ["/* Generated by gen_vectors.py from vectors.json: do not edit. */",
             "#ifndef FR_VECTORS_H", "#define FR_VECTORS_H", "#include <stddef.h>", "#include <stdint.h>",
             '#include "fr_frame.h"', "",
             "typedef struct { const char *name; uint8_t data[32]; size_t n; uint32_t crc; } fr_crc_vector;",
             "typedef struct { const char *name; uint8_t type; uint16_t seq; uint8_t frame[FR_MAX_FRAME]; size_t n;",
             "                 int64_t fields[12]; size_t n_fields; } fr_frame_vector;",
             "typedef struct { const char *name; unsigned accept; const uint8_t *data; size_t n;",
             "                 size_t n_frames; uint8_t types[8]; uint16_t seqs[8];",
             "                 uint32_t crc_errors, bad_frames, garbage_bytes, v1_hellos; int flush; } fr_stream_vector;", ""]
    for key, name in (("crc32c", "FR_CRC32C_VECTORS"), ("crc16", "FR_CRC16_VECTORS")):
        crcs = [f'    {{"{c["data_hex"][:16] or "empty"}", {_bytes_c(c["data_hex"])}, {len(c["data_hex"]) // 2}, '
                f'0x{c["crc"]:08x}u}},' for c in vectors[key]]
        lines += [f"static const fr_crc_vector {name}[] = {{", *crcs, "};", ""]
    frames = []
    for v in vectors["frames"]:
        vals = list(v["fields"].values())
        fields = "{" + ", ".join(f"{x}LL" if x != -2147483648 else "-2147483647LL - 1" for x in vals) + "}" if vals else "{0}"
        frames.append(f'    {{"{v["name"]}", 0x{v["type"]:02x}, {v["seq"]}, {_bytes_c(v["hex"])}, {len(v["hex"]) // 2}, '
                      f'{fields}, {len(vals)}}},')
    lines += ["static const fr_frame_vector FR_FRAME_VECTORS[] = {", *frames, "};", ""]
    streams = []
    for i, s in enumerate(vectors["streams"]):
        lines.append(f"static const uint8_t FR_STREAM_{i}[] = {_bytes_c(s['hex'])};")
        types = "{" + ", ".join(f"0x{t:02x}" for t, _ in s["frames"]) + "}" if s["frames"] else "{0}"
        seqs = "{" + ", ".join(str(q) for _, q in s["frames"]) + "}" if s["frames"] else "{0}"
        streams.append(f'    {{"{s["name"]}", {accept[s["accept"]]}, FR_STREAM_{i}, sizeof FR_STREAM_{i}, '
                       f'{len(s["frames"])}, {types}, {seqs}, {s["crc_errors"]}, {s["bad_frames"]}, {s["garbage_bytes"]}, '
                       f'{s["v1_hellos"]}, {int(s["flush"])}}},')
    lines += ["", "static const fr_stream_vector FR_STREAM_VECTORS[] = {", *streams, "};", "",
              "#endif /* FR_VECTORS_H */", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    if "--json" in sys.argv[1:]:
        JSON_PATH.write_text(json.dumps(make_json(), indent=1) + "\n")
    HEADER_PATH.write_text(make_header(json.loads(JSON_PATH.read_text())))
