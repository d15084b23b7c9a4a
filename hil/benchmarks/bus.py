"""Realtime closed loop over udp on this machine: missed deadlines, latency and period jitter.

Plant and ECU (passive law: this measures the transport and the schedule, not
a solver) run as OS processes in realtime mode; the harness records every frame
and the deadline checks of :mod:`hil.checks` produce the figures. Targets:
0 missed deadlines, latency p99 <= 2 ms, period jitter p99 <= 1 ms over
>= 10,000 ticks (200 s); ``--quick`` runs 500 ticks.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from hil.harness import BusLoop


class _Coast:
    """Straight coasting with a small steering sine (the frames carry changing values)."""

    direction = "left"

    def __init__(self, duration_s: float) -> None:
        self.duration_s = duration_s

    def swa_rad(self, t):
        return math.radians(20.0) * np.sin(2 * np.pi * 0.5 * np.asarray(t, dtype=float))


def run(quick: bool) -> dict[str, float | int]:
    ticks = 500 if quick else 10_000
    chunk_s = 10.0 if quick else 50.0  # several runs: each is one HIL_Run segment of the log
    n_runs = max(1, math.ceil(ticks * 0.02 / chunk_s))
    with tempfile.TemporaryDirectory(prefix="brakehil-bench-") as tmp:
        loop = BusLoop("passive", bus="udp", mode="realtime", record_dir=Path(tmp))
        with loop:
            for _ in range(n_runs):
                loop.run(_Coast(ticks * 0.02 / n_runs), v0_mps=80.0 / 3.6)
        s = loop.summary()
    t = s["timing"]
    ecu_lateness = max(r.ecu["max_lateness_ms"] for r in loop.runs)
    return {
        "bus_udp_realtime_ticks": t["ticks"],
        "bus_udp_realtime_missed_deadlines": t["missed_deadlines"],
        "bus_udp_realtime_latency_ms_p50": t["latency_ms_p50"],
        "bus_udp_realtime_latency_ms_p99": t["latency_ms_p99"],
        "bus_udp_realtime_period_jitter_ms_p99": t["period_jitter_ms_p99"],
        "bus_udp_realtime_lost_frames": s["recording"]["lost_frames"],
        "bus_udp_realtime_ecu_max_lateness_ms": ecu_lateness,
        "bus_udp_realtime_degraded_ticks": s["ecu"]["degraded_ticks"],
    }
