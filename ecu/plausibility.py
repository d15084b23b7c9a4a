"""Sensor plausibility monitors: sensor values that the E2E protection cannot vouch for.

E2E profile 2 protects the transport (CRC, counter), not the value: a sensor
whose output freezes while its bus interface keeps sending passes every frame
check. Two monitors catch it, fed every ECU tick with the decoded signals:

Frozen value (yaw rate, ay, steering-wheel angle). A real sensor's output moves
with the car: the yaw rate at 0.01 deg/s and ay at 0.001 m/s^2 resolution change
by at least one step from one 20 ms tick to the next whenever the car manoeuvres
(a yaw rate swinging +-20 deg/s at 0.7 Hz passes a whole step in well under a
millisecond except at its extrema, where it stays within one step for a few ms
only). A signal is flagged when its decoded value stays identical, bit for bit,
over K consecutive ticks that brought a fresh frame of its message (the ECU takes
the latest 10 ms frame every 20 ms), while the car moves faster than
``min_speed_mps`` AND an independent signal spans more than its activity
threshold over the same ticks: ay or the steering angle for the yaw rate, the yaw
rate or the steering angle for ay, the yaw rate AND ay for the steering angle.
Without dynamics in the others (straight driving, steady cornering) a constant
value is legitimate and nothing is flagged. The false-alarm margin is K against
the longest bit-identical run seen while the others moved, over the sine-with-dwell
series (tests/ecu/test_plausibility.py): 2 ticks for the yaw rate (K = 6), 5 for
ay (K = 10). A steering wheel held still while the car reacts is a legitimate
state (the dwell of a sine with dwell, ESC braking in a steady corner, 4.2 s in
the tail of an SWD), so its window is long (10 s): the steering check only
catches a sensor frozen through a long manoeuvre.

Model-based yaw rate. References, each good where another is weak: the wheel-speed
difference across an axle, rear ``(v_RR - v_RL) / track`` and front
``(v_FR - v_FL) / (track cos delta)`` (exact for free-rolling wheels at any
sideslip, since both wheels of an axle share the lateral velocity; an axle with
a braked wheel (actual pressure above ``brake_free_bar``) gives no reference,
and a wheel that lifts off and keeps its spin, as the SUV's inner rear wheel
does at the limit, makes one wrong), and the kinematic yaw rate
``ay / (v cos beta) - d beta / dt`` from the optical sideslip sensor (exact at any
slip; ``ay / v`` alone when no sideslip measurement is fresh, which is off by the
sideslip rate in transients). The yaw rate is implausible when it disagrees with
EVERY available reference by more than the band
``yaw_tolerance_radps + yaw_tolerance_rel * |r|`` for N consecutive ticks. Beyond
``model_max_sideslip_rad`` (a car sliding sideways: wheel speeds and the speed
estimate lose their meaning, the neglected ``v' tan beta`` grows), at this tick or
the previous one (the sideslip rate spans both), the model check holds its count;
the frozen-value check still runs.

Reaction (in the ECU node): a plausibility fault puts the ECU in degraded mode,
as a signal timeout does; ``plausible`` tells the node whether this tick counts
towards the M cycles of recovery, and :attr:`PlausibilityFlags.fault` stays set
until M consecutive plausible ticks have passed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ecu.interface import Quad
from ecu.nodeconfig import PlausibilityConfig

DEG = math.pi / 180.0


@dataclass(frozen=True, slots=True)
class PlausibilityFlags:
    """What the monitors found at one tick."""

    frozen_yaw_rate: bool
    frozen_ay: bool
    frozen_swa: bool
    yaw_rate_model: bool  # disagreeing with every available reference for N ticks
    plausible: bool  # no check failing at this tick (counts towards recovery)
    fault: bool  # latched: set on any check, cleared after M consecutive plausible ticks
    residual_wheels_radps: float  # r - the nearer free-rolling axle's yaw rate; NaN: none / too slow
    residual_kinematic_radps: float  # r - (ay / (v cos beta) - beta rate); NaN below min_speed_mps


class _Frozen:
    """Consecutive bit-identical fresh values of one signal, and the others' span meanwhile."""

    def __init__(self, n_evidence: int) -> None:
        self.n_evidence = n_evidence
        self.reset()

    def reset(self) -> None:
        self.value: float | None = None
        self.count = 0
        self.lo = [math.inf] * self.n_evidence
        self.hi = [-math.inf] * self.n_evidence

    def step(self, value: float, evidence: tuple[float, ...]) -> None:
        if value != self.value:  # a change (or the first frame) starts a new window
            self.value, self.count = value, 1
            self.lo, self.hi = list(evidence), list(evidence)
            return
        self.count += 1
        for i, e in enumerate(evidence):
            self.lo[i], self.hi[i] = min(self.lo[i], e), max(self.hi[i], e)

    def span(self, i: int) -> float:
        return self.hi[i] - self.lo[i] if self.count else 0.0


class PlausibilityMonitor:
    """``step(...)`` once per ECU tick with the latest decoded signals and which are fresh."""

    def __init__(
        self,
        config: PlausibilityConfig,
        *,
        track_m: float,
        wheel_radius_m: float,
        steering_ratio: float,
        period_s: float,
        recovery_cycles: int,
    ) -> None:
        self.config = config
        self.track_m = track_m
        self.steering_ratio = steering_ratio
        self.period_s = period_s
        self.wheel_radius_m = wheel_radius_m
        self.recovery_cycles = recovery_cycles
        self._yaw = _Frozen(2)  # evidence: ay, swa
        self._ay = _Frozen(2)  # evidence: yaw rate, swa
        self._swa = _Frozen(2)  # evidence: yaw rate, ay (both needed)
        self.reset()

    def reset(self) -> None:
        for f in (self._yaw, self._ay, self._swa):
            f.reset()
        self._disagree = 0
        self._beta_prev: float | None = None  # sideslip sensor at the previous tick (None: not fresh)
        self._plausible_run = 0
        self._fault = False
        self.events = 0  # faults raised since the reset (for the run report)

    def step(
        self,
        *,
        yaw_rate_dps: float,
        ay_mps2: float,
        swa_deg: float,
        wheel_speed_radps: Quad,
        p_act_bar: Quad,
        beta_deg: float,
        v_mps: float,
        inertial_fresh: bool,
        steering_fresh: bool,
        wheels_fresh: bool,
        sideslip_fresh: bool,
    ) -> PlausibilityFlags:
        """Decoded DBC values as received (deg/s, m/s^2, deg, rad/s, bar, the sideslip sensor's
        deg): the frozen check compares them exactly; ``v_mps`` is the ECU's speed estimate. A
        message that is not fresh this tick (lost, late) adds nothing: its timeout is the frame
        supervision's job."""
        c = self.config
        moving = v_mps >= c.min_speed_mps
        r = yaw_rate_dps * DEG
        swa = swa_deg * DEG
        if inertial_fresh:
            self._yaw.step(yaw_rate_dps, (ay_mps2, swa))
            self._ay.step(ay_mps2, (r, swa))
        if steering_fresh:
            self._swa.step(swa_deg, (r, ay_mps2))
        frozen_yaw = (
            moving
            and self._yaw.count >= c.frozen_yaw_rate_frames
            and (self._yaw.span(0) > c.activity_ay_mps2 or self._yaw.span(1) > c.activity_swa_rad)
        )
        frozen_ay = (
            moving
            and self._ay.count >= c.frozen_ay_frames
            and (self._ay.span(0) > c.activity_yaw_rate_radps or self._ay.span(1) > c.activity_swa_rad)
        )
        frozen_swa = (
            moving
            and self._swa.count >= c.frozen_swa_frames
            and self._swa.span(0) > c.activity_yaw_rate_radps
            and self._swa.span(1) > c.activity_ay_mps2
        )

        beta = beta_deg * DEG if sideslip_fresh and math.isfinite(beta_deg) else None
        beta_rate = None
        if beta is not None and self._beta_prev is not None:
            beta_rate = (beta - self._beta_prev) / self.period_s
        sliding = any(x is not None and abs(x) > c.model_max_sideslip_rad for x in (beta, self._beta_prev))
        self._beta_prev = beta
        res_w = res_k = math.nan
        if moving and not sliding:
            res_k = r - _kinematic_yaw_rate(ay_mps2, v_mps, beta, beta_rate)
            res_w = self._wheel_residual(r, swa, wheel_speed_radps, p_act_bar)
            band = c.yaw_tolerance_radps + c.yaw_tolerance_rel * abs(r)
            if inertial_fresh or wheels_fresh:
                disagree = abs(res_k) > band and (math.isnan(res_w) or abs(res_w) > band)
                self._disagree = self._disagree + 1 if disagree else 0
        elif not moving:
            self._disagree = 0
        model = self._disagree >= c.debounce_cycles

        failing = frozen_yaw or frozen_ay or frozen_swa or model
        plausible = not failing and self._disagree == 0
        if failing:
            self.events += not self._fault
            self._fault, self._plausible_run = True, 0
        elif self._fault:
            self._plausible_run = self._plausible_run + 1 if plausible else 0
            self._fault = self._plausible_run < self.recovery_cycles
        return PlausibilityFlags(
            frozen_yaw_rate=frozen_yaw,
            frozen_ay=frozen_ay,
            frozen_swa=frozen_swa,
            yaw_rate_model=model,
            plausible=plausible,
            fault=self._fault,
            residual_wheels_radps=res_w,
            residual_kinematic_radps=res_k,
        )

    def _wheel_residual(self, r: float, swa: float, w: Quad, p_act_bar: Quad) -> float:
        """r minus the yaw rate of the free-rolling axle nearer to it; NaN when both axles brake."""
        rw, t, free = self.wheel_radius_m, self.track_m, self.config.brake_free_bar
        out = math.nan
        if p_act_bar[2] <= free and p_act_bar[3] <= free:
            out = r - (w[3] - w[2]) * rw / t
        if p_act_bar[0] <= free and p_act_bar[1] <= free:
            front = r - (w[1] - w[0]) * rw / (t * math.cos(swa / self.steering_ratio))
            out = front if math.isnan(out) or abs(front) < abs(out) else out
        return out


def _kinematic_yaw_rate(ay: float, v: float, beta: float | None, beta_rate: float | None) -> float:
    """r = ay / (v cos beta) - d beta / dt (the lateral kinematics at the CG, v' tan beta neglected)."""
    if beta is None or beta_rate is None:
        return ay / v
    return ay / (v * math.cos(beta)) - beta_rate
