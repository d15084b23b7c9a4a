"""``brakehil codegen``: export the explicit law artifact to C tables (firmware_c/generated)."""

from __future__ import annotations

import argparse

from ecu import codegen
from hil.cli import UsageError


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "codegen",
        help="generate firmware_c/generated from the law artifact",
        description="Write enmpc_law_data.{c,h} from the law artifact and report the worst-case "
        "operation count. Then rebuild the library: make -C firmware_c.",
    )
    codegen.add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        return codegen.run(args)
    except codegen.CodegenError as exc:
        raise UsageError(str(exc)) from None
