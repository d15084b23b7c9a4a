"""The plant process: the vehicle plant on the bus, sending sensor frames and applying requests.

The plant itself (:class:`plant.vehicle.Plant`, with its EHB model) is not
changed: this node feeds it the steering profile and the caliper pressure
requests received in ESC_BrakeRequest, and sends every sensor message of the
DBC at its cycle time. The hydraulic unit's supervision lives here: when no
valid request has arrived for ``request_timeout_s`` the unit releases (requests
taken as 0), the fail-safe state of an ESC hydraulic unit.

Schedules:

- ``lockstep``: every ``tick_period_s`` of simulated time the node sends the
  sensor frames, then HIL_Clock (the test bench's tick), waits for the ECU's
  answer (ESC_Status with that tick, after ESC_BrakeRequest) and only then
  advances simulated time; the run is deterministic. On a direct in-process link
  (:mod:`dbc.link`) the ECU has answered before the clock frame's ``send``
  returns, so nothing waits.
- ``realtime``: input step k at ``t0 + k * input_step`` on the monotonic
  clock with the request that had arrived by then; sensor frames at their
  cycle (HIL_Clock every tick as the time reference of the recording).

The harness drives runs with the JSON lines of :mod:`dbc.control` on stdin
(:func:`serve`). The sensor signals come from :func:`dbc.contract.sensor_signals`.
The plant never imports ``ecu``.
"""

from __future__ import annotations

import gc
import json
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import can
import numpy as np

from dbc import control
from dbc.bus import transport_echoes
from dbc.codec import Codec, FrameError, OwnFrames, RejectKind, RxMonitor, SurvivingListener
from dbc.contract import (
    AUTHENTICATED_RX,
    BASE_SENSOR_MESSAGES,
    CLOCK,
    REQUEST,
    RUN_INDEX_MODULUS,
    SENSOR_MESSAGES,
    STATUS,
    auth_message,
    check_period,
    request_pressures,
    sensor_signals,
)
from dbc.e2e import CounterCheck, CounterStatus
from dbc.fieldmeta import meta
from dbc.link import LinkEnd
from dbc.secoc import AUTH_ID_OFFSET, Pairing, SecOC, require_node_contract, session_freshness
from plant.interface import Driver, Measurement, PlantInput
from plant.params import PlantParams
from plant.sensors import SensorConfig, SensorSet
from plant.vehicle import Plant

DEFAULT_PATH = Path(__file__).with_name("node.yaml")
StopCondition = Callable[[Measurement], bool]


@dataclass(frozen=True)
class PlantNodeConfig:
    """Settings of the plant process (loaded by the harness from plant/node.yaml)."""

    input_step_s: float = field(metadata=meta("s", ge=1e-4, le=0.01))
    sensor_period_s: float = field(metadata=meta("s", ge=0.001, le=0.1))
    tick_period_s: float = field(metadata=meta("s", ge=0.001, le=0.1))
    record_period_s: float = field(metadata=meta("s", ge=0.001, le=0.1))
    send_sideslip: bool
    request_timeout_s: float = field(metadata=meta("s", ge=0.005, le=1.0))
    answer_timeout_s: float = field(metadata=meta("s", ge=0.001, le=60.0))
    sensors: SensorConfig  # the production sensor set's errors (plant/sensors.py)

    def __post_init__(self) -> None:
        if 0.0 < self.request_timeout_s < self.tick_period_s:  # (a value <= 0: the range check names it)
            raise ValueError(
                f"request_timeout_s = {self.request_timeout_s} s is shorter than one tick "
                f"(tick_period_s = {self.tick_period_s} s): every request would time out"
            )
        check_period(self.tick_period_s, "tick_period_s", CLOCK)
        for name in SENSOR_MESSAGES:
            check_period(self.sensor_period_s, "sensor_period_s", name)
        SensorSet(self.sensors, self.sensor_period_s)  # sensors.latency_s: a whole number of frames


def _every(period: float, step: float, what: str) -> int:
    n = round(period / step)
    if n < 1 or abs(n * step - period) > 1e-9:
        raise ValueError(f"{what} = {period} s must be an integer multiple of input_step_s = {step} s")
    return n


class RequestListener(SurvivingListener):
    """Receives ESC_BrakeRequest (checked: length, CRC, range, counter; a pressure above the hydraulic
    unit's ``p_max_bar`` is clamped to it and counted) and ESC_Status (the tick answer).

    With SecOC a frame's integrity (length, CRC) is checked on arrival, before it waits for its
    authenticator: a corrupt frame is an integrity reject (``integrity_rejected``), and its
    authenticator, which then matches nothing, is not counted again as an authentication reject.
    An exception raised while receiving is counted (``rx_errors``) and receiving goes on."""

    def __init__(
        self, codec: Codec, *, p_max_bar: float = math.inf, secoc: SecOC | None = None, echoes: int = 0
    ) -> None:
        self.codec = codec
        self.p_max_bar = p_max_bar  # the hydraulic unit's maximum: a request above it is clamped, counted
        self._req_id = codec.message(REQUEST).frame_id
        self._status_id = codec.message(STATUS).frame_id
        self.pairing = None if secoc is None else Pairing(secoc, {self._req_id})
        sent = (*SENSOR_MESSAGES, CLOCK, *(auth_message(n) for n in AUTHENTICATED_RX if secoc is not None))
        # echoes: how often the transport hands the plant's own frames back (dbc.bus.transport_echoes)
        self.own = OwnFrames({codec.message(n).frame_id for n in sent}, echoes=echoes)
        self.monitor: RxMonitor | None = None  # observes accepted requests and rejections (campaigns)
        self._lock = threading.Condition()
        self.reset()

    def reset(self) -> None:
        with self._lock:
            self.requests: list[tuple[float, tuple[float, float, float, float]]] = []  # (monotonic, p)
            self.answered: dict[int, float] = {}  # tick -> monotonic arrival of its ESC_Status
            self.rejected = 0
            self.auth_rejected = 0  # requests without a valid, fresh authenticator (also in rejected)
            self.integrity_rejected = 0  # authenticated requests failing length or CRC (also in rejected)
            self._corrupt: set[int] = set()  # identifiers whose last frame failed its integrity check
            self.intrusions = 0  # frames with the plant's own identifiers from another sender
            self.over_limit = 0  # requests with a pressure above p_max_bar (clamped to it)
            self.rx_errors = 0
            self._counter = {REQUEST: CounterCheck(1), STATUS: CounterCheck(1)}

    def on_message_received(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        if msg.is_error_frame:
            return
        if fid in self.own.own_ids:
            if self.own.intrusion(msg):
                if self.monitor is not None:
                    self.monitor.rejected(RejectKind.INTRUSION)
                with self._lock:
                    self.intrusions += 1
            return
        pairing = self.pairing
        if pairing is not None and fid in pairing.auth_ids:
            frame, discarded = pairing.authenticator(msg)
            protected_id = fid - AUTH_ID_OFFSET
            orphan = frame is None and protected_id not in self._corrupt
            self._corrupt.discard(protected_id)
            for _ in range(discarded + orphan):
                self._auth_reject()
            if frame is None:
                return
            msg, fid = frame, frame.arbitration_id
        elif pairing is not None and fid in pairing.protected_ids:
            try:  # a corrupt frame is rejected as what it is, and never waits for an authenticator
                self.codec.check_integrity(msg)
            except FrameError as exc:
                self._integrity_reject(exc.kind)
                self._corrupt.add(fid)
                return
            self._corrupt.discard(fid)
            for _ in range(pairing.frame(msg)):
                self._auth_reject()  # pushed out: it never got an authenticator
            return
        if fid not in (self._req_id, self._status_id):
            return
        now = time.monotonic()
        try:
            d = self.codec.decode(msg)
        except FrameError:
            with self._lock:
                self.rejected += 1
            return
        assert d.counter is not None  # ESC_BrakeRequest and ESC_Status carry E2E counters
        status = self._counter[d.name].step(d.counter)
        with self._lock:
            if status in (CounterStatus.REPEATED, CounterStatus.WRONG_SEQUENCE):
                self.rejected += 1
                return
            if d.name == REQUEST:
                if self.monitor is not None:
                    self.monitor.accepted(msg)
                p = request_pressures(d.signals)
                if max(p) > self.p_max_bar:
                    self.over_limit += 1
                    p = tuple(min(v, self.p_max_bar) for v in p)  # type: ignore[assignment]
                self.requests.append((now, p))
            else:
                self.answered[int(d.signals["ESC_Tick"])] = now
            self._lock.notify_all()

    def _integrity_reject(self, kind: RejectKind) -> None:
        if self.monitor is not None:
            self.monitor.rejected(kind)
        with self._lock:
            self.rejected += 1
            self.integrity_rejected += 1

    def _auth_reject(self) -> None:
        if self.monitor is not None:
            self.monitor.rejected(RejectKind.AUTH)
        with self._lock:
            self.rejected += 1
            self.auth_rejected += 1

    def wait_answer(self, tick: int, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while tick not in self.answered:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._lock.wait(remaining)
            return True

    def latest_before(self, t_monotonic: float, start: int) -> int:
        """Index of the last request that arrived by ``t_monotonic`` (scanning from ``start``), or -1."""
        with self._lock:
            i = start
            while i + 1 < len(self.requests) and self.requests[i + 1][0] <= t_monotonic:
                i += 1
            return i

    def latest(self) -> tuple[float, tuple[float, float, float, float]] | None:
        with self._lock:
            return self.requests[-1] if self.requests else None


TRACE_SCALARS = (
    "t_s",
    "x_m",
    "y_m",
    "psi_rad",
    "vx_mps",
    "vy_mps",
    "yaw_rate_radps",
    "ax_mps2",
    "ay_mps2",
    "beta_rad",
    "swa_rad",
    "swa_rate_radps",
    "delta_rad",
    "alpha_r_rad",
)
# p_req_bar: the requests as applied at the plant input
TRACE_QUADS = ("wheel_speed_radps", "p_act_bar", "alpha_rad", "kappa", "fz_n", "p_req_bar")


@dataclass
class PlantRunReport:
    """What the plant process reports at the end of a run."""

    run: int
    mode: str
    ticks: int
    unanswered_ticks: int  # lockstep: ticks the ECU did not answer within answer_timeout_s
    sent: dict[str, int]
    rejected_requests: int
    auth_rejected_requests: int  # of which without a valid, fresh authenticator (SecOC)
    integrity_rejected_requests: int  # of which corrupt on arrival (length, CRC), before SecOC
    intrusions: int  # frames with the plant's own identifiers from another sender
    rx_errors: int  # exceptions while receiving (transport or listener), survived
    over_limit_requests: int  # requests above the hydraulic unit's p_max (clamped to it)
    failsafe_steps: int  # input steps spent with the requests released by the timeout
    late_slots: int  # realtime: sensor slots sent more than one input step late
    trace: str | None

    def to_json(self) -> str:
        return json.dumps(self.__dict__, sort_keys=True)


class PlantNode:
    """Runs one manoeuvre at a time on the bus.

    ``secoc`` signs the sensor and clock frames and verifies the requests (:mod:`dbc.secoc`);
    every session passes one (``brakehil plant``, the harness, the in-process loop): without
    it the node is a block under unit test."""

    def __init__(
        self,
        plant: Plant,
        config: PlantNodeConfig,
        bus: can.BusABC | LinkEnd,
        codec: Codec | None = None,
        *,
        secoc: SecOC | None = None,
    ):
        self.plant = plant
        self.config = config
        self.bus = bus
        self.codec = codec or Codec()
        # refuse to run a safety message unchecked, or (with a key) unauthenticated
        require_node_contract(self.codec, authenticated=secoc is not None)
        self.secoc = secoc  # authenticator frames (dbc.secoc): sent after sensor and clock frames
        self.session_seed = b""  # with the run index, the session freshness value (dbc.secoc)
        self.listener = RequestListener(
            self.codec, p_max_bar=plant.params.brakes.p_max_bar, secoc=secoc, echoes=transport_echoes(bus)
        )
        self.notifier: can.Notifier | None = None
        dt = config.input_step_s
        self.sensor_every = _every(config.sensor_period_s, dt, "sensor_period_s")
        self.tick_every = _every(config.tick_period_s, dt, "tick_period_s")
        self.record_every = _every(config.record_period_s, dt, "record_period_s")
        self.messages = SENSOR_MESSAGES if config.send_sideslip else BASE_SENSOR_MESSAGES
        self.sensors = SensorSet(config.sensors, config.sensor_period_s)
        self.sent: dict[str, int] = {}

    def start(self) -> None:
        """Start receiving: a python-can Notifier on the bus, or the listener on a direct link."""
        if isinstance(self.bus, LinkEnd):
            self.bus.attach(self.listener)
        else:
            self.notifier = can.Notifier(self.bus, [self.listener], timeout=0.05)

    def stop(self) -> None:
        if self.notifier is not None:
            self.notifier.stop()
            self.notifier = None

    # -- frames ---------------------------------------------------------------------------
    def sensor_frames(self, m: Measurement) -> list[tuple[str, can.Message]]:
        """The frames of every sensor message for the true state ``m``, as the sensors report it
        (:mod:`plant.sensors`; one call per sensor frame, in time order)."""
        values = sensor_signals(self.sensors.measure(m))  # type: ignore[arg-type]  # read-only fields
        return [(n, self.codec.encode(n, values[n], saturate=True)) for n in self.messages]

    def _send(self, name: str, frame: can.Message) -> None:
        self.listener.own.sent(frame)  # before sending: the transport may echo it at once
        self.bus.send(frame)
        self.sent[name] = self.sent.get(name, 0) + 1
        if self.secoc is not None:  # every frame the plant sends is a safety frame
            auth = self.secoc.sign(frame)
            self.listener.own.sent(auth)
            self.bus.send(auth)

    def _send_sensors(self, m: Measurement) -> None:
        for name, frame in self.sensor_frames(m):
            self._send(name, frame)

    def _send_clock(self, tick: int, run: int) -> None:
        signals: dict[str, float] = {"HIL_Clock_Tick": tick, "HIL_Clock_Run": run % RUN_INDEX_MODULUS}
        self._send(CLOCK, self.codec.encode(CLOCK, signals))

    # -- runs -----------------------------------------------------------------------------
    def _begin(self, run: int, v0_mps: float) -> Measurement:
        self.listener.reset()
        self.codec.reset_counters()
        if self.secoc is not None:
            self.secoc.start_session(session_freshness(run, self.session_seed))
            assert self.listener.pairing is not None
            self.listener.pairing.reset()
        self.sent = {n: 0 for n in (*self.messages, CLOCK)}
        self.sensors.reset(run)
        return self.plant.reset(v0_mps)

    def set_params(self, params: PlantParams) -> None:
        """Use ``params`` (road, friction level, ...) from the next run on: a new plant is built
        only when they differ from the current ones."""
        if params != self.plant.params:
            self.plant = Plant(params)

    def run_lockstep(
        self, run: int, swa: np.ndarray, v0_mps: float, *, stop: StopCondition | None = None
    ) -> tuple[PlantRunReport, list]:
        """Step through ``swa`` (one angle per input step) in lockstep with the ECU; ``stop``
        (checked at every recorded sample, after recording it) ends the run early."""
        return self._lockstep(
            run, swa.size, lambda k, m, applied: PlantInput(float(swa[k]), applied), v0_mps, stop
        )

    def run_driven(
        self, run: int, driver: Driver, v0_mps: float, *, stop: StopCondition | None = None
    ) -> tuple[PlantRunReport, list]:
        """As :meth:`run_lockstep`, with the driver's input computed every input step from the
        latest measurement (:class:`plant.interface.Driver`) for ``driver.duration_s``; every
        caliper gets the larger of the driver's pressure and the ESC's request."""

        def command(k: int, m: Measurement, applied: tuple[float, float, float, float]) -> PlantInput:
            cmd = driver.step(m)
            p = tuple(max(a, b) for a, b in zip(applied, cmd.p_req_bar, strict=True))
            return PlantInput(cmd.swa_rad, p, cmd.throttle)  # type: ignore[arg-type]

        n_steps = math.ceil(driver.duration_s / self.config.input_step_s - 1e-9)
        return self._lockstep(run, n_steps, command, v0_mps, stop)

    def _lockstep(
        self,
        run: int,
        n_steps: int,
        command: Callable[[int, Measurement, tuple[float, float, float, float]], PlantInput],
        v0_mps: float,
        stop: StopCondition | None,
    ) -> tuple[PlantRunReport, list]:
        cfg, dt = self.config, self.config.input_step_s
        m = self._begin(run, v0_mps)
        rows: list = []
        p_req = (0.0, 0.0, 0.0, 0.0)
        last_valid_t = 0.0
        unanswered = failsafe = 0
        n_req_seen = ticks = 0
        stopped = False
        for k in range(n_steps):
            t = k * dt
            if k % self.sensor_every == 0:
                self._send_sensors(m)
            if k % self.tick_every == 0:
                tick = k // self.tick_every
                ticks += 1
                self._send_clock(tick, run)
                if self.listener.wait_answer(tick, cfg.answer_timeout_s):
                    latest = self.listener.latest()
                    if latest is not None and len(self.listener.requests) > n_req_seen:
                        n_req_seen = len(self.listener.requests)
                        p_req, last_valid_t = latest[1], t
                else:
                    unanswered += 1
            applied = p_req
            if t - last_valid_t >= cfg.request_timeout_s - 1e-12:
                applied, failsafe = (0.0, 0.0, 0.0, 0.0), failsafe + 1
            if k % self.record_every == 0:
                rows.append(_row(m, applied))
                if stop is not None and stop(m):
                    stopped = True
                    break
            m = self.plant.step(command(k, m, applied), dt)
        if not stopped and n_steps % self.record_every == 0:
            rows.append(_row(m, applied))
        return self._report(run, "lockstep", ticks, unanswered, failsafe, 0), rows

    def run_realtime(
        self, run: int, swa: np.ndarray, v0_mps: float, t0: float
    ) -> tuple[PlantRunReport, list]:
        """Input step k at ``t0 + k * input_step`` on the monotonic clock, with the request that had
        arrived by that instant; sensor frames (and HIL_Clock at ticks) at the start of their step.

        The state for a sensor instant is integrated one input step ahead (with the requests known
        by then, as a 1 kHz hydraulic controller would), so the frames leave on time.
        """
        cfg, dt = self.config, self.config.input_step_s
        m = self._begin(run, v0_mps)
        rows: list = []
        failsafe = late = 0
        applied = (0.0, 0.0, 0.0, 0.0)
        ri = -1
        for k in range(swa.size):
            due = t0 + k * dt
            if k % self.sensor_every == 0:
                control.sleep_until(due)
                late += time.monotonic() - due > dt
                self._send_sensors(m)
                if k % self.tick_every == 0:
                    self._send_clock(k // self.tick_every, run)
            else:
                remaining = due - time.monotonic()
                if remaining > 0:
                    time.sleep(remaining)
            ri = self.listener.latest_before(due, ri)
            arrival, p_req = self.listener.requests[ri] if ri >= 0 else (t0, (0.0, 0.0, 0.0, 0.0))
            if due - arrival >= cfg.request_timeout_s:
                applied, failsafe = (0.0, 0.0, 0.0, 0.0), failsafe + 1
            else:
                applied = p_req
            if k % self.record_every == 0:
                rows.append(_row(m, applied))
            m = self.plant.step(PlantInput(float(swa[k]), applied), dt)
        if swa.size % self.record_every == 0:
            rows.append(_row(m, applied))
        ticks = math.ceil(swa.size / self.tick_every)
        return self._report(run, "realtime", ticks, 0, failsafe, late), rows

    def _report(
        self, run: int, mode: str, ticks: int, unanswered: int, failsafe: int, late: int
    ) -> PlantRunReport:
        return PlantRunReport(
            run=run,
            mode=mode,
            ticks=ticks,
            unanswered_ticks=unanswered,
            sent=dict(self.sent),
            rejected_requests=self.listener.rejected,
            auth_rejected_requests=self.listener.auth_rejected,
            integrity_rejected_requests=self.listener.integrity_rejected,
            intrusions=self.listener.intrusions,
            rx_errors=self.listener.rx_errors,
            over_limit_requests=self.listener.over_limit,
            failsafe_steps=failsafe,
            late_slots=late,
            trace=None,
        )


def _row(m: Measurement, applied: tuple[float, ...]) -> tuple:
    quads = [getattr(m, q) for q in TRACE_QUADS[:-1]]
    return (*(getattr(m, f) for f in TRACE_SCALARS), *(v for q in quads for v in q), *applied)


def trace_arrays(rows: list) -> dict[str, np.ndarray]:
    """The plant trace of a run: every Measurement field every record period, and the requests
    as applied at the plant input (after the request-timeout supervision); quads are n x 4."""
    n = len(TRACE_SCALARS)
    a = np.asarray(rows, dtype=float).reshape(-1, n + 4 * len(TRACE_QUADS))
    arrays = {f: a[:, i] for i, f in enumerate(TRACE_SCALARS)}
    for i, q in enumerate(TRACE_QUADS):
        arrays[q] = a[:, n + 4 * i : n + 4 * i + 4]
    return arrays


def save_trace(rows: list, path: Path) -> None:
    """The plant trace of a run as .npz (:func:`trace_arrays`)."""
    control.save_arrays(path, trace_arrays(rows))


class _Runs:
    """The plant's answers to the harness's commands (:func:`dbc.control.serve`)."""

    def __init__(self, node: PlantNode, mode: str) -> None:
        self.node, self.mode = node, mode

    def on_run(self, cmd: control.RunCommand) -> control.Event:
        if cmd.profile is None or cmd.v0_mps is None or (self.mode == "realtime" and cmd.t0 is None):
            return control.Error("a plant run needs profile, v0_mps (and t0 in realtime)")
        swa = np.load(cmd.profile)
        self.node.session_seed = bytes.fromhex(cmd.session) if cmd.session else b""
        if self.mode == "lockstep":
            report, rows = self.node.run_lockstep(cmd.run, swa, cmd.v0_mps)
        else:
            gc.disable()  # no collector pause inside a sensor period; collected after the run
            try:
                report, rows = self.node.run_realtime(cmd.run, swa, cmd.v0_mps, float(cmd.t0))  # type: ignore[arg-type]
            finally:
                gc.enable()
                gc.collect()
        if cmd.trace:
            save_trace(rows, Path(cmd.trace))
            report.trace = cmd.trace
        return control.Done(report=json.loads(report.to_json()))

    def on_stop(self, cmd: control.StopCommand) -> control.Event:
        return control.Error("the plant has no run to stop: its runs end with their profile")


def serve(node: PlantNode, mode: str, control_in: IO[str] = sys.stdin, out: IO[str] = sys.stdout) -> None:
    """Runs commanded by the harness (:mod:`dbc.control`): ``run`` drives one manoeuvre (``profile``
    holds the steering angle in rad for every input step) and replies ``done`` with the
    :class:`PlantRunReport`; ``quit`` ends the process."""
    node.start()
    try:
        control.serve(_Runs(node, mode), control_in, out)
    finally:
        node.stop()
