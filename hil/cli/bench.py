"""``brakehil bench``: speed and memory figures, measured side by side in one run."""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import sys
from pathlib import Path

from hil.benchmarks import BENCHMARKS


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("bench", help="measure speed and timing figures", description=__doc__)
    p.add_argument("--json", type=Path, metavar="FILE", help="write the figures to FILE as JSON")
    p.add_argument("--quick", action="store_true", help="fewer samples (for smoke tests)")
    p.add_argument(
        "--only", action="append", choices=BENCHMARKS, metavar="TOPIC",
        help=f"run only these topics (repeatable; one of {', '.join(BENCHMARKS) or 'none'})",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    figures: dict[str, object] = {"python": platform.python_version(), "machine": platform.machine()}
    for name in args.only or BENCHMARKS:
        module = importlib.import_module(f"hil.benchmarks.{name}")
        print(f"bench: {name} ...", file=sys.stderr, flush=True)
        figures.update(module.run(quick=args.quick))
    text = json.dumps(figures, indent=2, sort_keys=True)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    return 0
