"""Plant speed: simulated seconds per wall-clock second, stepping in 10 ms calls.

The manoeuvre is a 0.7 Hz sine-with-dwell-like steer at 80 km/h with pressure
requests on two calipers, so that the tyre, load-transfer and brake paths all
run (a straight coast would flatter the figure). Compilation happens before the
clock starts (numba cache or not).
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
    """Return ``plant_realtime_factor`` and the per-call latency percentile ``plant_step_us_p50``."""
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
    return {
        "plant_realtime_factor": round(n_calls * STEP_S / wall, 1),
        "plant_step_us_p50": round(statistics.median(durations) * 1e6, 1),
    }
