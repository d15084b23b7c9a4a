"""``brakehil synth``: synthesise the explicit NMPC law (seed Section 4.1) and write the artifact.

Boxes of the k-d partition are evaluated on a local process pool (``--workers``, default all
cores) or on a Dask distributed cluster (``--scheduler``). Progress is checkpointed after
every box; running the same command again after an interruption resumes from the checkpoint
(the configuration hash in the checkpoint must match, otherwise it starts over).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ecu.config import DEFAULT_PATH as CONTROLLER_CONFIG
from ecu.config import ControllerConfig
from ecu.explicit import parallel, synth
from hil import settings
from hil.cli import UsageError

DEFAULT_CHECKPOINT = Path("out/synth/checkpoint.jsonl")


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("synth", help="synthesise the explicit NMPC law", description=__doc__)
    p.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run the boxes on this Dask scheduler instead")
    p.add_argument(
        "--out",
        type=Path,
        default=synth.LAW_PATH,
        metavar="FILE",
        help=f"law artifact to write (default: {synth.LAW_PATH.name} in ecu/explicit)",
    )
    p.add_argument(
        "--config",
        type=Path,
        default=synth.DEFAULT_PATH,
        metavar="FILE",
        help="synthesis settings (default: ecu/explicit/synth.yaml)",
    )
    p.add_argument(
        "--controller-config",
        type=Path,
        default=CONTROLLER_CONFIG,
        metavar="FILE",
        help="controller settings (default: ecu/controller.yaml)",
    )
    p.add_argument(
        "--checkpoint",
        type=Path,
        default=DEFAULT_CHECKPOINT,
        metavar="FILE",
        help=f"checkpoint file (default: {DEFAULT_CHECKPOINT})",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--max-boxes",
        type=int,
        metavar="N",
        help="stop after evaluating N boxes (kept in the checkpoint; run again to resume); no law is written",
    )
    p.add_argument("--report", type=Path, metavar="FILE", help="write the synthesis report (JSON)")
    p.set_defaults(func=run)


def configs(controller_path: Path, synth_path: Path) -> tuple[ControllerConfig, synth.SynthConfig, str]:
    """Both configurations and the hash a law made from them carries."""
    ccfg = settings.load(ControllerConfig, controller_path)
    scfg = settings.load(synth.SynthConfig, synth_path)
    return ccfg, scfg, settings.config_hash(ccfg, scfg)


def run(args: argparse.Namespace) -> int:
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if args.max_boxes is not None and args.max_boxes < 0:
        raise UsageError(f"--max-boxes must be >= 0, got {args.max_boxes}")
    if args.workers is not None and args.scheduler:
        raise UsageError("--workers and --scheduler exclude each other")
    ccfg, scfg, chash = configs(args.controller_config, args.config)
    if args.scheduler:
        try:
            runner = parallel.DaskRunner(args.scheduler)
        except ConnectionError as exc:
            raise UsageError(str(exc)) from None
    else:
        workers = args.workers or parallel.default_workers()
        runner = parallel.ProcessPool(workers) if workers > 1 else None
    workers = getattr(runner, "workers", 1)
    try:
        law, rep = synth.synthesize(
            ccfg,
            scfg,
            chash,
            run_map=runner,
            checkpoint=args.checkpoint,
            progress=not args.no_progress,
            workers=workers,
            max_boxes=args.max_boxes,
        )
    finally:
        if runner is not None:
            runner.close()
    text = rep.to_json()
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(json.dumps(json.loads(text), indent=2, sort_keys=True) + "\n")
    if law is None:
        print(
            f"brakehil synth: stopped after {rep.boxes_evaluated} boxes in {rep.wall_s:.1f} s on {workers} "
            f"worker(s); checkpoint {args.checkpoint}",
            file=sys.stderr,
        )
        return 0
    law.save(args.out)
    print(
        f"brakehil synth: {rep.partitions} partitions, {rep.regions} regions, depth {rep.depth_max}, "
        f"{rep.unresolved} unresolved, {rep.boxes_evaluated} boxes evaluated "
        f"({rep.boxes_from_checkpoint} from the checkpoint) in {rep.wall_s:.1f} s wall "
        f"({rep.cpu_s:.0f} s CPU) on {workers} worker(s); "
        f"law {law.law_hash} -> {args.out}",
        file=sys.stderr,
    )
    return 0
