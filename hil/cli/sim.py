"""``brakehil sim``: one sine-with-dwell run (same loop, outputs and report as ``series``).

The amplitude is a multiple of A (``4.0A``) or an angle (``103.2deg``). A comes
from the slowly increasing steer unless ``--a-deg`` gives it.
"""

from __future__ import annotations

import argparse

from hil.cli.series import add_common_options, execute
from hil.r13h import DIRECTIONS


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("sim", help="run one sine-with-dwell manoeuvre", description=__doc__)
    add_common_options(p)
    p.add_argument("--amplitude", required=True, metavar="AMP", help="e.g. 4.0A or 103.2deg")
    p.add_argument(
        "--direction",
        choices=DIRECTIONS,
        default="left",
        help="left = counter-clockwise first (default: left)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return execute(args, directions=(args.direction,), amplitudes=[args.amplitude])
