"""In-process bus segments for the fault campaign's fast path: the gateway between two nodes, no bus.

A :class:`Segment` is an in-memory bus segment with any number of ends
(:class:`SegmentEnd`, a :class:`dbc.link.LinkEnd`, so the plant and ECU nodes
attach their listeners to it as to a direct link): a frame sent on one end is
handed, synchronously and in the sender's thread, to the segment's taps (the
recorders) and then to every other end's listeners. The campaign puts the plant
node and the gateway's plant side on one segment, the gateway's ECU side and
the ECU node on the other, and a bench end on the plant segment for the run
markers: the frame sequence of the udp lockstep, with the ECU answering each
clock frame inside its delivery.

:class:`RunClock` gives the recordings a time base: the run time of the plant's
latest frame (frame ``j`` of a cyclic message at ``j`` times its cycle time, as
the gateway reads it); :class:`StampedTap` records a copy of every frame with
that time as its timestamp (the run's epoch is 0).
"""

from __future__ import annotations

import copy

import can

from dbc.codec import Codec
from dbc.contract import CLOCK, SENSOR_MESSAGES
from dbc.link import LinkEnd
from hil.harness import MemoryRecorder


class Segment:
    """An in-memory bus segment: taps first, then every other end, inside the sender's ``send``."""

    def __init__(self) -> None:
        self.ends: list[SegmentEnd] = []
        self.taps: list[can.Listener] = []

    def end(self) -> SegmentEnd:
        """A new end of this segment (a node's ``bus``)."""
        end = SegmentEnd(self)
        self.ends.append(end)
        return end

    def deliver(self, sender: SegmentEnd, msg: can.Message) -> None:
        for tap in self.taps:
            tap.on_message_received(msg)
        for end in self.ends:
            if end is not sender:
                for listener in end.listeners:
                    listener.on_message_received(msg)


class SegmentEnd(LinkEnd):
    """One end of a :class:`Segment` (what it sends reaches the segment's other ends)."""

    def __init__(self, segment: Segment) -> None:
        super().__init__()
        self.segment = segment

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Hand ``msg`` to the segment now (``timeout`` is accepted for python-can's surface)."""
        self.sent += 1
        self.segment.deliver(self, msg)


class RunClock(can.Listener):
    """The run time of the plant's latest cyclic frame, from the frames themselves (a tap on the
    plant's segment: its sensor and clock frames are sent there by the plant alone)."""

    def __init__(self, codec: Codec) -> None:
        self._cycle_s = {
            codec.message(n).frame_id: (codec.message(n).cycle_time or 0) * 1e-3
            for n in (*SENSOR_MESSAGES, CLOCK)
        }
        self.reset()

    def reset(self) -> None:
        """A new run: time 0, no frame seen."""
        self.t_s = 0.0
        self._index: dict[int, int] = {}

    def on_message_received(self, msg: can.Message) -> None:
        cycle = self._cycle_s.get(msg.arbitration_id)
        if cycle is None or msg.is_extended_id:
            return
        j = self._index.get(msg.arbitration_id, 0)
        self._index[msg.arbitration_id] = j + 1
        self.t_s = max(self.t_s, j * cycle)


class StampedTap(can.Listener):
    """Records a copy of every frame, timestamped with the :class:`RunClock`'s time."""

    def __init__(self, clock: RunClock, recorder: MemoryRecorder) -> None:
        self.clock, self.recorder = clock, recorder

    def on_message_received(self, msg: can.Message) -> None:
        frame = copy.copy(msg)  # the same object travels on: the other segment stamps its own copy
        frame.timestamp = self.clock.t_s
        self.recorder.on_message_received(frame)
