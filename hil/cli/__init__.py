"""The ``brakehil`` command: one entry point, one module per subcommand.

Each module in :data:`SUBCOMMANDS` exports ``add_subparser(subparsers)``, which
registers its parser and sets ``func`` (called with the parsed namespace; its
return value is the exit status).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from hil.settings import ConfigError

# Module names under hil.cli, in the order ``brakehil --help`` lists them.
SUBCOMMANDS = [
    "bench",
    "codegen",
    "series",
    "sim",
    "ecu",
    "plant",
    "check",
    "faults",
    "synth",
    "law",
    "validate",
]


class UsageError(Exception):
    """A command-line value that is well-formed but not acceptable; printed as a usage error."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="brakehil",
        description="CAN-bus brake-ECU emulator and HIL harness for an explicit NMPC stability controller.",
    )
    subparsers = parser.add_subparsers(title="subcommands", dest="subcommand", metavar="SUBCOMMAND")
    subparsers.required = True
    for name in SUBCOMMANDS:
        importlib.import_module(f"hil.cli.{name}").add_subparser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        parser.exit(2, f"brakehil {args.subcommand}: error: {exc}\n")
    except ConfigError as exc:
        parser.exit(2, f"brakehil {args.subcommand}: configuration error: {exc}\n")
    except KeyboardInterrupt:
        parser.exit(130, "interrupted\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
