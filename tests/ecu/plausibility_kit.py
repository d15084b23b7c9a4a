"""In-process plant runs with the ECU node's own plausibility monitor watched.

:class:`Watched` records, at every tick, what the ECU node's monitor stepped on (the
decoded frames, offset-corrected, the node's speed estimate and its sideslip source:
the production set unless ecu/node.yaml says otherwise) and what it found: the false-alarm
margins are the ECU's, not a replica's. ``freeze_yaw_at_s`` holds the yaw-rate sensor's
output from that time on (the ``stuck`` fault: counter and CRC stay valid), and the
controller then acts on the frozen value, as the ECU would.

:func:`sensor_fault_run` injects a sensor fault where it arises, in what the plant's
sensors report (the frames then carry it with valid E2E), and reads the ECU node's
own reaction: the first tick with ESC_Fault_Plausibility after the onset.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ecu.node import FAULT_ORDER, plausibility_monitor
from ecu.nodeconfig import DEFAULT_PATH as ECU_CONFIG
from ecu.nodeconfig import NodeConfig
from ecu.plausibility import DEG, PlausibilityFlags, PlausibilityMonitor
from hil import controllers, settings
from hil.closedloop import InProcessLoop
from hil.r13h import swd_profile
from hil.testconfig import DEFAULT_PATH as TEST_CONFIG
from hil.testconfig import TestSettings
from plant.interface import Measurement
from plant.params import DEFAULT_PATH as PLANT_CONFIG
from plant.params import PlantParams

WHEELS = ("FL", "FR", "RL", "RR")
A_DEG = 24.5  # steering amplitude A of the plant's SUV (the fault campaign's value)
NODE = settings.load(NodeConfig, ECU_CONFIG)
TEST = settings.load(TestSettings, TEST_CONFIG)
PLANT = settings.load(PlantParams, PLANT_CONFIG)


def monitor(config: NodeConfig = NODE) -> PlausibilityMonitor:
    return plausibility_monitor(config)


@dataclass
class Tick:
    t_s: float
    flags: PlausibilityFlags
    v_mps: float
    yaw_rate_dps: float  # as decoded (frozen when the fault is on)
    ay_mps2: float
    swa_deg: float


class Watched:
    """The ECU node's own plausibility monitor, watched: every tick it steps on (the decoded
    frames, offset-corrected, with the node's speed estimate and sideslip source) is recorded
    with its findings."""

    def __init__(self, loop: InProcessLoop) -> None:
        self.ticks: list[Tick] = []
        node = loop.ecu
        period = node.config.period_s
        step, sensor_data = node.plausibility.step, node._sensor_data
        seen: dict[str, object] = {}

        def watched_step(**kw: object) -> PlausibilityFlags:
            seen.clear()
            seen.update(kw)
            return step(**kw)  # type: ignore[arg-type]

        def watched_sensor_data(tick: int, snap):  # type: ignore[no-untyped-def]
            out = sensor_data(tick, snap)
            flags = out[1]
            if flags is not None:
                if tick == 0:
                    self.ticks = []
                self.ticks.append(Tick(tick * period, flags, float(seen["v_mps"]),  # type: ignore[arg-type]
                                       float(seen["yaw_rate_dps"]), float(seen["ay_mps2"]),  # type: ignore[arg-type]
                                       float(seen["swa_deg"])))  # type: ignore[arg-type]
            return out

        node.plausibility.step = watched_step  # type: ignore[method-assign]
        node._sensor_data = watched_sensor_data  # type: ignore[method-assign]


class YawHold:
    """The yaw-rate sensor's output held at its value at ``from_s`` from then on (the ``stuck``
    fault: the frames keep a valid counter and CRC, and carry the same bits)."""

    def __init__(self, from_s: float) -> None:
        self.from_s = from_s
        self.value: float | None = None

    def __call__(self, m: Measurement, out: Measurement) -> Measurement:
        if m.t_s < self.from_s - 1e-9:
            return out
        if self.value is None:
            self.value = out.yaw_rate_radps
        return replace(out, yaw_rate_radps=self.value)


def inject(loop: InProcessLoop, fault: Callable[[Measurement, Measurement], Measurement]) -> None:
    """Apply ``fault(truth, reported) -> reported`` to what the plant's sensors report."""
    sensors = loop.plant.sensors
    measure = sensors.measure
    sensors.measure = lambda m: fault(m, measure(m))  # type: ignore[method-assign]


def watched_loop(controller: str, *, freeze_yaw_at_s: float | None = None) -> tuple[InProcessLoop, Watched]:
    """The in-process loop with ``controller`` and the ECU's monitor watched; ``freeze_yaw_at_s``
    holds the yaw-rate sensor from then on, and the controller acts on the frozen value, as the
    ECU would."""
    loop = InProcessLoop(PLANT, controllers.make_controller(controller), TEST.closed_loop)
    if freeze_yaw_at_s is not None:
        inject(loop, YawHold(freeze_yaw_at_s))
    return loop, Watched(loop)


def swd_run(controller: str, amplitude_A: float, direction: str, *, freeze_yaw_at_s: float | None = None):
    """One sine with dwell at ``amplitude_A`` x A; returns the watched ticks and the record."""
    loop, watched = watched_loop(controller, freeze_yaw_at_s=freeze_yaw_at_s)
    profile = swd_profile(TEST.swd, TEST.criteria, amplitude_A * A_DEG, direction)  # type: ignore[arg-type]
    ts = loop.run(profile, v0_mps=TEST.swd.speed_kph / 3.6)
    return watched.ticks, ts


def margins(ticks: list[Tick]) -> dict[str, float]:
    """How close a fault-free run came to each alarm (1.0 = at the threshold): the model check's
    nearest valid reference, the steering cross-check, the rate-of-change limits, and the longest
    bit-identical runs against the frozen checks' K."""
    worst = {"model_band_ratio": 0.0, "steering_band_ratio": 0.0, "rate_ratio": 0.0}
    disagree_run = longest = 0
    for t in ticks:
        f = t.flags
        if t.v_mps >= NODE.plausibility.min_speed_mps:  # rate limits count while the car moves
            worst["rate_ratio"] = max(worst["rate_ratio"], f.rate_ratio)
        if not math.isnan(f.steering_ratio):
            worst["steering_band_ratio"] = max(worst["steering_band_ratio"], f.steering_ratio)
        if math.isnan(f.model_ratio):
            continue
        worst["model_band_ratio"] = max(worst["model_band_ratio"], f.model_ratio)
        disagree_run = disagree_run + 1 if f.model_ratio > 1.0 else 0
        longest = max(longest, disagree_run)
    out = {**worst, "model_longest_disagreement": float(longest)}
    c = NODE.plausibility
    # the longest bit-identical run of each signal while moving with the others showing dynamics
    # (what the frozen check's K must stay above); evidence as in ecu/plausibility.py
    evidence = {
        "yaw_rate_dps": (("ay_mps2", c.activity_ay_mps2, 1.0), ("swa_deg", c.activity_swa_rad, DEG)),
        "ay_mps2": (("yaw_rate_dps", c.activity_yaw_rate_radps, DEG), ("swa_deg", c.activity_swa_rad, DEG)),
        "swa_deg": (("yaw_rate_dps", c.activity_yaw_rate_radps, DEG), ("ay_mps2", c.activity_ay_mps2, 1.0)),
    }
    for name, others in evidence.items():
        best = 0
        i = 0
        while i < len(ticks):
            j = i
            while j + 1 < len(ticks) and getattr(ticks[j + 1], name) == getattr(ticks[i], name):
                j += 1
            run = ticks[i : j + 1]
            moving = all(t.v_mps >= c.min_speed_mps for t in run)
            spans = [np.ptp([getattr(t, o) * f for t in run]) > thr for o, thr, f in others]
            dynamic = all(spans) if name == "swa_deg" else any(spans)
            if moving and dynamic:
                best = max(best, j - i + 1)
            i = j + 1
        out[f"longest_frozen_{name}"] = float(best)
    return out


def alarms(ticks: list[Tick]) -> int:
    return int(np.sum([t.flags.fault for t in ticks]))


# -- sensor faults at the sensor (the frames carry them with valid E2E, as a faulty sensor) -------
SENSOR_FAULTS: dict[str, Callable[[float, Measurement, np.random.Generator], Measurement]] = {
    # each: (time since onset, the sensed measurement, a generator) -> the faulty one
    "offset_5dps": lambda dt, m, g: replace(m, yaw_rate_radps=m.yaw_rate_radps + 5.0 * DEG),
    "drift_1dps_per_s": lambda dt, m, g: replace(m, yaw_rate_radps=m.yaw_rate_radps + 1.0 * DEG * dt),
    "gain_1.5": lambda dt, m, g: replace(m, yaw_rate_radps=1.5 * m.yaw_rate_radps),
    "noise_burst_5dps": lambda dt, m, g: replace(
        m, yaw_rate_radps=m.yaw_rate_radps + (5.0 * DEG * g.standard_normal() if dt < 0.5 else 0.0)
    ),
    "steering_offset_15deg": lambda dt, m, g: replace(m, swa_rad=m.swa_rad + 15.0 * DEG),
    "wheel_dropout_RL": lambda dt, m, g: replace(
        m, wheel_speed_radps=(m.wheel_speed_radps[0], m.wheel_speed_radps[1], 0.0, m.wheel_speed_radps[3])
    ),
}


@dataclass
class FaultRun:
    onset_s: float
    detected_s: float  # first tick with ESC_Fault_Plausibility at or after the onset (NaN: never)
    false_before: int  # plausibility-fault ticks before the onset
    checks: list[str]  # the checks that fired at the detection tick
    p_max_bar: float  # the largest request between the onset and the detection
    p_at_onset_bar: float  # the largest request of the last tick before the onset


def sensor_fault_run(
    fault: str | Callable[[float, Measurement, np.random.Generator], Measurement] | None,
    *,
    onset_s: float,
    amplitude_A: float = 3.0,
    direction: str = "left",
    controller: str = "implicit",
    stuck_yaw: bool = False,
) -> FaultRun:
    """One sine with dwell with the ECU node's own monitors (in-process loop, sensor errors on) and
    ``fault`` applied to what the sensors report from ``onset_s`` on (``stuck_yaw``: the yaw rate
    held at its value at the onset)."""
    loop = InProcessLoop(PLANT, controllers.make_controller(controller), TEST.closed_loop)
    fn = SENSOR_FAULTS[fault] if isinstance(fault, str) else fault
    rng = np.random.default_rng(7)
    hold = YawHold(onset_s) if stuck_yaw else None

    def faulty(m: Measurement, out: Measurement) -> Measurement:
        if m.t_s >= onset_s - 1e-9:
            if hold is not None:
                out = hold(m, out)
            if fn is not None:
                out = fn(m.t_s - onset_s, out, rng)
        return out

    inject(loop, faulty)
    watched = Watched(loop)
    profile = swd_profile(TEST.swd, TEST.criteria, amplitude_A * A_DEG, direction)  # type: ignore[arg-type]
    loop.run(profile, v0_mps=TEST.swd.speed_kph / 3.6)
    records = loop.ecu.records
    bit = 1 << FAULT_ORDER.index("ESC_Fault_Plausibility")
    hits = [r for r in records if r.faults & bit and r.t_s >= onset_s - 1e-9]
    before = sum(1 for r in records if r.faults & bit and r.t_s < onset_s - 1e-9)
    at_onset = max([max(r.p_req_bar) for r in records if r.t_s < onset_s - 1e-9][-1:], default=0.0)
    if not hits:
        return FaultRun(onset_s, math.nan, before, [], max(max(r.p_req_bar) for r in records), at_onset)
    first = hits[0]
    f = next(t.flags for t in watched.ticks if abs(t.t_s - first.t_s) < 1e-9)
    names = ("frozen_yaw_rate", "frozen_ay", "frozen_swa", "yaw_rate_model", "ay_model", "rate", "steering",
             "wheel_dropout", "offset", "heading")
    p_max = max((max(r.p_req_bar) for r in records if onset_s - 1e-9 <= r.t_s < first.t_s), default=0.0)
    return FaultRun(onset_s, first.t_s, before, [n for n in names if getattr(f, n)], p_max, at_onset)
