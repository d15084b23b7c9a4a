"""Realtime closed loop over udp on this machine: missed deadlines, latency and period jitter.

Plant and ECU (the product's ECU: the generated C explicit law through ctypes,
evaluated every tick) run as OS processes in realtime mode; the harness records every frame
and the deadline checks of :mod:`hil.checks` produce the figures. Targets:
0 missed deadlines, latency p99 <= 2 ms, period jitter p99 <= 1 ms over
>= 10,000 ticks (200 s); ``--quick`` runs 500 ticks. Beside these wall-clock figures, the CPU time
the ECU process spends per tick (``bus_udp_realtime_ecu_cpu_ms_per_tick``: its whole process,
receive thread included, against the 20 ms tick) and the plant process per simulated second.

On a virtual machine the hypervisor can deschedule the guest's CPUs: the
guest then loses time that no scheduling policy inside it can win back
(``cyclictest`` on the 2-vCPU CI machine, idle otherwise, measured wake-up
latencies up to 51 ms in 120 s). ``bus_udp_realtime_host_steal_ms`` is the
CPU time the host took from this guest during the measurement (the ``steal``
column of ``/proc/stat``, summed over CPUs), so a missed deadline can be told
apart from a slow ECU: a realtime result is only meaningful with it near 0.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np

from dbc.contract import REQUEST, cycle_time_s
from hil.harness import BusLoop


class _Coast:
    """Straight coasting with a small steering sine (the frames carry changing values)."""

    direction = "left"

    def __init__(self, duration_s: float) -> None:
        self.duration_s = duration_s

    def swa_rad(self, t: np.ndarray | float) -> np.ndarray:
        return math.radians(20.0) * np.sin(2 * np.pi * 0.5 * np.asarray(t, dtype=float))


def host_steal_ms() -> float | None:
    """CPU time stolen from this guest by its hypervisor since boot, all CPUs (None: not Linux)."""
    try:
        fields = Path("/proc/stat").read_text(encoding="ascii").split("\n", 1)[0].split()
        return int(fields[8]) * 1e3 / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def process_cpu_s(pid: int) -> float | None:
    """CPU time (user + system, all threads) the process ``pid`` has used so far (None: not Linux).

    Unlike wall-clock figures, other processes competing for the cores do not inflate it.
    """
    try:
        stat = Path(f"/proc/{pid}/stat").read_text(encoding="ascii")
        fields = stat.rsplit(")", 1)[1].split()  # after the command name, which may hold spaces
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def run(quick: bool) -> dict[str, float | int | None]:
    ticks = 500 if quick else 10_000
    tick_s = cycle_time_s(REQUEST)  # the ECU tick
    chunk_s = 10.0 if quick else 50.0  # several runs: each is one HIL_Run segment of the log
    n_runs = max(1, math.ceil(ticks * tick_s / chunk_s))
    with tempfile.TemporaryDirectory(prefix="brakehil-bench-") as tmp:
        loop = BusLoop("explicit", bus="udp", mode="realtime", record_dir=Path(tmp))
        with loop:
            assert loop.ecu is not None and loop.plant is not None
            ecu_pid, plant_pid = loop.ecu.proc.pid, loop.plant.proc.pid
            steal0, ecu0, plant0 = host_steal_ms(), process_cpu_s(ecu_pid), process_cpu_s(plant_pid)
            for _ in range(n_runs):
                loop.run(_Coast(ticks * tick_s / n_runs), v0_mps=80.0 / 3.6)
            steal1, ecu1, plant1 = host_steal_ms(), process_cpu_s(ecu_pid), process_cpu_s(plant_pid)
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
        "bus_udp_realtime_host_steal_ms": _diff(steal0, steal1),
        "bus_udp_realtime_ecu_cpu_ms_per_tick": _per(_diff(ecu0, ecu1), t["ticks"] / 1e3),
        "bus_udp_realtime_plant_cpu_s_per_sim_s": _per(_diff(plant0, plant1), t["ticks"] * 0.02),
    }


def _diff(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else b - a


def _per(x: float | None, n: float) -> float | None:
    return None if x is None or n <= 0 else round(x / n, 4)
