"""``furuta-gym record``: its options checked (the excitation file before the rig is opened) ->
`furuta_gym.deploy.record.record`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .deploy import add_rig_flags

DESCRIPTION = "``furuta-gym record EXCITATION.csv --rig SPEC --out log.csv``: play a command file open loop and log it."


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "record",
        help="play a sysid excitation file open loop on a rig and log it",
        description=DESCRIPTION,
    )
    p.add_argument("excitation", type=Path, help="command file t,voltage (furuta-gym sysid --excitations)")
    p.add_argument("--rig", required=True, help="serial:PATH or udp:HOST:PORT")
    p.add_argument("--out", type=Path, required=True, help="log CSV (t,voltage,theta,alpha + rig time, applied)")
    p.add_argument("--rate", type=float, default=None, help="sample rate [Hz] (default: the envs' control rate)")
    p.add_argument("--time-scale", type=float, default=1.0, help="pace X times faster (virtual rig --speed X)")
    p.add_argument("--yes", action="store_true", help="do not wait for Enter after printing the instructions")
    p.add_argument(
        "--no-recentre",
        action="store_true",
        help="start where the arm is (default: first drive it back to the centre, count 0, and wait until the "
        "pendulum hangs still)",
    )
    p.add_argument(
        "--params",
        default="seed-rig",
        help="nominal rig (preset or YAML) whose inertia tunes the recentring (default seed-rig)",
    )
    p.add_argument(
        "--settle-timeout",
        type=float,
        default=60.0,
        help="how long to wait for the pendulum to hang still before the experiment [s] (default 60)",
    )
    add_rig_flags(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    if args.rate is not None and not args.rate > 0:
        raise ValueError(f"--rate must be > 0 Hz, got {args.rate!r}")
    if not args.time_scale > 0:
        raise ValueError(f"--time-scale must be > 0, got {args.time_scale!r}")
    if not args.settle_timeout > 0:
        raise ValueError(f"--settle-timeout must be > 0 s, got {args.settle_timeout!r}")
    from furuta_gym.deploy import record

    _, _, meta, notes = record.load_excitation(args.excitation)  # a ValueError for a bad file, before the rig
    print(f"{args.excitation}: experiment {meta.get('experiment', '?')}" + "".join(f"\n  {n}" for n in notes))
    wait = None
    if not args.yes and sys.stdin.isatty():
        wait = lambda: input("set the rig up as above, then press Enter to start (^C to abort) ")  # noqa: E731
    s = record.record(  # a rig or link error propagates: the CLI prints it as one line naming the device
        args.excitation,
        args.rig,
        args.out,
        record.CONTROL_FREQ if args.rate is None else args.rate,
        args.time_scale,
        wait,
        home=args.home,
        clear_faults=args.clear_faults,
        recentre=not args.no_recentre,
        params=args.params,
        settle_timeout=args.settle_timeout,
        progress=lambda line: print(f"record: {line}", flush=True),
    )
    c = s["counters"]
    print(
        f"wrote {s['out']}: {s['samples']} samples; late samples {s['late']}, lost commands {s['lost_commands']}, "
        f"dropped replies {c['dropped']}, CRC errors {c['crc_errors']}"
    )
    return 0
