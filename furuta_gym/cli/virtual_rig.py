"""``furuta-gym virtual-rig``: its options -> a `VirtualRigConfig` -> `furuta_gym.rig.virtual.serve`."""

from __future__ import annotations

import argparse

from furuta_gym.rig.protocol import WATCHDOG_MS


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "virtual-rig",
        help="run the firmware core against the MuJoCo plant in real time, on a pty or UDP",
        description="A virtual rig: the firmware's C core (built with cc, loaded with ctypes) on the MuJoCo plant, "
        "in real time. The first stdout line is the rig spec to pass to --rig.",
    )
    p.add_argument("--params", default="seed-rig", help="plant: preset or FurutaParams YAML (default seed-rig)")
    p.add_argument("--seed", type=int, default=0, help="seed of the start offset and of --corrupt-tx")
    p.add_argument("--udp", default=None, metavar="HOST:PORT", help="serve over UDP instead of a pty (port 0: any)")
    p.add_argument(
        "--controller",
        default=None,
        metavar="DIR",
        help="an exported controller module (export --c DIR) linked into the firmware as its on-board controller",
    )
    p.add_argument("--ctrl-capacity", type=int, default=None, metavar="BYTES", help="the board's controller buffer")
    p.add_argument(
        "--ctrl-period-us", type=int, default=None, metavar="US", help="the period a loaded controller must have [us]"
    )
    p.add_argument("--speed", type=float, default=1.0, help="rig clock / wall clock (default 1, real time)")
    p.add_argument("--init-alpha", type=float, default=0.0, help="start offset from hanging, U(-x, x) rad")
    p.add_argument("--watchdog-ms", type=int, default=WATCHDOG_MS, help="firmware watchdog default [ms]")
    p.add_argument("--arm-limit", type=float, default=None, help="firmware soft arm limit [rad] (default 1.25 pi)")
    p.add_argument("--overspeed", type=float, default=None, help="firmware arm overspeed limit [rad/s] (default 20)")
    p.add_argument("--reverse-motor", action="store_true", help="simulate motor leads wired the wrong way round")
    p.add_argument("--tick-us", type=int, default=1000, help="firmware tick [us] (default 1000)")
    p.add_argument("--pwm-bits", type=int, default=None, help="amplifier PWM resolution (default continuous)")
    p.add_argument("--deadband", type=float, default=0.0, help="amplifier deadband [V]")
    p.add_argument("--corrupt-tx", type=float, default=0.0, help="fraction of reply chunks with a bit flipped")
    p.add_argument("--truth", default=None, help="write the plant's true state per tick to this CSV (debug aid)")
    p.add_argument("--latency", type=int, default=0, help="amplifier command latency [ticks]")
    p.add_argument(
        "--lockstep",
        type=int,
        default=0,
        metavar="N",
        help="not real time: run N ticks per host frame (deterministic; record --time-scale inf)",
    )
    p.add_argument("--spin-us", type=float, default=150.0, help="busy-wait before each tick's deadline [us]")
    p.add_argument(
        "--max-catch-up-ms",
        type=_catch_up_ms,
        default=10.0,
        help="a stall of the rig process up to this long is replayed as missed ticks; a longer one pauses "
        "the rig clock ('none': replay every stall, as a board would see a host pause) [ms]",
    )
    p.add_argument("--seconds", type=float, default=None, help="stop after this many seconds of rig time (default: ^C)")
    p.add_argument("--control", action="store_true", help="read operator requests (JSON lines) on stdin; EOF stops")
    p.set_defaults(func=run)
    return p


def _catch_up_ms(text: str) -> float | None:
    if text.lower() == "none":
        return None
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 ms or 'none', got {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    from furuta_gym.rig import virtual

    config = virtual.VirtualRigConfig(
        params=args.params,
        seed=args.seed,
        init_alpha=args.init_alpha,
        speed=args.speed,
        tick_us=args.tick_us,
        watchdog_ms=args.watchdog_ms,
        arm_limit_rad=args.arm_limit,
        overspeed_rad_s=args.overspeed,
        motor_sign=-1 if args.reverse_motor else 1,
        pwm_bits=args.pwm_bits,
        deadband=args.deadband,
        latency=args.latency,
        lockstep=args.lockstep,
        spin_us=args.spin_us,
        max_catch_up_us=None if args.max_catch_up_ms is None else int(round(args.max_catch_up_ms * 1000)),
        corrupt_tx=args.corrupt_tx,
        truth=args.truth,
        udp=args.udp,
        controller=args.controller,
        ctrl_capacity_bytes=args.ctrl_capacity,
        ctrl_period_us=args.ctrl_period_us,
    )
    return virtual.serve(config, args.control, args.seconds)
