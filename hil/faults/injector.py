"""The fault injector: a gateway between the plant's bus segment and the ECU's.

The plant and the ECU run on two channels of the same transport (two udp groups,
or two vcan interfaces); :class:`Gateway` forwards every frame from one segment
to the other through python-can ``Notifier`` listeners, and while a
:class:`Fault` is armed it alters the frames it forwards. Nothing is changed in
either node: they see an ordinary bus. :class:`GatewayProcess` runs it in a
process of its own (the campaign's choice); :func:`flood` adds a babbling node.

Time base. A fault is scheduled on the run's time axis (seconds since the run
started), which the gateway reads from the frames themselves: frame ``j`` of a
cyclic message in a run is at ``j * cycle time`` (the plant sends one per period,
in order, in both lockstep and realtime), so the same schedule injects at the same
frame in both modes and a lockstep campaign is deterministic. Random choices
(share of frames dropped, payload of unknown frames) come from a
``random.Random(seed)`` drawn in frame order.

Every altered frame is packed through the DBC (cantools, raw values) and, where
the fault keeps the E2E protection intact (frozen counter, stuck value,
out-of-range value), re-protected with :func:`dbc.e2e.protect`; a corrupted CRC
or a truncated frame is the fault itself.

Authentication. The nodes authenticate their safety frames (SecOC, :mod:`dbc.secoc`).
With the bench's key the gateway stands for faults inside the senders, above their SecOC
layer: it drops the authenticators it receives and signs every authenticated frame it
forwards, altered or not, in the session the bench announces (HIL_Session), so the
receivers' E2E, timeout and plausibility checks meet the fault as the campaign defines it
(an attacker without the key is the attack campaign's, :mod:`hil.faults.attacks`). Without
a key it forwards the authenticators as they come.
"""

from __future__ import annotations

import copy
import heapq
import multiprocessing
import multiprocessing.queues
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection

import can

from dbc import e2e
from dbc.bus import BusSpec, open_bus
from dbc.codec import Codec
from dbc.contract import AUTHENTICATED, REQUEST, RUN_MARKER, RUN_START, SESSION
from dbc.control import set_realtime_priority
from dbc.link import LinkEnd
from dbc.secoc import AUTH_ID_OFFSET, SecOC, announced_session
from plant.sensors import SensorFault

# What the gateway does to the frames of the target message while the fault is active.
FRAME_KINDS = (
    "drop",  # discard (share < 1: a random share of them)
    "delay",  # hold for delay_s, then forward in order
    "duplicate",  # forward twice
    "reorder",  # swap every pair of consecutive frames
    "crc",  # corrupt the CRC byte
    "counter_freeze",  # counter stuck at its value at onset (CRC recomputed: a stuck sender)
    "counter_jump",  # counter offset by counter_step (CRC recomputed)
    "length",  # truncate to length bytes
    "unknown_id",  # forward, and add a frame with an identifier the DBC does not know
    "stuck",  # signal frozen at its value at onset, counter and CRC still valid
    "raw_value",  # signal set to raw_value (out of range, or an invalid marker), CRC valid
)
# Faults that are not frame manipulations: the campaign acts on its own (flood thread, kill -9).
OTHER_KINDS = ("flood", "kill_ecu", "kill_plant")
# A fault of a sensor, injected in the plant's sensor model (plant.sensors.SensorFault): the gateway
# forwards its frames untouched, they carry the faulty value with intact E2E.
SENSOR_KINDS = ("sensor",)
KINDS = FRAME_KINDS + OTHER_KINDS + SENSOR_KINDS

UNKNOWN_IDS = ((0x123, False), (0x7FF, False), (0x18DAF110, True))


@dataclass(frozen=True)
class Fault:
    """One fault of the campaign: what, on which message, when, and the reaction it must cause.

    ``message`` None means every sensor message of the plant (a burst on the whole
    segment); ``sensor`` is the sensor fault of kind ``sensor`` (its window is the fault's).
    ``reaction`` is the defined reaction (ecu/SAFETY.md): ``discard`` (invalid frames
    rejected and counted, control continues), ``degraded`` (signal timeout or implausible
    value -> ramp to 0 -> recovery), ``failsafe`` (the hydraulic unit releases on its request
    timeout), ``none_defined`` (no reaction is specified for it).
    """

    name: str
    kind: str
    mode: str  # lockstep | realtime
    reaction: str
    start_s: float
    duration_s: float
    message: str | None = None
    share: float = 1.0
    delay_s: float = 0.0
    counter_step: int = 5
    length: int = 6
    signal: str | None = None
    raw_value: int = 0
    load: float = 0.0  # flood: target bus load (share of the nominal bitrate)
    seed: int = 1
    sensor: SensorFault | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"fault {self.name}: unknown kind {self.kind!r} (one of {', '.join(KINDS)})")
        if (self.kind in SENSOR_KINDS) != (self.sensor is not None):
            raise ValueError(f"fault {self.name}: a sensor fault (kind sensor) and only it gives ``sensor``")
        if self.sensor is not None and (
            self.sensor.start_s != self.start_s or self.sensor.duration_s != self.duration_s
        ):
            raise ValueError(f"fault {self.name}: the sensor fault's window must be the fault's")
        if self.mode not in ("lockstep", "realtime"):
            raise ValueError(f"fault {self.name}: mode must be lockstep or realtime")
        if self.kind in OTHER_KINDS and self.mode != "realtime":
            raise ValueError(f"fault {self.name}: {self.kind} needs the realtime mode (wall-clock time)")
        if not (0.0 < self.share <= 1.0) or self.duration_s <= 0.0 or self.start_s < 0.0:
            raise ValueError(f"fault {self.name}: share in (0, 1], duration > 0, start >= 0")

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def active(self, t_s: float) -> bool:
        return self.start_s - 1e-9 <= t_s < self.end_s - 1e-9


@dataclass
class InjectionLog:
    """What the gateway did in one run (its own account, compared with the recordings)."""

    forwarded_to_ecu: dict[int, int] = field(default_factory=dict)  # identifier -> frames sent
    forwarded_to_plant: dict[int, int] = field(default_factory=dict)
    affected: int = 0  # frames dropped, altered, held, duplicated or added
    onset_s: float | None = None  # run time of the first affected frame
    last_valid_request_s: float | None = None  # last request forwarded unaltered before the onset
    beyond_tolerance_s: float | None = None  # drop: first loss beyond E2EMaxDeltaCounter - 1 in a row
    flood_frames: int = 0


def _bump(d: dict[int, int], key: int, n: int = 1) -> None:
    d[key] = d.get(key, 0) + n


class Gateway:
    """Forwards plant segment <-> ECU segment and injects the armed :class:`Fault`; with ``key``
    it signs the authenticated frames it forwards (see the module docstring).

    The segments are python-can buses, or in-process segments (:class:`dbc.link.LinkEnd`s,
    :mod:`hil.faults.inprocess`), where a frame is delivered inside ``send``: the ECU then
    answers a forwarded clock frame while the gateway is still forwarding it (the lock is
    reentrant)."""

    def __init__(
        self,
        plant_bus: can.BusABC | LinkEnd,
        ecu_bus: can.BusABC | LinkEnd,
        codec: Codec | None = None,
        *,
        key: bytes | None = None,
    ) -> None:
        self.plant_bus, self.ecu_bus = plant_bus, ecu_bus
        self.codec = codec or Codec()
        self._protected = {self.codec.message(n).frame_id for n in AUTHENTICATED}
        self._auth_ids = {i + AUTH_ID_OFFSET for i in self._protected}
        self._session_id = self.codec.message(SESSION).frame_id
        # one signer per direction (each has its own counters; both follow the announced session)
        self._signers = None if key is None else {"ecu": SecOC(key), "plant": SecOC(key)}
        db = self.codec.db
        self._by_id = {m.frame_id: m for m in db.messages}
        self._to_ecu = {m.frame_id for m in db.messages if set(m.senders) & {"PLANT", "HIL_BENCH"}}
        self._to_plant = {m.frame_id for m in db.messages if "ESC_ECU" in m.senders}
        self._sensor_ids = {m.frame_id for m in db.messages if "PLANT" in m.senders}
        self._marker_id = self.codec.message(RUN_MARKER).frame_id
        self._request_id = self.codec.message(REQUEST).frame_id
        self._lock = threading.RLock()
        self._notifiers: list[can.Notifier] = []
        self.fault: Fault | None = None
        self.arm(None)

    # -- lifecycle ------------------------------------------------------------------------
    def start(self) -> Gateway:
        """Start forwarding: a python-can Notifier per bus, or the listeners on in-process segments."""
        for bus, fn in ((self.plant_bus, self.from_plant), (self.ecu_bus, self.from_ecu)):
            if isinstance(bus, LinkEnd):
                bus.attach(_Call(fn))
            else:
                self._notifiers.append(can.Notifier(bus, [_Call(fn)], timeout=0.05))
        return self

    def stop(self) -> None:
        for n in self._notifiers:
            n.stop()
        self._notifiers = []

    def arm(self, fault: Fault | None) -> None:
        """Set the fault of the next run (None: a plain gateway); the run's state starts afresh."""
        with self._lock:
            self.fault = fault
            self.log = InjectionLog()
            self._index: dict[int, int] = {}
            self._held: list[tuple[float, int, can.Message]] = []  # (due, seq, frame): delay
            self._held_seq = 0
            self._pair: can.Message | None = None  # reorder
            self._frozen: dict[str, int] = {}  # counter_freeze / stuck: raw value at onset
            self._rng = random.Random(fault.seed if fault else 0)
            self._unknown = 0
            self._lost_run: dict[str, int] = {}

    # -- time base ------------------------------------------------------------------------
    def _time_of(self, fid: int) -> float:
        """Run time of this frame: its index in the run times its message's cycle time."""
        j = self._index.get(fid, 0)
        self._index[fid] = j + 1
        cycle = self._by_id[fid].cycle_time or 0
        return j * cycle * 1e-3

    # -- plant -> ECU ---------------------------------------------------------------------
    def from_plant(self, msg: can.Message) -> None:
        """A frame received on the plant segment (its Notifier calls this)."""
        fid = msg.arbitration_id
        if msg.is_error_frame or msg.is_extended_id or fid not in self._to_ecu:
            return  # our own forwarded ECU frames, or traffic that is not the plant's
        with self._lock:
            if fid == self._marker_id:
                self._on_marker(msg)
                self._to(self.ecu_bus, msg, self.log.forwarded_to_ecu)
                return
            if fid == self._session_id:
                self._on_session(msg)
                self._to(self.ecu_bus, msg, self.log.forwarded_to_ecu)
                return
            if self._signers is not None and fid in self._auth_ids:
                return  # the gateway signs what it forwards itself
            t = self._time_of(fid)
            self._release_due(t)
            f = self.fault
            targeted = (
                f is not None
                and f.kind in FRAME_KINDS
                and fid in self._sensor_ids
                and (f.message is None or self._by_id[fid].name == f.message)
            )
            if not targeted:
                self._to(self.ecu_bus, msg, self.log.forwarded_to_ecu)
                return
            assert f is not None
            if not f.active(t):
                self._end_of_window(fid)
                self._to(self.ecu_bus, msg, self.log.forwarded_to_ecu)
                return
            self._inject(f, msg, t)

    def _on_marker(self, msg: can.Message) -> None:
        if self.codec.decode(msg).signals["HIL_Run_State"] == RUN_START:
            self._index.clear()

    def _on_session(self, msg: can.Message) -> None:
        """A run's session announced: the signers start it (their counters start again)."""
        if self._signers is not None:
            session = announced_session(self.codec.decode(msg).signals)
            for signer in self._signers.values():
                signer.start_session(session)

    def _inject(self, f: Fault, msg: can.Message, t: float) -> None:
        """Apply the fault to one frame of its target message (inside the fault window)."""
        name = self._by_id[msg.arbitration_id].name
        if f.kind == "drop" and f.share < 1.0 and self._rng.random() >= f.share:
            self._lost_run[name] = 0
            self._to(self.ecu_bus, msg, self.log.forwarded_to_ecu)  # this one passes
            return
        self._affected(t)
        out: list[can.Message] = []
        if f.kind == "drop":
            self._count_loss(name, t)
        elif f.kind == "delay":
            heapq.heappush(self._held, (t + f.delay_s, self._held_seq, msg))
            self._held_seq += 1
        elif f.kind == "duplicate":
            out = [msg, msg]
        elif f.kind == "reorder":
            if self._pair is None:
                self._pair = msg
            else:
                out, self._pair = [msg, self._pair], None
        elif f.kind == "crc":
            crc_sig = _e2e_signal(self.codec.crc_signal(name), name, "CRC")
            raw = self._raw(msg)
            out = [self._pack(msg, {crc_sig: raw[crc_sig] ^ 0x5A}, protect=False)]
        elif f.kind == "counter_freeze":
            sig = _e2e_signal(self.codec.counter_signal(name), name, "counter")
            frozen = self._frozen.setdefault(sig, self._raw(msg)[sig])
            out = [self._pack(msg, {sig: frozen}, protect=True)]
        elif f.kind == "counter_jump":
            sig = _e2e_signal(self.codec.counter_signal(name), name, "counter")
            c = self._raw(msg)[sig]
            out = [self._pack(msg, {sig: (c + f.counter_step) % e2e.COUNTER_MODULO}, protect=True)]
        elif f.kind == "length":
            out = [_copy(msg, data=bytes(msg.data)[: f.length])]
        elif f.kind == "unknown_id":
            fid, ext = UNKNOWN_IDS[self._unknown % len(UNKNOWN_IDS)]
            self._unknown += 1
            junk = bytes(self._rng.randrange(256) for _ in range(8))
            out = [msg, can.Message(arbitration_id=fid, is_extended_id=ext, data=junk)]
        elif f.kind == "stuck":
            assert f.signal is not None
            frozen = self._frozen.setdefault(f.signal, self._raw(msg)[f.signal])
            out = [self._pack(msg, {f.signal: frozen}, protect=True)]
        elif f.kind == "raw_value":
            assert f.signal is not None
            out = [self._pack(msg, {f.signal: f.raw_value}, protect=True)]
        else:  # pragma: no cover - Fault.__post_init__ admits no other kind here
            raise AssertionError(f.kind)
        for frame in out:
            self._to(self.ecu_bus, frame, self.log.forwarded_to_ecu)

    def _count_loss(self, name: str, t: float) -> None:
        """A receiver accepts up to E2EMaxDeltaCounter - 1 lost frames in a row; note the first beyond."""
        n = self._lost_run.get(name, 0) + 1
        self._lost_run[name] = n
        config = self.codec.e2e_config(name)
        tolerated = config.max_delta_counter - 1 if config is not None else 0
        if n > tolerated and self.log.beyond_tolerance_s is None:
            self.log.beyond_tolerance_s = t

    def _end_of_window(self, fid: int) -> None:
        """After the window: flush what is still held (delay: a burst; reorder: the odd frame)."""
        while self._held:
            _, _, frame = heapq.heappop(self._held)
            self._to(self.ecu_bus, frame, self.log.forwarded_to_ecu)
        if self._pair is not None:
            self._to(self.ecu_bus, self._pair, self.log.forwarded_to_ecu)
            self._pair = None

    def _release_due(self, t: float) -> None:
        while self._held and self._held[0][0] <= t + 1e-9:
            _, _, frame = heapq.heappop(self._held)
            self._to(self.ecu_bus, frame, self.log.forwarded_to_ecu)

    def _affected(self, t: float) -> None:
        self.log.affected += 1
        if self.log.onset_s is None:
            self.log.onset_s = t

    # -- ECU -> plant ---------------------------------------------------------------------
    def from_ecu(self, msg: can.Message) -> None:
        """A frame received on the ECU segment (its Notifier calls this)."""
        fid = msg.arbitration_id
        if msg.is_error_frame or msg.is_extended_id or fid not in self._to_plant:
            return
        with self._lock:
            if self._signers is not None and fid in self._auth_ids:
                return  # the gateway signs what it forwards itself
            t = self._time_of(fid)
            f = self.fault
            if f is not None and f.kind in FRAME_KINDS and f.message == self._by_id[fid].name and f.active(t):
                self._affected(t)
                if f.kind == "drop":
                    return
                if f.kind == "raw_value":
                    assert f.signal is not None
                    msg = self._pack(msg, {f.signal: f.raw_value}, protect=True)
                else:
                    raise ValueError(f"fault {f.name}: {f.kind} is not supported on ECU frames")
            elif fid == self._request_id and self.log.onset_s is None:
                self.log.last_valid_request_s = t
            self._to(self.plant_bus, msg, self.log.forwarded_to_plant)

    # -- helpers --------------------------------------------------------------------------
    def _to(self, bus: can.BusABC | LinkEnd, msg: can.Message, counts: dict[int, int]) -> None:
        bus.send(msg)
        _bump(counts, msg.arbitration_id)
        if self._signers is not None and msg.arbitration_id in self._protected and not msg.is_extended_id:
            auth = self._signers["ecu" if bus is self.ecu_bus else "plant"].sign(msg)
            bus.send(auth)
            _bump(counts, auth.arbitration_id)

    def _raw(self, msg: can.Message) -> dict[str, int]:
        m = self._by_id[msg.arbitration_id]
        raw = m.decode(bytes(msg.data), decode_choices=False, scaling=False)
        assert isinstance(raw, dict)  # a plain message (no multiplexing, no containers)
        return {k: int(v) for k, v in raw.items()}  # type: ignore[arg-type]  # raw values: integers

    def _pack(self, msg: can.Message, raw_updates: dict[str, int], *, protect: bool) -> can.Message:
        """Re-pack ``msg`` through the DBC with some raw signal values replaced."""
        m = self._by_id[msg.arbitration_id]
        raw = self._raw(msg)
        raw.update(raw_updates)
        data = m.encode(raw, scaling=False, padding=False, strict=False)
        config = self.codec.e2e_config(m.name)
        if protect and config is not None:
            data = e2e.protect(data, config)
        return _copy(msg, data=bytes(data))

    def log_snapshot(self) -> InjectionLog:
        """A copy of the run's log as it stands (taken under the gateway's lock)."""
        with self._lock:
            return copy.deepcopy(self.log)

    # -- flood ----------------------------------------------------------------------------
    def book_flood(self, frame_id: int, sent: int) -> None:
        """Book the frames a flood process sent on the ECU segment (lost-frame accounting)."""
        with self._lock:
            self.log.flood_frames += sent
            _bump(self.log.forwarded_to_ecu, frame_id, sent)
            self.log.affected += sent


class GatewayProcess:
    """A :class:`Gateway` in a process of its own, commanded over a pipe.

    In the harness's process the gateway shares one interpreter lock with the two
    recorders (and their log writers); on its own it forwards with less delay and
    jitter, which the realtime cases need. Same ``arm``/``log``/``book_flood``.
    """

    def __init__(
        self,
        plant_spec: BusSpec,
        ecu_spec: BusSpec,
        *,
        rt_priority: int = 0,
        timeout_s: float = 60.0,
        key: bytes | None = None,
    ) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        args = (plant_spec, ecu_spec, rt_priority, child, key)
        self.proc = ctx.Process(target=_serve, args=args, daemon=True)
        self.proc.start()
        if not self._conn.poll(timeout_s):
            self.proc.kill()
            raise RuntimeError(f"gateway process did not start within {timeout_s:.0f} s")
        self._conn.recv()

    def _call(self, *cmd: object) -> object:
        self._conn.send(cmd)
        if not self._conn.poll(30.0):
            raise RuntimeError(f"gateway process did not answer {cmd[0]!r}")
        return self._conn.recv()

    def arm(self, fault: Fault | None) -> None:
        self._call("arm", fault)

    @property
    def log(self) -> InjectionLog:
        log = self._call("log")
        assert isinstance(log, InjectionLog)
        return log

    def book_flood(self, frame_id: int, sent: int) -> None:
        self._call("book_flood", frame_id, sent)

    def stop(self) -> None:
        if self.proc.is_alive():
            try:
                self._call("stop")
            except (RuntimeError, OSError, EOFError):
                pass
            self.proc.join(timeout=5.0)
            if self.proc.is_alive():
                self.proc.kill()
                self.proc.join()


def _serve(
    plant_spec: BusSpec, ecu_spec: BusSpec, rt_priority: int, conn: Connection, key: bytes | None
) -> None:
    """The gateway process: open both segments, forward, answer commands until "stop".

    With ``rt_priority`` > 0 it runs under SCHED_FIFO (before its threads start, so they
    inherit it), like the realtime nodes it sits between; not permitted -> normal scheduling.
    """
    set_realtime_priority(rt_priority)  # not permitted: normal scheduling
    plant_bus, ecu_bus = open_bus(plant_spec), open_bus(ecu_spec)  # buffers sized for a flood by open_bus
    gw = Gateway(plant_bus, ecu_bus, key=key).start()
    conn.send("ready")
    try:
        while True:
            cmd, *args = conn.recv()
            if cmd == "arm":
                gw.arm(args[0])
                conn.send(None)
            elif cmd == "log":
                conn.send(gw.log_snapshot())
            elif cmd == "book_flood":
                gw.book_flood(*args)
                conn.send(None)
            else:
                conn.send(None)
                break
    except EOFError:
        pass
    finally:
        gw.stop()
        plant_bus.shutdown()
        ecu_bus.shutdown()


def flood(
    *, spec: BusSpec, frame_id: int, rate_hz: float, start: float, until: float, rt_priority: int = 0
) -> int:
    """Flood a segment with ``rate_hz`` frames per second from ``start`` to ``until`` (monotonic
    clock, shared by every process on this host) from a process of its own (SCHED_FIFO with
    ``rt_priority`` > 0), started now and waiting for ``start``; returns the frames it sent."""
    ctx = multiprocessing.get_context("spawn")
    result = ctx.Queue()
    args = (spec, frame_id, rate_hz, start, until, rt_priority, result)
    proc = ctx.Process(target=_flood, args=args, daemon=True)
    proc.start()
    try:
        return int(result.get(timeout=max(until - time.monotonic(), 0.0) + 30.0))
    finally:
        proc.join(timeout=5.0)
        if proc.is_alive():
            proc.kill()


def _flood(
    spec: BusSpec,
    frame_id: int,
    rate_hz: float,
    start: float,
    until: float,
    rt_priority: int,
    result: multiprocessing.queues.Queue[int],
) -> None:
    """The flood process: an absolute schedule in 1 ms batches (the rate holds however it is woken)."""
    set_realtime_priority(rt_priority)  # not permitted: normal scheduling
    bus = open_bus(spec)
    sent = 0
    payload = bytes(8)  # all-zero data: the longest stuffed frame, the heaviest load
    try:
        while (wait := start - time.monotonic()) > 0:
            time.sleep(min(wait, 0.01))
        while (now := time.monotonic()) < until:
            due = int((now - start) * rate_hz) + 1
            while sent < due:
                bus.send(can.Message(arbitration_id=frame_id, is_extended_id=False, data=payload))
                sent += 1
            time.sleep(0.0005)
    finally:
        bus.shutdown()
        result.put(sent)


class _Call(can.Listener):
    def __init__(self, fn: Callable[[can.Message], None]) -> None:
        self.fn = fn

    def on_message_received(self, msg: can.Message) -> None:
        self.fn(msg)


def _e2e_signal(signal: str | None, message: str, what: str) -> str:
    """The E2E counter or CRC signal of ``message`` (the gateway's E2E faults need one)."""
    if signal is None:
        raise ValueError(f"{message}: no E2E {what} signal in the DBC to inject a fault into")
    return signal


def _copy(msg: can.Message, *, data: bytes) -> can.Message:
    return can.Message(
        arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id, data=data, dlc=len(data)
    )


# -- bus load ------------------------------------------------------------------------------
def _crc15(bits: list[int]) -> int:
    """CAN's CRC-15 (polynomial 0x4599) over the bits from SOF to the end of the data field."""
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def frame_bits(frame_id: int, data: bytes, *, extended: bool = False) -> int:
    """Bits a classic CAN data frame occupies on the wire, stuff bits included (exact, for this
    payload), plus the 3-bit interframe space: the unit of the bus-load figure."""

    def field_bits(value: int, n: int) -> list[int]:
        return [(value >> (n - 1 - i)) & 1 for i in range(n)]

    bits = [0]  # SOF
    if extended:
        # base ID, SRR, IDE, extension, RTR, r1, r0
        bits += [*field_bits(frame_id >> 18, 11), 1, 1, *field_bits(frame_id & 0x3FFFF, 18), 0, 0, 0]
    else:
        bits += [*field_bits(frame_id, 11), 0, 0, 0]  # RTR, IDE, r0
    bits += field_bits(len(data), 4)
    for byte in data:
        bits += field_bits(byte, 8)
    bits += field_bits(_crc15(bits), 15)
    stuffed, run, last = 0, 0, None
    for b in bits:  # a stuff bit after 5 equal bits; the stuff bit itself starts a new run
        if b == last:
            run += 1
        else:
            run, last = 1, b
        if run == 5:
            stuffed += 1
            run, last = 1, 1 - b
    # CRC delimiter, ACK slot + delimiter, EOF (7), interframe space (3)
    return len(bits) + stuffed + 1 + 2 + 7 + 3
