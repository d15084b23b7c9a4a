"""``brakehil campaign``: manoeuvres x friction levels x controllers (x speeds x amplitudes), in parallel.

Runs the cartesian product of ``--scenarios`` (manoeuvre names of hil/manoeuvres/,
or ``all``), ``--mu`` (friction levels), ``--controller``, ``--speed-kph`` (default:
each manoeuvre's own) and ``--amplitudes`` (items with a unit: ``4.0A`` for swd,
``40deg`` for the steering manoeuvres, ``5degrms`` for the steering noise, ``0.5g``,
``80bar``; a manoeuvre takes the items of its unit, else its own amplitude), or the
same keys from ``--matrix FILE.yaml``. Every run is independent, in-process (the plant
node and the ECU node over a direct link) or, with ``--bus NAME``, in lockstep over that
bus with the ECU as its own process (as ``brakehil series --bus``; the plant node and the
driver in the run's process; bus.log and the ECU's files in DIR/bus/<id>/; the bus checks
are part of the verdict), on ``--workers N`` local processes or on a Dask cluster
(``--scheduler ADDRESS``, or ``local:N`` for a LocalCluster of N processes). In parallel
over a bus, every worker needs a channel of its own: udp without ``--channel`` (a port
per worker process). One line per finished run on stdout. Finished runs are kept in
``DIR/runs/<id>.json`` and skipped when the campaign runs again. Writes
``DIR/summary.json`` and ``DIR/report.html``. A matrix file with ``swd_targets`` (e.g.
``hil/matrices/friction_swd.yaml``) also judges the sine-with-dwell runs against the passive
car and those targets (:mod:`hil.targets`) and prints the table. Exit status 0 when every
run passed (and the targets, if given, are met), 1 when some failed, 2 for a bad option or file.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dbc.bus import BusError, open_bus
from hil.campaign import (
    DEFAULT_CONTROLLERS,
    DEFAULT_MU,
    CampaignError,
    load_matrix,
    parse_amplitude_items,
    plan,
    resolve_manoeuvres,
    run_campaign,
)
from hil.cli import UsageError, add_bus_options, add_command_parser, bus_spec, say, writable_dir, write_json
from hil.closedloop import LoopUnavailable
from hil.controllers import CONTROLLERS
from hil.scenarios import BusOption
from hil.targets import markdown


def _list(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _floats(text: str, option: str) -> list[float]:
    try:
        return [float(t) for t in _list(text)]
    except ValueError:
        raise UsageError(f"{option} {text!r}: expected comma-separated numbers") from None


def _bus(args: argparse.Namespace) -> BusOption | None:
    """The campaign's bus (None: in-process), opened once here so that a bus that cannot be
    opened is a usage error before any run; in parallel only udp with a port per worker."""
    if args.bus == "none":
        return None
    spec = bus_spec(args)
    try:
        open_bus(spec).shutdown()
    except (BusError, OSError) as exc:
        raise UsageError(f"--bus {args.bus}: {exc}") from None
    parallel = args.workers > 1 or args.scheduler is not None
    if parallel and not (spec.kind == "udp" and args.channel is None):
        raise UsageError(
            f"--bus {args.bus}{'' if args.channel is None else ' --channel ' + args.channel}: parallel runs "
            "would share one channel and hear each other; use --workers 1, or --bus udp without "
            "--channel (a port per worker process)"
        )
    return BusOption(spec.kind, args.channel)


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = add_command_parser(subparsers, "campaign", doc=__doc__, help="run a manoeuvre campaign in parallel")
    p.add_argument("--scenarios", metavar="LIST", help="manoeuvre names, comma-separated, or all (default)")
    p.add_argument("--mu", metavar="LIST", help="friction levels (default: 1.0,0.7,0.5,0.3)")
    p.add_argument("--controller", metavar="LIST", help="passive,implicit,explicit (default: all three)")
    p.add_argument("--amplitudes", metavar="LIST", help="e.g. 4.0A,6.5A,40deg,5degrms")
    p.add_argument("--speed-kph", metavar="LIST", help="speeds for every manoeuvre (default: each its own)")
    p.add_argument("--matrix", type=Path, metavar="FILE", help="a YAML file with these keys instead")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=1, metavar="N", help="local processes (default 1)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address, or local:N")
    add_bus_options(p, default="none", in_process=True, adapter_options=False)
    p.add_argument("--no-report", action="store_true", help="skip report.html")
    p.add_argument("--json", metavar="FILE", help="write summary.json also to FILE (- = stdout)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be >= 1")
    if args.scheduler is not None and args.scheduler.startswith("local:"):
        n = args.scheduler.split(":", 1)[1]
        if not n.isdigit() or int(n) < 1:
            raise UsageError(f"--scheduler {args.scheduler}: local:N needs N >= 1")
    matrix = load_matrix(args.matrix) if args.matrix else None
    scenarios = _list(args.scenarios) if args.scenarios else list(matrix.scenarios if matrix else ["all"])
    mu = _floats(args.mu, "--mu") if args.mu else list(matrix.mu if matrix else DEFAULT_MU)
    default_ctrls = matrix.controllers if matrix else DEFAULT_CONTROLLERS
    ctrls = _list(args.controller) if args.controller else list(default_ctrls)
    bad = [c for c in ctrls if c not in CONTROLLERS]
    if bad:
        raise UsageError(f"--controller {','.join(bad)}: unknown; expected {', '.join(CONTROLLERS)}")
    amps = _list(args.amplitudes) if args.amplitudes else list(matrix.amplitudes if matrix else [])
    default_speeds = matrix.speed_kph if matrix else ()
    speeds = _floats(args.speed_kph, "--speed-kph") if args.speed_kph else list(default_speeds)
    bus = _bus(args)
    out = writable_dir(args.out, "--out")
    try:
        runs = plan(
            resolve_manoeuvres(scenarios),
            mu=mu,
            controllers=ctrls,
            amplitudes=parse_amplitude_items(amps),
            speeds_kph=speeds or None,
        )
    except CampaignError as exc:
        raise UsageError(str(exc)) from None
    say(f"campaign: {len(runs)} runs -> {out}")
    try:
        result = run_campaign(
            runs,
            out,
            workers=args.workers,
            scheduler=args.scheduler,
            report=not args.no_report,
            bus=bus,
            swd_targets=matrix.swd_targets if matrix else None,
        )
    except LoopUnavailable as exc:  # a node process over the bus failed (the finished runs are kept)
        raise UsageError(str(exc)) from None
    failed = [e for e in result.entries if not e["pass"]]
    for e in failed:
        say(f"FAIL {e['id']}: {'; '.join(e['why'])}")
    say(
        f"campaign: {len(result.entries) - len(failed)} of {len(result.entries)} runs pass; "
        f"{result.ran} run, {result.skipped} kept; wall {result.wall_s:.1f} s, CPU of the runs "
        f"{result.cpu_s_runs:.1f} s ({result.executor}); {out / 'summary.json'}"
    )
    targets = result.summary.get("swd_targets")
    if targets is not None:
        say("sine-with-dwell targets (" + args.matrix.name + "):\n" + markdown(targets["rows"]))
        for row in targets["rows"]:
            for miss in row["misses"]:
                say(f"MISSED {miss}")
        say(f"sine-with-dwell targets: {'met' if targets['met'] else 'NOT met'}")
    if args.json:
        write_json(json.dumps(result.summary, indent=2), args.json)
    return 1 if failed or (targets is not None and not targets["met"]) else 0
