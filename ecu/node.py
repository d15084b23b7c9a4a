"""The ECU process: receive sensor frames, supervise them, tick the controller, send requests.

Receive path (python-can ``Notifier`` thread, :class:`RxSupervisor`): every
frame is decoded through the DBC and checked for identifier, length, CRC,
signal range and rolling counter (:mod:`dbc.codec`, :mod:`dbc.e2e`); an invalid
frame is discarded and counted by kind. Valid frames update the latest value
of their message.

Tick (:meth:`EcuNode.tick`, every 20 ms): a snapshot of the received state;
per required message a timeout after ``timeout_cycles`` ticks without a valid
frame; speed from the wheel speeds and sideslip from the sensor or the on-board
estimator; the sensor plausibility monitors (:mod:`ecu.plausibility`: a value
frozen or at odds with the wheel speeds and kinematics, which E2E cannot see);
the controller's ``step``; the safety layer (requests clamped to [0, p_max],
NaN replaced by the previous request, degraded mode on a timeout or an
implausible value, ramping the requests to 0 at a bounded rate until every
required message has been fresh and every value plausible for
``recovery_cycles`` ticks); then ESC_BrakeRequest, ESC_Status, ESC_Diag,
ESC_RxDiag on the bus.

Two schedules: ``realtime`` ticks on an absolute monotonic schedule
(``t0 + k * period + phase``, never drifting); ``lockstep`` ticks on each
valid HIL_Clock frame. The harness drives runs through JSON lines on stdin
(:func:`serve`); ``ecu`` never imports ``hil``.
"""

from __future__ import annotations

import gc
import json
import math
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import can
import numpy as np

from dbc.codec import Codec, FrameError, RejectKind
from dbc.e2e import CounterCheck, CounterStatus
from ecu.estimator import Estimator
from ecu.interface import BrakeRequest, Controller, SensorData
from ecu.nodeconfig import NodeConfig
from ecu.plausibility import PlausibilityFlags, PlausibilityMonitor

DEG = math.pi / 180.0
WHEELS = ("FL", "FR", "RL", "RR")
SENSOR_MESSAGES = ("VEH_Steering", "VEH_Inertial", "VEH_WheelSpeeds", "VEH_BrakePressure", "VEH_Sideslip")
TX_MESSAGES = ("ESC_BrakeRequest", "ESC_Status", "ESC_Diag", "ESC_RxDiag")
CLOCK = "HIL_Clock"
# ESC_Mode value table (DBC)
MODE_OFF, MODE_STANDBY, MODE_ACTIVE, MODE_DEGRADED, MODE_FAULT = range(5)
FAULT_SIGNALS = {
    "VEH_Steering": "ESC_Fault_Steering",
    "VEH_Inertial": "ESC_Fault_Inertial",
    "VEH_WheelSpeeds": "ESC_Fault_WheelSpeeds",
    "VEH_BrakePressure": "ESC_Fault_BrakePressure",
    "VEH_Sideslip": "ESC_Fault_Sideslip",
}
NO_PARTITION, NO_REGION = 1023, 16383
SIDESLIP_VALID = 1


def plausibility_monitor(config: NodeConfig) -> PlausibilityMonitor:
    """The ECU's plausibility monitor, with the vehicle data of the node's estimator settings."""
    return PlausibilityMonitor(
        config.plausibility,
        track_m=config.estimator.track_m,
        wheel_radius_m=config.estimator.wheel_radius_m,
        steering_ratio=config.estimator.steering_ratio,
        period_s=config.period_s,
        recovery_cycles=config.supervision.recovery_cycles,
    )


def required_messages(config: NodeConfig) -> tuple[str, ...]:
    """The sensor messages whose timeout puts the ECU in degraded mode."""
    base = SENSOR_MESSAGES[:4]
    return (*base, "VEH_Sideslip") if config.sideslip_source == "sensor" else base


@dataclass
class RxSnapshot:
    """What the receive path knew at a tick."""

    latest: dict[str, dict[str, float]]
    fresh: set[str]  # messages with a valid frame since the previous snapshot
    rejected: dict[str, int]  # per RejectKind value, since the run started
    rejected_since_last: int


class RxSupervisor(can.Listener):
    """Decode and check every received frame (runs in the Notifier thread)."""

    def __init__(self, codec: Codec, *, clock_queue: queue.Queue[tuple[int, float]] | None = None) -> None:
        self.codec = codec
        self.clock_queue = clock_queue
        self._own_ids = {codec.message(n).frame_id for n in TX_MESSAGES}
        self._ignored_ids = {codec.message("HIL_Run").frame_id}
        rx = (*SENSOR_MESSAGES, CLOCK)
        self._rx_ids = {codec.message(n).frame_id for n in rx}
        self._counters = {n: CounterCheck(codec.e2e_config(n).max_delta_counter) for n in rx}
        self._lock = threading.Lock()
        self.reset()

    def reset(self) -> None:
        with self._lock:
            self._latest: dict[str, dict[str, float]] = {}
            self._fresh: set[str] = set()
            self._rejected = {k.value: 0 for k in RejectKind}
            self._rejected_since = 0
            for c in self._counters.values():
                c.reset()

    def on_message_received(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        if msg.is_error_frame or msg.is_remote_frame or fid in self._own_ids or fid in self._ignored_ids:
            return  # udp delivers our own frames back; run markers are for the recording
        if fid not in self._rx_ids:
            self._reject(RejectKind.UNKNOWN_ID)
            return
        try:
            decoded = self.codec.decode(msg)
        except FrameError as exc:
            self._reject(exc.kind)
            return
        status = self._counters[decoded.name].step(decoded.counter)
        if status in (CounterStatus.REPEATED, CounterStatus.WRONG_SEQUENCE):
            self._reject(RejectKind.COUNTER)
            return
        if decoded.name == CLOCK:
            if self.clock_queue is not None:
                self.clock_queue.put((int(decoded.signals["HIL_Clock_Tick"]), time.monotonic()))
            return
        if decoded.name == "VEH_Sideslip" and decoded.signals["VEH_Sideslip_Status"] != SIDESLIP_VALID:
            return  # a frame that is intact but says "no valid measurement": not fresh
        with self._lock:
            self._latest[decoded.name] = decoded.signals
            self._fresh.add(decoded.name)

    def _reject(self, kind: RejectKind) -> None:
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
            )
            self._fresh.clear()
            self._rejected_since = 0
        return snap


@dataclass
class TickRecord:
    """One tick, as the ECU saw it (the run's ECU trace is a list of these)."""

    tick: int
    t_s: float  # nominal tick time since the start of the run
    lateness_ms: float
    compute_ms: float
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


FAULT_ORDER = (
    "ESC_Fault_Steering",
    "ESC_Fault_Inertial",
    "ESC_Fault_WheelSpeeds",
    "ESC_Fault_BrakePressure",
    "ESC_Fault_Sideslip",
    "ESC_Fault_RxFrame",
    "ESC_Fault_Law",
    "ESC_Fault_Overrun",
    "ESC_Fault_Plausibility",
)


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
    overruns: int
    trace: str | None = None
    extra: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(self.__dict__, sort_keys=True)


class EcuNode:
    """The ECU's per-tick logic, independent of how ticks are triggered."""

    def __init__(
        self, controller: Controller, config: NodeConfig, bus: can.BusABC, codec: Codec | None = None
    ) -> None:
        self.controller = controller
        self.config = config
        self.bus = bus
        self.codec = codec or Codec()
        self.required = required_messages(config)
        self.clock_queue: queue.Queue[tuple[int, float]] = queue.Queue()
        self.rx = RxSupervisor(self.codec, clock_queue=self.clock_queue)
        self.estimator = Estimator(config.estimator, config.period_s)
        self.plausibility = plausibility_monitor(config)
        self.notifier: can.Notifier | None = None
        self.run_index = 0
        self.reset()

    def start(self) -> None:
        """Start receiving (a python-can Notifier on the bus)."""
        self.notifier = can.Notifier(self.bus, [self.rx], timeout=0.05)

    def stop(self) -> None:
        if self.notifier is not None:
            self.notifier.stop()
            self.notifier = None

    def reset(self, run: int = 0) -> None:
        """A new run: controller, estimator, supervision, counters and the trace start afresh."""
        self.run_index = run
        self.controller.reset()
        self.estimator.reset()
        self.plausibility.reset()
        self.rx.reset()
        self.codec.reset_counters()
        while not self.clock_queue.empty():
            self.clock_queue.get_nowait()
        self.miss_cycles = {m: 0 for m in self.required}
        self.healthy_cycles = 0
        self.timeouts = 0
        self.degraded = False
        self.p_prev: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.sent = {m: 0 for m in TX_MESSAGES}
        self.records: list[TickRecord] = []

    # -- one tick -------------------------------------------------------------------------
    def tick(self, tick: int, lateness_s: float) -> TickRecord:
        t_start = time.perf_counter()
        cfg, sup = self.config, self.config.supervision
        snap = self.rx.snapshot()
        faults = {name: False for name in FAULT_ORDER}
        for m in self.required:
            self.miss_cycles[m] = 0 if m in snap.fresh else self.miss_cycles[m] + 1
            self.timeouts += self.miss_cycles[m] == sup.timeout_cycles  # one event per timeout
            if self.miss_cycles[m] >= sup.timeout_cycles:  # also when never received since the start
                faults[FAULT_SIGNALS[m]] = True
        timed_out = any(faults[FAULT_SIGNALS[m]] for m in self.required)
        sensors, beta_est, beta_sensor = self._sensor_data(tick, snap)
        plaus = self._plausibility(snap, sensors)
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

        request = BrakeRequest()
        if sensors is not None and not self.degraded:
            request = self.controller.step(sensors)
        p, clamp, fallback = self._safe_requests(request)
        clamp = clamp or bool(request.diag.get("clamped", 0.0))  # the law's own output clamp (C firmware)
        faults["ESC_Fault_Law"] = fallback
        compute_ms = (time.perf_counter() - t_start) * 1e3
        overrun = lateness_s * 1e3 + compute_ms > cfg.period_s * 1e3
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
        )
        self.records.append(record)
        return record

    def _sensor_data(self, tick: int, snap: RxSnapshot) -> tuple[SensorData | None, float, float]:
        latest = snap.latest
        if not all(m in latest for m in SENSOR_MESSAGES[:3]):
            return None, math.nan, math.nan
        st, ine, ws = latest["VEH_Steering"], latest["VEH_Inertial"], latest["VEH_WheelSpeeds"]
        swa = st["VEH_SWA"] * DEG
        r = ine["VEH_YawRate"] * DEG
        wheel = tuple(ws[f"VEH_WheelSpeed_{w}"] for w in WHEELS)
        est = self.estimator.step(
            swa_rad=swa, yaw_rate_radps=r, ay_mps2=ine["VEH_Ay"], wheel_speed_radps=wheel
        )
        beta_sensor = latest["VEH_Sideslip"]["VEH_Beta"] * DEG if "VEH_Sideslip" in latest else math.nan
        beta = beta_sensor if self.config.sideslip_source == "sensor" else est.beta_rad
        pb = latest.get("VEH_BrakePressure")
        p_act = tuple(pb[f"VEH_P_{w}"] for w in WHEELS) if pb else (0.0, 0.0, 0.0, 0.0)
        sensors = SensorData(
            t_s=tick * self.config.period_s,
            swa_rad=swa,
            yaw_rate_radps=r,
            ay_mps2=ine["VEH_Ay"],
            ax_mps2=ine["VEH_Ax"],
            v_mps=est.v_mps,
            beta_rad=None if math.isnan(beta) else beta,
            wheel_speed_mps=est.wheel_speed_mps,
            p_act_bar=p_act,  # type: ignore[arg-type]
        )
        return sensors, est.beta_rad, beta_sensor

    def _plausibility(self, snap: RxSnapshot, sensors: SensorData | None) -> PlausibilityFlags | None:
        """The plausibility monitors on the decoded values (None before every sensor message arrived)."""
        if sensors is None:
            return None
        latest, fresh = snap.latest, snap.fresh
        ine, ws = latest["VEH_Inertial"], latest["VEH_WheelSpeeds"]
        side = latest.get("VEH_Sideslip")
        return self.plausibility.step(
            yaw_rate_dps=ine["VEH_YawRate"],
            ay_mps2=ine["VEH_Ay"],
            swa_deg=latest["VEH_Steering"]["VEH_SWA"],
            wheel_speed_radps=tuple(ws[f"VEH_WheelSpeed_{w}"] for w in WHEELS),  # type: ignore[arg-type]
            p_act_bar=sensors.p_act_bar,
            beta_deg=side["VEH_Beta"] if side is not None else math.nan,
            v_mps=sensors.v_mps,
            inertial_fresh="VEH_Inertial" in fresh,
            steering_fresh="VEH_Steering" in fresh,
            wheels_fresh="VEH_WheelSpeeds" in fresh,
            sideslip_fresh="VEH_Sideslip" in fresh,
        )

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
        tick,
        p,
        mode,
        active,
        faults,
        lateness_s,
        compute_ms,
        clamp,
        fallback,
        overrun,
        request: BrakeRequest,
        snap: RxSnapshot,
    ) -> None:
        c = self.codec
        frames = [
            c.encode("ESC_BrakeRequest", {f"ESC_P_Req_{w}": v for w, v in zip(WHEELS, p, strict=True)}),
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
                    "ESC_Rx_CrcErrors": snap.rejected["crc"],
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
            self.bus.send(frame)
            self.sent[name] += 1

    # -- schedules ------------------------------------------------------------------------
    def run_lockstep(self, stop: threading.Event) -> None:
        """Tick once per valid HIL_Clock frame until ``stop`` is set."""
        while not stop.is_set():
            try:
                tick, arrival = self.clock_queue.get(timeout=0.05)
            except queue.Empty:
                continue
            self.tick(tick, time.monotonic() - arrival)

    def run_realtime(self, stop: threading.Event, t0_monotonic: float, n_ticks: int | None) -> None:
        """Tick at ``t0 + k * period + phase`` (absolute: lateness never accumulates).

        A tick that wakes up after the next tick's time is skipped (counted as
        missed by the harness: no request for it), so the schedule never drifts.
        """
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
        k = 0
        while not stop.is_set() and (n_ticks is None or k < n_ticks):
            due = t0_monotonic + k * period + phase
            _sleep_until(due, stop)
            if stop.is_set():
                break
            late = time.monotonic() - due
            if late >= period:
                k += int(late // period)
                continue
            self.tick(k, late)
            k += 1

    def report(self, trace_path: Path | None) -> RunReport:
        recs = self.records
        fault_ticks = {n: sum(1 for r in recs if r.faults >> i & 1) for i, n in enumerate(FAULT_ORDER)}
        if trace_path is not None:
            save_trace(recs, trace_path)
        return RunReport(
            run=self.run_index,
            ticks=len(recs),
            sent=dict(self.sent),
            rejected=self.rx.snapshot().rejected,
            fault_ticks=fault_ticks,
            degraded_ticks=sum(1 for r in recs if r.mode == MODE_DEGRADED),
            max_lateness_ms=max((r.lateness_ms for r in recs), default=0.0),
            overruns=sum(1 for r in recs if r.faults >> 7 & 1),
            trace=str(trace_path) if trace_path is not None else None,
            extra={"plausibility_events": float(self.plausibility.events)},
        )


def _diag_int(diag: dict[str, float], key: str, default: int) -> int:
    v = diag.get(key)
    return default if v is None or not math.isfinite(v) or v < 0 else int(v)


def _sleep_until(due: float, stop: threading.Event) -> None:
    """Sleep to an absolute monotonic time; the last ``SPIN_S`` by spinning (a sleep overshoots by
    up to ~1 ms on a loaded virtual machine, a spin of 0.8 ms every 20 ms costs 4 % of a core)."""
    while True:
        remaining = due - time.monotonic()
        if remaining <= 0.0 or stop.is_set():
            return
        if remaining > SPIN_S:
            time.sleep(remaining - SPIN_S)


SPIN_S = 8e-4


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


def save_trace(records: list[TickRecord], path: Path) -> None:
    """The ECU trace of a run as .npz (one array per field; p_req_bar is n x 4)."""
    arrays = {f: np.array([getattr(r, f) for r in records], dtype=float) for f in TRACE_FIELDS}
    arrays["p_req_bar"] = np.array([r.p_req_bar for r in records], dtype=float).reshape(-1, 4)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)


def serve(node: EcuNode, mode: str, control: IO[str] = sys.stdin, out: IO[str] = sys.stdout) -> None:
    """Run the ECU under the harness's control: JSON lines on ``control``, replies on ``out``.

    Commands: ``{"cmd": "run", "run": i, "t0": monotonic, "ticks": n, "trace": path|null}``
    (realtime: ``t0``/``ticks`` set the schedule; lockstep: ticks follow HIL_Clock),
    ``{"cmd": "stop"}`` (ends the run, replies with the :class:`RunReport`),
    ``{"cmd": "quit"}``. Without a control stream (standalone use) see :func:`run_standalone`.
    """
    node.start()
    _reply(out, {"event": "ready"})
    worker: threading.Thread | None = None
    stop = threading.Event()
    trace: Path | None = None
    try:
        for line in control:
            if not line.strip():
                continue
            cmd = json.loads(line)
            if cmd["cmd"] == "run":
                node.reset(int(cmd["run"]))
                trace = Path(cmd["trace"]) if cmd.get("trace") else None
                stop = threading.Event()
                if mode == "lockstep":
                    worker = threading.Thread(target=node.run_lockstep, args=(stop,), daemon=True)
                else:
                    args = (stop, float(cmd["t0"]), cmd.get("ticks"))
                    worker = threading.Thread(target=node.run_realtime, args=args, daemon=True)
                worker.start()
                _reply(out, {"event": "started", "run": node.run_index})
            elif cmd["cmd"] == "stop":
                if worker is not None:
                    if mode == "realtime" and cmd.get("wait", True):
                        worker.join()
                    stop.set()
                    worker.join()
                    worker = None
                _reply(out, {"event": "done", "report": json.loads(node.report(trace).to_json())})
            elif cmd["cmd"] == "quit":
                break
    finally:
        stop.set()
        if worker is not None:
            worker.join()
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


def _reply(out: IO[str], obj: dict) -> None:
    out.write(json.dumps(obj) + "\n")
    out.flush()
