"""Encode and decode brakehil frames through the DBC, with E2E counter and CRC.

Nothing on the bus is packed by hand: the signal layout, scaling and ranges
come from :file:`brakehil.dbc` (cantools); :mod:`dbc.e2e` adds the counter and
CRC. Receivers run :meth:`Codec.decode`, which rejects a frame for an unknown
identifier, a wrong length, a bad CRC or a signal outside its DBC range, each
with its own :class:`FrameError` kind so that the ECU can count them; the
counter supervision (stateful, per receiver) is :class:`dbc.e2e.CounterCheck`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import can
from cantools.database.can import Database, Message

from dbc import e2e, load


class RejectKind(Enum):
    """Why a received frame was discarded (one counter each in ESC_RxDiag)."""

    UNKNOWN_ID = "unknown_id"
    LENGTH = "length"
    CRC = "crc"
    COUNTER = "counter"
    RANGE = "range"


class FrameError(ValueError):
    """A frame that is not a valid instance of its DBC message."""

    def __init__(self, kind: RejectKind, frame_id: int, reason: str) -> None:
        self.kind, self.frame_id = kind, frame_id
        super().__init__(f"frame 0x{frame_id:03X}: {reason}")


@dataclass(frozen=True, slots=True)
class Decoded:
    """A received frame that passed length, CRC and range checks."""

    name: str
    signals: dict[str, float]
    counter: int | None  # rolling counter, None when the message has none
    timestamp: float


# Headroom for float rounding when a decoded value sits exactly on a range limit.
_RANGE_EPS = 1e-9


class Codec:
    """Encoder/decoder for the brakehil DBC; one instance per process (it holds the tx counters)."""

    def __init__(self, db: Database | None = None) -> None:
        self.db = db or load()
        self._by_id: dict[int, Message] = {m.frame_id: m for m in self.db.messages}
        self._e2e = {m.name: e2e.config_of(m) for m in self.db.messages}
        self._counter_signal = {m.name: _find(m, "_Counter") for m in self.db.messages}
        self._crc_signal = {m.name: _find(m, "_CRC") for m in self.db.messages}
        self._tx_counter: dict[str, int] = {}

    def message(self, name_or_id: str | int) -> Message:
        if isinstance(name_or_id, int):
            return self._by_id[name_or_id]
        return self.db.get_message_by_name(name_or_id)

    def e2e_config(self, name: str) -> e2e.E2EConfig | None:
        return self._e2e[name]

    def counter_signal(self, name: str) -> str | None:
        return self._counter_signal[name]

    def reset_counters(self) -> None:
        """Start every transmitted counter at 0 again (a new run)."""
        self._tx_counter.clear()

    def encode(
        self, name: str, signals: dict[str, float], *, saturate: bool = False, counter: int | None = None
    ) -> can.Message:
        """A python-can message for ``name``: the next counter value and the CRC are filled in.

        ``signals`` holds every data signal (not the counter/CRC). With
        ``saturate`` a value beyond its DBC range is clipped to the range (a
        sensor at its end stop); otherwise it raises. ``counter`` overrides the
        rolling counter (fault injection and tests).
        """
        msg = self.db.get_message_by_name(name)
        values = dict(signals)
        if saturate:
            values = {k: _clip(msg.get_signal_by_name(k), v) for k, v in values.items()}
        counter_name, crc_name = self._counter_signal[name], self._crc_signal[name]
        if counter_name is not None:
            if counter is None:
                counter = self._tx_counter.get(name, 0)
                self._tx_counter[name] = (counter + 1) % e2e.COUNTER_MODULO
            values[counter_name] = counter
        if crc_name is not None:
            values[crc_name] = 0
        data = msg.encode(values, scaling=True, padding=False, strict=True)
        config = self._e2e[name]
        if config is not None:
            data = e2e.protect(data, config)
        return can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False)

    def decode(self, frame: can.Message) -> Decoded:
        """Check and decode a received frame; raises :class:`FrameError` when it is invalid."""
        fid = frame.arbitration_id
        msg = self._by_id.get(fid)
        if msg is None or frame.is_extended_id:
            raise FrameError(RejectKind.UNKNOWN_ID, fid, "identifier not in the DBC")
        data = bytes(frame.data)
        if len(data) != msg.length:
            raise FrameError(RejectKind.LENGTH, fid, f"{msg.name}: length {len(data)}, DBC says {msg.length}")
        config = self._e2e[msg.name]
        if config is not None and not e2e.crc_ok(data, config):
            raise FrameError(RejectKind.CRC, fid, f"{msg.name}: CRC mismatch")
        values = msg.decode(data, decode_choices=False, scaling=True)
        for sig in msg.signals:
            v = float(values[sig.name])
            lo, hi = sig.minimum, sig.maximum
            if (
                not math.isfinite(v)
                or (lo is not None and v < lo - _RANGE_EPS)
                or (hi is not None and v > hi + _RANGE_EPS)
            ):
                raise FrameError(RejectKind.RANGE, fid, f"{msg.name}.{sig.name} = {v} outside [{lo}, {hi}]")
        counter_name = self._counter_signal[msg.name]
        counter = int(values[counter_name]) if counter_name is not None else None
        skip = (counter_name, self._crc_signal[msg.name])
        signals = {k: float(v) for k, v in values.items() if k not in skip}
        return Decoded(name=msg.name, signals=signals, counter=counter, timestamp=frame.timestamp)


def _find(message: Message, suffix: str) -> str | None:
    names = [s.name for s in message.signals if s.name == message.name + suffix]
    return names[0] if names else None


def _clip(signal, value: float) -> float:
    lo = signal.minimum if signal.minimum is not None else -math.inf
    hi = signal.maximum if signal.maximum is not None else math.inf
    if math.isnan(value):
        raise ValueError(f"{signal.name}: NaN cannot be encoded")
    return min(max(value, lo), hi)
