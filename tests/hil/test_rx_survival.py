"""Receive paths that cannot be cut: 10^4 hostile datagrams on the udp group during a live run.

Plant and ECU nodes (authenticated) run in lockstep in threads of this process, each on its own
:class:`dbc.bus.LoopbackUdpBus` of one private group; a third socket sends 10^4
datagrams to the same group while they run: random bytes, msgpack that is not a
mapping, frames whose length disagrees with their data, 11-bit identifiers above
0x7FF, CAN FD frames, oversize datagrams and well-formed frames of unknown
identifiers. Judged on load-independent terms: every tick answered (the plant waits up
to 30 s for each answer), every ECU tick's
CPU time within the period, every hostile datagram dropped by the bus or rejected by
the ECU and counted, and both receive threads still alive at the end.
"""

from __future__ import annotations

import random
import socket
import struct
import threading
from dataclasses import dataclass

import msgpack
import numpy as np

from dbc.bus import LOOPBACK, session_udp_channel, udp_address
from hil.faults.attacks import UdpPair
from tests.hil.test_node import ProportionalYawController

N_DATAGRAMS = 10_000
KINDS = ("random", "not_a_mapping", "bad_dlc", "id_above_7ff", "fd", "oversize", "unknown_id")


def _frame(**over: object) -> dict[str, object]:
    frame: dict[str, object] = {
        "timestamp": 0.0, "arbitration_id": 0x7AA, "is_extended_id": False, "is_remote_frame": False,
        "is_error_frame": False, "channel": None, "dlc": 8, "data": bytes(8), "is_fd": False,
        "bitrate_switch": False, "error_state_indicator": False,
    }
    frame.update(over)
    return frame


def hostile_datagram(rng: random.Random, kind: str) -> bytes:
    """One datagram of ``kind`` (:data:`KINDS`)."""
    if kind == "random":
        return rng.randbytes(rng.randrange(0, 300))
    if kind == "not_a_mapping":
        return bytes(msgpack.packb(rng.choice([[1, 2, 3], 7, "x" * 40, None, 1.5])))
    if kind == "bad_dlc":
        return bytes(msgpack.packb(_frame(arbitration_id=0x200, dlc=rng.randrange(0, 8), data=bytes(8))))
    if kind == "id_above_7ff":
        return bytes(msgpack.packb(_frame(arbitration_id=rng.randrange(0x800, 0x1000))))
    if kind == "fd":
        return bytes(msgpack.packb(_frame(arbitration_id=0x200, is_fd=True, dlc=64, data=bytes(64))))
    if kind == "oversize":
        return rng.randbytes(5000)
    data = rng.randbytes(8)  # a valid frame of an identifier not in the DBC
    return bytes(msgpack.packb(_frame(arbitration_id=rng.randrange(0x600, 0x7FF), data=data)))


@dataclass
class Survival:
    sent: dict[str, int]
    ticks: int
    unanswered_ticks: int
    ecu_ticks: int
    ecu_max_compute_ms: float
    ecu_dropped: dict[str, int]
    plant_dropped: dict[str, int]
    ecu_unknown_ids: int
    ecu_rx_errors: int
    plant_rx_errors: int
    threads_alive: bool


def blast(channel: str, n: int, seed: int, done: threading.Event) -> dict[str, int]:
    group, port = udp_address(channel)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, struct.pack("@I", 0))
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(LOOPBACK))
    rng = random.Random(seed)
    sent = dict.fromkeys(KINDS, 0)
    try:
        for i in range(n):
            kind = KINDS[i % len(KINDS)]
            sock.sendto(hostile_datagram(rng, kind), (group, port))
            sent[kind] += 1
            if i % 20 == 19:
                done.wait(0.0005)  # paced: ~10^4 datagrams in about the run's length
    finally:
        sock.close()
    return sent


def run_under_fire(n: int = N_DATAGRAMS, seconds: float = 3.0, seed: int = 7) -> Survival:
    channel = session_udp_channel(seed + 17)
    # authenticated, as every session; the plant waits long for each answer: an unanswered tick is
    # then a cut receive path, not an ECU thread that a loaded machine scheduled late
    pair = UdpPair.open(channel, ProportionalYawController(), run=0, seed=b"")
    plant, node, pbus, ebus = pair.plant, pair.node, pair.pbus, pair.ebus
    stop, done = threading.Event(), threading.Event()
    t = np.arange(round(seconds / pair.config.input_step_s)) * pair.config.input_step_s
    swa = np.radians(90.0) * np.sin(2 * np.pi * 0.7 * t)
    sent: dict[str, int] = {}
    attacker = threading.Thread(target=lambda: sent.update(blast(channel, n, seed, done)))
    worker = pair.start(stop)
    try:
        attacker.start()
        report, _ = plant.run_lockstep(0, swa, 80 / 3.6)
        attacker.join()
        # the run may end before the last datagrams are read (a receive thread a loaded machine
        # scheduled late): until every hostile datagram has been counted on both buses, or their
        # counts stand still for 2 s
        malformed = n - sent["unknown_id"]
        counts, still_since = (-1, -1), 0.0
        for k in range(400):
            now = (sum(pbus.dropped.values()), sum(ebus.dropped.values()))
            if now == (malformed, malformed):
                break
            if now != counts:
                counts, still_since = now, k * 0.05
            elif k * 0.05 - still_since >= 2.0:
                break
            done.wait(0.05)
        assert plant.notifier is not None and node.notifier is not None
        alive = all(th.is_alive() for nt in (plant.notifier, node.notifier) for th in nt._readers)  # type: ignore[union-attr]
    finally:
        done.set()
        pair.close(stop, worker)
    rejected = node.rx.snapshot().rejected
    return Survival(
        sent=sent,
        ticks=report.ticks,
        unanswered_ticks=report.unanswered_ticks,
        ecu_ticks=len(node.records),
        ecu_max_compute_ms=max(r.compute_ms for r in node.records),
        ecu_dropped=dict(ebus.dropped),
        plant_dropped=dict(pbus.dropped),
        ecu_unknown_ids=rejected["unknown_id"],
        ecu_rx_errors=node.rx.rx_errors,
        plant_rx_errors=plant.listener.rx_errors,
        threads_alive=alive,
    )


def test_ten_thousand_hostile_datagrams_cut_no_receive_path():
    s = run_under_fire()
    assert sum(s.sent.values()) == N_DATAGRAMS
    assert s.threads_alive
    assert s.unanswered_ticks == 0 and s.ecu_ticks == s.ticks  # every tick answered
    assert s.ecu_max_compute_ms < 20.0  # CPU time of every tick within the period
    unknown = s.sent["unknown_id"]
    malformed = N_DATAGRAMS - unknown
    # every hostile datagram was dropped by the bus or rejected by the ECU, and counted
    assert sum(s.ecu_dropped.values()) == malformed and s.ecu_unknown_ids == unknown
    assert sum(s.plant_dropped.values()) == malformed
    assert s.ecu_rx_errors == 0 and s.plant_rx_errors == 0  # nothing even reached on_error


if __name__ == "__main__":
    print(run_under_fire())
