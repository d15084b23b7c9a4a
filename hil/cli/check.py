"""``brakehil check LOG``: the deadline and brake-pressure checks on a recorded CAN log.

Any candump ``-L`` log works (the harness's ``bus.log``, or ``candump -L vcan0``
taken during someone else's session); ``.asc``/``.blf`` too. The limits come
from the plant's EHB parameters and the ECU settings. Exit status: 0 when every
check passes, 1 when one fails, 2 for an unreadable log.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ecu.nodeconfig import DEFAULT_PATH as ECU_CONFIG
from ecu.nodeconfig import NodeConfig
from hil import settings
from hil.checks import CheckLimits, LogError, check_log, summarize
from hil.cli import UsageError
from plant.params import DEFAULT_PATH as PLANT_CONFIG
from plant.params import PlantParams


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "check", help="check deadlines and brake pressures in a CAN log", description=__doc__
    )
    p.add_argument("log", type=Path, metavar="LOG", help="candump -L log (.log), or .asc / .blf")
    p.add_argument("--plant-config", type=Path, default=PLANT_CONFIG, metavar="YAML")
    p.add_argument("--ecu-config", type=Path, default=ECU_CONFIG, metavar="YAML")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the per-run results and the summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    limits = CheckLimits.from_configs(
        settings.load(PlantParams, args.plant_config), settings.load(NodeConfig, args.ecu_config)
    )
    try:
        results = check_log(args.log, limits)
    except LogError as exc:
        raise UsageError(str(exc)) from None
    summary = summarize(results)
    for r in results:
        t, p = r.timing, r.pressure
        failed = [n for n, c in p.checks.items() if c["pass"] is False]
        lat = "-" if t.latency_ms_p99 is None else f"{t.latency_ms_p99:.2f}"
        print(
            f"run {r.run if r.run is not None else '-'}: {r.frames} frames, {t.mode}, {t.ticks} ticks, "
            f"{t.missed_deadlines} missed, latency p99 {lat} ms, counter breaks "
            f"{sum(t.counter_breaks.values())}, invalid {sum(r.invalid_frames.values())}, "
            f"pressure {'ok' if p.passed else 'FAILED: ' + ', '.join(failed)}"
        )
    ok = all(r.passed for r in results)
    print(json.dumps(summary, indent=2))
    print("check: PASS" if ok else "check: FAIL")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps({"runs": [json.loads(r.to_json()) for r in results], **summary}, indent=2)
        )
    return 0 if ok else 1
