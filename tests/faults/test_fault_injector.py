"""The gateway's fault kinds, frame by frame, and the ECU's reaction to each (in one process).

A vehicle stream (the plant's frames, well formed, own counters) goes through the
gateway into an ECU node's receive path; the node is ticked by hand every two sensor
cycles, so each test is deterministic and takes milliseconds. The process-level
campaign (tests/faults/test_fault_campaign.py) repeats the important ones over udp.
"""

from __future__ import annotations

import itertools
import math

import can
import pytest
from faultkit import CaptureBus

from dbc.codec import Codec, FrameError, RejectKind
from dbc.secoc import AUTH_ID_OFFSET, TEST_KEY_PATH, SecOC, load_key, session_freshness, session_signals
from ecu.interface import BrakeRequest
from ecu.node import MODE_ACTIVE, MODE_DEGRADED, EcuNode
from ecu.nodeconfig import DEFAULT_PATH as ECU_CONFIG
from ecu.nodeconfig import NodeConfig
from hil import settings
from hil.faults.injector import UNKNOWN_IDS, Fault, Gateway, InjectionLog, frame_bits

CONFIG = settings.load(NodeConfig, ECU_CONFIG)
SUP = CONFIG.supervision
SENSORS = ("VEH_Steering", "VEH_Inertial", "VEH_WheelSpeeds", "VEH_BrakePressure", "VEH_Sideslip")


class Braking:
    """A controller that always asks for 100 bar front left (so the degraded ramp is visible)."""

    period_s = 0.02

    def reset(self) -> None:
        pass

    def step(self, sensors) -> BrakeRequest:
        return BrakeRequest(p_bar=(100.0, 0.0, 0.0, 0.0), active=True)


class Rig:
    """Plant stream -> gateway -> ECU node (receive listener), ticked by hand."""

    def __init__(self, fault: Fault | None) -> None:
        self.codec = Codec()
        self.to_ecu, self.to_plant = CaptureBus(), CaptureBus()
        self.gw = Gateway(self.to_plant, self.to_ecu, Codec())
        self.gw.arm(fault)
        self.node = EcuNode(Braking(), CONFIG, CaptureBus())
        self.values = {
            "VEH_Steering": {"VEH_SWA": 20.0, "VEH_SWA_Rate": 5.0},
            "VEH_Inertial": {"VEH_YawRate": 8.0, "VEH_Ay": 3.0, "VEH_Ax": -1.0},
            "VEH_WheelSpeeds": {f"VEH_WheelSpeed_{w}": 60.0 for w in ("FL", "FR", "RL", "RR")},
            "VEH_BrakePressure": {f"VEH_P_{w}": 10.0 for w in ("FL", "FR", "RL", "RR")},
            "VEH_Sideslip": {"VEH_Beta": 1.0, "VEH_Vx": 22.0, "VEH_Sideslip_Status": 1},
        }
        self.marker(start=True)
        self.k = 0
        self.records = []

    def marker(self, *, start: bool) -> None:
        m = self.codec.encode("HIL_Run", {"HIL_Run_Index": 0, "HIL_Run_State": int(start), "HIL_Run_Mode": 0})
        self.gw.from_plant(m)

    def deliver(self) -> None:
        for f in self.to_ecu.frames:
            self.node.rx.on_message_received(f)
        self.to_ecu.frames.clear()

    def tick(self) -> None:
        """One ECU cycle: two sensor cycles and a clock frame through the gateway, then a tick."""
        for _ in range(2):
            for name in SENSORS:
                self.gw.from_plant(self.codec.encode(name, self.values[name]))
            self.deliver()
        self.gw.from_plant(self.codec.encode("HIL_Clock", {"HIL_Clock_Tick": self.k, "HIL_Clock_Run": 0}))
        self.deliver()
        self.records.append(self.node.tick(self.k, 0.0))
        self.k += 1

    def run(self, n: int) -> list:
        for _ in range(n):
            self.tick()
        return self.records


def onset_tick(fault: Fault) -> int:
    return round(fault.start_s / CONFIG.period_s)


def test_plain_gateway_forwards_everything_unchanged():
    rig = Rig(None)
    forwarded = []
    original = rig.to_ecu.send
    rig.to_ecu.send = lambda m, timeout=None: (forwarded.append(m), original(m))  # type: ignore[method-assign]
    recs = rig.run(10)
    assert all(r.mode == MODE_ACTIVE and r.faults == 0 for r in recs[1:])
    assert rig.gw.log.affected == 0 and rig.gw.log.onset_s is None
    assert sum(rig.gw.log.forwarded_to_ecu.values()) == 1 + len(forwarded) == 1 + 10 * 11  # + the marker


@pytest.mark.parametrize(
    ("fault", "reject", "degraded"),
    [
        (Fault("crc", "crc", "lockstep", "degraded", 0.2, 0.2, message="VEH_Steering"), "crc", True),
        (
            Fault("len", "length", "lockstep", "degraded", 0.2, 0.2, message="VEH_Inertial", length=5),
            "length",
            True,
        ),
        (
            Fault("frz", "counter_freeze", "lockstep", "degraded", 0.2, 0.2, message="VEH_WheelSpeeds"),
            "counter",
            True,
        ),
        (
            Fault("dup", "duplicate", "lockstep", "discard", 0.2, 0.2, message="VEH_Inertial"),
            "counter",
            False,
        ),
        (
            Fault("jmp", "counter_jump", "lockstep", "discard", 0.2, 0.2, message="VEH_Steering"),
            "counter",
            False,
        ),
        (
            Fault("unk", "unknown_id", "lockstep", "discard", 0.2, 0.2, message="VEH_Steering"),
            "unknown_id",
            False,
        ),
        (
            Fault(
                "oor",
                "raw_value",
                "lockstep",
                "degraded",
                0.2,
                0.2,
                message="VEH_BrakePressure",
                signal="VEH_P_FL",
                raw_value=4000,
            ),
            "range",
            True,
        ),
    ],
    ids=lambda v: v.name if isinstance(v, Fault) else str(v),
)
def test_each_frame_fault_is_rejected_counted_and_gives_the_defined_reaction(fault, reject, degraded):
    rig = Rig(fault)
    recs = rig.run(30)
    k0 = onset_tick(fault)
    assert all(r.faults == 0 for r in recs[1:k0])  # nothing before the onset
    rejected = rig.node.rx.snapshot().rejected
    assert rejected[reject] > 0
    others = {k: v for k, v in rejected.items() if k not in (reject, "counter")}
    assert not any(others.values()) and rejected["counter"] <= (
        rejected[reject] if reject == "counter" else 1
    )
    # (the first intact frame after the window may jump the counter: one counter reject)
    assert recs[k0].faults != 0  # ESC_Fault_RxFrame (or a timeout) in the onset tick: detected at once
    was_degraded = any(r.mode == MODE_DEGRADED for r in recs)
    assert was_degraded == degraded
    if degraded:  # N cycles without a valid frame, then a bounded ramp, then recovery after M
        first = next(i for i, r in enumerate(recs) if r.mode == MODE_DEGRADED)
        assert first - k0 <= SUP.timeout_cycles
        ramp = SUP.ramp_down_bar_per_s * CONFIG.period_s
        last = max(i for i, r in enumerate(recs) if r.mode == MODE_DEGRADED)
        p = [r.p_req_bar[0] for r in recs[first - 1 : last + 1]]
        assert all(0.0 <= a - b <= ramp + 1e-9 or b == a == 0.0 for a, b in itertools.pairwise(p))
    assert recs[-1].mode == MODE_ACTIVE and recs[-1].faults == 0  # recovered


def test_stale_message_times_out_after_n_cycles_ramps_down_and_recovers_after_m():
    fault = Fault("stale", "drop", "lockstep", "degraded", 0.2, 0.5, message="VEH_WheelSpeeds")
    rig = Rig(fault)
    recs = rig.run(45)
    k0 = onset_tick(fault)
    first = next(i for i, r in enumerate(recs) if r.mode == MODE_DEGRADED)
    assert first == k0 + SUP.timeout_cycles - 1  # frames of tick k0-1's cycle arrived; N ticks without
    ramp = SUP.ramp_down_bar_per_s * CONFIG.period_s
    p = [r.p_req_bar[0] for r in recs[first:]]
    assert p[0] == pytest.approx(100.0 - ramp)
    zero = next(i for i, v in enumerate(p) if v == 0.0)
    assert zero == math.ceil(100.0 / ramp) - 1
    end = round(fault.end_s / CONFIG.period_s)
    back = next(i for i, r in enumerate(recs) if i > first and r.mode != MODE_DEGRADED)
    assert back == end + SUP.recovery_cycles - 1 or back == end + SUP.recovery_cycles
    assert all(r.p_req_bar[0] <= SUP.p_max_bar for r in recs)


def test_random_drop_is_seeded_and_only_losses_beyond_the_e2e_tolerance_are_rejected():
    def run(seed: int):
        fault = Fault(
            "d", "drop", "lockstep", "discard", 0.1, 1.0, message="VEH_Inertial", share=0.4, seed=seed
        )
        rig = Rig(fault)
        rig.run(60)
        return rig.gw.log.affected, rig.node.rx.snapshot().rejected["counter"], rig.gw.log.beyond_tolerance_s

    a, b = run(3), run(3)
    assert a == b  # deterministic
    assert run(4) != a
    affected, rejected, beyond = a
    assert 0.25 * 100 < affected < 0.55 * 100  # ~40 % of the 100 frames in the window
    assert beyond is not None and rejected >= 1  # two in a row: counter delta 3 > E2EMaxDeltaCounter 2


def test_delay_holds_frames_in_order_and_the_gap_at_the_onset_trips_the_timeout():
    fault = Fault("dl", "delay", "lockstep", "degraded", 0.2, 0.3, message="VEH_Steering", delay_s=0.1)
    rig = Rig(fault)
    recs = rig.run(40)
    assert rig.node.rx.snapshot().rejected["counter"] == 0  # the sequence is intact, only late
    assert any(r.mode == MODE_DEGRADED for r in recs)
    assert recs[-1].mode == MODE_ACTIVE


def test_reorder_swaps_pairs():
    fault = Fault("ro", "reorder", "lockstep", "degraded", 0.2, 0.2, message="VEH_Inertial")
    rig = Rig(fault)
    seen = []
    orig = rig.node.rx.on_message_received

    def spy(m):
        if m.arbitration_id == rig.codec.message("VEH_Inertial").frame_id:
            seen.append(m.data[1] & 0x0F)
        orig(m)

    rig.node.rx.on_message_received = spy  # type: ignore[method-assign]
    rig.run(25)
    k = 2 * onset_tick(fault)  # sensor frame index at the onset
    assert seen[k : k + 4] == [(k + 1) % 16, k % 16, (k + 3) % 16, (k + 2) % 16]


def test_stuck_value_keeps_e2e_intact_and_the_value_frozen():
    fault = Fault(
        "st", "stuck", "lockstep", "none_defined", 0.2, 0.4, message="VEH_Inertial", signal="VEH_YawRate"
    )
    rig = Rig(fault)
    rig.run(12)
    rig.values["VEH_Inertial"]["VEH_YawRate"] = -30.0  # the vehicle turns the other way
    rig.run(5)
    latest = rig.node.rx.snapshot().latest["VEH_Inertial"]
    assert latest["VEH_YawRate"] == pytest.approx(8.0)  # still the value at the onset
    assert latest["VEH_Ay"] == pytest.approx(3.0)
    assert sum(rig.node.rx.snapshot().rejected.values()) == 0  # nothing for E2E to see


def test_request_path_faults_reach_the_plant_side():
    codec = Codec()
    to_plant, to_ecu = CaptureBus(), CaptureBus()
    gw = Gateway(to_plant, to_ecu, Codec())
    gw.arm(
        Fault(
            "r",
            "raw_value",
            "lockstep",
            "failsafe",
            0.04,
            0.04,
            message="ESC_BrakeRequest",
            signal="ESC_P_Req_FL",
            raw_value=4000,
        )
    )
    for _ in range(6):
        gw.from_ecu(
            codec.encode("ESC_BrakeRequest", {f"ESC_P_Req_{w}": 10.0 for w in ("FL", "FR", "RL", "RR")})
        )
    kinds = []
    for f in to_plant.frames:
        try:
            codec.decode(f)
            kinds.append("ok")
        except FrameError as exc:
            kinds.append(exc.kind.value)
    assert kinds == ["ok", "ok", "range", "range", "ok", "ok"]
    assert gw.log.last_valid_request_s == pytest.approx(0.02)


def test_unknown_identifiers_cycle_through_standard_and_extended():
    rig = Rig(Fault("u", "unknown_id", "lockstep", "discard", 0.0, 0.06, message="VEH_Steering", seed=2))
    sent = []
    orig = rig.to_ecu.send
    rig.to_ecu.send = lambda m, timeout=None: (sent.append(m), orig(m))  # type: ignore[method-assign]
    rig.run(3)
    extra = [
        (m.arbitration_id, m.is_extended_id)
        for m in sent
        if m.arbitration_id not in {d.frame_id for d in rig.codec.db.messages}
    ]
    assert extra[:3] == list(UNKNOWN_IDS)
    assert rig.node.rx.snapshot().rejected[RejectKind.UNKNOWN_ID.value] == 6


def test_fault_settings_are_checked():
    with pytest.raises(ValueError, match="unknown kind"):
        Fault("x", "melt", "lockstep", "discard", 0.0, 1.0)
    with pytest.raises(ValueError, match="realtime"):
        Fault("x", "kill_ecu", "lockstep", "failsafe", 0.0, 1.0)
    with pytest.raises(ValueError, match="share"):
        Fault("x", "drop", "lockstep", "discard", 0.0, 1.0, share=0.0)


@pytest.mark.parametrize("n", range(9))
def test_frame_bits_within_the_can_bounds(n):
    """44 + 8n bits + 3 interframe space, plus at most floor((34 + 8n - 1) / 4) stuff bits (classic CAN)."""
    for fid, data in ((0x000, bytes(n)), (0x7FF, b"\xff" * n), (0x155, bytes(range(n)))):
        bits = frame_bits(fid, data)
        assert 47 + 8 * n <= bits <= 47 + 8 * n + (34 + 8 * n - 1) // 4
    assert frame_bits(0x18DAF110, bytes(8), extended=True) > frame_bits(0x110, bytes(8))


def test_flood_rate_reaches_the_declared_load():
    from hil.faults.campaign import BITRATE_BPS, FLOOD_ID, flood_rate_hz, nominal_bits_per_s

    codec = Codec()
    rate = flood_rate_hz(codec, 0.98)
    load = (nominal_bits_per_s(codec) + rate * frame_bits(FLOOD_ID, bytes(8))) / BITRATE_BPS
    assert load == pytest.approx(0.98)
    # the regular traffic with its authenticators: about 34 % (about 20 % without them)
    assert 0.3 < nominal_bits_per_s(codec) / BITRATE_BPS < 0.4
    assert 0.15 < nominal_bits_per_s(codec, authenticated=False) / BITRATE_BPS < 0.3


def test_marker_restarts_the_time_base():
    """A new run (HIL_Run START) puts the next frame of every message back at t = 0."""
    fault = Fault("crc", "crc", "lockstep", "degraded", 0.0, 0.01, message="VEH_Steering")
    rig = Rig(fault)
    rig.run(3)
    assert rig.gw.log.affected == 1  # only the first steering frame (t = 0) is in the window
    rig.marker(start=True)
    rig.run(1)
    assert rig.gw.log.affected == 2  # the first frame of the new run is at t = 0 again


def test_lost_frame_accounting_sees_a_missing_and_an_extra_frame():
    """Per segment: what the senders say they sent (each authenticated frame followed by its
    authenticator; the run markers and the session announcement) minus what was recorded."""
    from hil.faults.campaign import _Action, _lost_frames

    codec = Codec()
    log = InjectionLog()
    steering = codec.message("VEH_Steering").frame_id
    request = codec.message("ESC_BrakeRequest").frame_id
    sec_steering, sec_request = steering + AUTH_ID_OFFSET, request + AUTH_ID_OFFSET
    marker, session = codec.message("HIL_Run").frame_id, codec.message("HIL_Session").frame_id
    log.forwarded_to_ecu = {steering: 3, sec_steering: 3}  # the gateway signs what it forwards
    log.forwarded_to_plant = {request: 2, sec_request: 2}
    frames_p = [
        can.Message(arbitration_id=i)
        for i in (marker, session, *[steering, sec_steering] * 3, *[request, sec_request] * 2, marker)
    ]
    ecu_side = (*[steering, sec_steering] * 3, *[request, sec_request] * 2)
    frames_e = [can.Message(arbitration_id=i) for i in ecu_side]
    plant = {"sent": {"VEH_Steering": 3}}
    ecu = {"sent": {"ESC_BrakeRequest": 2}}
    action = _Action.__new__(_Action)
    action.fault, action.onset_s = None, None
    assert _lost_frames(frames_p, frames_e, plant, ecu, log, codec, action, 0.0) == (0, 0)
    assert _lost_frames(frames_p, frames_e[1:], plant, ecu, log, codec, action, 0.0) == (1, 0)
    extra = [*frames_e, can.Message(arbitration_id=request)]
    assert _lost_frames(frames_p, extra, plant, ecu, log, codec, action, 0.0) == (0, 1)


class SignedRig(Rig):
    """The Rig with authenticated nodes: the plant side signs its frames, the gateway holds the
    bench key (it learns the run's session from HIL_Session) and the ECU verifies."""

    def __init__(self, fault: Fault | None) -> None:
        key = load_key(TEST_KEY_PATH)
        self.plant_secoc = SecOC(key)
        self.plant_secoc.start_session(session_freshness(0, SEED))
        super().__init__(fault)
        self.gw = Gateway(self.to_plant, self.to_ecu, Codec(), key=key)
        self.gw.arm(fault)
        self.node = EcuNode(Braking(), CONFIG, CaptureBus(), secoc=SecOC(key))
        self.node.session_seed = SEED
        self.node.reset(0)
        self.marker(start=True)
        self.gw.from_plant(self.codec.encode("HIL_Session", session_signals(0, SEED)))
        self.sent_auth = 0

    def tick(self) -> None:
        send = self.gw.from_plant

        def signed(frame: can.Message) -> None:
            send(frame)
            send(self.plant_secoc.sign(frame))  # dropped by the gateway, which signs itself
            self.sent_auth += 1

        self.gw.from_plant = signed  # type: ignore[method-assign]
        try:
            super().tick()
        finally:
            self.gw.from_plant = send  # type: ignore[method-assign]


SEED = bytes.fromhex("c0ffee01")


def test_a_keyed_gateway_signs_what_it_forwards_so_the_fault_meets_the_e2e_checks():
    """Without a fault every frame reaches the ECU authenticated (nothing rejected); a corrupted CRC,
    forwarded with a valid authenticator, is rejected as a CRC error (the sender's fault above its
    SecOC layer), not as an authentication failure."""
    rig = SignedRig(None)
    recs = rig.run(10)
    assert all(r.mode == MODE_ACTIVE and r.faults == 0 for r in recs[1:])
    assert sum(rig.node.rx.snapshot().rejected.values()) == 0 and rig.sent_auth == 10 * 11
    fault = Fault("crc", "crc", "lockstep", "degraded", 0.2, 0.2, message="VEH_Steering")
    rig = SignedRig(fault)
    recs = rig.run(30)
    rejected = rig.node.rx.snapshot().rejected
    assert rejected["crc"] == 20 and rejected["auth"] == 0, rejected
    assert any(r.mode == MODE_DEGRADED for r in recs)


# -- the hydraulic unit's check order: integrity before authentication ---------------------------
def _signed_request(p_fl: float, codec: Codec, signer: SecOC) -> tuple[can.Message, can.Message]:
    from dbc.contract import REQUEST, request_signals

    frame = codec.encode(REQUEST, request_signals((p_fl, 0.0, 0.0, 0.0)))
    return frame, signer.sign(frame)


@pytest.mark.parametrize("corruption", ["crc", "length"])
def test_plant_counts_a_corrupt_request_as_an_integrity_reject_not_an_authentication_one(corruption):
    """A request corrupted after it was signed (its authenticator intact) fails its CRC or length
    on arrival: rejected as such, never waited for, and its authenticator not counted again."""
    from plant.node import RequestListener

    key = load_key(TEST_KEY_PATH)
    rx, tx = SecOC(key), SecOC(key)
    for s in (rx, tx):
        s.start_session(session_freshness(0))
    listener = RequestListener(Codec(), p_max_bar=180.0, secoc=rx)
    rejected: list[RejectKind] = []

    class Monitor:
        def accepted(self, msg: can.Message) -> None:
            pass

        def rejected(self, kind: RejectKind) -> None:
            rejected.append(kind)

    listener.monitor = Monitor()  # type: ignore[assignment]
    codec = Codec()
    frame, auth = _signed_request(20.0, codec, tx)
    data = bytearray(frame.data)
    if corruption == "crc":
        data[0] ^= 0x5A  # the CRC byte (profile 2: byte 0)
    else:
        data = data[:6]
    bad = can.Message(
        arbitration_id=frame.arbitration_id, is_extended_id=False, data=bytes(data), dlc=len(data)
    )
    for f in (bad, auth):
        listener.on_message_received(f)
    good, good_auth = _signed_request(30.0, codec, tx)
    for f in (good, good_auth):
        listener.on_message_received(f)
    want = RejectKind.CRC if corruption == "crc" else RejectKind.LENGTH
    assert rejected == [want]
    assert (listener.rejected, listener.integrity_rejected, listener.auth_rejected) == (1, 1, 0)
    assert [p for _, p in listener.requests] == [(30.0, 0.0, 0.0, 0.0)]  # the next one is applied
    # control: an intact frame whose authenticator does not verify is an authentication reject
    forged, _ = _signed_request(40.0, codec, SecOC(bytes(16)))
    listener.on_message_received(forged)
    listener.on_message_received(SecOC(bytes(16)).sign(forged))
    assert (listener.integrity_rejected, listener.auth_rejected) == (1, 1)
    assert len(listener.requests) == 1
