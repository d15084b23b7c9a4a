"""``brakehil faults --json FILE [--quick] [--bus none|udp]``: the fault campaign, one row per fault class.

A line per case as it finishes (its wall time), then the table. With ``--json -``
the JSON goes to stdout and the lines and the table to stderr.

Each fault is injected during a sine-with-dwell run at 5A: a frame fault by a
gateway between the plant's and the ECU's bus segments, a sensor fault in the
plant's sensor model. ``--bus none`` (the default) runs the cases that only need
the frame sequence (lockstep) and the sensor faults in-process: the plant node,
the gateway and the ECU node in this process on in-memory segments, the same
frames and SecOC; the realtime cases (delay, flood, kill -9: the wall clock and
OS processes) run with the nodes as processes over udp all the same. ``--bus udp``
runs every case with the nodes as processes over udp (the sensor faults are then
listed as not run, with the reason). ``--key-file`` is the SecOC key of both nodes.

The JSON holds per case ``fault, bus, injected, detected, detection_ms,
safe_state_ms, recovered, unsafe_requests, ramp_violations, lost_frames`` and
more, and a summary (with ``wall_s``, ``cpu_s`` and ``not_run``). Exit status 0
when every fault with a defined reaction (ecu/SAFETY.md) was detected, nothing
unsafe was requested and no frame was lost; 1 otherwise. Faults without a defined
reaction (an INVALID sideslip frame to an ECU that does not use the optical sensor)
are reported, detected or not; a case not run is never counted as passed or failed,
only listed.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import TextIO

from hil import controllers
from hil.cli import UsageError, add_command_parser, say, writable_dir, writable_file, write_json
from hil.cli.ecu import add_key_file_option, key_from_args
from hil.closedloop import LoopUnavailable
from hil.faults.attacks import run_attacks
from hil.faults.campaign import A_DEG, BUSES, CASES, CampaignResult, run_campaign


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = add_command_parser(subparsers, "faults", doc=__doc__, help="run the fault-injection campaign")
    p.add_argument(
        "--json",
        type=Path,
        required=True,
        metavar="FILE",
        help="write the results to FILE as JSON (- = stdout)",
    )
    p.add_argument("--quick", action="store_true", help="a few fault classes only (for make test)")
    p.add_argument(
        "--only", metavar="LIST", help=f"comma-separated cases ({', '.join(c.name for c in CASES)})"
    )
    p.add_argument(
        "--controller",
        choices=controllers.CONTROLLERS,
        default="implicit",
        help="controller of the ECU process (default: implicit NMPC)",
    )
    p.add_argument(
        "--a-deg",
        type=float,
        default=A_DEG,
        metavar="DEG",
        help=f"steering amplitude A; the runs steer 5A (default: {A_DEG:g})",
    )
    p.add_argument(
        "--bus",
        "--interface",
        dest="bus",
        choices=BUSES,
        default="none",
        metavar="NAME",
        help="none: the lockstep and sensor cases in-process, the realtime ones over udp; udp: every "
        "case with plant and ECU as processes over udp (default: none)",
    )
    add_key_file_option(p)
    p.add_argument("--work-dir", type=Path, metavar="DIR", help="recordings and node logs (default: temp)")
    p.add_argument(
        "--attacks",
        choices=("with", "only", "none"),
        default="none",
        help="the attack classes against the authenticated bus (hil.faults.attacks): with the fault "
        "cases, only them, or none (default: none)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    only = None
    if args.only is not None:
        only = tuple(s.strip() for s in args.only.split(",") if s.strip())
        unknown = sorted(set(only) - {c.name for c in CASES})
        if unknown or not only:
            raise UsageError(f"--only: unknown case(s) {', '.join(unknown) or '(empty list)'}")
    if not (math.isfinite(args.a_deg) and 0.0 < args.a_deg <= 100.0):
        raise UsageError(f"--a-deg {args.a_deg}: must be in (0, 100] deg")
    to_stdout = str(args.json) == "-"
    if not to_stdout:
        writable_file(args.json, "--json")
    if args.work_dir is not None:
        writable_dir(args.work_dir, "--work-dir")
    try:
        controllers.make_controller(args.controller)
    except controllers.ControllerUnavailable as exc:
        raise UsageError(f"--controller {args.controller}: {exc}") from None
    key_from_args(args)  # a key file that cannot be used: a usage error naming it
    out = sys.stderr if to_stdout else sys.stdout
    work = args.work_dir or Path(tempfile.mkdtemp(prefix="brakehil-faults-"))
    timer = CaseTimer(out)
    if args.attacks == "only":
        result = CampaignResult(controller=args.controller, cases=[], baselines=[], wall_s=0.0)
    else:
        try:
            result = run_campaign(
                controller=args.controller,
                work_dir=work,
                quick=args.quick,
                only=only,
                a_deg=args.a_deg,
                bus=args.bus,
                key_file=args.key_file,
                progress=timer.starting,
            )
        except LoopUnavailable as exc:
            raise UsageError(str(exc)) from None
    if args.attacks != "none":
        t0 = time.monotonic()
        timer.starting("attacks")
        result.attacks = run_attacks(work)
        result.wall_s += time.monotonic() - t0
    timer.starting(None)
    write_json(result.to_json(), args.json)
    head = f"{'fault':<30}{'bus':>5}{'det':>4}{'det ms':>8}{'safe ms':>8}{'rec':>6}{'unsafe':>7}{'ramp':>5}"
    say(head + f"{'lost':>5}", stream=out)
    for r in result.cases:
        num = lambda v: "-" if v is None else f"{v:.0f}"  # noqa: E731
        say(
            f"{r.fault:<30}{r.bus:>5}{'yes' if r.detected else 'NO':>4}{num(r.detection_ms):>8}"
            f"{num(r.safe_state_ms):>8}{r.recovered!s:>6}{r.unsafe_requests:>7}{r.ramp_violations:>5}"
            f"{r.lost_frames:>5}",
            stream=out,
        )
    for n in result.not_run:
        say(f"{n['fault']:<30} not run: {n['reason']}", stream=out)
    for a in result.attacks:
        det = "-" if a.detection_ms is None else f"{a.detection_ms:.1f}"
        say(
            f"{a.attack:<22}{'yes' if a.detected else 'NO':>4}{det:>8}  attacker frames sent "
            f"{a.attack_frames_sent}, accepted {a.attack_frames_accepted}",
            stream=out,
        )
    s = result.summary()
    fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    say(
        f"{s['detected']}/{s['classes']} detected (not detected: {', '.join(s['not_detected']) or 'none'}); "
        f"worst detection {fmt(s['worst_detection_ms'])} ms, worst time to safe state "
        f"{fmt(s['worst_safe_state_ms'])} ms; unsafe requests {s['unsafe_requests']}; "
        f"lost frames {s['lost_frames']}; {len(s['not_run'])} not run; wall {s['wall_s']:.1f} s, "
        f"CPU {s['cpu_s']:.1f} s",
        stream=out,
    )
    say(f"recordings in {work}; results in {'stdout' if to_stdout else args.json}", stream=out)
    ok = not s["not_detected_with_defined_reaction"] and s["unsafe_requests"] == 0 and s["lost_frames"] == 0
    ok = ok and s["attack_frames_accepted"] == 0 and not s["attacks_not_detected"]
    return 0 if ok else 1


class CaseTimer:
    """A line per finished case (name, wall time), flushed: the campaign reports each case as
    it starts, so a case is finished when the next one starts (``None``: the end)."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.current: str | None = None
        self.started = 0.0
        self.done = 0

    def starting(self, name: str | None) -> None:
        now = time.perf_counter()
        if self.current is not None:
            self.done += 1
            say(f"faults: [{self.done}] {self.current:<22} {now - self.started:6.1f} s", stream=self.stream)
        self.current, self.started = name, now
