"""Realtime over udp: generous, percentile-based limits (the machine is shared; the bench has the targets)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.harness import BusLoop

pytestmark = pytest.mark.timing


class Coast:
    direction = "left"
    duration_s = 4.0

    def swa_rad(self, t):
        return math.radians(20.0) * np.sin(2 * np.pi * 0.5 * np.asarray(t, dtype=float))


@pytest.fixture
def hil_mode() -> str:
    return "realtime"


@pytest.mark.hil_expect_faults("ESC_Fault_Overrun")
def test_realtime_udp_deadlines_percentiles(hil_loop: BusLoop):
    hil_loop.run(Coast(), v0_mps=80.0 / 3.6)
    t = hil_loop.runs[-1].check.timing
    print(
        f"\nrealtime udp: {t.ticks} ticks, missed {t.missed_deadlines}, "
        f"latency p50 {t.latency_ms_p50:.2f} ms p99 {t.latency_ms_p99:.2f} ms, "
        f"period jitter p99 {t.period_jitter_ms_p99:.2f} ms"
    )
    assert t.mode == "realtime" and t.ticks == 200
    assert t.missed_deadlines <= 0.05 * t.ticks
    assert t.latency_ms_p50 < 5.0 and t.latency_ms_p99 < 15.0
    assert t.period_jitter_ms_p99 < 10.0
    assert not any(t.counter_breaks.values())
