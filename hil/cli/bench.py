"""``brakehil bench``: speed and memory figures, measured side by side in one run.

A line per topic as it finishes (its wall time). The figures go as JSON to
``--json FILE``, or to stdout without ``--json`` (or with ``--json -``); the
progress lines then go to stderr, so stdout carries only the JSON.
With --compare FILE, the explicit topic also generates, builds (in a
temporary directory) and times that law artifact on the same points in
the same run (figures explicit_compare_*).
"""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import sys
import time
from pathlib import Path

from ecu.explicit import artifact
from hil.benchmarks import BENCHMARKS
from hil.cli import UsageError, add_command_parser, say, writable_file, write_json


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = add_command_parser(subparsers, "bench", doc=__doc__, help="measure speed and timing figures")
    p.add_argument(
        "--json",
        type=Path,
        default=Path("-"),
        metavar="FILE",
        help="write the figures to FILE as JSON (default: - = stdout)",
    )
    p.add_argument("--quick", action="store_true", help="fewer samples (for smoke tests)")
    p.add_argument(
        "--only",
        action="append",
        choices=BENCHMARKS,
        metavar="TOPIC",
        help=f"run only these topics (repeatable; one of {', '.join(BENCHMARKS) or 'none'})",
    )
    p.add_argument(
        "--compare",
        type=Path,
        metavar="FILE",
        help="also time this law artifact (e.g. an earlier law.json), built in a temporary directory, "
        "side by side with the committed law (explicit topic)",
    )
    p.set_defaults(func=run)


def _compared_law(args: argparse.Namespace, topics: list[str]) -> artifact.Law | None:
    """The --compare law, loaded and validated; None without the option."""
    if args.compare is None:
        return None
    if "explicit" not in topics:
        raise UsageError("--compare needs the explicit topic (add --only explicit)")
    try:
        return artifact.load(args.compare)
    except artifact.LawError as exc:
        raise UsageError(f"--compare: {exc}") from None


def run(args: argparse.Namespace) -> int:
    to_stdout = str(args.json) == "-"
    if not to_stdout:
        writable_file(args.json, "--json")
    topics = args.only or BENCHMARKS
    compare = _compared_law(args, topics)
    progress = sys.stderr if to_stdout else sys.stdout
    figures: dict[str, object] = {"python": platform.python_version(), "machine": platform.machine()}
    for k, name in enumerate(topics, 1):
        module = importlib.import_module(f"hil.benchmarks.{name}")
        started = time.perf_counter()
        if name == "explicit":
            found = module.run(quick=args.quick, compare=compare)
        else:
            found = module.run(quick=args.quick)
        figures.update(found)
        wall_s = time.perf_counter() - started
        say(f"bench: [{k}/{len(topics)}] {name:<9} {len(found):>3} figures  {wall_s:6.1f} s", stream=progress)
    write_json(json.dumps(figures, indent=2, sort_keys=True), args.json)
    if not to_stdout:
        say(f"figures: {args.json}")
    return 0
