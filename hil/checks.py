"""Deadline and brake-pressure checks on a recorded CAN log (any run, any recorder).

Input is the list of frames of a recording (python-can messages with their
receive timestamps), e.g. the harness's ``bus.log`` or a ``candump -L vcan0``
capture. A log that cannot be judged (no frame, no sensor frame, timestamps
that are NaN, all equal or running backwards) is a :class:`LogError`. The log
is cut into runs at the HIL_Run START/STOP markers (a log without markers is
one run). Per run:

Deadlines (:class:`TimingResult`): the tick of each request is the ESC_Tick of
the ESC_Status frame the ECU sends right after it, and the ESC_Diag frame after
that carries the ECU's own compute time for the tick (ESC_ComputeTime). The
tick's reference is the HIL_Clock frame of that tick (lockstep: the trigger;
realtime: the bench's time reference, sent right after the tick's sensor
frames). In every mode a tick is missed when it has no request, or when its
compute time exceeds the tick budget (the period). In realtime a tick is also
missed when its wall-clock latency (request minus clock frame) exceeds the
period, and the period jitter (|request period - period|) of every pair of
consecutive ticks must stay within ``jitter_max_rel`` of the period. In
lockstep the wall-clock latency only says how the host scheduled the
processes: it is reported, not judged. Each missed tick is counted under its
first cause (no request, compute time, latency). Counter continuity: every
step of every rolling counter must be +1.

Brake pressure (:class:`PressureResult`): requests within [0, p_max]; the actual
pressures' build-up and release rates within the hydraulic unit's limits; the
actual pressure explained by the requests through a pure delay and a first-order
lag (both identified from the log by a grid search over a model with the unit's
rate limits) that match the configured values; no request while ESC_Active is
0 and no pressure once the requests have been 0 long enough to release; full
release at the end.

Time axis for the pressure checks: sensor frame j of a message is at
``j * cycle time`` (the plant sends one per period, in order), request k at
``k * period`` (lockstep) or plus its measured latency (realtime).

:meth:`RunCheck.failures` names every failed check of a run and why.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import can
import numpy as np

from dbc import ContractError
from dbc.codec import Codec, Decoded, FrameError, RejectKind
from dbc.contract import AUTHENTICATED, SAFETY_MESSAGES, SESSION, WHEELS
from dbc.secoc import AUDIT_KINDS, LogAudit, announced_session, require_authentication, session_freshness

if TYPE_CHECKING:
    from ecu.nodeconfig import NodeConfig
    from plant.params import PlantParams

HIL_RUN_START = 1
RUN_MODE_REALTIME = 1
SENSOR_PREFIX = "VEH_"
MAX_REORDER_S = 1.0  # receive queues deliver frames out of order by fractions of a second, never more
# why a tick missed its deadline, in the order a missed tick is attributed
MISS_CAUSES = {
    "no_request": "no request",
    "compute_time": "compute time > {period} ms",
    "latency": "latency > {period} ms",
}


class LogError(ValueError):
    """A recording that cannot be read; the message names the file, the line and the reason."""


@dataclass(frozen=True)
class CheckLimits:
    """What the checks compare against (from the plant's EHB parameters and the ECU settings)."""

    period_s: float  # ECU tick
    p_max_bar: float  # ECU request clamp
    build_rate_bar_per_s: float  # hydraulic unit limits
    release_rate_bar_per_s: float
    delay_s: float  # configured transport delay
    tau_s: float  # configured first-order lag
    p_max_unit_bar: float  # hydraulic unit saturation
    delay_tol_s: float = 0.004
    tau_tol_rel: float = 0.25
    rate_tol_rel: float = 0.05
    fit_rms_max_bar: float = 2.0
    release_threshold_bar: float = 0.5
    min_excitation_bar: float = 5.0
    jitter_max_rel: float = 0.5  # realtime: |request period - period| <= this * period

    @classmethod
    def from_configs(cls, plant_params: PlantParams, node_config: NodeConfig) -> CheckLimits:
        b = plant_params.brakes
        return cls(
            period_s=node_config.period_s,
            p_max_bar=node_config.supervision.p_max_bar,
            build_rate_bar_per_s=b.build_rate_bar_per_s,
            release_rate_bar_per_s=b.release_rate_bar_per_s,
            delay_s=b.transport_delay_s,
            tau_s=b.time_constant_s,
            p_max_unit_bar=b.p_max_bar,
        )

    @property
    def settle_s(self) -> float:
        """Time after the requests fall to 0 by which the calipers must be released."""
        return self.delay_s + self.p_max_unit_bar / self.release_rate_bar_per_s + 5.0 * self.tau_s


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


@dataclass
class TimingResult:
    mode: str  # "lockstep", "realtime" or "unknown"
    ticks: int
    missed_deadlines: int
    missed_by_cause: dict[str, int]  # MISS_CAUSES -> ticks (each missed tick under its first cause)
    period_ms: float  # the tick budget
    compute_ms_p50: float | None  # the ECU's own compute time per tick (ESC_Diag ESC_ComputeTime)
    compute_ms_p99: float | None
    compute_ms_max: float | None
    ticks_without_compute_time: int  # ticks with a request but no ESC_Diag after it
    latency_ms_p50: float | None  # clock frame -> request (judged in realtime only)
    latency_ms_p99: float | None
    latency_ms_max: float | None
    period_jitter_ms_p99: float | None  # realtime only
    period_jitter_ms_max: float | None
    jitter_limit_ms: float | None  # realtime only
    jitter_violations: int  # consecutive-tick pairs beyond the jitter limit (realtime only)
    counter_breaks: dict[str, int]
    compute_ms: list[float] = field(default_factory=list, repr=False)
    latency_ms: list[float] = field(default_factory=list, repr=False)
    request_period_ms: list[float] = field(default_factory=list, repr=False)
    jitter_ms: list[float] = field(default_factory=list, repr=False)

    @property
    def passed(self) -> bool:
        return not self.failures()

    def failures(self) -> list[str]:
        """Why the timing check fails, one phrase per failed part ([] when it passes)."""
        out = []
        if self.ticks == 0:
            out.append("no ECU tick in the run (no HIL_Clock and no ESC_Status frame)")
        if self.missed_deadlines:
            counted = {c: n for c, n in self.missed_by_cause.items() if n}
            causes = ", ".join(
                (f"{n} " if len(counted) > 1 else "") + MISS_CAUSES[c].format(period=f"{self.period_ms:g}")
                for c, n in counted.items()
            )
            s = "s" if self.missed_deadlines != 1 else ""
            out.append(f"{self.missed_deadlines} missed deadline{s} ({causes})")
        if self.jitter_violations:
            out.append(
                f"period jitter > {self.jitter_limit_ms:g} ms at {self.jitter_violations} tick(s) "
                f"(max {self.period_jitter_ms_max:.1f} ms)"
            )
        breaks = {k: v for k, v in self.counter_breaks.items() if v}
        if breaks:
            out.append("counter breaks: " + ", ".join(f"{k} {v}" for k, v in sorted(breaks.items())))
        return out

    def summary(self) -> dict:
        d = {
            k: v
            for k, v in asdict(self).items()
            if k not in ("compute_ms", "latency_ms", "request_period_ms", "jitter_ms")
        }
        return {**d, "pass": self.passed, "failures": self.failures()}


@dataclass
class PressureResult:
    checks: dict[str, dict]  # name -> {"pass": bool | None (not applicable), ...figures}
    delay_ms: float | None  # identified
    tau_ms: float | None

    @property
    def passed(self) -> bool:
        return all(c["pass"] is not False for c in self.checks.values())

    def failures(self) -> list[str]:
        """Each failed pressure check with its figures against its limit ([] when all pass)."""
        return [f"{name} {_pressure_why(name, c)}" for name, c in self.checks.items() if c["pass"] is False]

    def summary(self) -> dict:
        return {
            **self.checks,
            "identified_delay_ms": self.delay_ms,
            "identified_tau_ms": self.tau_ms,
            "pass": self.passed,
        }


def _pressure_why(name: str, c: dict) -> str:
    if name == "requests_in_range":
        return f"{c['min_bar']:.1f}..{c['max_bar']:.1f} bar outside [0, {c['limit_bar']:g}] bar"
    if name in ("build_rate", "release_rate"):
        return f"{c['max_bar_per_s']:.0f} bar/s > {c['limit_bar_per_s']:.0f} bar/s"
    if name == "no_pressure_while_inactive":
        return (
            f"{c['status_request_mismatches']} ESC_Active/request mismatches, "
            f"{c['max_settled_pressure_bar']:.1f} bar left {c['settle_s']:.2f} s after the requests fell to 0"
        )
    if name == "release_at_end":
        return f"last request {c['last_request_bar']:.1f} bar, last actual {c['last_actual_bar']:.1f} bar"
    if name == "delay_and_lag":
        return (
            f"identified delay {c['delay_ms']:.0f} ms (configured {c['configured_delay_ms']:.0f}), "
            f"lag {c['tau_ms']:.0f} ms (configured {c['configured_tau_ms']:.0f}), "
            f"fit RMS {c['rms_bar']:.2f} bar"
        )
    return "failed"


@dataclass
class AuthResult:
    """The SecOC authenticators of a run (:class:`dbc.secoc.LogAudit`)."""

    session_source: str  # "HIL_Session" (announced in the run) or "run index and seed" (none announced)
    frames: int  # frames of authenticated messages
    verified: int  # of which followed by a matching, fresh authenticator
    failures: dict[str, int]  # per dbc.secoc.AUDIT_KINDS, plus "session_conflict"
    first_failures: list[str]

    @property
    def passed(self) -> bool:
        return not any(self.failures.values())

    def why(self) -> str:
        counted = ", ".join(f"{n} {AUDIT_KINDS.get(k, k)}" for k, n in self.failures.items() if n)
        return f"authentication: {sum(self.failures.values())} failures ({counted}); first: " + "; ".join(
            self.first_failures
        )

    def summary(self) -> dict:
        return {"judged": True, **asdict(self), "pass": self.passed}


@dataclass
class RunCheck:
    run: int | None
    frames: int
    invalid_frames: dict[str, int]  # frames in the recording that fail the DBC/E2E checks
    timing: TimingResult
    pressure: PressureResult
    auth: AuthResult | None = None  # None: the authenticators were not verified (no key given)

    @property
    def frames_passed(self) -> bool:
        return not any(self.invalid_frames.values()) and (self.auth is None or self.auth.passed)

    @property
    def passed(self) -> bool:
        return self.timing.passed and self.pressure.passed and self.frames_passed

    def failures(self) -> list[tuple[str, str]]:
        """(check, why) for every failed check: "timing", "pressure" and "frames" (invalid frames)."""
        out = [("timing", why) for why in self.timing.failures()]
        out += [("pressure", why) for why in self.pressure.failures()]
        bad = {k: v for k, v in self.invalid_frames.items() if v}
        if bad:
            out.append(("frames", "invalid frames: " + ", ".join(f"{k} {v}" for k, v in sorted(bad.items()))))
        if self.auth is not None and not self.auth.passed:
            out.append(("frames", self.auth.why()))
        return out

    def to_json(self) -> str:
        return json.dumps(
            {
                "run": self.run,
                "frames": self.frames,
                "invalid_frames": self.invalid_frames,
                "timing": self.timing.summary(),
                "pressure_checks": self.pressure.summary(),
                "authentication": self.auth.summary() if self.auth is not None else {"judged": False},
                "timing_pass": self.timing.passed,
                "pressure_pass": self.pressure.passed,
                "frames_pass": self.frames_passed,
                "pass": self.passed,
                "failures": [{"check": c, "why": w} for c, w in self.failures()],
            }
        )


# -- reading -------------------------------------------------------------------------------
def read_log(path: Path) -> list[can.Message]:
    """Every frame of a log at once (:func:`iter_log` checks it as it reads)."""
    return list(iter_log(path))


def iter_log(path: Path) -> Iterator[can.Message]:
    """Frames of a candump ``-L`` log, read line by line (own parser: a bad line is a
    :class:`LogError` with its number); ``.asc``/``.blf`` through python-can's readers. A log
    without frames, or whose timestamps are not finite, all equal or running backwards, is a
    :class:`LogError` too (nothing to judge), raised where it shows (the end, for the last two)."""
    path = Path(path)
    if path.is_dir():
        raise LogError(f"{path}: is a directory, not a log file")
    if not path.exists():
        raise LogError(f"{path}: cannot read: No such file or directory")
    axis = _TimeAxis(path)
    if path.suffix.lower() in (".asc", ".blf"):
        try:
            reader = iter(can.LogReader(str(path)))
            while True:
                try:
                    frame = next(reader)
                except StopIteration:
                    break
                axis.add(frame.timestamp, f"frame {axis.n + 1}")
                yield frame
        except LogError:
            raise
        except Exception as exc:  # the readers raise many types on corrupt input
            raise LogError(f"{path}: cannot read {path.suffix} log: {type(exc).__name__}: {exc}") from None
        axis.finish()
        return
    try:
        f = path.open("rb")
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc.strerror}") from None
    with f:
        offset = 0
        for no, raw in enumerate(f, 1):
            try:
                line = raw.decode("ascii")
            except UnicodeDecodeError as exc:
                byte = offset + exc.start
                raise LogError(f"{path}: not a text candump log (byte {byte} is not ASCII)") from None
            offset += len(raw)
            if not line.strip():
                continue
            frame = _parse_candump_line(line, path, no)
            axis.add(frame.timestamp, f"line {no}")
            yield frame
    axis.finish()


class _TimeAxis:
    """The checks of :func:`iter_log` on the timestamps, frame by frame (constant memory): finite,
    not all equal, going forwards (steps back of up to MAX_REORDER_S are receive-queue reordering;
    the checks sort)."""

    def __init__(self, path: Path) -> None:
        self.path, self.n, self.back, self.forward = path, 0, 0, 0
        self.first = self.last = math.nan

    def add(self, t: float, where: str) -> None:
        if not math.isfinite(t):
            raise LogError(f"{self.path}: {where}: timestamp {t} is not a finite number")
        if self.n:
            step = t - self.last
            if step < -MAX_REORDER_S:
                raise LogError(
                    f"{self.path}: {where}: timestamp goes back {-step:.3f} s (from {self.last} to {t})"
                )
            self.back += step < 0
            self.forward += step > 0
        else:
            self.first = t
        self.n += 1
        self.last = t

    def finish(self) -> None:
        if not self.n:
            raise LogError(f"{self.path}: no CAN frame in the log")
        if self.n > 1 and self.forward == 0 and self.back == 0:
            raise LogError(
                f"{self.path}: all {self.n} timestamps are equal ({self.first}): the log has no time axis"
            )
        if self.n > 1 and self.back >= self.forward:
            raise LogError(
                f"{self.path}: timestamps do not increase ({self.back} of {self.n - 1} steps go back)"
            )


def _parse_candump_line(line: str, path: Path, no: int) -> can.Message:
    def bad(reason: str) -> LogError:
        return LogError(f"{path}: line {no}: {reason}: {line.strip()[:80]!r}")

    parts = line.split()
    if len(parts) < 3 or not (parts[0].startswith("(") and parts[0].endswith(")")):
        raise bad("expected '(TIMESTAMP) INTERFACE ID#DATA'")
    try:
        ts = float(parts[0][1:-1])
    except ValueError:
        raise bad("timestamp is not a number") from None
    ident, sep, data = parts[2].partition("#")
    if not sep:
        raise bad("no '#' between identifier and data")
    if data.startswith("#") or data.upper().startswith("R"):
        raise bad("CAN FD and remote frames are not part of the brakehil DBC")
    if len(ident) not in (3, 8):
        raise bad("identifier must have 3 (standard) or 8 (extended) hex digits")
    try:
        fid = int(ident, 16)
        payload = bytes.fromhex(data)
    except ValueError:
        raise bad("identifier or data is not hexadecimal") from None
    if len(payload) > 8:
        raise bad(f"{len(payload)} data bytes (classic CAN carries at most 8)")
    return can.Message(
        timestamp=ts, arbitration_id=fid, data=payload, is_extended_id=len(ident) == 8, channel=parts[1]
    )


def iter_runs(
    frames: Iterable[can.Message], codec: Codec
) -> Iterator[tuple[int | None, str | None, list[can.Message]]]:
    """Cut at HIL_Run markers: (run index, mode, frames of the run), one run at a time: a run is
    yielded at its STOP marker (or the next START), so only the run being read is in memory.
    Frames outside runs are dropped; a log without any marker is one run."""
    run_id = codec.message("HIL_Run").frame_id
    current: list[can.Message] | None = None
    head: tuple[int | None, str | None] = (None, None)
    unmarked: list[can.Message] | None = []  # the frames so far, while no marker has been seen
    for f in frames:
        if f.arbitration_id == run_id and not f.is_extended_id:
            try:
                d = codec.decode(f)
            except FrameError:
                continue
            unmarked = None
            if current is not None:
                yield (*head, current)
            if d.signals["HIL_Run_State"] == HIL_RUN_START:
                mode = "realtime" if d.signals["HIL_Run_Mode"] == RUN_MODE_REALTIME else "lockstep"
                current, head = [], (int(d.signals["HIL_Run_Index"]), mode)
            else:
                current = None
            continue
        if current is not None:
            current.append(f)
        elif unmarked is not None:
            unmarked.append(f)
    if current is not None:
        yield (*head, current)
    if unmarked is not None:
        yield (None, None, unmarked)


# -- checks --------------------------------------------------------------------------------
def check_run(
    frames: list[can.Message],
    limits: CheckLimits,
    codec: Codec,
    *,
    run: int | None = None,
    mode: str | None = None,
    key: bytes | None = None,
    seed: bytes = b"",
) -> RunCheck:
    """The checks of one run. With ``key`` also its SecOC authenticators (:func:`check_auth`;
    the session is the one the run's HIL_Session announces, else that of ``run`` and ``seed``)."""
    invalid = {k.value: 0 for k in RejectKind}
    decoded = []
    # Judge the frames in the order they were sent: the receive timestamp is taken when a frame
    # is queued, but vcan delivers each CPU's queue on its own, so a sender that moves between
    # CPUs can be received out of order (seen in a 2-CPU guest whose realtime nodes starved one
    # CPU's queue for 0.2 s). On a CAN bus both orders are the same.
    ordered = sorted(frames, key=lambda m: m.timestamp)
    for f in ordered:
        try:
            decoded.append(codec.decode(f))
        except FrameError as exc:
            invalid[exc.kind.value] += 1
    timing, req_times = _timing(decoded, limits, codec, mode)
    pressure = _pressure(decoded, limits, codec, timing.mode, req_times)
    auth = None if key is None else check_auth(ordered, decoded, codec, key, run=run, seed=seed)
    return RunCheck(
        run=run, frames=len(frames), invalid_frames=invalid, timing=timing, pressure=pressure, auth=auth
    )


def check_auth(
    frames: list[can.Message],
    decoded: list[Decoded],
    codec: Codec,
    key: bytes,
    *,
    run: int | None,
    seed: bytes = b"",
) -> AuthResult:
    """The run's authenticators (:class:`dbc.secoc.LogAudit`) in the order of ``frames``, under the
    session its HIL_Session frame announces (two different announcements: a failure), else the
    session of ``run`` (0 without markers) and ``seed`` (a standalone session's)."""
    sessions = list(dict.fromkeys(announced_session(d.signals) for d in decoded if d.name == SESSION))
    session = sessions[0] if sessions else session_freshness(run or 0, seed)
    protected = {codec.message(n).frame_id: n for n in AUTHENTICATED}
    audit = LogAudit(key, session, protected)
    for f in frames:
        audit.add(f)
    audit.finish()
    failures = {**audit.failures, "session_conflict": max(len(sessions) - 1, 0)}
    first = list(audit.first)
    if len(sessions) > 1:
        first.insert(0, f"{len(sessions)} different sessions announced in one run (HIL_Session)")
    return AuthResult(
        session_source="HIL_Session" if sessions else "run index and seed",
        frames=audit.frames,
        verified=audit.verified,
        failures=failures,
        first_failures=first,
    )


def check_log(
    path: Path,
    limits: CheckLimits,
    codec: Codec | None = None,
    *,
    key: bytes | None = None,
    seed: bytes = b"",
) -> list[RunCheck]:
    """Every run of the log checked, one run in memory at a time (with ``key``: its SecOC
    authenticators too, :func:`check_run`); a log (or a run) without any sensor frame is a
    :class:`LogError`, as is a DBC whose safety messages lack E2E (or, with ``key``, their
    authenticator frames)."""
    codec = codec or Codec()
    try:
        codec.require_protection(SAFETY_MESSAGES)
        if key is not None:
            require_authentication(codec, AUTHENTICATED)
    except ContractError as exc:
        raise LogError(str(exc)) from None
    sensor_ids = {m.frame_id for m in codec.db.messages if m.name.startswith(SENSOR_PREFIX)}
    results: list[RunCheck] = []
    unmarked = False
    for r, m, frames in iter_runs(iter_log(path), codec):
        unmarked = r is None and m is None
        if not any(f.arbitration_id in sensor_ids and not f.is_extended_id for f in frames):
            where = "the log" if unmarked and not results else f"run {'-' if r is None else r}"
            raise LogError(
                f"{path}: no sensor frame ({SENSOR_PREFIX}* message) in {where}: nothing to check against"
            )
        results.append(check_run(frames, limits, codec, run=r, mode=m, key=key, seed=seed))
        del frames
    return results


def _timing(
    decoded: list[Decoded], limits: CheckLimits, codec: Codec, mode: str | None
) -> tuple[TimingResult, dict[int, float]]:
    clocks: dict[int, float] = {}
    req_of_tick: dict[int, float] = {}
    compute_of_tick: dict[int, float] = {}
    counters: dict[str, int | None] = {}
    breaks: dict[str, int] = {}
    last_req: float | None = None
    last_tick: int | None = None  # the tick of the last ESC_Status, until its ESC_Diag
    for d in decoded:
        if d.counter is not None:
            prev = counters.get(d.name)
            if prev is not None and (d.counter - prev) % 16 != 1:
                breaks[d.name] = breaks.get(d.name, 0) + 1
            breaks.setdefault(d.name, 0)
            counters[d.name] = d.counter
        if d.name == "HIL_Clock":
            clocks.setdefault(int(d.signals["HIL_Clock_Tick"]), d.timestamp)
        elif d.name == "ESC_BrakeRequest":
            last_req, last_tick = d.timestamp, None
        elif d.name == "ESC_Status" and last_req is not None:
            last_tick = int(d.signals["ESC_Tick"])
            req_of_tick.setdefault(last_tick, last_req)
            last_req = None
        elif d.name == "ESC_Diag" and last_tick is not None:
            compute_of_tick.setdefault(last_tick, float(d.signals["ESC_ComputeTime"]))
            last_tick = None
    if mode is None:
        if clocks:
            ks = sorted(clocks)
            clock_steps = np.diff([clocks[k] for k in ks])
            mode = (
                "realtime"
                if clock_steps.size and abs(np.median(clock_steps) - limits.period_s) < 2e-3
                else "lockstep"
            )
        else:
            mode = "realtime" if req_of_tick else "unknown"
    period_ms = limits.period_s * 1e3
    judge_latency = mode == "realtime"
    # the ticks the run should have had: every clock frame, else the span of the ticks answered
    if clocks:
        expected = sorted(clocks)
    else:
        ks = sorted(req_of_tick)
        expected = list(range(ks[0], ks[-1] + 1)) if ks else []
    latency: list[float] = []
    causes = dict.fromkeys(MISS_CAUSES, 0)
    for k in expected:
        tr = req_of_tick.get(k)
        lat = (tr - clocks[k]) * 1e3 if tr is not None and k in clocks else None
        if lat is not None:
            latency.append(lat)
        if tr is None:
            causes["no_request"] += 1
        elif compute_of_tick.get(k, 0.0) > period_ms:
            causes["compute_time"] += 1
        elif judge_latency and lat is not None and lat > period_ms:
            causes["latency"] += 1
    compute = [compute_of_tick[k] for k in sorted(compute_of_tick)]
    periods: list[float] = []
    if mode == "realtime":
        ks = sorted(req_of_tick)
        periods = [(req_of_tick[b] - req_of_tick[a]) * 1e3 for a, b in itertools.pairwise(ks) if b == a + 1]
    jitter = [abs(p - period_ms) for p in periods]
    jitter_limit = limits.jitter_max_rel * period_ms if mode == "realtime" else None
    t_req = {
        k: k * limits.period_s + ((req_of_tick[k] - clocks[k]) if mode == "realtime" and k in clocks else 0.0)
        for k in req_of_tick
    }
    result = TimingResult(
        mode=mode,
        ticks=len(expected),
        missed_deadlines=sum(causes.values()),
        missed_by_cause=causes,
        period_ms=period_ms,
        compute_ms_p50=_pct(compute, 50),
        compute_ms_p99=_pct(compute, 99),
        compute_ms_max=max(compute, default=None),
        ticks_without_compute_time=sum(1 for k in req_of_tick if k not in compute_of_tick),
        latency_ms_p50=_pct(latency, 50),
        latency_ms_p99=_pct(latency, 99),
        latency_ms_max=max(latency, default=None),
        period_jitter_ms_p99=_pct(jitter, 99) if mode == "realtime" else None,
        period_jitter_ms_max=max(jitter, default=None) if mode == "realtime" else None,
        jitter_limit_ms=jitter_limit,
        jitter_violations=sum(1 for j in jitter if j > jitter_limit) if jitter_limit is not None else 0,
        counter_breaks=breaks,
        compute_ms=compute,
        latency_ms=latency,
        request_period_ms=periods,
        jitter_ms=jitter,
    )
    return result, t_req


def _pressure(
    decoded: list[Decoded], limits: CheckLimits, codec: Codec, mode: str, t_req: dict[int, float]
) -> PressureResult:
    cycle = (codec.message("VEH_BrakePressure").cycle_time or 10) * 1e-3
    # Sample index of each actual-pressure frame, robust to frames missing from the log: after
    # HIL_Clock k (sent right after the tick's sensor frames) the n-th frame is sample k * ratio + n
    # (a frame that cannot be placed so is left out); without clock frames, the rolling counter's steps.
    ratio = round(limits.period_s / cycle)
    frames: list[Decoded] = []
    index: list[int] = []
    clock: int | None = None
    last_counter: int | None = None
    since, j, in_sync = 0, -1, True
    for d in decoded:
        if d.name == "HIL_Clock":
            clock, since, in_sync = int(d.signals["HIL_Clock_Tick"]), 0, True
        elif d.name == "VEH_BrakePressure":
            since += 1
            gap = last_counter is not None and d.counter is not None and (d.counter - last_counter) % 16 != 1
            last_counter = d.counter
            if clock is not None:
                in_sync = in_sync and not gap and since <= ratio
                if not in_sync:
                    continue  # frames are missing before this one: it cannot be placed until the next clock
                j = clock * ratio + since
            else:
                j += ((_counter(d) - _counter(frames[-1])) % 16 or 16) if frames else 1
            frames.append(d)
            index.append(j)
    p_act = np.array([[d.signals[f"VEH_P_{w}"] for w in WHEELS] for d in frames], dtype=float).reshape(-1, 4)
    reqs: list[tuple[float, tuple]] = []
    active_pairs: list[tuple[bool, tuple]] = []
    last_p: tuple | None = None
    for d in decoded:
        if d.name == "ESC_BrakeRequest":
            last_p = tuple(d.signals[f"ESC_P_Req_{w}"] for w in WHEELS)
        elif d.name == "ESC_Status" and last_p is not None:
            k = int(d.signals["ESC_Tick"])
            if k in t_req:
                reqs.append((t_req[k], last_p))
            active_pairs.append((bool(d.signals["ESC_Active"]), last_p))
            last_p = None
    reqs.sort()
    checks: dict[str, dict] = {}
    all_req = np.array([p for _, p in reqs], dtype=float).reshape(-1, 4)
    lo = float(all_req.min()) if all_req.size else 0.0
    hi = float(all_req.max()) if all_req.size else 0.0
    checks["requests_in_range"] = {
        "pass": bool(lo >= 0.0 and hi <= limits.p_max_bar + 1e-6),
        "min_bar": lo,
        "max_bar": hi,
        "limit_bar": limits.p_max_bar,
    }
    inconsistent = sum(1 for act, p in active_pairs if act != any(v > 0.0 for v in p))
    # rates of the actual pressures (one quantum of 0.1 bar per sample allowed on top)
    if p_act.shape[0] >= 2:
        dp = np.diff(p_act, axis=0) / (np.diff(np.array(index, dtype=float)) * cycle)[:, None]
        build, release = float(dp.max()), float(-dp.min())
    else:
        build = release = 0.0
    q = 0.1 / cycle
    build_lim = limits.build_rate_bar_per_s * (1 + limits.rate_tol_rel) + q
    rel_lim = limits.release_rate_bar_per_s * (1 + limits.rate_tol_rel) + q
    checks["build_rate"] = {"pass": build <= build_lim, "max_bar_per_s": build, "limit_bar_per_s": build_lim}
    checks["release_rate"] = {
        "pass": release <= rel_lim,
        "max_bar_per_s": release,
        "limit_bar_per_s": rel_lim,
    }
    # requests as a zero-order hold on the sensor time axis
    t_act = np.array(index, dtype=float) * cycle
    req_at = _hold(reqs, t_act)
    # no pressure while inactive: requests all 0 for longer than the release time
    zero_since = _zero_since(reqs, t_act)
    settled = (t_act - zero_since) >= limits.settle_s
    residual = p_act[settled].max() if settled.any() else 0.0
    checks["no_pressure_while_inactive"] = {
        "pass": bool(inconsistent == 0 and residual <= limits.release_threshold_bar),
        "status_request_mismatches": inconsistent,
        "max_settled_pressure_bar": float(residual),
        "settle_s": limits.settle_s,
    }
    end_req = float(max(reqs[-1][1])) if reqs else 0.0
    end_act = float(p_act[-1].max()) if p_act.size else 0.0
    checks["release_at_end"] = {
        "pass": bool(end_req == 0.0 and end_act <= limits.release_threshold_bar),
        "last_request_bar": end_req,
        "last_actual_bar": end_act,
    }
    delay_ms = tau_ms = None
    # samples whose request history is incomplete in the log (a tick without its request) are not fitted
    missing = [
        k * limits.period_s
        for k in range(min(t_req, default=0), max(t_req, default=-1) + 1)
        if k not in t_req
    ]
    horizon = limits.delay_s + 5.0 * limits.tau_s + limits.period_s
    usable = np.ones(t_act.size, dtype=bool)
    for tm in missing:
        usable &= ~((t_act >= tm) & (t_act <= tm + horizon))
    if hi >= limits.min_excitation_bar and usable.sum() > 10:
        delay, tau, rms = identify_delay_lag(t_act, req_at, p_act, limits, reqs, usable=usable)
        delay_ms, tau_ms = delay * 1e3, tau * 1e3
        ok = (
            abs(delay - limits.delay_s) <= limits.delay_tol_s + (1e-3 if mode == "realtime" else 0.0)
            and abs(tau - limits.tau_s) <= limits.tau_tol_rel * limits.tau_s
            and rms <= limits.fit_rms_max_bar
        )
        checks["delay_and_lag"] = {
            "pass": bool(ok),
            "delay_ms": delay_ms,
            "tau_ms": tau_ms,
            "rms_bar": rms,
            "configured_delay_ms": limits.delay_s * 1e3,
            "configured_tau_ms": limits.tau_s * 1e3,
        }
    else:
        checks["delay_and_lag"] = {"pass": None, "reason": "no pressure request to identify from"}
    return PressureResult(checks=checks, delay_ms=delay_ms, tau_ms=tau_ms)


def _counter(d: Decoded) -> int:
    """The rolling counter of a decoded sensor frame (every sensor message has E2E)."""
    assert d.counter is not None
    return d.counter


def _hold(reqs: list[tuple[float, tuple]], t: np.ndarray) -> np.ndarray:
    out = np.zeros((t.size, 4))
    if not reqs:
        return out
    times = np.array([r[0] for r in reqs])
    vals = np.array([r[1] for r in reqs], dtype=float)
    idx = np.searchsorted(times, t + 1e-9, side="right") - 1
    ok = idx >= 0
    out[ok] = vals[idx[ok]]
    return out


def _zero_since(reqs: list[tuple[float, tuple]], t: np.ndarray) -> np.ndarray:
    """For each time, since when every request has been 0 (inf while a request is > 0)."""
    since = np.full(t.size, np.inf)
    start = 0.0
    events = []  # (time, all_zero)
    for tr, p in reqs:
        events.append((tr, max(p) == 0.0))
    j, state, start = 0, True, -np.inf
    for i, ti in enumerate(t):
        while j < len(events) and events[j][0] <= ti + 1e-9:
            zero = events[j][1]
            if zero and not state:
                start = events[j][0]
            state = zero
            j += 1
        since[i] = start if state else np.inf
    return since


def identify_delay_lag(
    t_act: np.ndarray,
    req_at: np.ndarray,
    p_act: np.ndarray,
    limits: CheckLimits,
    reqs: list[tuple[float, tuple]],
    *,
    usable: np.ndarray | None = None,
) -> tuple[float, float, float]:
    """Grid search for the pure delay and the first-order time constant that explain the log.

    The model is the hydraulic unit's structure (delay -> saturation -> lag -> rate limits) on a
    1 ms grid, driven by the requests as held between their times; every (delay, tau) pair is
    simulated at once (numpy over the grid) and the one with the least RMS error is returned.
    """
    dt = 1e-3
    delays = np.arange(0.0, 0.041, 0.001)
    taus = np.arange(0.010, 0.2001, 0.005)
    dd, tt = np.meshgrid(delays, taus, indexing="ij")
    dd, tt = dd.ravel(), tt.ravel()
    n_fine = round(t_act[-1] / dt) + 1
    t_fine = np.arange(n_fine) * dt
    req_fine = np.clip(_hold(reqs, t_fine), 0.0, limits.p_max_unit_bar)
    lag = 1.0 - np.exp(-dt / taus)[:, None]
    up, down = limits.build_rate_bar_per_s * dt, limits.release_rate_bar_per_s * dt
    shifts = np.round(delays / dt).astype(int)
    # The model is time-invariant and at rest (0 bar, no request) before the first request, so
    # its response to the requests delayed by d is its undelayed response shifted by d: one
    # simulation per time constant, then every delay is a shifted read of it.
    traj = np.empty((n_fine, taus.size, 4))  # state before fine step i, undelayed requests
    p = np.zeros((taus.size, 4))
    for i in range(n_fine):
        traj[i] = p
        step = np.clip((req_fine[i] - p) * lag, -down, up)
        p = np.clip(p + step, 0.0, limits.p_max_unit_bar)
    sample_at = {round(t / dt): s for s, t in enumerate(t_act) if usable is None or usable[s]}
    samples = list(sample_at.items())
    err = np.zeros((delays.size, taus.size))
    for c in range(0, len(samples), 256):
        chunk = samples[c : c + 256]
        at = np.array([i for i, _ in chunk])[:, None] - shifts[None, :]  # (samples, delays)
        p_model = np.where((at >= 0)[:, :, None, None], traj[np.clip(at, 0, n_fine - 1)], 0.0)
        p_meas = p_act[[s for _, s in chunk]][:, None, None, :]
        err += ((p_model - p_meas) ** 2).sum(axis=(0, 3))
    err_flat = err.ravel()
    n_samples = 4 * len(samples)
    rms = np.sqrt(err_flat / max(n_samples, 1))
    best = int(np.argmin(rms))
    return float(dd[best]), float(tt[best]), float(rms[best])


# -- aggregation over a series -------------------------------------------------------------
def summarize(checks: list[RunCheck]) -> dict:
    """``summary.json``'s "timing" and "pressure_checks" over every run."""
    lat = [v for c in checks for v in c.timing.latency_ms]
    jit = [v for c in checks for v in c.timing.jitter_ms]
    comp = [v for c in checks for v in c.timing.compute_ms]
    timing = {
        "ticks": sum(c.timing.ticks for c in checks),
        "missed_deadlines": sum(c.timing.missed_deadlines for c in checks),
        "missed_by_cause": {
            cause: sum(c.timing.missed_by_cause.get(cause, 0) for c in checks) for cause in MISS_CAUSES
        },
        "period_ms": checks[0].timing.period_ms if checks else None,
        "latency_judged": any(c.timing.mode == "realtime" for c in checks),
        "compute_ms_p50": _pct(comp, 50),
        "compute_ms_p99": _pct(comp, 99),
        "compute_ms_max": max(comp, default=None),
        "ticks_without_compute_time": sum(c.timing.ticks_without_compute_time for c in checks),
        "latency_ms_p50": _pct(lat, 50),
        "latency_ms_p99": _pct(lat, 99),
        "latency_ms_max": max(lat, default=None),
        "period_jitter_ms_p99": _pct(jit, 99),
        "period_jitter_ms_max": max(jit, default=None),
        "jitter_violations": sum(c.timing.jitter_violations for c in checks),
        "counter_breaks": sum(sum(c.timing.counter_breaks.values()) for c in checks),
        "invalid_frames": sum(sum(c.invalid_frames.values()) for c in checks),
        "runs_failed": sum(not c.timing.passed for c in checks),
        "pass": all(c.timing.passed for c in checks),
    }
    names = sorted({n for c in checks for n in c.pressure.checks})
    pressure: dict = {}
    for n in names:
        res = [c.pressure.checks[n]["pass"] for c in checks if n in c.pressure.checks]
        pressure[n] = {
            "passed": sum(r is True for r in res),
            "failed": sum(r is False for r in res),
            "not_applicable": sum(r is None for r in res),
        }
    delays = [c.pressure.delay_ms for c in checks if c.pressure.delay_ms is not None]
    taus = [c.pressure.tau_ms for c in checks if c.pressure.tau_ms is not None]
    pressure["identified_delay_ms"] = {"min": min(delays), "max": max(delays)} if delays else None
    pressure["identified_tau_ms"] = {"min": min(taus), "max": max(taus)} if taus else None
    pressure["pass"] = all(c.pressure.passed for c in checks)
    audits = [c.auth for c in checks if c.auth is not None]
    judged = bool(audits) and len(audits) == len(checks)  # every run's authenticators verified
    kinds = (*AUDIT_KINDS, "session_conflict")
    authentication = {
        "judged": judged,
        "frames": sum(a.frames for a in audits),
        "verified": sum(a.verified for a in audits),
        "failures": {k: sum(a.failures.get(k, 0) for a in audits) for k in kinds},
        "pass": all(a.passed for a in audits) if judged else None,  # None: not judged (no key)
    }
    return {"timing": timing, "pressure_checks": pressure, "authentication": authentication}


# -- report section ------------------------------------------------------------------------
def save_timing_samples(path: Path, checks: list[RunCheck]) -> None:
    """Per-tick latency, compute time and period jitter of every run (for the report's histograms)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        path,
        latency_ms=np.array([v for c in checks for v in c.timing.latency_ms], dtype=float),
        compute_ms=np.array([v for c in checks for v in c.timing.compute_ms], dtype=float),
        jitter_ms=np.array([v for c in checks for v in c.timing.jitter_ms], dtype=float),
    )

