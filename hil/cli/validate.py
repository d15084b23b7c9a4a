"""brakehil validate: the explicit law against the NLP at fresh random parameters in its box."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ecu.explicit import artifact, local, validation
from hil.cli import UsageError
from hil.cli.law import add_law_option, selected_road
from hil.cli.synth import Progress, configs

DESCRIPTION = """\
Compare the explicit law with the NLP (solved by IPOPT) at random parameter points: in the law's
box (--set box), in near-nominal driving (--set nominal: |e| <= 2 deg/s, |alpha_R| <= 1.5 deg,
|delta| <= 2.5 deg, v 14-23 m/s) or both. By default the law is the deployed C tables (the
compiled library firmware_c/build/libenmpc.so, which must have been generated from the law:
otherwise run brakehil codegen && make -C firmware_c); --evaluator artifact uses the Python
reference evaluator instead. Reported: the cost error eps, the solution error rho (a fraction of
the wheel's full braking force) and the extra constraint violation gamma, as the synthesis
defines them; nuisance points (the NLP applies no brake force, every |F| <= 50 N, but the law
asks for more than 0.5 bar on a wheel); missed interventions (the NLP brakes more than 1000 N on
a wheel, the law less than 100 N on every wheel); and the largest jumps of the law across e = 0,
across partition faces and across the boundary of layer 0 (the zero-move certificate), each as a
fraction of full brake force, with where. The law must have been made from the current
configuration (otherwise: run brakehil synth). With --road, the law of that road friction
(ecu/explicit/roads): its artifact, its settings (the NLP at that road's friction) and its own
library firmware_c/build/roads/<road>/libenmpc.so. The result (JSON) goes to standard output and,
with --json, to a file; progress goes to standard error."""


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "validate", help="compare the explicit law with the NLP", description=DESCRIPTION
    )
    p.add_argument(
        "--samples", type=int, default=2000, metavar="N", help="random parameter points (default 2000)"
    )
    p.add_argument("--seed", type=int, default=1, metavar="S", help="seed of the samples (default 1)")
    p.add_argument(
        "--set",
        dest="sample_set",
        choices=(*validation.SETS, "both"),
        default="box",
        help="where the points are drawn: the law's box, the near-nominal set, or both (N each; "
        "default box)",
    )
    p.add_argument(
        "--evaluator",
        choices=validation.EVALUATORS,
        default="c",
        help="the law evaluated: c, the compiled tables (default), or artifact, the Python reference",
    )
    p.add_argument(
        "--workers", type=int, default=1, metavar="W", help="processes solving the NLP (default 1)"
    )
    p.add_argument("--json", type=Path, metavar="FILE", help="also write the result to FILE (JSON)")
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress report (otherwise: a bar on a terminal, a line every 10 s in a pipe or log)",
    )
    add_law_option(p)
    p.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="synthesis settings the law must match (default: the road's, ecu/explicit/synth.yaml "
        "for the dry road)",
    )
    p.add_argument(
        "--controller-config",
        type=Path,
        metavar="FILE",
        help="controller settings (default: the road's, ecu/controller.yaml for the dry road)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.samples < 1:
        raise UsageError(f"--samples must be >= 1, got {args.samples}")
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    road, law_path = selected_road(args)
    ccfg, _, chash = configs(
        args.controller_config or road.controller_path, args.config or road.synth_path
    )
    try:
        law = artifact.load(law_path)
        law.check_config(chash, law_path)
    except artifact.LawError as exc:
        raise UsageError(str(exc)) from None
    from ecu.firmware import FirmwareError
    from ecu.ocp import Ocp

    # the dry road's library is the default one (BRAKEHIL_FIRMWARE_LIB may override it)
    lib = road.lib_path if args.law is None and road.name != "dry" else None
    try:
        evaluator = validation.LawEvaluator(law, args.evaluator, lib)
    except FirmwareError as exc:
        raise UsageError(f"--evaluator c: {exc}") from None
    progress = None if args.no_progress else Progress("validate", "samples")
    try:
        res = validation.validate(
            law,
            local.LocalModel(Ocp(ccfg)),
            samples=args.samples,
            seed=args.seed,
            progress=progress,
            set_name=args.sample_set,
            evaluator=evaluator,
            workers=args.workers,
        )
    finally:
        if progress is not None:
            progress.close()
    text = res.to_json()
    print(text, flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    print(
        f"brakehil validate ({res.set}, {res.evaluator} law): {100 * res.within_tolerance_fraction:.2f} % "
        f"of {res.samples} samples within tolerance ({res.nlp_failures} NLP failures, {res.no_output} "
        f"without output); {res.nuisance_points} nuisance points (max {res.nuisance_max_bar:.2f} bar), "
        f"{res.missed_interventions} missed interventions; jump max {res.jump_max:.3f} "
        f"({res.jump_where.get('kind', '-')}); solution error p99 {res.solution_error_p99:.3f}, "
        f"cost error p99 {res.cost_error_p99:.3f}",
        file=sys.stderr,
    )
    return 0
