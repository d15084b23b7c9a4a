"""``brakehil law info``: size, box, tolerances and configuration hash of a law artifact."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ecu.explicit import artifact, synth
from hil.cli import UsageError


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("law", help="inspect an explicit-law artifact", description=__doc__)
    sub = p.add_subparsers(dest="law_command", metavar="COMMAND")
    sub.required = True
    info = sub.add_parser("info", help="summary of the law (JSON)")
    info.add_argument(
        "--law",
        type=Path,
        default=synth.LAW_PATH,
        metavar="FILE",
        help="law artifact (default: ecu/explicit/law.json)",
    )
    info.add_argument("--json", type=Path, metavar="FILE", help="also write the summary to FILE")
    info.set_defaults(func=run_info)


def summary(law: artifact.Law) -> dict:
    return {
        "partitions": len(law.partitions),
        "regions": law.n_regions,
        "depth_max": law.tree.depth_max(),
        "box": {"lo": list(law.box_lo), "hi": list(law.box_hi), "params": list(artifact.PARAMS)},
        "tolerances": dict(law.tolerances),
        "config_hash": law.config_hash,
        "law_hash": law.law_hash,
    }


def run_info(args: argparse.Namespace) -> int:
    try:
        law = artifact.load(args.law)
    except artifact.LawError as exc:
        raise UsageError(str(exc)) from None
    text = json.dumps(summary(law), indent=2, sort_keys=True)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    return 0
