"""Loading the shipped policy's controller blob over the wire into a virtual rig (CTRL_LOAD_*), over a pty
in real time: clean, and with `--corrupt` of the frames corrupted both ways (one bit flipped: the host's
frames, `CorruptingTransport`, and the rig's transmitted chunks, `corrupt_tx`).

    PYTHONPATH=. python bench/bench_ctrl_load.py [--loads 5] [--corrupt 0.01] [--out DIR]

Per load: wall time [s], frames sent, NACKs, the board's verdict and self-test error; then CTRL_CHECK of
the loaded blob. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from furuta_gym.rig.client import Rig
from furuta_gym.rig.firmware import controller_blob
from furuta_gym.rig.transport import CorruptingTransport, open_transport
from furuta_gym.rig.virtual import VirtualRig
from furuta_gym.rl.export_c import export_c


def loads(blob: bytes, ctrl_id: dict, n: int, corrupt: float) -> list[dict]:
    out = []
    with VirtualRig(corrupt_tx=corrupt) as vr:
        link = CorruptingTransport(open_transport(vr.spec), corrupt, seed=1)
        with Rig(link, reply_timeout=0.05) as rig:
            for _ in range(n):
                sent, nacks, t0 = rig.counters.sent, rig.counters.nacks, time.perf_counter()
                info = rig.load_controller(blob)
                dt = time.perf_counter() - t0
                check = rig.check_controller(**ctrl_id)
                out.append(
                    {
                        "seconds": round(dt, 3),
                        "frames_sent": rig.counters.sent - sent,
                        "nacks": rig.counters.nacks - nacks,
                        "verdict": info["verdict"],
                        "selftest_error": info["selftest_error"],
                        "check_verdict": check["verdict"],
                    }
                )
        st = vr.state()
    out.append({"host_corrupted": len(link.corrupted), "rig_crc_errors": st["counters"]["crc_errors"]})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loads", type=int, default=5)
    ap.add_argument("--corrupt", type=float, default=0.01)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    out = a.out or Path(tempfile.mkdtemp(prefix="bench-ctrl-load-"))
    export_c("shipped", out / "shipped_c")
    got = controller_blob(out / "shipped_c")
    assert got is not None
    blob, ctrl_id = got
    result = {
        "blob_bytes": len(blob),
        "chunks": -(-len(blob) // 40),
        "clean": loads(blob, ctrl_id, a.loads, 0.0),
        f"corrupt_{a.corrupt:g}": loads(blob, ctrl_id, a.loads, a.corrupt),
    }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
