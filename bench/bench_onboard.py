"""On-board control against the host loop on the virtual rig over a pty, in real time.

    PYTHONPATH=. python bench/bench_onboard.py [--seconds 60] [--out DIR]

The shipped policy, exported to C (`export --c`), deployed for `--seconds` twice on fresh virtual rigs of
the seed rig (nothing linked into their firmware): `deploy --on-board` (its blob loaded over the wire, the
board's tick runs it) and the host loop (`deploy --host-loop`). Per run: missed
deadlines (host loop: a sample more than a tenth of the period late on the host's clock; on board:
a control tick more than that late on the rig clock), deadline error p99/max, the board's compute
time p50/p99/max and its control ticks over one tick (`ctrl_overruns`), lost TELEMETRY, the final
upright time, faults, and the virtual rig's own stalls (its process late by > 20 ms: the rig clock
stands still through them, `RigLoop`), which a board does not have.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from furuta_gym.deploy.deploy import deploy
from furuta_gym.rig.virtual import VirtualRig
from furuta_gym.rl.export_c import export_c


def run(seconds: float, out: Path, on_board: bool, module: Path) -> dict:
    log = out / ("onboard.csv" if on_board else "host.csv")
    with VirtualRig() as vr:
        kw = {"on_board": module} if on_board else {"watchdog_ms": 100}
        s = deploy("shipped", vr.spec, seconds, log, home=True, **kw)
        st = vr.state()
    s["rig"] = {k: st[k] for k in ("overdue_ticks", "max_late_us", "paused_us")} | {
        "stalls": len(st["stalls"]),
        "ctrl_ticks": st["counters"]["ctrl_ticks"],
        "ctrl_overruns": st["counters"]["ctrl_overruns"],
    }
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    out = a.out or Path(tempfile.mkdtemp(prefix="bench-onboard-"))
    out.mkdir(parents=True, exist_ok=True)
    module = out / "shipped_c"
    export_c("shipped", module)
    res = {"on_board": run(a.seconds, out, True, module), "host": run(a.seconds, out, False, module)}
    keys = (
        "stop_reason",
        "seconds",
        "final_upright_s",
        "missed_deadlines",
        "period_error_p99_ms",
        "period_error_max_ms",
        "compute_p50_us",
        "compute_p99_us",
        "compute_max_us",
        "lost_telemetry",
        "faults",
        "rig",
    )
    print(json.dumps({k: {key: v.get(key) for key in keys} for k, v in res.items()}, indent=1, default=str))


if __name__ == "__main__":
    main()
