"""The ``furuta-gym`` console script. Each subcommand module registers itself with ``add_parser``."""

from __future__ import annotations

import argparse
import importlib
import sys


def main(argv: list[str] | None = None) -> int:
    from .sysid import cli as sysid_cli

    parser = argparse.ArgumentParser(prog="furuta-gym", description="Furuta pendulum rig simulator tools.")
    sub = parser.add_subparsers(dest="command", required=True)
    sysid_cli.add_parser(sub)
    importlib.import_module("furuta_gym.rig.virtual").add_parser(sub)
    importlib.import_module("furuta_gym.rig.deploy").add_parser(sub)
    importlib.import_module("furuta_gym.rig.record").add_parser(sub)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        print(f"furuta-gym {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
