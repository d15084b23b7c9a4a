"""Plant speed: simulated seconds per wall-clock second, stepping in 10 ms calls.

The manoeuvre is a 0.7 Hz sine-with-dwell-like steer at 80 km/h with pressure
requests on two calipers, so that the tyre, load-transfer and brake paths all
run (a straight coast would flatter the figure). Compilation happens before the
clock starts (numba cache or not).

``plant_realtime_factor`` is 10 ms over the median wall time of one 10 ms call:
robust against preemption by other processes on a shared machine.
``plant_realtime_factor_wall`` is the plain total (simulated time / wall time),
which such preemption lowers.
"""

from __future__ import annotations

import math
import statistics
import time

from hil import settings
from plant.interface import PlantInput
from plant.params import DEFAULT_PATH, PlantParams
from plant.vehicle import Plant

STEP_S = 0.01


def _command(t_s: float) -> PlantInput:
    swa = math.radians(60.0) * math.sin(2.0 * math.pi * 0.7 * t_s)
    p = 40.0 if math.sin(2.0 * math.pi * 0.3 * t_s) > 0.0 else 0.0
    return PlantInput(swa_rad=swa, p_req_bar=(p, 0.0, p, 0.0))


def run(quick: bool) -> dict[str, float]:
    """Real-time factors (median-based and total) and per-call latency percentiles."""
    params = settings.load(PlantParams, DEFAULT_PATH)
    plant = Plant(params)
    plant.reset(v0_mps=80.0 / 3.6)
    plant.step(_command(0.0), STEP_S)  # compile / load the cache outside the measurement
    n_calls = 500 if quick else 3000
    commands = [_command(k * STEP_S) for k in range(n_calls)]
    durations = []
    plant.reset(v0_mps=80.0 / 3.6)
    start = time.perf_counter()
    for cmd in commands:
        t0 = time.perf_counter()
        plant.step(cmd, STEP_S)
        durations.append(time.perf_counter() - t0)
    wall = time.perf_counter() - start
    p50 = statistics.median(durations)
    p99 = statistics.quantiles(durations, n=100)[98]
    return {
        "plant_realtime_factor": round(STEP_S / p50, 1),
        "plant_realtime_factor_wall": round(n_calls * STEP_S / wall, 1),
        "plant_step_us_p50": round(p50 * 1e6, 1),
        "plant_step_us_p99": round(p99 * 1e6, 1),
    }
