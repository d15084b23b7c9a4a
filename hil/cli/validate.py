"""``brakehil validate``: the explicit law against the NLP at fresh random parameters in its box.

Errors eps (relative cost error), rho (solution error, fraction of full braking force) and
gamma (additional constraint violation) as defined by the synthesis (ecu/explicit/local.py).
The law must have been made from the current configuration (otherwise: run brakehil synth).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ecu.config import DEFAULT_PATH as CONTROLLER_CONFIG
from ecu.explicit import artifact, local, synth, validation
from hil.cli import UsageError
from hil.cli.synth import configs


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("validate", help="compare the explicit law with the NLP", description=__doc__)
    p.add_argument(
        "--samples", type=int, default=2000, metavar="N", help="random parameter points (default 2000)"
    )
    p.add_argument("--seed", type=int, default=1, metavar="S", help="seed of the samples (default 1)")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the result to FILE")
    p.add_argument(
        "--law",
        type=Path,
        default=synth.LAW_PATH,
        metavar="FILE",
        help="law artifact (default: ecu/explicit/law.json)",
    )
    p.add_argument(
        "--config",
        type=Path,
        default=synth.DEFAULT_PATH,
        metavar="FILE",
        help="synthesis settings the law must match (default: ecu/explicit/synth.yaml)",
    )
    p.add_argument(
        "--controller-config",
        type=Path,
        default=CONTROLLER_CONFIG,
        metavar="FILE",
        help="controller settings (default: ecu/controller.yaml)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.samples < 1:
        raise UsageError(f"--samples must be >= 1, got {args.samples}")
    ccfg, _, chash = configs(args.controller_config, args.config)
    try:
        law = artifact.load(args.law)
        law.check_config(chash, args.law)
    except artifact.LawError as exc:
        raise UsageError(str(exc)) from None
    from ecu.ocp import Ocp

    res = validation.validate(law, local.LocalModel(Ocp(ccfg)), samples=args.samples, seed=args.seed)
    text = res.to_json()
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    print(
        f"brakehil validate: {100 * res.within_tolerance_fraction:.2f} % of {res.samples} samples within "
        f"tolerance ({res.nlp_failures} NLP failures, {res.no_output} without output)",
        file=sys.stderr,
    )
    return 0
