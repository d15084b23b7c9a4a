"""Open a python-can bus by name: the transports brakehil runs on.

``socketcan``  vcan0 or a real can0 (kernel SocketCAN);
``udp``        python-can's ``udp_multicast`` (cross-process, works on kernels
               without SocketCAN). Channel ``GROUP[:PORT]`` (IPv4 group). The
               TTL is 0 so no datagram leaves this machine;
``virtual``    python-can's in-process bus (unit tests: threads in one process);
``auto``       socketcan on vcan0 when that interface exists, else udp;
``none``       no bus (the in-process loop); :func:`open_bus` refuses it.

A bus is used as python-can gives it (no second abstraction). Note that the
udp transport also delivers a process's own frames back to it: receivers filter
by identifier (each node only acts on the DBC messages it receives).
"""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass
from pathlib import Path

import can

KINDS = ("socketcan", "udp", "virtual", "auto", "none")
DEFAULT_UDP_GROUP = "239.74.163.2"
DEFAULT_UDP_PORT = 43113
DEFAULT_SOCKETCAN_CHANNEL = "vcan0"
DEFAULT_VIRTUAL_CHANNEL = "brakehil"


class BusError(ValueError):
    """A bus name or channel that cannot be opened; the message says which and why."""


@dataclass(frozen=True, slots=True)
class BusSpec:
    """A resolved transport: ``kind`` is never ``auto`` here."""

    kind: str
    channel: str

    def cli_args(self) -> list[str]:
        """The ``--bus/--channel`` arguments that open the same bus in another process."""
        return ["--bus", self.kind, "--channel", self.channel]


def vcan0_exists() -> bool:
    return Path("/sys/class/net/vcan0").exists()


def session_udp_channel(seed: int | None = None) -> str:
    """A udp channel private to this session: the port is derived from ``seed`` (default: the pid),
    so parallel test runs on one machine do not hear each other."""
    seed = os.getpid() if seed is None else seed
    return f"{DEFAULT_UDP_GROUP}:{20000 + seed % 30000}"


def resolve(kind: str, channel: str | None = None) -> BusSpec:
    """Turn a bus name (+ optional channel) into a concrete :class:`BusSpec`."""
    if kind not in KINDS:
        raise BusError(f"unknown bus {kind!r} (choose from {', '.join(KINDS)})")
    if kind == "none":
        raise BusError("bus 'none' has no transport to open")
    if kind == "auto":
        kind = "socketcan" if vcan0_exists() else "udp"
        if kind == "socketcan":
            channel = channel or DEFAULT_SOCKETCAN_CHANNEL
    if kind == "socketcan":
        return BusSpec("socketcan", channel or DEFAULT_SOCKETCAN_CHANNEL)
    if kind == "udp":
        return BusSpec("udp", channel or session_udp_channel())
    return BusSpec("virtual", channel or DEFAULT_VIRTUAL_CHANNEL)


def _udp_address(channel: str) -> tuple[str, int]:
    group, _, port = channel.partition(":")
    try:
        parts = [int(p) for p in group.split(".")]
        valid = len(parts) == 4 and 224 <= parts[0] <= 239 and all(0 <= p <= 255 for p in parts)
        port_no = int(port) if port else DEFAULT_UDP_PORT
    except ValueError:
        valid, port_no = False, 0
    if not valid or not 1 <= port_no <= 65535:
        raise BusError(
            f"udp channel {channel!r}: expected an IPv4 multicast GROUP[:PORT], e.g. 239.74.163.2:43113"
        )
    return group, port_no


def open_bus(spec: BusSpec | str, channel: str | None = None) -> can.BusABC:
    """Open the bus ``spec`` (a :class:`BusSpec`, or a bus name plus ``channel``)."""
    if isinstance(spec, str):
        spec = resolve(spec, channel)
    try:
        if spec.kind == "socketcan":
            bus = can.Bus(interface="socketcan", channel=spec.channel, receive_own_messages=False)
            _enlarge_receive_buffer(bus.socket)  # type: ignore[attr-defined]
            return bus
        if spec.kind == "udp":
            group, port = _udp_address(spec.channel)
            bus = can.Bus(interface="udp_multicast", channel=group, port=port, hop_limit=0, fd=False)
            _enlarge_receive_buffer(bus._multicast._socket)  # type: ignore[attr-defined]
            return bus
        return can.Bus(interface="virtual", channel=spec.channel, receive_own_messages=False)
    except (OSError, can.CanError, ImportError) as exc:
        raise BusError(f"cannot open {spec.kind} bus on {spec.channel!r}: {exc}") from None


UDP_RECEIVE_BUFFER_BYTES = 8 * 1024 * 1024


def _enlarge_receive_buffer(sock: socket.socket) -> None:
    """Room for a few seconds of traffic: a receiver that is not scheduled for a while (a loaded
    machine) must not lose datagrams; the kernel's default (~200 kB) holds only ~300 frames."""
    force = getattr(socket, "SO_RCVBUFFORCE", None)
    try:
        if force is not None and os.geteuid() == 0:
            sock.setsockopt(socket.SOL_SOCKET, force, UDP_RECEIVE_BUFFER_BYTES)
        else:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER_BYTES)  # capped: rmem_max
    except OSError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER_BYTES)
