"""The ECU process: receive sensor frames, supervise them, tick the controller, send requests.

Receive path (python-can ``Notifier`` thread, :class:`RxSupervisor`): every
frame is decoded through the DBC and checked for identifier, length, CRC,
signal range and rolling counter (:mod:`dbc.codec`, :mod:`dbc.e2e`); an invalid
frame is discarded and counted by kind. Valid frames update the latest value
of their message.

Tick (:meth:`EcuNode.tick`, every 20 ms): a snapshot of the received state;
per required message a timeout after ``timeout_cycles`` ticks without a valid
frame; the learnt sensor offsets; the sensor plausibility monitors
(:mod:`ecu.plausibility`: a value frozen, changing faster than physics allows, or
at odds with the wheel speeds, kinematics and steering, which E2E cannot see;
the controller and the estimator get the rate-limited, offset-corrected values);
speed from the wheel speeds and sideslip from the sensor or the on-board
estimator; the controller's ``step``; the safety layer (requests clamped to [0, p_max],
no rise of a request while a value is under suspicion,
NaN replaced by the previous request, degraded mode on a timeout or an
implausible value, ramping the requests to 0 at a bounded rate until every
required message has been fresh and every value plausible for
``recovery_cycles`` ticks); then ESC_BrakeRequest, ESC_Status, ESC_Diag,
ESC_RxDiag on the bus.

Schedules: ``realtime`` ticks on an absolute monotonic schedule
(``t0 + k * period + phase``, never drifting); ``lockstep`` ticks on each
valid HIL_Clock frame, inside the receive call (:meth:`EcuNode.tick_on_clock`:
on a bus, :meth:`EcuNode.run_lockstep`; on a direct in-process link, the same
blocks without a thread). A tick overruns when its
compute time (CPU time of the tick) exceeds the period; in realtime also when
its lateness plus its wall-clock duration does. The harness drives runs through
the JSON lines of :mod:`dbc.control` on stdin (:func:`serve`); ``ecu`` never
imports ``hil``.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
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
    AUTHENTICATED_TX,
    BASE_SENSOR_MESSAGES,
    CLOCK,
    FAULT_ORDER,
    FAULT_SIGNALS,
    MODE_ACTIVE,
    MODE_DEGRADED,
    MODE_OFF,
    MODE_STANDBY,
    NO_PARTITION,
    NO_REGION,
    OVERRUN_BIT,
    RUN_MARKER,
    SENSOR_MESSAGES,
    SESSION,
    SIDESLIP,
    SIDESLIP_VALID,
    TX_MESSAGES,
    auth_message,
    check_same_period,
    decode_sensors,
    request_signals,
)
from dbc.e2e import CounterCheck, CounterStatus
from dbc.link import LinkEnd
from dbc.secoc import AUTH_ID_OFFSET, Pairing, SecOC, require_node_contract, session_freshness
from ecu.estimator import Estimator, OffsetLearner, Offsets
from ecu.friction import FrictionEstimator, VehicleGeometry
from ecu.interface import BrakeRequest, Controller, SensorData
from ecu.nodeconfig import NodeConfig
from ecu.plausibility import DEG, PlausibilityFlags, PlausibilityMonitor
from ecu.slip import SlipLimiter

ClockSink = Callable[[int, float], object]  # (tick, monotonic arrival)


def plausibility_monitor(config: NodeConfig) -> PlausibilityMonitor:
    """The ECU's plausibility monitor, with the vehicle data of the node's estimator settings."""
    e = config.estimator
    return PlausibilityMonitor(
        config.plausibility,
        track_m=e.track_m,
        wheel_radius_m=e.wheel_radius_m,
        steering_ratio=e.steering_ratio,
        period_s=config.period_s,
        recovery_cycles=config.supervision.recovery_cycles,
        wheelbase_m=e.lf_m + e.lr_m,
        understeer_s2pm2=Estimator(e, config.period_s).understeer_s2pm2,
    )


def offset_learner(config: NodeConfig) -> OffsetLearner:
    """The ECU's offset learning, with the vehicle data of the node's estimator settings."""
    e = config.estimator
    return OffsetLearner(
        config.offset_learning, track_m=e.track_m, wheel_radius_m=e.wheel_radius_m, period_s=config.period_s
    )


def required_messages(config: NodeConfig) -> tuple[str, ...]:
    """The sensor messages whose timeout puts the ECU in degraded mode."""
    base = BASE_SENSOR_MESSAGES
    return (*base, SIDESLIP) if config.sideslip_source == "sensor" else base


@dataclass
class RxSnapshot:
    """What the receive path knew at a tick."""

    latest: dict[str, dict[str, float]]
    fresh: set[str]  # messages with a valid frame since the previous snapshot
    rejected: dict[str, int]  # per RejectKind value, since the run started
    rejected_since_last: int
    intrusions_since_last: int = 0  # frames with the ECU's own identifiers from another sender


class RxSupervisor(SurvivingListener):
    """Decode and check every received frame (runs in the Notifier thread).

    Nothing received ends the receive thread: an exception raised while receiving (by the
    transport or by this listener) is counted as an ``rx_error`` rejection (ESC_Fault_RxFrame)."""

    def __init__(
        self,
        codec: Codec,
        *,
        on_clock: Callable[[int], None] | None = None,
        secoc: SecOC | None = None,
        echoes: int = 0,
    ) -> None:
        self.codec = codec
        self.on_clock = on_clock  # called with the tick of every valid HIL_Clock frame
        tx = (*TX_MESSAGES, *(auth_message(n) for n in AUTHENTICATED_TX if secoc is not None))
        # echoes: how often the transport hands the ECU's own frames back (dbc.bus.transport_echoes)
        self.own = OwnFrames({codec.message(n).frame_id for n in tx}, echoes=echoes)
        self._ignored_ids = {codec.message(n).frame_id for n in (RUN_MARKER, SESSION)}  # for the recording
        rx = (*SENSOR_MESSAGES, CLOCK)
        self._rx_ids = {codec.message(n).frame_id for n in rx}
        self._counters = {n: CounterCheck(codec.e2e_config(n).max_delta_counter) for n in rx}  # type: ignore[union-attr]
        self._pairing = (
            None if secoc is None else Pairing(secoc, {codec.message(n).frame_id for n in AUTHENTICATED_RX})
        )
        if self._pairing is None:  # authenticators on the bus are not for an ECU without a key
            self._ignored_ids |= {
                codec.message(auth_message(n)).frame_id for n in (*AUTHENTICATED_RX, *AUTHENTICATED_TX)
            }
        self.monitor: RxMonitor | None = None  # observes every accepted frame and rejection (campaigns)
        self._lock = threading.Lock()
        self.reset()

    def reset(self) -> None:
        with self._lock:
            self._latest: dict[str, dict[str, float]] = {}
            self._fresh: set[str] = set()
            self._rejected = {k.value: 0 for k in RejectKind}
            self._rejected_since = 0
            self._intrusions_since = 0
            for c in self._counters.values():
                c.reset()
            if self._pairing is not None:
                self._pairing.reset()
            self._corrupt: set[int] = set()  # identifiers whose last frame failed its integrity check

    def on_message_received(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        if msg.is_error_frame or msg.is_remote_frame or fid in self._ignored_ids:
            return  # run markers and session announcements are for the recording
        if fid in self.own.own_ids:
            if self.own.intrusion(msg):  # another sender with one of the ECU's own identifiers
                self._reject(RejectKind.INTRUSION)
                with self._lock:
                    self._intrusions_since += 1
            return
        pairing = self._pairing
        if pairing is not None:
            if fid in pairing.protected_ids:
                try:  # a corrupt frame is rejected as what it is, and never waits for an authenticator
                    self.codec.check_integrity(msg)
                except FrameError as exc:
                    self._reject(exc.kind)
                    self._corrupt.add(fid)  # its authenticator then matches nothing: not counted again
                    return
                self._corrupt.discard(fid)
                for _ in range(pairing.frame(msg)):
                    self._reject(RejectKind.AUTH)  # pushed out: it never got an authenticator
                return
            if fid in pairing.auth_ids:
                frame, discarded = pairing.authenticator(msg)
                protected_id = fid - AUTH_ID_OFFSET
                orphan = frame is None and protected_id not in self._corrupt
                self._corrupt.discard(protected_id)
                for _ in range(discarded + orphan):
                    self._reject(RejectKind.AUTH)
                if frame is None:
                    return
                msg = frame
                fid = msg.arbitration_id
        self._accept(msg, fid)

    def _accept(self, msg: can.Message, fid: int) -> None:
        if fid not in self._rx_ids:
            self._reject(RejectKind.UNKNOWN_ID)
            return
        try:
            decoded = self.codec.decode(msg)
        except FrameError as exc:
            self._reject(exc.kind)
            return
        assert decoded.counter is not None  # every received message has E2E (require_protection)
        status = self._counters[decoded.name].step(decoded.counter)
        if status in (CounterStatus.REPEATED, CounterStatus.WRONG_SEQUENCE):
            self._reject(RejectKind.COUNTER)
            return
        if self.monitor is not None:
            self.monitor.accepted(msg)
        if decoded.name == CLOCK:
            if self.on_clock is not None:
                self.on_clock(int(decoded.signals["HIL_Clock_Tick"]))
            return
        if decoded.name == SIDESLIP and decoded.signals["VEH_Sideslip_Status"] != SIDESLIP_VALID:
            return  # a frame that is intact but says "no valid measurement": not fresh
        with self._lock:
            self._latest[decoded.name] = decoded.signals
            self._fresh.add(decoded.name)

    def on_error(self, exc: Exception) -> None:
        super().on_error(exc)
        self._reject(RejectKind.RX_ERROR)

    def _reject(self, kind: RejectKind) -> None:
        if self.monitor is not None:
            self.monitor.rejected(kind)
        with self._lock:
            self._rejected[kind.value] += 1
            self._rejected_since += 1

    def snapshot(self) -> RxSnapshot:
        with self._lock:
            snap = RxSnapshot(
                latest={k: dict(v) for k, v in self._latest.items()},
                fresh=set(self._fresh),
                rejected=dict(self._rejected),
                rejected_since_last=self._rejected_since,
                intrusions_since_last=self._intrusions_since,
            )
            self._fresh.clear()
            self._rejected_since = 0
            self._intrusions_since = 0
        return snap


@dataclass
class TickRecord:
    """One tick, as the ECU saw it (the run's ECU trace is a list of these)."""

    tick: int
    t_s: float  # nominal tick time since the start of the run
    lateness_ms: float  # from the tick's due time (realtime) or its clock frame (lockstep) to its start
    compute_ms: float  # CPU time of the tick (ESC_ComputeTime)
    mode: int
    faults: int  # bit i = ESC_Status fault signal i (ESC_Fault_Steering = bit 0 ...)
    p_req_bar: tuple[float, float, float, float]
    active: bool
    fallback: bool
    clamp: bool
    v_est_mps: float
    beta_est_rad: float  # the on-board estimator's value (always computed)
    beta_used_rad: float  # what the controller got (sensor or estimator)
    beta_sensor_rad: float  # NaN when no sensor frame
    yaw_rate_ref_radps: float
    mu_est: float  # the road-friction estimate the controller got (NaN before the sensors arrived)


RECENT_RECORDS = 1000  # ticks kept without a trace (keep_trace=False): the last 20 s


@dataclass
class RunStats:
    """What a run's report needs, accumulated tick by tick (constant memory)."""

    ticks: int = 0
    fault_ticks: list[int] = field(default_factory=lambda: [0] * len(FAULT_ORDER))
    degraded_ticks: int = 0
    max_lateness_ms: float = 0.0
    max_compute_ms: float = 0.0

    def add(self, r: TickRecord) -> None:
        self.ticks += 1
        for i in range(len(FAULT_ORDER)):
            self.fault_ticks[i] += r.faults >> i & 1
        self.degraded_ticks += r.mode == MODE_DEGRADED
        self.max_lateness_ms = max(self.max_lateness_ms, r.lateness_ms)
        self.max_compute_ms = max(self.max_compute_ms, r.compute_ms)


@dataclass
class RunReport:
    """What the ECU reports when a run ends (sent to the harness as JSON)."""

    run: int
    ticks: int
    sent: dict[str, int]
    rejected: dict[str, int]
    fault_ticks: dict[str, int]  # ticks with each fault bit set
    degraded_ticks: int
    max_lateness_ms: float
    max_compute_ms: float
    overruns: int
    trace: str | None = None
    extra: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(self.__dict__, sort_keys=True)


class EcuNode:
    """The ECU's per-tick logic, independent of how ticks are triggered.

    ``bus`` is a python-can bus or one end of a :mod:`dbc.link` (anything with ``send``).
    The controller's period must be the node's tick period (ecu/node.yaml ``period_s``,
    itself checked against the DBC when the settings load). ``secoc`` signs the requests and
    verifies the received frames (:mod:`dbc.secoc`); every session passes one (``brakehil ecu``,
    the harness, the in-process loop): without it the node is a block under unit test.
    """

    def __init__(
        self,
        controller: Controller,
        config: NodeConfig,
        bus: can.BusABC | LinkEnd,
        codec: Codec | None = None,
        *,
        keep_trace: bool = True,
        secoc: SecOC | None = None,
    ) -> None:
        check_same_period(
            controller.period_s,
            "the controller's period_s (ecu/controller.yaml ocp.ts_s, or the law artifact's controller.ts_s)",
            config.period_s,
            "the ECU tick (ecu/node.yaml period_s)",
        )
        self.controller = controller
        self.config = config
        self.bus = bus
        self.codec = codec or Codec()
        # refuse to run a safety message unchecked, or (with a key) unauthenticated
        require_node_contract(self.codec, authenticated=secoc is not None)
        self.required = required_messages(config)
        self._clock_sink: ClockSink | None = None  # set by the lockstep schedule; realtime ignores the clock
        # held while a clock frame ticks the node in the receive thread: the lockstep schedule ends
        # only after the tick in progress has recorded itself (its answer is on the bus already)
        self._clock_lock = threading.RLock()
        self.secoc = secoc  # authenticator frames (dbc.secoc): verified on receipt, sent after requests
        self.rx = RxSupervisor(self.codec, on_clock=self._on_clock, secoc=secoc, echoes=transport_echoes(bus))
        self.estimator = Estimator(config.estimator, config.period_s)
        self.slip = SlipLimiter(
            config.wheel_slip,
            track_m=config.estimator.track_m,
            p_max_bar=config.supervision.p_max_bar,
            period_s=config.period_s,
        )
        self.friction = FrictionEstimator(
            config.friction,
            VehicleGeometry.of(config.estimator, config.friction.yaw_inertia_kgm2),
            config.period_s,
        )
        self.offsets = offset_learner(config)
        self.plausibility = plausibility_monitor(config)
        self.notifier: can.Notifier | None = None
        self.run_index = 0
        self.session_seed = b""  # with the run index, the session freshness value (dbc.secoc)
        self.keep_trace = keep_trace  # False: only the last RECENT_RECORDS ticks are kept (flat memory)
        self.reset()

    def start(self) -> None:
        """Start receiving: a python-can Notifier on the bus, or the listener on a direct link."""
        if isinstance(self.bus, LinkEnd):
            self.bus.attach(self.rx)
        else:
            self.notifier = can.Notifier(self.bus, [self.rx], timeout=0.05)

    def _on_clock(self, tick: int) -> None:
        with self._clock_lock:
            sink = self._clock_sink
            if sink is not None:
                sink(tick, time.monotonic())

    def tick_on_clock(self) -> None:
        """Lockstep without a thread: every valid HIL_Clock frame ticks the node inside the receive
        call (a direct in-process link, where the sender waits for nothing)."""
        self._clock_sink = lambda tick, arrival: self.tick(tick, time.monotonic() - arrival)

    def stop(self) -> None:
        if self.notifier is not None:
            self.notifier.stop()
            self.notifier = None

    def reset(self, run: int = 0) -> None:
        """A new run: controller, estimator, supervision, counters and the trace start afresh."""
        self.run_index = run
        self.controller.reset()
        self.estimator.reset()
        self.friction.reset()
        self.slip.reset()
        self.offsets.reset()
        self._beta_est_prev = 0.0
        self.plausibility.reset()
        self.rx.reset()
        self.codec.reset_counters()
        if self.secoc is not None:
            self.secoc.start_session(session_freshness(run, self.session_seed))
        self.miss_cycles = {m: 0 for m in self.required}
        self.healthy_cycles = 0
        self.timeouts = 0
        self.degraded = False
        self.p_prev: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.sent = {m: 0 for m in TX_MESSAGES}
        self.records: list[TickRecord] | deque[TickRecord] = (
            [] if self.keep_trace else deque(maxlen=RECENT_RECORDS)
        )
        self.stats = RunStats()

    # -- one tick -------------------------------------------------------------------------
    def tick(self, tick: int, lateness_s: float, *, realtime: bool = False) -> TickRecord:
        """One tick: snapshot, supervision, estimator, plausibility, controller, safety layer, tx.

        ``lateness_s`` is how late the tick starts; with ``realtime`` it counts towards the
        deadline (lateness + the tick's duration > period is an overrun, as is, in every
        mode, a tick whose CPU time exceeds the period)."""
        t_start, cpu_start = time.perf_counter(), time.thread_time()
        cfg, sup = self.config, self.config.supervision
        snap = self.rx.snapshot()
        faults = {name: False for name in FAULT_ORDER}
        for m in self.required:
            self.miss_cycles[m] = 0 if m in snap.fresh else self.miss_cycles[m] + 1
            self.timeouts += self.miss_cycles[m] == sup.timeout_cycles  # one event per timeout
            if self.miss_cycles[m] >= sup.timeout_cycles:  # also when never received since the start
                faults[FAULT_SIGNALS[m]] = True
        timed_out = any(faults[FAULT_SIGNALS[m]] for m in self.required)
        sensors, plaus, beta_est, beta_sensor = self._sensor_data(tick, snap)
        implausible = plaus is not None and plaus.fault  # latched until M plausible ticks
        faults["ESC_Fault_Plausibility"] = implausible
        if timed_out or implausible:
            self.degraded = True
        if self.degraded:  # recovery: M consecutive ticks, every message fresh, every value plausible
            healthy = not timed_out and (plaus is None or plaus.plausible)
            self.healthy_cycles = self.healthy_cycles + 1 if healthy else 0
            if self.healthy_cycles >= sup.recovery_cycles and not implausible:
                self.degraded, self.healthy_cycles = False, 0
                self.controller.reset()  # its memory predates the fault
        faults["ESC_Fault_RxFrame"] = snap.rejected_since_last > 0
        faults["ESC_Fault_Intrusion"] = snap.intrusions_since_last > 0

        request = BrakeRequest()
        if sensors is not None and not self.degraded:
            request = self.controller.step(sensors)
        p, clamp, fallback = self._safe_requests(request)
        if sensors is not None:  # the ABS function: a wheel past its slip limit gets less pressure
            p = self.slip.limit(
                p,
                v_mps=sensors.v_mps,
                yaw_rate_radps=sensors.yaw_rate_radps,
                wheel_speed_mps=sensors.wheel_speed_mps,
                p_act_bar=sensors.p_act_bar,
            )
        if plaus is not None and not plaus.plausible and not self.degraded:
            # a value under suspicion (rate-limited, or disagreeing while the check debounces) builds
            # no pressure: the requests may fall, not rise, until it is plausible again or a fault
            p = tuple(min(a, b) for a, b in zip(p, self.p_prev, strict=True))  # type: ignore[assignment]
        clamp = clamp or bool(request.diag.get("clamped", 0.0))  # the law's own output clamp (C firmware)
        faults["ESC_Fault_Law"] = fallback
        compute_ms = (time.thread_time() - cpu_start) * 1e3
        wall_ms = (time.perf_counter() - t_start) * 1e3
        budget_ms = cfg.period_s * 1e3
        overrun = compute_ms > budget_ms or (realtime and lateness_s * 1e3 + wall_ms > budget_ms)
        faults["ESC_Fault_Overrun"] = overrun
        active = any(v > 0.0 for v in p)
        if self.degraded:
            mode = MODE_DEGRADED
        elif sensors is None:
            mode = MODE_OFF  # initialising: not every sensor message received yet
        else:
            mode = MODE_ACTIVE if active else MODE_STANDBY
        self._send(
            tick, p, mode, active, faults, lateness_s, compute_ms, clamp, fallback, overrun, request, snap
        )
        self.p_prev = p
        record = TickRecord(
            tick=tick,
            t_s=tick * cfg.period_s,
            lateness_ms=lateness_s * 1e3,
            compute_ms=compute_ms,
            mode=mode,
            faults=sum(1 << i for i, n in enumerate(FAULT_ORDER) if faults[n]),
            p_req_bar=p,
            active=active,
            fallback=fallback,
            clamp=clamp,
            v_est_mps=sensors.v_mps if sensors else math.nan,
            beta_est_rad=beta_est,
            beta_used_rad=sensors.beta_rad if sensors and sensors.beta_rad is not None else math.nan,
            beta_sensor_rad=beta_sensor,
            yaw_rate_ref_radps=request.yaw_rate_ref_radps,
            mu_est=sensors.mu_est if sensors and sensors.mu_est is not None else math.nan,
        )
        self.records.append(record)
        self.stats.add(record)
        return record

    def _sensor_data(
        self, tick: int, snap: RxSnapshot
    ) -> tuple[SensorData | None, PlausibilityFlags | None, float, float]:
        """The controller's input from the decoded frames (None before the motion messages
        arrived), the plausibility monitors' findings, the estimator's sideslip and the sensor's
        (NaN if none).

        Order: the learnt offsets (from the decoded values), the plausibility monitors (frozen
        check on the decoded values, rate-of-change limits, model and cross-checks on the
        offset-corrected ones), then the estimator and the controller on the rate-limited,
        offset-corrected values."""
        reading = decode_sensors(snap.latest)
        if reading is None:
            return None, None, math.nan, math.nan
        fresh = snap.fresh
        v_raw, _ = self.estimator.speed(reading.wheel_speed_radps, reading.yaw_rate_radps)
        offsets: Offsets = self.offsets.step(
            yaw_rate_radps=reading.yaw_rate_radps,
            ay_mps2=reading.ay_mps2,
            swa_rad=reading.swa_rad,
            v_mps=v_raw,
            wheel_speed_radps=reading.wheel_speed_radps,
            p_act_bar=reading.p_act_bar,
            ax_mps2=reading.ax_mps2,
        )
        plaus = self.plausibility.step(
            yaw_rate_dps=reading.yaw_rate_dps,
            ay_mps2=reading.ay_mps2,
            ax_mps2=reading.ax_mps2,
            swa_deg=reading.swa_deg,
            wheel_speed_radps=reading.wheel_speed_radps,
            p_act_bar=reading.p_act_bar,
            beta_deg=reading.beta_deg,
            v_mps=v_raw,
            inertial_fresh="VEH_Inertial" in fresh,
            steering_fresh="VEH_Steering" in fresh,
            wheels_fresh="VEH_WheelSpeeds" in fresh,
            # the optical sensor's sideslip is a reference only where it is part of the sensor set
            sideslip_fresh="VEH_Sideslip" in fresh and self.config.sideslip_source == "sensor",
            offsets=offsets,
            beta_est_rad=self._beta_est_prev,
        )
        acc = plaus.accepted
        yaw = acc.yaw_rate_dps * DEG - offsets.yaw_rate_applied_radps
        ay = acc.ay_mps2 - offsets.ay_applied_mps2
        est = self.estimator.step(
            swa_rad=acc.swa_deg * DEG,
            yaw_rate_radps=yaw,
            ay_mps2=ay,
            ax_mps2=acc.ax_mps2,
            wheel_speed_radps=acc.wheel_speed_radps,
        )
        beta_sensor = reading.beta_rad
        beta = beta_sensor if self.config.sideslip_source == "sensor" else est.beta_rad
        sensors = SensorData(
            t_s=tick * self.config.period_s,
            swa_rad=acc.swa_deg * DEG,
            yaw_rate_radps=yaw,
            ay_mps2=ay,
            ax_mps2=acc.ax_mps2,
            v_mps=est.v_mps,
            beta_rad=None if math.isnan(beta) else beta,
            wheel_speed_mps=est.wheel_speed_mps,
            p_act_bar=reading.p_act_bar,
        )
        sensors = dataclasses.replace(sensors, mu_est=self.friction.step(sensors).mu)
        self._beta_est_prev = est.beta_rad
        return sensors, plaus, est.beta_rad, beta_sensor

    def _safe_requests(self, request: BrakeRequest) -> tuple[tuple[float, float, float, float], bool, bool]:
        """Clamp to [0, p_max]; NaN -> previous request; degraded -> bounded ramp to 0."""
        sup = self.config.supervision
        if self.degraded:
            step = sup.ramp_down_bar_per_s * self.config.period_s
            return tuple(max(v - step, 0.0) for v in self.p_prev), False, False  # type: ignore[return-value]
        raw = tuple(float(v) for v in request.p_bar)
        fallback = bool(request.fallback) or len(raw) != 4 or any(math.isnan(v) for v in raw)
        if len(raw) != 4 or any(math.isnan(v) for v in raw):
            raw = self.p_prev
        p = tuple(min(max(v, 0.0), sup.p_max_bar) for v in raw)
        clamp = any(abs(a - b) > 1e-9 for a, b in zip(p, raw, strict=True))
        return p, clamp, fallback  # type: ignore[return-value]

    def _send(
        self,
        tick: int,
        p: tuple[float, float, float, float],
        mode: int,
        active: bool,
        faults: dict[str, bool],
        lateness_s: float,
        compute_ms: float,
        clamp: bool,
        fallback: bool,
        overrun: bool,
        request: BrakeRequest,
        snap: RxSnapshot,
    ) -> None:
        c = self.codec
        frames = [
            c.encode("ESC_BrakeRequest", request_signals(p)),
            c.encode(
                "ESC_Status",
                {
                    "ESC_Mode": mode,
                    "ESC_Active": int(active),
                    "ESC_Tick": tick,
                    **{n: int(faults[n]) for n in FAULT_ORDER},
                },
            ),
            c.encode(
                "ESC_Diag",
                {
                    "ESC_Fallback": int(fallback),
                    "ESC_Clamp": int(clamp),
                    "ESC_Overrun": int(overrun),
                    "ESC_TickLateness": max(lateness_s * 1e3, 0.0),
                    "ESC_ComputeTime": compute_ms,
                    "ESC_Partition": _diag_int(request.diag, "partition", NO_PARTITION),
                    "ESC_Region": _diag_int(request.diag, "region", NO_REGION),
                },
                saturate=True,
            ),
            c.encode(
                "ESC_RxDiag",
                {
                    "ESC_Rx_CrcErrors": snap.rejected["crc"] + snap.rejected["auth"],  # SecOC: as CRC
                    "ESC_Rx_CounterErrors": snap.rejected["counter"],
                    "ESC_Rx_LengthErrors": snap.rejected["length"],
                    "ESC_Rx_RangeErrors": snap.rejected["range"],
                    "ESC_Rx_Timeouts": self.timeouts,
                    "ESC_Rx_UnknownIds": snap.rejected["unknown_id"],
                },
                saturate=True,
            ),
        ]
        for name, frame in zip(TX_MESSAGES, frames, strict=True):
            self.rx.own.sent(frame)  # before sending: the transport may echo it at once
            self.bus.send(frame)
            self.sent[name] += 1
            if self.secoc is not None and name in AUTHENTICATED_TX:
                auth = self.secoc.sign(frame)
                self.rx.own.sent(auth)
                self.bus.send(auth)

    # -- schedules ------------------------------------------------------------------------
    def run_lockstep(self, stop: threading.Event) -> None:
        """Tick on every valid HIL_Clock frame until ``stop`` is set, inside the receive call
        (:meth:`tick_on_clock`): frames are handled in bus order, so a tick sees exactly the frames
        that came before its clock frame, however late the receive thread runs (a replayed log,
        which does not wait for the ECU's answers, gives the recorded ticks)."""
        self.tick_on_clock()
        try:
            stop.wait()
        finally:
            with self._clock_lock:  # a tick in progress finishes (and is in the trace) first
                self._clock_sink = None

    def run_realtime(self, stop: threading.Event, t0_monotonic: float, n_ticks: int | None) -> None:
        """Tick at ``t0 + k * period + phase`` (absolute: lateness never accumulates).

        A tick that wakes up after the next tick's time is skipped (counted as
        missed by the harness: no request for it), so the schedule never drifts.
        """
        self._clock_sink = None
        period, phase = self.config.period_s, self.config.realtime_phase_s
        gc.disable()  # no collector pause inside a tick; collected once the run is over
        try:
            self._realtime_ticks(stop, t0_monotonic, n_ticks, period, phase)
        finally:
            gc.enable()
            gc.collect()

    def _realtime_ticks(
        self, stop: threading.Event, t0_monotonic: float, n_ticks: int | None, period: float, phase: float
    ) -> None:
        """The absolute schedule itself: sleep to each slot, skip the slots that have fully passed."""
        k = 0
        while not stop.is_set() and (n_ticks is None or k < n_ticks):
            due = t0_monotonic + k * period + phase
            control.sleep_until(due, stop)
            if stop.is_set():
                break
            late = time.monotonic() - due
            if late >= period:
                k += int(late // period)
                continue
            self.tick(k, late, realtime=True)
            k += 1

    def report(self, trace_path: Path | None) -> RunReport:
        """The run's report from its running statistics; the trace file needs ``keep_trace``."""
        st = self.stats
        if trace_path is not None:
            if not self.keep_trace:
                raise ValueError("a trace needs every tick: the node was built with keep_trace=False")
            save_trace(list(self.records), trace_path)
        return RunReport(
            run=self.run_index,
            ticks=st.ticks,
            sent=dict(self.sent),
            rejected=self.rx.snapshot().rejected,
            fault_ticks=dict(zip(FAULT_ORDER, st.fault_ticks, strict=True)),
            degraded_ticks=st.degraded_ticks,
            max_lateness_ms=st.max_lateness_ms,
            max_compute_ms=st.max_compute_ms,
            overruns=st.fault_ticks[OVERRUN_BIT],
            trace=str(trace_path) if trace_path is not None else None,
            extra={
                "plausibility_events": float(self.plausibility.events),
                "slip_limited_ticks": float(self.slip.limited_ticks),
            },
        )


def _session_seed(cmd: control.RunCommand) -> bytes:
    """The SecOC session seed of a run command (none: the run index alone, dbc.secoc)."""
    try:
        return bytes.fromhex(cmd.session) if cmd.session else b""
    except ValueError:
        return b""


def _diag_int(diag: dict[str, float], key: str, default: int) -> int:
    v = diag.get(key)
    return default if v is None or not math.isfinite(v) or v < 0 else int(v)


TRACE_FIELDS = (
    "tick",
    "t_s",
    "lateness_ms",
    "compute_ms",
    "mode",
    "faults",
    "active",
    "fallback",
    "clamp",
    "v_est_mps",
    "beta_est_rad",
    "beta_used_rad",
    "beta_sensor_rad",
    "yaw_rate_ref_radps",
)


def trace_arrays(records: Sequence[TickRecord]) -> dict[str, np.ndarray]:
    """The ECU trace of a run: one array per field (p_req_bar is n x 4)."""
    arrays = {f: np.array([getattr(r, f) for r in records], dtype=float) for f in TRACE_FIELDS}
    arrays["p_req_bar"] = np.array([r.p_req_bar for r in records], dtype=float).reshape(-1, 4)
    return arrays


def save_trace(records: list[TickRecord], path: Path) -> None:
    """The ECU trace of a run as .npz (:func:`trace_arrays`)."""
    control.save_arrays(path, trace_arrays(records))


class _Runs:
    """The ECU's answers to the harness's commands (:func:`dbc.control.serve`)."""

    def __init__(self, node: EcuNode, mode: str) -> None:
        self.node, self.mode = node, mode
        self.worker: threading.Thread | None = None
        self.stop = threading.Event()
        self.trace: Path | None = None

    def on_run(self, cmd: control.RunCommand) -> control.Event:
        self.end()
        node = self.node
        self.trace = Path(cmd.trace) if cmd.trace else None
        node.keep_trace = self.trace is not None  # without a trace file: flat memory however long
        node.session_seed = _session_seed(cmd)
        node.reset(cmd.run)
        self.stop = threading.Event()
        if self.mode == "lockstep":
            node.tick_on_clock()  # before "started": the plant's first clock frame may follow at once
            self.worker = threading.Thread(target=node.run_lockstep, args=(self.stop,), daemon=True)
        else:
            if cmd.t0 is None:
                return control.Error("realtime run without t0")
            args = (self.stop, float(cmd.t0), cmd.ticks)
            self.worker = threading.Thread(target=node.run_realtime, args=args, daemon=True)
        self.worker.start()
        return control.Started(run=node.run_index)

    def on_stop(self, cmd: control.StopCommand) -> control.Event:
        if self.worker is not None and self.mode == "realtime" and cmd.wait:
            self.worker.join()
        self.end()
        return control.Done(report=json.loads(self.node.report(self.trace).to_json()))

    def end(self) -> None:
        self.stop.set()
        if self.worker is not None:
            self.worker.join()
            self.worker = None


def serve(node: EcuNode, mode: str, control_in: IO[str] = sys.stdin, out: IO[str] = sys.stdout) -> None:
    """Run the ECU under the harness's control (:mod:`dbc.control`: ``run`` arms a run — realtime:
    ``t0``/``ticks`` set the schedule; lockstep: ticks follow HIL_Clock —, ``stop`` ends it and
    replies with the :class:`RunReport`). Standalone use: :func:`run_standalone`."""
    node.start()
    runs = _Runs(node, mode)
    try:
        control.serve(runs, control_in, out)
    finally:
        runs.end()
        node.stop()


def run_standalone(node: EcuNode, mode: str, stop: threading.Event) -> RunReport:
    """Run one open-ended run (until ``stop``): for manual sessions with candump."""
    node.start()
    try:
        if mode == "lockstep":
            node.run_lockstep(stop)
        else:
            node.run_realtime(stop, time.monotonic() + 0.05, None)
    finally:
        node.stop()
    return node.report(None)
