"""In-process plant runs with the plausibility monitor watching what the ECU would receive.

:class:`Watched` wraps a controller block: at every tick the plant's signals are
encoded into the DBC frames the plant node sends and decoded again (so the
monitor sees exactly the bus's quantisation, bit for bit), the ECU's speed
estimate is formed from the decoded wheel speeds, and the monitor steps on them
before the controller does. ``freeze_yaw_at_s`` freezes the decoded yaw rate
from that time on (the ``stuck`` fault: counter and CRC would still be valid),
and the controller then acts on the frozen value, as the ECU would.

:func:`sensor_fault_run` injects a sensor fault where it arises, in what the plant's
sensors report (the frames then carry it with valid E2E), and reads the ECU node's
own reaction: the first tick with ESC_Fault_Plausibility after the onset.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from dbc.codec import Codec
from ecu.estimator import Estimator
from ecu.interface import BrakeRequest, Controller, SensorData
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
    """A controller block behind the bus's quantisation, with the monitor stepping first."""

    def __init__(
        self, inner: Controller, mon: PlausibilityMonitor, *, freeze_yaw_at_s: float | None = None
    ) -> None:
        self.inner = inner
        self.period_s = inner.period_s
        self.monitor = mon
        self.freeze_yaw_at_s = freeze_yaw_at_s
        self.codec = Codec()
        self.estimator = Estimator(NODE.estimator, NODE.period_s)
        self.ticks: list[Tick] = []
        self._frozen: float | None = None

    def reset(self) -> None:
        """The ECU resets its controller at a run's start and again when it leaves degraded mode;
        the watching side (monitor, record) starts afresh only with a new run (its tick at t = 0)."""
        self.inner.reset()

    def _new_run(self) -> None:
        self.monitor.reset()
        self.codec.reset_counters()
        self.estimator.reset()
        self.ticks = []
        self._frozen = None

    def _bus(self, name: str, values: dict[str, float]) -> dict[str, float]:
        return self.codec.decode(self.codec.encode(name, values, saturate=True)).signals

    def step(self, s: SensorData) -> BrakeRequest:
        if s.t_s == 0.0:
            self._new_run()
        radius = PLANT.wheels.radius_m
        st = self._bus("VEH_Steering", {"VEH_SWA": s.swa_rad / DEG, "VEH_SWA_Rate": 0.0})
        ine = self._bus(
            "VEH_Inertial",
            {"VEH_YawRate": s.yaw_rate_radps / DEG, "VEH_Ay": s.ay_mps2, "VEH_Ax": s.ax_mps2},
        )
        ws = self._bus(
            "VEH_WheelSpeeds",
            {f"VEH_WheelSpeed_{w}": v / radius for w, v in zip(WHEELS, s.wheel_speed_mps, strict=True)},
        )
        yaw = ine["VEH_YawRate"]
        if self.freeze_yaw_at_s is not None and s.t_s >= self.freeze_yaw_at_s - 1e-9:
            self._frozen = yaw if self._frozen is None else self._frozen
            yaw = self._frozen
        wheel = tuple(ws[f"VEH_WheelSpeed_{w}"] for w in WHEELS)
        v, _ = self.estimator.speed(wheel, yaw * DEG)  # type: ignore[arg-type]
        flags = self.monitor.step(
            yaw_rate_dps=yaw,
            ay_mps2=ine["VEH_Ay"],
            swa_deg=st["VEH_SWA"],
            wheel_speed_radps=wheel,  # type: ignore[arg-type]
            p_act_bar=tuple(round(p, 1) for p in s.p_act_bar),  # type: ignore[arg-type]
            beta_deg=round((s.beta_rad or 0.0) / DEG, 2),
            v_mps=v,
            inertial_fresh=True,
            steering_fresh=True,
            wheels_fresh=True,
            sideslip_fresh=True,
        )
        self.ticks.append(Tick(s.t_s, flags, v, yaw, ine["VEH_Ay"], st["VEH_SWA"]))
        return self.inner.step(replace(s, yaw_rate_radps=yaw * DEG))


def swd_run(controller: str, amplitude_A: float, direction: str, *, freeze_yaw_at_s: float | None = None):
    """One sine with dwell at ``amplitude_A`` x A; returns the watched ticks and the record."""
    watched = Watched(controllers.make_controller(controller), monitor(), freeze_yaw_at_s=freeze_yaw_at_s)
    loop = InProcessLoop(PLANT, watched, TEST.closed_loop)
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
    sensors = loop.plant.sensors
    measure = sensors.measure
    rng = np.random.default_rng(7)
    held: list[float] = []

    def faulty(m: Measurement) -> Measurement:
        out = measure(m)
        if m.t_s >= onset_s - 1e-9:
            if stuck_yaw:
                held.append(held[0] if held else out.yaw_rate_radps)
                out = replace(out, yaw_rate_radps=held[0])
            if fn is not None:
                out = fn(m.t_s - onset_s, out, rng)
        return out

    sensors.measure = faulty  # type: ignore[method-assign]
    mon = loop.ecu.plausibility
    step = mon.step
    flags: list[PlausibilityFlags] = []

    def watched(**kw: object) -> PlausibilityFlags:
        f = step(**kw)  # type: ignore[arg-type]
        flags.append(f)
        return f

    mon.step = watched  # type: ignore[method-assign]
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
    f = flags[records.index(first) - (len(records) - len(flags))]
    names = ("frozen_yaw_rate", "frozen_ay", "frozen_swa", "yaw_rate_model", "ay_model", "rate", "steering",
             "wheel_dropout", "offset", "heading")
    p_max = max((max(r.p_req_bar) for r in records if onset_s - 1e-9 <= r.t_s < first.t_s), default=0.0)
    return FaultRun(onset_s, first.t_s, before, [n for n in names if getattr(f, n)], p_max, at_onset)
