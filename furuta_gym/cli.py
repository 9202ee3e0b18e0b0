"""The ``furuta-gym`` console script. Each subcommand module registers itself with ``add_parser``."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    from . import evaluate, export, sweep, train
    from .rig import deploy as rig_deploy
    from .rig import firmware_cli
    from .rig import record as rig_record
    from .rig import virtual as rig_virtual
    from .sysid import cli as sysid_cli

    parser = argparse.ArgumentParser(prog="furuta-gym", description="Furuta pendulum rig simulator tools.")
    sub = parser.add_subparsers(dest="command", required=True)
    train.add_parser(sub)
    evaluate.add_parser(sub)
    export.add_parser(sub)
    sysid_cli.add_parser(sub)
    firmware_cli.add_parser(sub)
    rig_virtual.add_parser(sub)
    rig_deploy.add_parser(sub)
    rig_record.add_parser(sub)
    sweep.add_parser(sub)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        print(f"furuta-gym {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
