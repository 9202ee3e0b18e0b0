"""A soak of on-board control on the virtual rig: corrupted frames both ways and a host that stops.

    PYTHONPATH=. python bench/bench_onboard_soak.py [--seconds 180] [--corrupt 0.01] [--stop-every 30]
        [--stop-ms 200] [--out DIR]

The shipped policy exported to C and its blob loaded over the wire (CTRL_LOAD_*, under the same corruption)
into a virtual rig whose transmitted chunks are corrupted at `--corrupt` (one bit flipped, `corrupt_tx`);
nothing is linked into its firmware. `deploy --on-board` (supervision 500 ms) runs in a child
process whose own frames are corrupted at the same rate (`CorruptingTransport`); every `--stop-every` s
the child is stopped (SIGSTOP) for `--stop-ms`, then continued. Reported: the deploy summary (stop reason,
faults, lost TELEMETRY, link counters), the rig's faults and counters, and from the log the largest
|alpha| after the pendulum first came within 0.1 rad of upright (upright throughout: below 0.1 rad,
the success threshold) and the number of rows beyond 0.1 rad after that.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from furuta_gym.rig.virtual import VirtualRig
from furuta_gym.rl.export_c import export_c

CHILD = """
import json, sys
from furuta_gym.deploy.deploy import deploy
from furuta_gym.rig.transport import CorruptingTransport, open_transport
spec, seconds, log, module, rate = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4], float(sys.argv[5])
link = CorruptingTransport(open_transport(spec), rate, seed=1)
s = deploy("shipped", link, seconds, log, home=True, on_board=module)
s["host_corrupted"] = len(link.corrupted)
print("SUMMARY " + json.dumps(s, default=str), flush=True)
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=180.0)
    ap.add_argument("--corrupt", type=float, default=0.01)
    ap.add_argument("--stop-every", type=float, default=30.0)
    ap.add_argument("--stop-ms", type=float, default=200.0)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    out = a.out or Path(tempfile.mkdtemp(prefix="bench-onboard-soak-"))
    out.mkdir(parents=True, exist_ok=True)
    module = out / "shipped_c"
    export_c("shipped", module)
    log = out / "soak.csv"
    with VirtualRig(corrupt_tx=a.corrupt) as vr:  # no controller linked: deploy loads it over the wire
        child = subprocess.Popen(
            [sys.executable, "-c", CHILD, vr.spec, str(a.seconds), str(log), str(module), str(a.corrupt)],
            stdout=subprocess.PIPE,
            text=True,
        )
        stops = 0
        t0 = time.monotonic()
        while child.poll() is None:
            time.sleep(0.05)
            if time.monotonic() - t0 > (stops + 1) * a.stop_every and log.exists():
                os.kill(child.pid, signal.SIGSTOP)
                time.sleep(a.stop_ms / 1000)
                os.kill(child.pid, signal.SIGCONT)
                stops += 1
        stdout = child.stdout.read() if child.stdout else ""
        state = vr.state()
    summary = json.loads(stdout.split("SUMMARY ", 1)[1]) if "SUMMARY " in stdout else {"stdout": stdout}
    with open(log) as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    alpha = np.array([float(r["alpha"]) for r in rows])
    wrapped = np.abs((alpha + np.pi) % (2 * np.pi) - np.pi)
    first = int(np.argmax(wrapped < 0.1)) if np.any(wrapped < 0.1) else len(wrapped)
    after = wrapped[first:]
    print(
        json.dumps(
            {
                "host_stops": stops,
                "stop_ms": a.stop_ms,
                "deploy": {
                    k: summary.get(k)
                    for k in (
                        "stop_reason",
                        "seconds",
                        "faults",
                        "final_upright_s",
                        "missed_deadlines",
                        "lost_telemetry",
                        "host_corrupted",
                        "counters",
                    )
                },
                "rig": {
                    "faults": state["faults"],
                    "corrupted_chunks": state["corrupted"],
                    "counters": state["counters"],
                    "stalls": len(state["stalls"]),
                    "paused_us": state["paused_us"],
                },
                "upright_from_s": first * 0.01,
                "max_abs_alpha_after_upright": float(after.max()) if len(after) else None,
                "rows_beyond_0.1_after_upright": int(np.sum(after >= 0.1)),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
