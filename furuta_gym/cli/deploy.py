"""``furuta-gym deploy``: its options checked (the policy before the rig is opened) -> `furuta_gym.deploy.deploy.deploy`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from furuta_gym.rig.protocol import ONBOARD_SUPERVISION_MS, WATCHDOG_MS

from . import json_object

DESCRIPTION = "``furuta-gym deploy POLICY --rig SPEC --seconds S --log run.csv``: run a policy on a rig."


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "deploy", help="run a policy on a rig (serial or UDP) and log it", description=DESCRIPTION
    )
    p.add_argument("policy", help="ONNX, SB3 zip, lqr, energy, shipped[:NAME] or module:factory")
    p.add_argument("--rig", required=True, help="serial:PATH or udp:HOST:PORT")
    p.add_argument("--seconds", type=float, default=10.0, help="episode length [s] (default 10)")
    p.add_argument("--log", type=Path, default=None, help="CSV log (sysid format plus estimates and flags)")
    p.add_argument(
        "--sim-env",
        default=None,
        help="the simulated env the policy was trained on (default: from an SB3 run's config.yaml, else Furuta-v0)",
    )
    p.add_argument("--env-kwargs", default="{}", help="that env's keyword arguments, as JSON")
    p.add_argument(
        "--watchdog-ms", type=int, default=WATCHDOG_MS, help=f"firmware command watchdog [ms] (default {WATCHDOG_MS})"
    )
    p.add_argument("--algo", default=None, help="SB3 algorithm if it cannot be told from the zip")
    p.add_argument("--vecnormalize", default=None, help="VecNormalize statistics of an SB3 policy")
    p.add_argument("--onnx-actions", default="normalized", choices=("normalized", "volts"))
    loop = p.add_mutually_exclusive_group()
    loop.add_argument(
        "--on-board",
        action="store_true",
        help="run the policy on the board: exported to C into --c-dir, its blob loaded over the wire (or the "
        "firmware's linked module checked); an error if that cannot be done. The default for an SB3 SAC/TQC/SBX "
        "actor where the firmware has on-board control (2.0+; older firmware: the host loop, with a note)",
    )
    loop.add_argument(
        "--host-loop", action="store_true", help="run the policy on the host (the default for ONNX, lqr, energy)"
    )
    p.add_argument(
        "--c-dir", type=Path, default=None, help="where on-board control exports the policy (default: a temp dir)"
    )
    p.add_argument(
        "--supervision-ms",
        type=int,
        default=ONBOARD_SUPERVISION_MS,
        help=f"--on-board: host silence that stops the rig [ms] (default {ONBOARD_SUPERVISION_MS})",
    )
    add_rig_flags(p)
    p.set_defaults(func=run)
    return p


def add_rig_flags(p: argparse.ArgumentParser) -> None:
    """--home and --clear-faults (deploy, record)."""
    p.add_argument(
        "--home",
        action="store_true",
        help="zero the counts first: the arm is at its centre mark and the pendulum hangs still (homing)",
    )
    p.add_argument(
        "--clear-faults",
        action="store_true",
        help="clear faults the firmware has latched (after finding their cause); without it such a rig is refused",
    )


def check(args: argparse.Namespace) -> dict[str, Any]:
    """The env kwargs parsed from their JSON; a ValueError naming a bad option, before any device is opened:
    the policy (its file or name; a factory is called on the simulated env, so one that gives no policy fails
    here), the env kwargs' JSON, the episode length and the watchdog."""
    from furuta_gym.benchmark.policies import check_policy_spec, is_factory_spec, load_policy_for, policy_env

    check_policy_spec(args.policy)
    env_kwargs = json_object(args.env_kwargs, "--env-kwargs")
    if not args.seconds > 0:
        raise ValueError(f"--seconds must be > 0, got {args.seconds!r}")
    from furuta_gym.rig.protocol import WATCHDOG_MAX_MS, WATCHDOG_MIN_MS

    if not WATCHDOG_MIN_MS <= args.watchdog_ms <= WATCHDOG_MAX_MS:
        raise ValueError(
            f"--watchdog-ms must be in {WATCHDOG_MIN_MS}..{WATCHDOG_MAX_MS} (the firmware's bounds), got {args.watchdog_ms!r}"
        )
    from furuta_gym.rig.protocol import SUPERVISION_MAX_MS, SUPERVISION_MIN_MS

    if not SUPERVISION_MIN_MS <= args.supervision_ms <= SUPERVISION_MAX_MS:
        raise ValueError(
            f"--supervision-ms must be in {SUPERVISION_MIN_MS}..{SUPERVISION_MAX_MS} (the firmware's bounds), "
            f"got {args.supervision_ms!r}"
        )
    if args.c_dir is not None and args.host_loop:
        raise ValueError("--c-dir is for on-board control, not --host-loop")
    if args.vecnormalize is not None and not Path(args.vecnormalize).is_file():
        raise ValueError(f"VecNormalize stats file {args.vecnormalize!r} does not exist")
    if is_factory_spec(args.policy):
        load_policy_for(args.policy, args.sim_env or policy_env(args.policy))
    return env_kwargs


def export_for_board(args: argparse.Namespace, env_kwargs: dict[str, Any]) -> Path:
    """--on-board: export the policy to C (`export --c`) for the sim env and `env_kwargs`; the module's directory."""
    import tempfile

    from furuta_gym.benchmark.policies import policy_env
    from furuta_gym.rl.export_c import export_c

    out = args.c_dir if args.c_dir is not None else Path(tempfile.mkdtemp(prefix="furuta-onboard-"))
    export_c(
        args.policy,
        out,
        env_id=args.sim_env or policy_env(args.policy),
        env_kwargs=env_kwargs or None,
        algo=args.algo,
        vecnormalize=args.vecnormalize,
    )
    return Path(out)


def on_board_default(policy: str) -> str | None:
    """Why `policy` runs on the host loop by default (None: it can run on board, an SB3 actor exported to C;
    the others have no controller blob: ONNX and factories run on the host, lqr / energy on board only linked)."""
    from furuta_gym.benchmark.policies import resolve_shipped
    from furuta_gym.sim.controllers import CONTROLLERS

    if policy in CONTROLLERS:
        return f"{policy!r} is a built-in controller (on board only linked into the firmware: --on-board)"
    path, _ = resolve_shipped(policy)
    if not str(path).endswith(".zip"):
        return f"{policy!r} is not an SB3 zip (its actor cannot be loaded into the board)"
    return None


def run(args: argparse.Namespace) -> int:
    """Deploy with parsed options; the exit status: 0, 3 (`EXIT_FAULT`) for a run that ended in a fault, 130
    for ^C. A rig or link error propagates (`furuta_gym.cli` prints it as one line naming the device)."""
    env_kwargs = check(args)
    from furuta_gym.benchmark.policies import policy_env
    from furuta_gym.deploy import deploy

    on_board_dir, on_board_fallback = None, False
    if args.on_board:
        on_board_dir = export_for_board(args, env_kwargs)
    elif not args.host_loop and on_board_default(args.policy) is None:  # the default: on board where it can
        try:
            on_board_dir, on_board_fallback = export_for_board(args, env_kwargs), True
        except ValueError as exc:  # an actor the C export does not support
            print(f"note: running the host loop: {exc}", file=sys.stderr)
    summary = deploy.deploy(
        args.policy,
        args.rig,
        args.seconds,
        args.log,
        args.sim_env or policy_env(args.policy),
        env_kwargs,
        args.watchdog_ms,
        home=args.home,
        clear_faults=args.clear_faults,
        algo=args.algo,
        vecnormalize=args.vecnormalize,
        onnx_actions=args.onnx_actions,
        on_board=on_board_dir,
        supervision_ms=args.supervision_ms,
        on_board_fallback=on_board_fallback,
    )
    print(deploy.format_summary(summary))
    if summary["stop_reason"] == "interrupted":
        return 130
    if summary["faults"]:
        print(f"the run ended in fault(s): {', '.join(summary['faults'])}", file=sys.stderr)
        return deploy.EXIT_FAULT
    return 0
