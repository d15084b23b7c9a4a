"""The fault campaign: every fault class injected into a closed-loop run, the reactions measured.

Each case of the catalogue (hil/faults/catalogue.yaml, :mod:`hil.faults.catalogue`) is one run
of a sine with dwell (hil/r13h.yaml ``campaign``: 5A of the SUV's A, faults injected while the
ESC brakes, in the dwell); a fault-free baseline run per loop comes first. Two loops share
the run flow and the evaluation (:class:`_CaseLoop`):

- :class:`FaultLoop` runs the plant and the ECU as OS processes (the harness's
  :class:`hil.harness.NodeSession`) on two udp bus segments joined by the
  :class:`hil.faults.injector.Gateway` (in a process of its own), and records both
  segments (:class:`hil.harness.Recording`: ``plant_side.log``, ``ecu_side.log``, candump
  ``-L``): in lockstep where only the sequence matters (deterministic) and in realtime
  where the wall clock does (delay, flood, kill -9; nodes and gateway under SCHED_FIFO
  like the harness's realtime nodes).
- :class:`InProcessFaultLoop`, the fast path (``bus`` "none"): the same plant node, ECU
  node and gateway in this process on two in-memory segments (:mod:`hil.faults.inprocess`),
  both recorded in memory; the lockstep frame sequence, so a case gives the udp lockstep's
  request stream and figures. The sensor faults (kind ``sensor``: injected in the plant's
  sensor model, :class:`plant.sensors.SensorFault`) run here only.

Per case (:class:`CaseResult`), all from the recordings and the nodes' reports:

- ``detected`` / ``detection_ms``: the first ECU tick at or after the onset whose
  ESC_Status shows a fault bit or DEGRADED, or whose ESC_RxDiag counters rose
  (ECU-side faults); for faults on the request path, the hydraulic unit's
  reaction: a rejected request (counted by the plant) or its request timeout
  (``failsafe_steps`` > 0; the instant is the last valid request + the timeout).
  Times are on the run's axis (tick ``k`` at ``k * 20 ms``), onset = the first
  affected frame.
- ``safe_state_ms``: degraded mode -> the first request frame with all four
  pressures 0 (None when the fault clears before the ramp ends:
  ``release_interrupted``); fail-safe -> the request timeout, from which the
  hydraulic unit's command is 0 (the trace shows no request applied after it, and
  the actual pressure at that instant and when the requests resume); a discarded
  frame -> the detection itself (control continues on valid data).
- ``recovered``: a healthy ECU tick after the fault (no fault bit, not degraded;
  later alarms are counted in ``alarms_after_recovery``); for fail-safe also the
  unit applying requests again; after kill -9 of the plant a fresh plant and a
  clean run.
- ``unsafe_requests``: request frames sent by the ECU with a pressure above
  p_max, below 0 or not decodable, plus plant input steps with such a request
  applied (NaN included); ``ramp_violations``: degraded ticks whose request rose
  or fell faster than the configured ramp.
- ``lost_frames``: per segment, what each sender says it sent (plant, ECU,
  gateway, flood, the run markers) minus what the recording holds
  (``unaccounted_frames``: recorded but sent by nobody).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import resource
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import can
import numpy as np

from dbc import control
from dbc.bus import resolve, session_udp_channel
from dbc.codec import Codec, FrameError
from dbc.contract import (
    AUTHENTICATED,
    CLOCK,
    MODE_ACTIVE,
    MODE_DEGRADED,
    MODE_STANDBY,
    REQUEST,
    RUN_MARKER,
    RX_DIAG,
    RX_FAULTS,
    SESSION,
    SIDESLIP,
    STATUS,
    PeriodMismatch,
    auth_message,
    request_pressures,
    run_marker_signals,
)
from dbc.secoc import TEST_KEY_PATH, KeyFileError, SecOC, load_key, session_signals
from ecu.node import EcuNode, required_messages
from ecu.nodeconfig import DEFAULT_PATH as ECU_CONFIG
from ecu.nodeconfig import NodeConfig
from hil import controllers, settings
from hil.closedloop import steering_samples
from hil.faults import catalogue
from hil.faults.attacks import AttackResult
from hil.faults.injector import SENSOR_KINDS, Fault, Gateway, GatewayProcess, InjectionLog, flood, frame_bits
from hil.faults.inprocess import RunClock, Segment, StampedTap
from hil.harness import REALTIME_PRIORITY, HarnessError, MemoryRecorder, NodeSession, Recording, RunPlan
from hil.r13h import SwdProfile
from hil.testconfig import DEFAULT_PATH as TEST_CONFIG
from hil.testconfig import TestSettings
from plant.node import DEFAULT_PATH as PLANT_NODE_CONFIG
from plant.node import PlantNode, PlantNodeConfig
from plant.node import save_trace as save_plant_trace
from plant.params import DEFAULT_PATH as PLANT_CONFIG
from plant.params import PlantParams
from plant.vehicle import Plant

BITRATE_BPS = 500_000  # nominal bitrate of the brakehil bus (a chassis CAN at 500 kbit/s)
TEST = settings.load(TestSettings, TEST_CONFIG)  # the campaign's manoeuvre: sections swd and campaign
A_DEG = TEST.campaign.a_deg  # the default steering amplitude A (hil/r13h.yaml campaign.a_deg)
# The optical sideslip sensor's frame is supervised only where the ECU requires it (ecu/node.yaml
# sideslip_source: sensor, the test vehicle); the production ECU uses its own estimate, so a
# rejected sideslip frame is only discarded and an intact one marked INVALID has no effect.
SIDESLIP_REQUIRED = SIDESLIP in required_messages(settings.load(NodeConfig, ECU_CONFIG))
FLOOD_ID = 0x001  # an identifier the DBC does not know, with the highest priority: a babbling node


def campaign_profile(duration_s: float, a_deg: float = A_DEG, test: TestSettings = TEST) -> SwdProfile:
    """The campaign's sine with dwell (hil/r13h.yaml: ``campaign`` amplitude and start, ``swd``
    frequency and dwell), to the left, over ``duration_s``."""
    return SwdProfile(
        direction="left",
        amplitude_rad=math.radians(test.campaign.amplitude_A * a_deg),
        frequency_hz=test.swd.frequency_hz,
        dwell_s=test.swd.dwell_s,
        t_start_s=test.campaign.t_start_s,
        duration_s=duration_s,
    )


# -- the cases -----------------------------------------------------------------------------
L, R = "lockstep", "realtime"
CATALOGUE = catalogue.load(TEST.campaign, sideslip_required=SIDESLIP_REQUIRED)  # hil/faults/catalogue.yaml
CASES: tuple[Fault, ...] = CATALOGUE.cases
SENSOR_CASES: tuple[Fault, ...] = CATALOGUE.sensor_cases  # in the plant's sensor model: in-process only
QUICK = CATALOGUE.quick
# Cases that need the wall clock or OS processes: run over udp whatever the bus chosen.
NEEDS_PROCESSES = "realtime mode: the wall clock and OS processes (delay, flood, kill -9)"


# -- results -------------------------------------------------------------------------------
@dataclass
class CaseResult:
    fault: str
    kind: str
    message: str | None
    mode: str
    reaction: str  # the defined reaction it must cause (ecu/SAFETY.md)
    injected: bool
    frames_affected: int
    onset_s: float | None
    detected: bool
    detected_by: str
    detection_ms: float | None
    safe_state_ms: float | None
    recovered: bool | None
    recovery_ms: float | None
    unsafe_requests: int
    ramp_violations: int
    lost_frames: int
    unaccounted_frames: int
    false_alarms: int  # ECU ticks with a fault before the onset
    max_request_bar: float
    extra: dict = field(default_factory=dict)
    # attacker frames a node acted on: None for the gateway's injections (the fault model, not an
    # attacker: the gateway holds the bench key and signs what it forwards, hil.faults.injector);
    # the attack classes are hil.faults.attacks
    attack_frames_accepted: int | None = None
    bus: str = "udp"  # where the case ran: udp (plant and ECU processes) or none (in-process)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)


@dataclass
class CampaignResult:
    controller: str
    cases: list[CaseResult]
    baselines: list[CaseResult]  # one fault-free run per mode, before the cases
    wall_s: float
    attacks: list[AttackResult] = field(default_factory=list)  # hil.faults.attacks (--attacks)
    cpu_s: float = 0.0  # this process and its ended children (the node processes)
    not_run: list[dict[str, str]] = field(default_factory=list)  # cases not run here, with the reason

    def summary(self) -> dict:
        c = self.cases
        det = [r.detection_ms for r in c if r.detection_ms is not None]
        safe = [r.safe_state_ms for r in c if r.safe_state_ms is not None]
        by_mode = {
            m: max((r.detection_ms for r in c if r.mode == m and r.detection_ms is not None), default=None)
            for m in (L, R)
        }
        return {
            "controller": self.controller,
            "bitrate_bps": BITRATE_BPS,
            "classes": len(c),
            "classes_with_defined_reaction": sum(r.reaction != "none_defined" for r in c),
            "injected": sum(r.injected for r in c),
            "detected": sum(r.detected for r in c),
            "not_detected": [r.fault for r in c if not r.detected],
            "not_detected_with_defined_reaction": [
                r.fault for r in c if not r.detected and r.reaction != "none_defined"
            ],
            "worst_detection_ms": max(det) if det else None,
            "worst_detection_ms_by_mode": by_mode,
            "worst_safe_state_ms": max(safe) if safe else None,
            "unsafe_requests": sum(r.unsafe_requests for r in c),
            "ramp_violations": sum(r.ramp_violations for r in c),
            "lost_frames": sum(r.lost_frames for r in c),
            "unaccounted_frames": sum(r.unaccounted_frames for r in c),
            "false_alarms": sum(r.false_alarms for r in c),
            "not_recovered": [r.fault for r in c if r.recovered is False],
            "baseline": [
                {
                    "mode": b.extra["mode"],
                    "false_alarms": b.false_alarms,
                    "unsafe_requests": b.unsafe_requests,
                    "lost_frames": b.lost_frames,
                    "overrun_ticks": b.extra["overrun_ticks"],
                    "plant_failsafe_steps": b.extra["plant_failsafe_steps"],
                    "gateway_latency_ms": b.extra["gateway_latency_ms"],
                }
                for b in self.baselines
            ],
            "wall_s": self.wall_s,
            "cpu_s": self.cpu_s,
            "bus_by_case": {r.fault: r.bus for r in c},
            "not_run": self.not_run,
            "attack_classes": len(self.attacks),
            "attack_frames_accepted": sum(a.attack_frames_accepted for a in self.attacks),
            "attacks_not_detected": [a.attack for a in self.attacks if not a.detected],
        }

    def to_json(self) -> str:
        return json.dumps(
            {
                "summary": self.summary(),
                "cases": [json.loads(r.to_json()) for r in self.cases]
                + [{"fault": a.attack, "kind": "attack", **a.to_json()} for a in self.attacks],
            },
            indent=2,
            sort_keys=True,
        )


# -- the loops -----------------------------------------------------------------------------
@dataclass
class _Acted:
    """What the campaign itself did at a case's onset (flood, kill -9; nothing for the others):
    the fault, its onset and end on the run's axis."""

    fault: Fault | None
    onset_s: float | None = None
    end_s: float | None = None


@dataclass
class _Executed:
    """One run as executed: both segments' frames, the nodes' reports, the injection's account."""

    frames_p: list[can.Message]
    frames_e: list[can.Message]
    plant_report: dict | None
    ecu_report: dict
    log: InjectionLog
    action: _Acted | _Action
    wall0: float  # the run's epoch on the recordings' time axis
    plant_trace: Path | None


class _CaseLoop:
    """The run flow of a case, whatever the transport: the sine with dwell of the case's span,
    the run executed (:meth:`_execute`, the transport's part), its figures (:func:`evaluate`).

    ``last_requests`` holds the pressures per tick of the last run and ``last_request_frames``
    its ESC_BrakeRequest payloads on the ECU segment, in order (to compare runs)."""

    bus = "udp"

    def __init__(self, controller: str, mode: str, work_dir: Path, *, a_deg: float) -> None:
        self.controller, self.mode, self.a_deg = controller, mode, a_deg
        self.work_dir = Path(work_dir)
        self.ecu_node = settings.load(NodeConfig, ECU_CONFIG)
        self.plant_node = settings.load(PlantNodeConfig, PLANT_NODE_CONFIG)
        self.codec = Codec()
        self._runs = 0
        self.last_requests: dict[int, tuple[float, ...]] = {}
        self.last_request_frames: list[bytes] = []

    def _execute(self, index: int, fault: Fault | None, swa: np.ndarray, duration_s: float) -> _Executed:
        raise NotImplementedError

    def run(self, fault: Fault | None, duration_s: float) -> CaseResult:
        index = self._runs
        self._runs += 1
        swa = steering_samples(campaign_profile(duration_s, self.a_deg), self.plant_node.input_step_s)
        x = self._execute(index, fault, swa, duration_s)
        req_id = self.codec.message(REQUEST).frame_id
        self.last_request_frames = [bytes(f.data) for f in x.frames_e if f.arbitration_id == req_id]
        # the requests per tick, to compare a lockstep case with the fault-free run
        self.last_requests = {
            t.tick: t.p for t in _ecu_ticks(x.frames_e, self.codec, self.ecu_node.period_s, math.inf)
        }
        result = evaluate(
            fault,
            x,
            mode=self.mode,
            duration_s=duration_s,
            codec=self.codec,
            ecu_node=self.ecu_node,
            plant_node=self.plant_node,
        )
        result.bus = self.bus
        return result


class FaultLoop(_CaseLoop):
    """Plant and ECU processes on two segments, the gateway between them, both segments recorded."""

    def __init__(
        self,
        controller: str,
        mode: str,
        work_dir: Path,
        *,
        a_deg: float = A_DEG,
        key_file: Path = TEST_KEY_PATH,
    ) -> None:
        super().__init__(controller, mode, work_dir, a_deg=a_deg)
        base = os.getpid() * 2 + (0 if mode == "lockstep" else 1) * 4 + 7919
        self.plant_spec = resolve("udp", session_udp_channel(base))
        self.ecu_spec = resolve("udp", session_udp_channel(base + 2))
        # realtime: the nodes and the gateway under SCHED_FIFO, as the harness runs its realtime nodes
        self.rt_priority = REALTIME_PRIORITY if mode == R else 0
        self.session = NodeSession(
            controller=controller,
            mode=mode,
            plant_spec=self.plant_spec,
            ecu_spec=self.ecu_spec,
            work_dir=self.work_dir,
            rt_priority=self.rt_priority,
            input_step_s=self.plant_node.input_step_s,
            tick_period_s=self.ecu_node.period_s,
            key_file=key_file,
        )
        self.codec = self.session.codec

    def start(self) -> FaultLoop:
        self.work_dir.mkdir(parents=True, exist_ok=True)
        self.plant_side = Recording(self.plant_spec, self.work_dir / "plant_side.log")
        self.ecu_side = Recording(self.ecu_spec, self.work_dir / "ecu_side.log")
        self.gateway = GatewayProcess(
            self.plant_spec, self.ecu_spec, rt_priority=self.rt_priority, key=self.session.key
        )
        self.session.start()
        return self

    def close(self) -> None:
        self.session.close()
        self.gateway.stop()
        for seg in (self.plant_side, self.ecu_side):
            seg.close()

    def __enter__(self) -> FaultLoop:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- one case -------------------------------------------------------------------------
    def _execute(self, index: int, fault: Fault | None, swa: np.ndarray, duration_s: float) -> _Executed:
        self.gateway.arm(fault)
        self.plant_side.memory.take()
        self.ecu_side.memory.take()
        plan = self.session.launch(index, swa, TEST.swd.speed_kph / 3.6, traces=(True, False))
        action = _Action(self, fault, plan)
        action.start()
        plant_report: dict | None = None
        try:
            plant_report = self.session.plant_report(plan)
        except HarnessError:
            if fault is None or fault.kind != "kill_plant":
                raise
            time.sleep(max(plan.t0 + duration_s - time.monotonic(), 0.0))
        action.join()
        ecu_report = self.session.stop_ecu(plan)
        frames_p, frames_e = self._drain()
        return _Executed(
            frames_p,
            frames_e,
            plant_report,
            ecu_report,
            self.gateway.log,
            action,
            plan.wall0,
            plan.plant_trace if plant_report is not None else None,
        )

    def run(self, fault: Fault | None, duration_s: float) -> CaseResult:
        result = super().run(fault, duration_s)
        if fault is not None and fault.kind == "kill_plant":
            self.session.restart_plant()
            check = self.run(None, 1.0)
            result.recovered = check.false_alarms == 0 and check.lost_frames == 0 and not check.detected
            result.extra["restart_run"] = {"false_alarms": check.false_alarms, "lost": check.lost_frames}
        return result

    def _drain(self, timeout_s: float = 2.0) -> tuple[list[can.Message], list[can.Message]]:
        """Wait for the recorders to hold what the gateway forwarded; then take both segments' frames."""
        log = self.gateway.log
        deadline = time.monotonic() + timeout_s
        self.plant_side.wait_for(log.forwarded_to_plant, deadline)
        self.ecu_side.wait_for(log.forwarded_to_ecu, deadline)
        time.sleep(0.05)
        return self.plant_side.memory.take()[0], self.ecu_side.memory.take()[0]


class InProcessFaultLoop(_CaseLoop):
    """The fast path: the plant node and the ECU node in this process, the :class:`Gateway` between
    them on two in-process segments (:mod:`hil.faults.inprocess`), both segments recorded.

    The same nodes, frames, SecOC sessions (announced by HIL_Session after each START marker,
    as the bench does) and gateway as :class:`FaultLoop` in lockstep, so a case gives the same
    request stream and the same figures; only the faults of the frame sequence and of the
    sensors run here (the wall clock and OS processes are the udp loop's)."""

    bus = "none"

    def __init__(
        self, controller: str, work_dir: Path, *, a_deg: float = A_DEG, key_file: Path = TEST_KEY_PATH
    ) -> None:
        super().__init__(controller, L, work_dir, a_deg=a_deg)
        try:
            key = load_key(key_file)
        except KeyFileError as exc:
            raise HarnessError(f"--key-file: {exc}") from None
        self.session_seed = os.urandom(4)  # this session's SecOC freshness seed, as the bench draws it
        plant_seg, ecu_seg = Segment(), Segment()
        self.clock = RunClock(self.codec)
        self.plant_side, self.ecu_side = MemoryRecorder(), MemoryRecorder()
        plant_seg.taps += [self.clock, StampedTap(self.clock, self.plant_side)]
        ecu_seg.taps.append(StampedTap(self.clock, self.ecu_side))
        params = settings.load(PlantParams, PLANT_CONFIG)
        self.plant = PlantNode(Plant(params), self.plant_node, plant_seg.end(), secoc=SecOC(key))
        try:
            self.ecu = EcuNode(
                controllers.make_controller(controller), self.ecu_node, ecu_seg.end(), secoc=SecOC(key)
            )
        except PeriodMismatch as exc:
            raise HarnessError(f"in-process fault loop: {exc}") from None
        self.gateway = Gateway(plant_seg.end(), ecu_seg.end(), key=key)
        self.bench = plant_seg.end()  # the run markers and session announcements

    def start(self) -> InProcessFaultLoop:
        self.work_dir.mkdir(parents=True, exist_ok=True)
        self.plant.start()
        self.ecu.start()
        self.ecu.tick_on_clock()
        self.gateway.start()
        return self

    def close(self) -> None:
        """Nothing to stop in-process."""

    def __enter__(self) -> InProcessFaultLoop:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _marker(self, index: int, *, start: bool) -> None:
        signals = run_marker_signals(index, start=start, realtime=False)
        self.bench.send(self.codec.encode(RUN_MARKER, signals))
        if start:
            self.bench.send(self.codec.encode(SESSION, session_signals(index, self.session_seed)))

    def _execute(self, index: int, fault: Fault | None, swa: np.ndarray, duration_s: float) -> _Executed:
        self.gateway.arm(fault)
        sensors = self.plant.sensors
        sensors.inject(fault.sensor if fault is not None else None)
        self.clock.reset()
        self.plant_side.take()
        self.ecu_side.take()
        self._marker(index, start=True)
        self.plant.session_seed = self.ecu.session_seed = self.session_seed
        self.ecu.reset(index)
        report, rows = self.plant.run_lockstep(index, swa, TEST.swd.speed_kph / 3.6)
        ecu_report = json.loads(self.ecu.report(None).to_json())
        self._marker(index, start=False)
        trace = self.work_dir / f"run{index:03d}.plant.npz"
        save_plant_trace(rows, trace)
        report.trace = str(trace)
        log = self.gateway.log_snapshot()
        if fault is not None and fault.sensor is not None:  # the sensor model's own account
            log.onset_s, log.affected = sensors.fault_onset_s, sensors.fault_frames
        sensors.inject(None)
        return _Executed(
            self.plant_side.take()[0],
            self.ecu_side.take()[0],
            json.loads(report.to_json()),
            ecu_report,
            log,
            _Acted(fault),
            0.0,
            trace,
        )


class _Action(threading.Thread):
    """What the campaign itself does at the onset: flood the ECU segment, or kill -9 a node."""

    def __init__(self, loop: FaultLoop, fault: Fault | None, plan: RunPlan) -> None:
        super().__init__(daemon=True)
        self.loop, self.fault, self.plan = loop, fault, plan
        self.t0 = plan.t0
        self.onset_s: float | None = None
        self.end_s: float | None = None

    def run(self) -> None:
        f = self.fault
        if f is None or f.kind not in ("flood", "kill_ecu", "kill_plant"):
            return
        loop = self.loop
        if f.kind == "flood":  # the flood process starts now and waits for the onset itself
            sent = flood(
                spec=loop.ecu_spec,
                frame_id=FLOOD_ID,
                rate_hz=flood_rate_hz(loop.codec, f.load),
                start=self.t0 + f.start_s,
                until=self.t0 + f.end_s,
                rt_priority=loop.rt_priority,
            )
            loop.gateway.book_flood(FLOOD_ID, sent)
            self.end_s = f.end_s
            return
        control.sleep_until(self.t0 + f.start_s)
        self.onset_s = time.monotonic() - self.t0
        if f.kind == "kill_ecu":
            loop.session.restart_ecu(self.plan)
        else:
            assert loop.session.plant is not None
            loop.session.plant.kill()
        self.end_s = time.monotonic() - self.t0


def nominal_bits_per_s(codec: Codec, *, authenticated: bool = True) -> float:
    """Bus load of the regular traffic on the ECU segment (every cyclic DBC message, 8 data bytes,
    worst-case stuffing), in bit/s; the SecOC authenticator frames unless ``authenticated`` is
    False (the campaign's nodes authenticate their frames)."""
    total = 0.0
    for m in codec.db.messages:
        is_auth = m.name.startswith("SEC_")
        if m.cycle_time and (authenticated or not is_auth):
            total += frame_bits(m.frame_id, b"\x00" * m.length) * 1000.0 / m.cycle_time
    return total


def flood_rate_hz(codec: Codec, load: float) -> float:
    """Flood frames per second that bring the ECU segment to ``load`` of the nominal bitrate."""
    spare = load * BITRATE_BPS - nominal_bits_per_s(codec)
    return max(spare, 0.0) / frame_bits(FLOOD_ID, bytes(8))


# -- evaluation ----------------------------------------------------------------------------
# RX_FAULTS (dbc.contract): fault bits about what the ECU received; ESC_Fault_Law and
# ESC_Fault_Overrun are its own and counted apart.


@dataclass
class _Tick:
    tick: int
    t_s: float
    p: tuple[float, ...]
    mode: int
    faults: frozenset[str]  # received-frame and plausibility fault bits set (RX_FAULTS)
    own_faults: frozenset[str]  # ESC_Fault_Law, ESC_Fault_Overrun
    rx_total: int
    unsafe: bool


def _ecu_ticks(frames: list[can.Message], codec: Codec, period_s: float, p_max: float) -> list[_Tick]:
    """The ECU's ticks as its frames on the ECU segment show them (request, status, rx diag)."""
    req_msg = codec.message(REQUEST)
    st_id = codec.message(STATUS).frame_id
    rx_id = codec.message(RX_DIAG).frame_id
    ticks: list[_Tick] = []
    p: tuple[float, ...] = (0.0,) * 4
    unsafe = False
    for f in frames:
        fid = f.arbitration_id
        if fid == req_msg.frame_id:
            raw = req_msg.decode(bytes(f.data), decode_choices=False, scaling=True)
            assert isinstance(raw, dict)  # a plain message (no multiplexing, no containers)
            p = request_pressures(raw)  # type: ignore[arg-type]  # decode_choices=False: numbers only
            unsafe = len(f.data) != req_msg.length or any(
                not math.isfinite(v) or v < 0.0 or v > p_max + 1e-6 for v in p
            )
        elif fid == st_id:
            try:
                s = codec.decode(f).signals
            except FrameError:
                continue
            on = {k for k, v in s.items() if k.startswith("ESC_Fault_") and v}
            k = int(s["ESC_Tick"])
            rx = ticks[-1].rx_total if ticks else 0
            rx_on, own = frozenset(on & set(RX_FAULTS)), frozenset(on - set(RX_FAULTS))
            ticks.append(_Tick(k, k * period_s, p, int(s["ESC_Mode"]), rx_on, own, rx, unsafe))
            unsafe = False
        elif fid == rx_id and ticks:
            try:
                s = codec.decode(f).signals
            except FrameError:
                continue
            counts = [v for k, v in s.items() if k.startswith("ESC_Rx_") and k != "ESC_Rx_Timeouts"]
            ticks[-1].rx_total = int(sum(counts))
    return ticks


def _healthy(t: _Tick) -> bool:
    return not t.faults and t.mode in (MODE_STANDBY, MODE_ACTIVE)


def _counts(frames: list[can.Message]) -> dict[int, int]:
    out: dict[int, int] = {}
    for f in frames:
        out[f.arbitration_id] = out.get(f.arbitration_id, 0) + 1
    return out


def evaluate(
    fault: Fault | None,
    run: _Executed,
    *,
    mode: str,
    duration_s: float,
    codec: Codec,
    ecu_node: NodeConfig,
    plant_node: PlantNodeConfig,
) -> CaseResult:
    """One case's figures from both recordings, the nodes' reports and the gateway's log."""
    frames_p, frames_e = run.frames_p, run.frames_e
    plant_report, ecu_report = run.plant_report, run.ecu_report
    log, action, wall0, plant_trace = run.log, run.action, run.wall0, run.plant_trace
    sup, period = ecu_node.supervision, ecu_node.period_s
    ticks = _ecu_ticks(frames_e, codec, period, sup.p_max_bar)
    name = fault.name if fault else "none"
    reaction = fault.reaction if fault else "none"
    acted = fault is not None and fault.kind in ("flood", "kill_ecu", "kill_plant")
    onset = action.onset_s if acted else log.onset_s
    if fault is not None and fault.kind == "flood":  # the first flood frame on the ECU segment
        onset = next((f.timestamp - wall0 for f in frames_e if f.arbitration_id == FLOOD_ID), None)
    injected = fault is not None and onset is not None
    end = None
    if fault is not None and onset is not None:
        end = action.end_s if fault.kind in ("kill_ecu", "kill_plant") else onset + fault.duration_s
    before = [t for t in ticks if onset is None or t.t_s < onset - 1e-9]
    # the first ticks of a run may come before every sensor message's first frame: not an alarm
    false_alarms = sum(1 for t in before if not _healthy(t) and t.t_s >= 0.1)

    det = _Detection()
    if fault is not None and onset is not None and reaction != "failsafe":
        det = _ecu_detection(ticks, onset, reaction)
    elif fault is not None and onset is not None and plant_report is not None:
        det = _plant_detection(fault, frames_p, codec, wall0, onset, log, plant_report, plant_node)

    recovered: bool | None = None
    rec_ms = None
    if fault is not None and onset is not None and end is not None and fault.kind != "kill_plant":
        # recovered: the first healthy tick after the fault; later alarms are counted apart
        post = [t for t in ticks if t.t_s >= end - 1e-9]
        first_ok = next((i for i, t in enumerate(post) if _healthy(t)), None)
        recovered = first_ok is not None
        if first_ok is not None:
            rec_ms = (post[first_ok].t_s - end) * 1e3
            det.extra["alarms_after_recovery"] = sum(not _healthy(t) for t in post[first_ok:])
        if reaction == "failsafe" and plant_report is not None:  # and the unit applies requests again
            fs_s = plant_report["failsafe_steps"] * plant_node.input_step_s
            recovered = recovered and onset + fs_s < duration_s - 0.1

    unsafe = sum(t.unsafe for t in ticks) + _unsafe_applied(plant_trace, sup.p_max_bar)
    lost, extra = _lost_frames(frames_p, frames_e, plant_report, ecu_report, log, codec, action, wall0)
    detail = {
        "ecu_rejected": ecu_report.get("rejected"),
        "degraded_ticks": ecu_report.get("degraded_ticks"),
        "plant_failsafe_steps": plant_report["failsafe_steps"] if plant_report else None,
        "plant_rejected_requests": plant_report["rejected_requests"] if plant_report else None,
        "ticks": len(ticks),
        "mode": mode,
        "overrun_ticks": sum("ESC_Fault_Overrun" in t.own_faults for t in ticks),
        "law_fallback_ticks": sum("ESC_Fault_Law" in t.own_faults for t in ticks),
        **det.extra,
    }
    if fault is None:  # a fault-free run: what the gateway itself adds, frame by frame
        detail["gateway_latency_ms"] = _gateway_latency(frames_p, frames_e, codec)
    if fault is not None and fault.kind == "flood" and onset is not None:
        detail["bus_load"] = _load(frames_e, wall0, onset, onset + fault.duration_s)
        detail["flood_frames"] = log.flood_frames
    if det.t_failsafe is not None and plant_trace is not None:
        resume = _first_valid_request_after(frames_p, codec, det.t_failsafe, period)
        detail["failsafe_at_s"] = det.t_failsafe
        detail["requests_resume_s"] = resume
        until = resume if resume is not None else end if end is not None else duration_s
        detail.update(_failsafe_figures(plant_trace, det.t_failsafe, until))
    if (
        fault is not None
        and fault.share < 1.0
        and log.beyond_tolerance_s is not None
        and det.detection_ms is not None
        and onset is not None
    ):
        # single losses are within E2EMaxDeltaCounter by design; the first loss beyond it
        detail["beyond_tolerance_s"] = log.beyond_tolerance_s
        detail["detection_after_tolerance_ms"] = det.detection_ms - (log.beyond_tolerance_s - onset) * 1e3
    detected, by, det_ms, safe_ms = det.detected, det.by, det.detection_ms, det.safe_state_ms
    ramp_viol = _ramp_violations(ticks, sup.ramp_down_bar_per_s * period)
    p_max_seen = max((max(t.p) for t in ticks), default=0.0)
    return CaseResult(
        fault=name,
        kind=fault.kind if fault else "none",
        message=fault.message if fault else None,
        mode=mode,
        reaction=reaction,
        injected=injected,
        frames_affected=log.affected,
        onset_s=onset,
        detected=detected,
        detected_by=by,
        detection_ms=det_ms,
        safe_state_ms=safe_ms,
        recovered=recovered,
        recovery_ms=rec_ms,
        unsafe_requests=int(unsafe),
        ramp_violations=ramp_viol,
        lost_frames=lost,
        unaccounted_frames=extra,
        false_alarms=false_alarms,
        max_request_bar=p_max_seen,
        extra=detail,
    )


@dataclass
class _Detection:
    detected: bool = False
    by: str = "-"
    detection_ms: float | None = None
    safe_state_ms: float | None = None
    t_failsafe: float | None = None
    extra: dict = field(default_factory=dict)


def _ecu_detection(ticks: list[_Tick], onset: float, reaction: str) -> _Detection:
    """The ECU's first report of the fault, and when its requests reached the safe state.

    Degraded mode's safe state is every request at 0 (reached by the ramp); when the fault
    clears before the ramp ends, the ECU recovers first and there is no such instant
    (``release_interrupted``). A discarded frame's safe state is its rejection."""
    before = [t for t in ticks if t.t_s < onset - 1e-9]
    rx_before = before[-1].rx_total if before else 0
    after = [t for t in ticks if t.t_s >= onset - 1e-9]
    first = next((t for t in after if t.faults or t.mode == MODE_DEGRADED or t.rx_total > rx_before), None)
    if first is None:
        return _Detection()
    flagged = bool(first.faults) or first.mode == MODE_DEGRADED
    out = _Detection(
        detected=True,
        by="ESC_Status " + (", ".join(sorted(first.faults)) or "ESC_Mode DEGRADED")
        if flagged
        else "ESC_RxDiag counters",
        detection_ms=(first.t_s - onset) * 1e3,
    )
    if reaction != "degraded":
        out.safe_state_ms = out.detection_ms
        return out
    for t in after:
        if t.t_s < first.t_s:
            continue
        if t.mode != MODE_DEGRADED:
            if any(x.mode == MODE_DEGRADED for x in after if x.t_s < t.t_s):
                out.extra["release_interrupted"] = True  # the fault cleared during the ramp
                break
            continue
        if max(t.p) == 0.0:
            out.safe_state_ms = (t.t_s - onset) * 1e3
            break
    out.extra["p_req_max_at_detection_bar"] = max(first.p)
    i = next((i for i, t in enumerate(after) if t.mode == MODE_DEGRADED), None)
    if i is not None:  # the ramp starts from the request of the tick before degraded mode
        out.extra["degraded_at_ms"] = (after[i].t_s - onset) * 1e3
        out.extra["p_req_max_before_degraded_bar"] = max((after[i - 1] if i else before[-1]).p)
    return out


def _plant_detection(
    fault: Fault,
    frames_p: list[can.Message],
    codec: Codec,
    wall0: float,
    onset: float,
    log: InjectionLog,
    plant_report: dict,
    plant_node: PlantNodeConfig,
) -> _Detection:
    """The hydraulic unit's reaction to a request-path fault: a rejected request (immediate), and
    the fail-safe release at the request timeout after the last valid request (the unit's
    command is 0 from then on: its safe state)."""
    out = _Detection()
    if plant_report["rejected_requests"] > 0 and fault.kind == "raw_value":
        out.detected, out.by, out.detection_ms = True, "plant: request rejected (range)", 0.0
    last_valid = _last_request_before(frames_p, codec, wall0, onset, log)
    if plant_report["failsafe_steps"] > 0 and last_valid is not None:
        out.t_failsafe = last_valid + plant_node.request_timeout_s
        if not out.detected:
            out.detected, out.by = True, "plant: request timeout (fail-safe)"
            out.detection_ms = (out.t_failsafe - onset) * 1e3
        out.safe_state_ms = (out.t_failsafe - onset) * 1e3
    return out


def _unsafe_applied(plant_trace: Path | None, p_max: float) -> int:
    """Plant input steps (trace records) with a request above p_max, below 0 or NaN applied."""
    if plant_trace is None or not plant_trace.exists():
        return 0
    a = np.load(plant_trace)["p_req_bar"]
    ok = np.isfinite(a) & (a >= 0.0) & (a <= p_max + 1e-6)
    return int(np.sum(~np.all(ok, axis=1)))


def _ramp_violations(ticks: list[_Tick], step_bar: float) -> int:
    """Degraded ticks whose request rose, or fell faster than the ramp (one 0.1-bar quantum on top)."""
    lim = step_bar + 0.1 + 1e-6
    bad = 0
    for a, b in itertools.pairwise(ticks):
        if b.mode != MODE_DEGRADED:
            continue
        d = [x - y for x, y in zip(a.p, b.p, strict=True)]
        bad += max(d) > lim or min(d) < -1e-6
    return bad


def _last_request_before(
    frames_p: list[can.Message], codec: Codec, wall0: float, onset: float, log: InjectionLog
) -> float | None:
    """Run time of the last valid request that reached the plant before the onset."""
    if log.last_valid_request_s is not None and log.onset_s is not None:
        return log.last_valid_request_s  # a gateway fault: the gateway saw it
    req_id = codec.message(REQUEST).frame_id
    times = [f.timestamp - wall0 for f in frames_p if f.arbitration_id == req_id]
    times = [t for t in times if t <= onset + 1e-9]
    return max(times) if times else None


# The plant's trace runs on the plant's monotonic clock, the recording on the harness's receive
# timestamps (the kernel's wall clock): the two are aligned to within a few milliseconds, so the
# first request after a release can appear applied just before the recording shows it arrive.
CLOCK_ALIGNMENT_S = 5e-3


def _failsafe_figures(plant_trace: Path, t_failsafe: float, end: float) -> dict:
    """From the plant's trace: requests applied while the unit should be released (must be none),
    and the actual pressure when the release began and when the fault ended."""
    tr = np.load(plant_trace)
    t, applied, p_act = tr["t_s"], tr["p_req_bar"], tr["p_act_bar"]
    span = (t > t_failsafe + 2e-3) & (t < end - CLOCK_ALIGNMENT_S)
    return {
        "failsafe_violations": int(np.sum(np.any(applied[span] > 0.0, axis=1))),
        "p_act_max_at_failsafe_bar": float(np.interp(t_failsafe, t, p_act.max(axis=1))),
        "p_act_max_at_fault_end_bar": float(np.interp(end, t, p_act.max(axis=1))),
    }


def _gateway_latency(
    frames_p: list[can.Message], frames_e: list[can.Message], codec: Codec
) -> dict[str, float | None]:
    """Receive time on the far segment minus on the near one, sensor frames (plant -> ECU) and
    requests (ECU -> plant), p50/p99 in ms; the n-th frame of a message on one segment is the
    n-th on the other (nothing is dropped or added without a fault)."""
    out: dict[str, float | None] = {}
    for name, near, far in (("VEH_Steering", frames_p, frames_e), ("ESC_BrakeRequest", frames_e, frames_p)):
        fid = codec.message(name).frame_id
        a = [f.timestamp for f in near if f.arbitration_id == fid]
        b = [f.timestamp for f in far if f.arbitration_id == fid]
        d = (np.array(b[: len(a)]) - np.array(a[: len(b)])) * 1e3
        key = "to_ecu" if name.startswith("VEH") else "to_plant"
        out[f"{key}_p50"] = float(np.percentile(d, 50)) if d.size else None
        out[f"{key}_p99"] = float(np.percentile(d, 99)) if d.size else None
    return out


def _first_valid_request_after(
    frames_p: list[can.Message], codec: Codec, t_from: float, period_s: float
) -> float | None:
    """Tick time of the first intact request on the plant segment after ``t_from`` (a request's
    tick is the ESC_Tick of the ESC_Status that follows it)."""
    req_id, st_id = codec.message(REQUEST).frame_id, codec.message(STATUS).frame_id
    pending: bool | None = None  # the last request since the previous status: intact?
    for f in frames_p:
        if f.arbitration_id == req_id:
            try:
                codec.decode(f)
                pending = True
            except FrameError:
                pending = False
        elif f.arbitration_id == st_id and pending is not None:
            try:
                t = codec.decode(f).signals["ESC_Tick"] * period_s
            except FrameError:
                continue
            if pending and t > t_from + 1e-9:
                return t
            pending = None
    return None


def _load(frames: list[can.Message], wall0: float, t_a: float, t_b: float) -> float:
    bits = sum(
        frame_bits(f.arbitration_id, bytes(f.data), extended=f.is_extended_id)
        for f in frames
        if t_a <= f.timestamp - wall0 < t_b
    )
    return bits / ((t_b - t_a) * BITRATE_BPS)


def _lost_frames(
    frames_p: list[can.Message],
    frames_e: list[can.Message],
    plant_report: dict | None,
    ecu_report: dict,
    log: InjectionLog,
    codec: Codec,
    action: _Acted | _Action,
    wall0: float,
) -> tuple[int, int]:
    """(lost, unaccounted): per segment and identifier, sent minus recorded.

    Senders: the plant (its report), the ECU (its report), the gateway (its log), the
    campaign (two run markers). A node killed with -9 reports nothing: its frames are
    taken as recorded up to the kill (after it, the restarted instance's report counts).
    """
    rec_p, rec_e = _counts(frames_p), _counts(frames_e)
    marker, session = codec.message(RUN_MARKER).frame_id, codec.message(SESSION).frame_id
    exp_p: dict[int, int] = dict(log.forwarded_to_plant)
    exp_e: dict[int, int] = dict(log.forwarded_to_ecu)
    exp_p[marker] = exp_p.get(marker, 0) + 2
    exp_p[session] = exp_p.get(session, 0) + 1
    # a node's report counts its messages; each authenticated one is followed by its authenticator
    ecu_ids = {codec.message(n).frame_id: n for n in ecu_report["sent"]}
    ecu_ids |= {codec.message(auth_message(n)).frame_id: n for n in ecu_report["sent"] if n in AUTHENTICATED}
    kill = action.fault.kind if action.fault is not None else None
    for fid, n in ecu_ids.items():
        sent = ecu_report["sent"][n]
        if kill == "kill_ecu" and action.onset_s is not None:
            cut = wall0 + action.onset_s + 0.05  # in flight at the kill; the restart takes far longer
            sent += sum(1 for f in frames_e if f.arbitration_id == fid and f.timestamp < cut)
        exp_e[fid] = exp_e.get(fid, 0) + sent
    if plant_report is not None:
        for n, sent in plant_report["sent"].items():
            for name in (n, auth_message(n)) if n in AUTHENTICATED else (n,):
                fid = codec.message(name).frame_id
                exp_p[fid] = exp_p.get(fid, 0) + sent
    else:  # plant killed: its frames are what the gateway received from it
        plant_ids = {m.frame_id for m in codec.db.messages if "PLANT" in m.senders}
        plant_ids |= {codec.message(n).frame_id for n in (CLOCK, auth_message(CLOCK))}
        for fid, n in rec_p.items():
            if fid in plant_ids:
                exp_p[fid] = exp_p.get(fid, 0) + n
    lost = extra = 0
    for exp, rec in ((exp_p, rec_p), (exp_e, rec_e)):
        for fid in set(exp) | set(rec):
            d = exp.get(fid, 0) - rec.get(fid, 0)
            lost += max(d, 0)
            extra += max(-d, 0)
    return lost, extra


def _deviation(reference: dict[int, tuple[float, ...]], run: dict[int, tuple[float, ...]]) -> float:
    """Largest difference of any caliper request from the fault-free run, tick by tick (bar)."""
    common = reference.keys() & run.keys()
    return max(
        (max(abs(a - b) for a, b in zip(reference[k], run[k], strict=True)) for k in common), default=0.0
    )


# -- the campaign --------------------------------------------------------------------------
BUSES = ("none", "udp")  # in-process (the fast path) | plant and ECU processes over udp


def run_campaign(
    *,
    controller: str,
    work_dir: Path,
    quick: bool = False,
    only: tuple[str, ...] | None = None,
    a_deg: float = A_DEG,
    bus: str = "none",
    key_file: Path = TEST_KEY_PATH,
    progress: Callable[[str], object] | None = None,
) -> CampaignResult:
    """Every case (``quick``: :data:`QUICK`), a loop per mode, each with a fault-free run first.

    ``bus`` "none": the lockstep and sensor cases in-process (:class:`InProcessFaultLoop`),
    the realtime ones over udp all the same (:data:`NEEDS_PROCESSES`); "udp": every case over
    udp (:class:`FaultLoop`), the sensor cases then not run (listed in ``not_run`` with the
    reason, never counted as passed). Each lockstep case also gets
    ``max_request_deviation_bar``: how far its requests differ from the fault-free run's,
    tick by tick (0 when the fault was fully absorbed). The gateway and the flood are spawned
    processes: call this from a script under ``if __name__ == "__main__":`` (as for any
    ``multiprocessing`` spawn).
    """
    if bus not in BUSES:
        raise ValueError(f"bus {bus!r}: one of {', '.join(BUSES)}")
    names = only if only is not None else (QUICK if quick else tuple(c.name for c in CASES))
    chosen = [c for c in CASES if c.name in names]
    not_run = [{"fault": c.name, "reason": NOT_RUN_OVER_UDP} for c in chosen if case_bus(c, bus) is None]
    cases = [c for c in chosen if case_bus(c, bus) is not None]
    t_start, cpu0 = time.monotonic(), _cpu_s()
    results: list[CaseResult] = []
    baselines: list[CaseResult] = []
    for mode in (L, R):
        todo = [c for c in cases if c.mode == mode]
        todo.sort(key=lambda c: c.kind == "kill_plant")  # the plant comes back, but last is cheapest
        if not todo:
            continue
        where = Path(work_dir) / mode
        loop: FaultLoop | InProcessFaultLoop
        if all(case_bus(c, bus) == "none" for c in todo):
            loop = InProcessFaultLoop(controller, where, a_deg=a_deg, key_file=key_file)
        else:
            loop = FaultLoop(controller, mode, where, a_deg=a_deg, key_file=key_file)
        with loop:
            if progress is not None:
                progress(f"baseline ({mode}, bus {loop.bus})")
            # no fault: no alarm, nothing unsafe or lost
            baselines.append(loop.run(None, TEST.campaign.run_s))
            reference = loop.last_requests
            for case in todo:
                if progress is not None:
                    progress(case.name)
                results.append(loop.run(case, CATALOGUE.run_s[case.name]))
                if loop.bus != bus:  # the fast path was chosen, and this case cannot take it
                    results[-1].extra["why_udp"] = NEEDS_PROCESSES
                if mode == L:  # deterministic: any difference from the fault-free run is the fault's
                    results[-1].extra["max_request_deviation_bar"] = _deviation(reference, loop.last_requests)
    order = {c.name: i for i, c in enumerate(CASES)}
    results.sort(key=lambda r: order[r.fault])
    return CampaignResult(
        controller=controller,
        cases=results,
        baselines=baselines,
        wall_s=time.monotonic() - t_start,
        cpu_s=_cpu_s() - cpu0,
        not_run=not_run,
    )


NOT_RUN_OVER_UDP = "a sensor fault is injected in the plant's sensor model: in-process only (--bus none)"


def case_bus(case: Fault, bus: str) -> str | None:
    """Where ``case`` runs when the campaign's bus is ``bus``: "none" (in-process), "udp" (the
    nodes as processes), or None (not run: a sensor fault over udp, :data:`NOT_RUN_OVER_UDP`).
    A realtime case runs over udp whatever ``bus`` (:data:`NEEDS_PROCESSES`)."""
    if case.mode == R:
        return "udp"
    if case.kind in SENSOR_KINDS:
        return "none" if bus == "none" else None
    return bus


def _cpu_s() -> float:
    """CPU time of this process and of its children that have ended (the node processes)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime
