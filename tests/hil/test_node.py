"""ECU and plant nodes: frame supervision, degraded mode, safety clamps, fail-safe, lockstep determinism.

The ECU node is fed frames directly (its receive listener) and ticked by hand, so
these tests are deterministic and fast; the last tests run the plant and ECU nodes
on python-can's in-process ``virtual`` bus in threads.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import threading
import time

import can
import numpy as np
import pytest

from dbc import e2e, link
from dbc.codec import Codec, OwnFrames
from dbc.contract import WHEELS
from dbc.secoc import SecOC
from ecu.interface import BrakeRequest, PassiveController, SensorData
from ecu.node import FAULT_ORDER, MODE_ACTIVE, MODE_DEGRADED, MODE_STANDBY, EcuNode
from ecu.nodeconfig import DEFAULT_PATH as ECU_CONFIG
from ecu.nodeconfig import NodeConfig
from hil import settings
from plant.node import DEFAULT_PATH as PLANT_NODE_CONFIG
from plant.node import TRACE_SCALARS, PlantNode, PlantNodeConfig, PlantRunReport
from plant.params import DEFAULT_PATH as PLANT_CONFIG
from plant.params import PlantParams
from plant.vehicle import Plant

CONFIG = settings.load(NodeConfig, ECU_CONFIG)  # the production sensor set (on-board sideslip estimate)
TEST_VEHICLE = dataclasses.replace(CONFIG, sideslip_source="sensor")  # with the optical sideslip sensor
SUP = CONFIG.supervision


class SentFrames(can.Listener):
    """The far end of a direct link (:mod:`dbc.link`): keeps what the node sends on ``end``."""

    def __init__(self) -> None:
        self.frames: list[can.Message] = []
        self.end, far = link.pair()
        far.attach(self)

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append(msg)


class ConstantController:
    period_s = 0.02

    def __init__(self, p: tuple[float, ...]) -> None:
        self.p = p
        self.resets = 0
        self.seen: list[SensorData] = []

    def reset(self) -> None:
        self.resets += 1

    def step(self, sensors: SensorData) -> BrakeRequest:
        self.seen.append(sensors)
        return BrakeRequest(p_bar=self.p, active=any(v > 0 for v in self.p))  # type: ignore[arg-type]


class Vehicle:
    """Sends well-formed sensor frames (own counters) into a node's receive listener: a car in
    steady cornering at 80 km/h whose signals agree with each other (yaw rate 5 deg/s, ay = v r,
    the wheels' left-right difference r t, the steering of the single-track model), so that the
    plausibility monitors find nothing wrong."""

    def __init__(self, node: EcuNode, *, swa_deg: float = 14.5, beta_deg: float = 1.5) -> None:
        self.codec = Codec()
        self.node = node
        self.values = {
            "VEH_Steering": {"VEH_SWA": swa_deg, "VEH_SWA_Rate": 0.0},
            "VEH_Inertial": {"VEH_YawRate": 5.0, "VEH_Ay": 1.94, "VEH_Ax": -0.5},
            # 60 rad/s at the CG (22.2 m/s with the ECU's 0.37 m), -+ r t / 2 on the left/right
            "VEH_WheelSpeeds": {f"VEH_WheelSpeed_{w}": 59.8 if w[1] == "L" else 60.2 for w in WHEELS},
            "VEH_BrakePressure": {f"VEH_P_{w}": 0.0 for w in WHEELS},
            "VEH_Sideslip": {"VEH_Beta": beta_deg, "VEH_Vx": 22.0, "VEH_Sideslip_Status": 1},
        }

    def frame(self, name: str, **override: int) -> can.Message:
        return self.codec.encode(name, self.values[name], **override)

    def cycle(self, skip: tuple[str, ...] = ()) -> None:
        """One ECU cycle (20 ms) = two 10 ms sensor cycles."""
        for _ in range(2):
            for name in self.values:
                if name not in skip:
                    self.node.rx.on_message_received(self.frame(name))


def make_node(controller=None, config: NodeConfig = CONFIG) -> tuple[EcuNode, SentFrames, Vehicle]:
    bus = SentFrames()
    node = EcuNode(controller or ConstantController((10.0, 0.0, 20.0, 0.0)), config, bus.end)
    return node, bus, Vehicle(node)


def decode_sent(bus: SentFrames, name: str) -> list[dict[str, float]]:
    codec = Codec()
    fid = codec.message(name).frame_id
    return [codec.decode(f).signals for f in bus.frames if f.arbitration_id == fid]


def fault_bit(name: str) -> int:
    return 1 << FAULT_ORDER.index(name)


def test_healthy_ticks_send_requests_status_and_diag():
    node, bus, veh = make_node()
    for k in range(3):
        veh.cycle()
        rec = node.tick(k, 0.0)
    assert rec.mode == MODE_ACTIVE and rec.faults == 0 and rec.p_req_bar == (10.0, 0.0, 20.0, 0.0)
    status = decode_sent(bus, "ESC_Status")
    assert [s["ESC_Tick"] for s in status] == [0, 1, 2] and all(s["ESC_Mode"] == MODE_ACTIVE for s in status)
    assert decode_sent(bus, "ESC_BrakeRequest")[-1]["ESC_P_Req_RL"] == pytest.approx(20.0)
    assert node.sent == {"ESC_BrakeRequest": 3, "ESC_Status": 3, "ESC_Diag": 3, "ESC_RxDiag": 3}


def test_speed_from_wheel_speeds_and_sideslip_from_the_sensor():
    ctrl = ConstantController((0.0,) * 4)
    node, _, veh = make_node(ctrl, TEST_VEHICLE)
    r, est = math.radians(5.0), CONFIG.estimator
    half = 0.5 * est.track_m * r / est.wheel_radius_m  # left wheels run slower in a left turn
    wheels = {"FL": 60.0 - half, "FR": 60.0 + half, "RL": 60.0 - half, "RR": 40.0}  # RR braked: slow
    veh.values["VEH_WheelSpeeds"] = {f"VEH_WheelSpeed_{w}": v for w, v in wheels.items()}
    veh.cycle()
    node.tick(0, 0.0)
    s = ctrl.seen[-1]
    assert s.v_mps == pytest.approx(60.0 * est.wheel_radius_m, abs=0.03)  # braked wheel left out
    assert s.beta_rad == pytest.approx(math.radians(1.5), abs=1e-6)
    assert s.swa_rad == pytest.approx(math.radians(14.5), abs=1e-6)


def test_estimator_used_when_no_sideslip_sensor_is_configured():
    ctrl = ConstantController((0.0,) * 4)
    assert CONFIG.sideslip_source == "estimator"  # the default: the production sensor set
    node, _, veh = make_node(ctrl, CONFIG)
    for k in range(5):
        veh.cycle(skip=("VEH_Sideslip",))
        rec = node.tick(k, 0.0)
    assert rec.faults == 0  # the sensor is not required, so its absence is no fault
    assert ctrl.seen[-1].beta_rad == pytest.approx(rec.beta_est_rad)
    assert ctrl.seen[-1].beta_rad != pytest.approx(math.radians(1.5))


class FrameCheckTests:
    """Capability mixin: every received safety message must pass these (opendbc style)."""

    MESSAGE: str
    NODE_CONFIG = CONFIG

    def test_bad_crc_is_discarded_and_counted(self):
        node, bus, veh = make_node()
        veh.cycle()
        node.tick(0, 0.0)
        bad = veh.frame(self.MESSAGE)
        data = bytearray(bad.data)
        data[0] ^= 0xFF
        bad.data = data
        before = dict(node.rx.snapshot().latest)
        node.rx.on_message_received(bad)
        snap = node.rx.snapshot()
        assert snap.rejected["crc"] == 1 and snap.latest == before
        rec = node.tick(1, 0.0)
        assert rec.faults & fault_bit("ESC_Fault_RxFrame") == 0  # the snapshot above consumed the event
        veh.node.rx.on_message_received(bad)
        assert node.tick(2, 0.0).faults & fault_bit("ESC_Fault_RxFrame")
        assert decode_sent(bus, "ESC_RxDiag")[-1]["ESC_Rx_CrcErrors"] == 2

    def test_counter_jump_is_discarded_and_counted(self):
        node, _, veh = make_node()
        veh.cycle()
        last = node.rx.snapshot().latest[self.MESSAGE]
        sent = veh.frame(self.MESSAGE)  # the next frame of the sequence, not delivered
        jump = veh.frame(self.MESSAGE, counter=(e2e.counter_of(bytes(sent.data)) + 5) % 16)
        node.rx.on_message_received(jump)
        snap = node.rx.snapshot()
        assert snap.rejected["counter"] == 1 and self.MESSAGE not in snap.fresh
        assert snap.latest[self.MESSAGE] == last

    def test_repeated_counter_is_discarded(self):
        node, _, veh = make_node()
        f = veh.frame(self.MESSAGE)
        node.rx.on_message_received(f)
        node.rx.on_message_received(f)
        assert node.rx.snapshot().rejected["counter"] == 1

    def test_timeout_trips_degraded_mode_with_bounded_ramp_then_recovers(self):
        ctrl = ConstantController((100.0, 0.0, 50.0, 0.0))
        node, bus, veh = make_node(ctrl, self.NODE_CONFIG)
        k = 0
        for _ in range(3):
            veh.cycle()
            node.tick(k, 0.0)
            k += 1
        ramp = SUP.ramp_down_bar_per_s * CONFIG.period_s
        recs = []
        for _ in range(SUP.timeout_cycles + 8):
            veh.cycle(skip=(self.MESSAGE,))
            recs.append(node.tick(k, 0.0))
            k += 1
        detect = next(i for i, r in enumerate(recs) if r.mode == MODE_DEGRADED)
        assert detect == SUP.timeout_cycles - 1  # N cycles without the message
        assert recs[detect].faults & fault_bit(f"ESC_Fault_{self.MESSAGE.removeprefix('VEH_')}")
        p = [r.p_req_bar[0] for r in recs[detect - 1 :]]
        assert all(a - b <= ramp + 1e-9 for a, b in itertools.pairwise(p))  # bounded release rate
        assert p[-1] == pytest.approx(max(100.0 - ramp * (len(p) - 1), 0.0))
        status = decode_sent(bus, "ESC_Status")[-1]
        assert status["ESC_Mode"] == MODE_DEGRADED
        assert decode_sent(bus, "ESC_RxDiag")[-1]["ESC_Rx_Timeouts"] == 1  # one timeout event
        resets = ctrl.resets
        for i in range(SUP.recovery_cycles):
            veh.cycle()
            rec = node.tick(k, 0.0)
            k += 1
            assert (rec.mode == MODE_DEGRADED) == (i < SUP.recovery_cycles - 1)
        assert rec.mode == MODE_ACTIVE and rec.p_req_bar[0] == 100.0 and ctrl.resets == resets + 1


class TestSteeringFrames(FrameCheckTests):
    MESSAGE = "VEH_Steering"


class TestInertialFrames(FrameCheckTests):
    MESSAGE = "VEH_Inertial"


class TestWheelSpeedFrames(FrameCheckTests):
    MESSAGE = "VEH_WheelSpeeds"


class TestBrakePressureFrames(FrameCheckTests):
    MESSAGE = "VEH_BrakePressure"


class TestSideslipFrames(FrameCheckTests):
    MESSAGE = "VEH_Sideslip"
    NODE_CONFIG = TEST_VEHICLE  # required only where the optical sensor is part of the sensor set


def test_requests_clamped_to_p_max_and_nan_holds_the_previous_request():
    node, _, veh = make_node(ConstantController((250.0, -5.0, 10.0, 0.0)))
    veh.cycle()
    rec = node.tick(0, 0.0)
    assert rec.p_req_bar == (SUP.p_max_bar, 0.0, 10.0, 0.0) and rec.clamp
    node.controller = ConstantController((math.nan, 1.0, 1.0, 1.0))
    veh.cycle()
    rec = node.tick(1, 0.0)
    assert rec.p_req_bar == (SUP.p_max_bar, 0.0, 10.0, 0.0) and rec.fallback
    assert rec.faults & fault_bit("ESC_Fault_Law")


def test_unknown_identifier_counted():
    node, bus, veh = make_node(PassiveController())
    veh.cycle()
    node.rx.on_message_received(can.Message(arbitration_id=0x7A0, data=bytes(8), is_extended_id=False))
    rec = node.tick(0, 0.0)
    assert rec.mode == MODE_STANDBY and decode_sent(bus, "ESC_RxDiag")[-1]["ESC_Rx_UnknownIds"] == 1


def test_own_frames_echoed_by_the_transport_are_ignored():
    node, bus, veh = make_node()
    node.rx.own = OwnFrames(node.rx.own.own_ids, echoes=1)  # a transport that echoes once (udp)
    veh.cycle()
    node.tick(0, 0.0)
    for f in bus.frames:
        node.rx.on_message_received(f)
    assert sum(node.rx.snapshot().rejected.values()) == 0


# -- plant and ECU nodes together on the in-process virtual bus ---------------------------------
class ProportionalYawController:
    """A deterministic, non-trivial law for the determinism test: brake the outer front wheel."""

    period_s = 0.02

    def reset(self) -> None:
        pass

    def step(self, s: SensorData) -> BrakeRequest:
        p = min(abs(s.yaw_rate_radps) * 400.0, 150.0)
        fl, fr = (p, 0.0) if s.yaw_rate_radps < 0 else (0.0, p)
        return BrakeRequest(p_bar=(fl, fr, 0.0, 0.0), active=p > 0)


def lockstep_on_virtual_bus(
    channel: str,
    controller,
    swa: np.ndarray,
    *,
    stop: threading.Event | None = None,
    answer_timeout_s: float | None = None,
    key: bytes | None = None,
) -> tuple[PlantRunReport, list, list[can.Message]]:
    """Plant and ECU nodes on python-can's virtual bus, each receiving in its Notifier thread and the
    ECU ticking in a worker thread (the bus lockstep); every frame on the bus, as an observer saw it."""
    params = settings.load(PlantParams, PLANT_CONFIG)
    pcfg = settings.load(PlantNodeConfig, PLANT_NODE_CONFIG)
    if answer_timeout_s is not None:
        pcfg = dataclasses.replace(pcfg, answer_timeout_s=answer_timeout_s)
    pbus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    ebus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    obs = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    plant = PlantNode(Plant(params), pcfg, pbus, secoc=None if key is None else SecOC(key))
    node = EcuNode(controller, CONFIG, ebus, secoc=None if key is None else SecOC(key))
    node.reset(0)  # the run's session (as the ECU's run command does)
    stop = stop or threading.Event()
    worker = threading.Thread(target=node.run_lockstep, args=(stop,))
    try:
        plant.start()
        node.start()
        worker.start()
        report, rows = plant.run_lockstep(0, swa, 80 / 3.6)
        t_end = time.time()  # the frames of the run (a hung tick released below may send after it)
    finally:
        stop.set()
        worker.join()
        node.stop()
        plant.stop()
    frames = []
    while (m := obs.recv(0.0)) is not None:
        if m.timestamp <= t_end:
            frames.append(m)
    for b in (pbus, ebus, obs):
        b.shutdown()
    return report, rows, frames


def _lockstep_run(channel: str, controller, seconds: float = 1.5, **kw):
    """A 90 deg sine at 0.7 Hz in lockstep: the report, the plant's rows and the request payloads."""
    t = np.arange(round(seconds / 0.001)) * 0.001
    swa = np.radians(90.0) * np.sin(2 * np.pi * 0.7 * t)
    report, rows, frames = lockstep_on_virtual_bus(channel, controller, swa, **kw)
    req_id = Codec().message("ESC_BrakeRequest").frame_id
    return report, rows, [bytes(f.data) for f in frames if f.arbitration_id == req_id]


def test_lockstep_is_deterministic_on_the_virtual_bus():
    rep1, rows1, req1 = _lockstep_run("det-a", ProportionalYawController())
    _, rows2, req2 = _lockstep_run("det-b", ProportionalYawController())
    assert rep1.unanswered_ticks == 0 and rep1.ticks == 75
    assert len(req1) == 75 and req1 == req2  # identical request streams
    assert max(max(r[-4:-2]) for r in rows1) > 10.0  # the law did brake the front wheels
    assert rows1 == rows2


class ConstantThenSilent(ConstantController):
    """Requests pressure for ``n`` ticks, then hangs (the ECU's receive path with it) until the
    run is over: tick n + 1 returns only when ``stop`` is set, after the plant's run."""

    def __init__(self, n: int, stop: threading.Event) -> None:
        super().__init__((80.0, 80.0, 40.0, 40.0))
        self.n, self.stop = n, stop

    def step(self, sensors: SensorData) -> BrakeRequest:
        if len(self.seen) >= self.n:
            self.stop.wait()
        return super().step(sensors)


def test_plant_releases_the_brakes_when_requests_stop():
    stop = threading.Event()
    # the plant waits 0.1 s per silent tick; an answer a loaded machine delays beyond that counts
    # as unanswered too (the plant then releases earlier, which the checks below allow); the
    # hung tick 16 answers only after the run, when its frames are no longer counted
    report, rows, reqs = _lockstep_run(
        "silent", ConstantThenSilent(15, stop), seconds=1.2, stop=stop, answer_timeout_s=0.1
    )
    timeout = settings.load(PlantNodeConfig, PLANT_NODE_CONFIG).request_timeout_s
    assert len(reqs) == 15 and report.ticks - 15 <= report.unanswered_ticks < report.ticks
    applied = np.array([r[-4:] for r in rows])
    i = len(TRACE_SCALARS) + 4  # after the wheel speeds (plant/node.py row layout)
    p_act = np.array([r[i : i + 4] for r in rows])
    t = np.arange(len(rows)) * 0.01
    last_request_t = 14 * 0.02
    assert applied[t < last_request_t].max() == 80.0
    assert np.all(applied[t >= last_request_t + timeout + 1e-9] == 0.0)  # released by the request timeout
    assert report.failsafe_steps > 0 and p_act[-1].max() < 0.5 and p_act.max() > 30.0


class HeldTick(ConstantController):
    """Its first step signals ``entered`` and returns only after ``release``: a tick still running
    in the receive thread when the harness ends the run."""

    def __init__(self) -> None:
        super().__init__((30.0, 30.0, 0.0, 0.0))
        self.entered, self.release = threading.Event(), threading.Event()

    def step(self, sensors: SensorData) -> BrakeRequest:
        self.entered.set()
        self.release.wait()
        return super().step(sensors)


def test_lockstep_ends_only_after_the_tick_in_progress_is_recorded():
    """The stop of a lockstep run waits for a tick that a clock frame started in the receive
    thread: its answer is on the bus already, so its record must be in the run's trace."""
    controller = HeldTick()
    node, _, veh = make_node(controller)
    veh.cycle()
    stop = threading.Event()
    worker = threading.Thread(target=node.run_lockstep, args=(stop,), daemon=True)
    worker.start()
    clock = Codec().encode("HIL_Clock", {"HIL_Clock_Tick": 7, "HIL_Clock_Run": node.run_index})
    rx = threading.Thread(target=node.rx.on_message_received, args=(clock,), daemon=True)
    rx.start()
    assert controller.entered.wait(60.0)
    stop.set()
    ended = threading.Event()
    joiner = threading.Thread(target=lambda: (worker.join(), ended.set()), daemon=True)
    joiner.start()
    assert not ended.wait(0.5)  # the schedule does not end under the running tick
    controller.release.set()
    joiner.join()
    rx.join()
    assert [r.tick for r in node.records] == [7]
    assert node.records[-1].p_req_bar[:2] == (30.0, 30.0)
