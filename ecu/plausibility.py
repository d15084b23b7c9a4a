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
series (tests/ecu/test_plausibility.py): 3 ticks for the yaw rate (K = 9), 3 for
ay (K = 10). A steering wheel held still while the car reacts is a legitimate
state (the dwell of a sine with dwell, ESC braking in a steady corner, 4.2 s in
the tail of an SWD), so its window is long (10 s): the steering check only
catches a sensor frozen through a long manoeuvre.

Model-based yaw rate. The yaw rate (offset-corrected) is compared with three
references, each used only where it is valid:

- the wheel-speed difference across an axle, rear ``(v_RR - v_RL) / track`` and
  front ``(v_FR - v_FL) / (track cos delta)`` (exact for free-rolling wheels at any
  sideslip, since both wheels of an axle share the lateral velocity): valid for an
  axle whose wheels are unbraked (actual pressure at most ``brake_free_bar``) while
  ``|ay| <= lift_ay_mps2``, front and rear (beyond, an inner wheel may lift and keep its
  spin, and the saturated tyres of a car sliding out slip under the wheels' drag: the passive
  SUV in the dwell at 5A, 0.93 g, reads 15 deg/s less yaw on its front wheels than it yaws);
- the kinematic yaw rate ``(ay cos beta - ax sin beta) / v - d beta / dt`` with a fresh optical
  sideslip measurement (exact at any slip), or ``ay / v`` without one, which is off
  by the sideslip rate: valid only in quasi-steady driving (yaw acceleration,
  ay jerk, steering rate and the estimator's sideslip rate over one tick below
  ``quiet_*`` for ``quiet_cycles`` ticks in a row: a car sliding back from a large
  sideslip yaws slowly while its sideslip changes fast);
- the linear single-track yaw rate for the steering angle and speed,
  ``v delta / (l (1 + K v^2))``: valid in quasi-steady driving in the steering's
  linear range (``|ay| <= linear_ay_mps2``) without brake intervention.

The yaw rate is implausible when there is at least one valid reference and it
disagrees with every valid one by more than the band
``yaw_tolerance_radps + yaw_tolerance_rel * |r|`` for N consecutive ticks; a tick
without any valid reference (the transient of a sine with dwell with both axles
braked) holds the count. Beyond ``model_max_sideslip_rad`` of sideslip (the
optical sensor's or the estimator's) the count is held as well.

Rate of change. Every signal (yaw rate, ax, ay, steering angle, each wheel speed)
is limited to a physical rate per tick; a faster change is limited (the
controller and the estimator get the limited value) and, while the car moves
faster than ``min_speed_mps``, counted; ``rate_fault_count`` limited ticks within
``rate_window_cycles`` are a fault (a noise burst, a jump).

Heading consistency. The yaw rate's integral must match the lateral kinematics'
over a whole manoeuvre, however transient: the acceleration normal to the velocity
is ``v (r + d beta / dt)``, so from one quasi-steady instant to the next
``integral of ((ay cos beta - ax sin beta) / v - r) dt`` equals the change of the
sideslip (the estimator's, or the sensor's, at both ends). An anchor is a tick in
quasi-steady driving (as for ``ay / v``) in the steering's linear range without
sliding; at each anchor the window since the previous one is judged and a new one
starts. The window's error must stay within ``heading_tolerance_rad +
heading_tolerance_rel * integral of |r| dt`` (the speed estimate's error, which
scales ay / v, grows with the yaw travel); a window longer than
``heading_max_window_s`` is not judged (the offsets' integral would dominate). This is
what sees a yaw-rate gain error: in a transient with both axles braked no
instantaneous reference is valid, but the heading the sensor integrates to is off
by the gain error times the yaw travel when the car settles.

Lateral acceleration: implausible beyond ``max_abs_ay_mps2`` (more than any tyre
can give), or, in quasi-steady driving up to ``lift_ay_mps2`` (as for ``ay / v``:
a car sliding at a steady rate has ``ay != v r``) with the yaw rate confirmed by a
wheel reference, off ``v r`` by more than ``ay_tolerance_mps2 + ay_tolerance_rel * |ay|``
(N ticks).

Steering cross-check. In quasi-steady, linear, unbraked driving the steering
angle must match the one the linear car needs for its yaw rate,
``ratio * r (l + K v^2) / v``, within ``steering_tolerance_rad +
steering_tolerance_rel * |that|`` (``steering_debounce_cycles`` ticks).

Wheel-speed dropout: an unbraked wheel below ``dropout_ratio`` of the speed
estimate for ``dropout_debounce_cycles`` ticks, while ``|ay| <= lift_ay_mps2`` (a
lifted inner wheel legitimately slows down). A wheel that fell below that share
while braked or while ``|ay| > lift_ay_mps2`` (a wheel locked by the brake, an
unloaded inner wheel) is given ``dropout_recovery_cycles`` instead before it
counts as a dropout: a locked wheel that lifted keeps its standstill until it
touches down again.

Offsets: a learnt yaw-rate or ay offset beyond the sensor's specification
(:class:`ecu.estimator.OffsetLearner`) is a fault.

Reaction (in the ECU node): a plausibility fault puts the ECU in degraded mode,
as a signal timeout does; ``plausible`` tells the node whether this tick counts
towards the M cycles of recovery, and :attr:`PlausibilityFlags.fault` stays set
until M consecutive plausible ticks have passed.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from ecu.estimator import Offsets
from ecu.interface import Quad
from ecu.nodeconfig import PlausibilityConfig

DEG = math.pi / 180.0


@dataclass(frozen=True, slots=True)
class PlausibilityFlags:
    """What the monitors found at one tick."""

    frozen_yaw_rate: bool
    frozen_ay: bool
    frozen_swa: bool
    yaw_rate_model: bool  # disagreeing with every valid reference for N ticks
    rate: bool  # rate_fault_count rate-limited ticks within the window
    ay_model: bool  # ay beyond the physical range, or against v r (yaw rate confirmed by the wheels)
    steering: bool  # steering angle against the yaw rate's
    wheel_dropout: bool
    offset: bool  # a learnt offset beyond the sensor's specification
    heading: bool  # the yaw rate's integral against the lateral kinematics' over the last window
    plausible: bool  # no check failing at this tick (counts towards recovery)
    fault: bool  # latched: set on any check, cleared after M consecutive plausible ticks
    residual_wheels_radps: float  # r - the nearer free-rolling axle's yaw rate; NaN: none / too slow
    residual_kinematic_radps: float  # r - the kinematic yaw rate; NaN below min_speed_mps
    accepted: Accepted  # the rate-limited signals (what the estimator and the controller get)
    # how close this tick came to each alarm (1.0 = at the threshold; NaN: not checked this tick)
    model_ratio: float  # the nearest valid reference's residual over the band
    steering_ratio: float  # the steering residual over its band
    rate_ratio: float  # the largest change over its limit (every signal, this tick)
    heading_ratio: float  # the window's heading error over its band (NaN: no window judged this tick)


@dataclass(frozen=True, slots=True)
class Accepted:
    """The signals after the rate-of-change limits (DBC units as decoded)."""

    yaw_rate_dps: float
    ay_mps2: float
    ax_mps2: float
    swa_deg: float
    wheel_speed_radps: Quad


class _Slew:
    """A signal limited to ``max_step`` per fresh value; ``step`` tells whether it had to limit."""

    def __init__(self, max_step: float) -> None:
        self.max_step = max_step
        self.value: float | None = None
        self.ratio = 0.0  # the last change over max_step

    def step(self, x: float) -> bool:
        self.ratio = 0.0
        if self.value is None:
            self.value = x
            return False
        d = x - self.value
        self.ratio = abs(d) / self.max_step
        if abs(d) <= self.max_step:
            self.value = x
            return False
        self.value += math.copysign(self.max_step, d)
        return True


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


@dataclass(slots=True)
class _HeadingWindow:
    """The heading consistency's accumulators since an anchor."""

    beta_rad: float  # the sideslip at the anchor
    error_rad: float = 0.0  # integral of (a_normal / v - r) dt
    travel_rad: float = 0.0  # integral of |r| dt
    span_s: float = 0.0
    slid: bool = False  # the car slid (beyond model_max_sideslip_rad) within the window


@dataclass(frozen=True, slots=True)
class _Tick:
    """One tick's accepted signals (SI, less the applied offsets) and driving state."""

    r: float  # yaw rate (rad/s)
    ay: float
    ax: float
    swa: float  # steering-wheel angle (rad)
    w: Quad  # wheel speeds (rad/s)
    p_act_bar: Quad
    v: float  # the speed estimate
    moving: bool  # v >= min_speed_mps
    quiet: bool  # quasi-steady for quiet_cycles ticks
    unbraked: bool  # no caliper above brake_free_bar
    beta: float | None  # the sideslip sensor's fresh value (None: none)
    beta_rate: float | None  # its rate over the last tick (None: unknown)
    sliding: bool  # a sideslip (sensor now or last tick, or estimator) beyond model_max_sideslip_rad
    inertial_fresh: bool
    steering_fresh: bool
    wheels_fresh: bool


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
        wheelbase_m: float = 2.67,
        understeer_s2pm2: float = 0.0,
    ) -> None:
        self.config = config
        self.track_m = track_m
        self.steering_ratio = steering_ratio
        self.period_s = period_s
        self.wheel_radius_m = wheel_radius_m
        self.recovery_cycles = recovery_cycles
        self.wheelbase_m = wheelbase_m
        self.understeer = understeer_s2pm2  # K of r = v delta / (l (1 + K v^2))
        self._yaw = _Frozen(2)  # evidence: ay, swa
        self._ay = _Frozen(2)  # evidence: yaw rate, swa
        self._swa = _Frozen(2)  # evidence: yaw rate, ay (both needed)
        self.reset()

    def reset(self) -> None:
        c, dt = self.config, self.period_s
        for f in (self._yaw, self._ay, self._swa):
            f.reset()
        self._disagree = 0
        self._steer_disagree = 0
        self._ay_disagree = 0
        self._dropout = [0, 0, 0, 0]
        self._slowed = [False, False, False, False]  # slow since it was braked or unloaded
        self._quiet = 0
        self._prev: tuple[float, float, float] | None = None  # corrected r (rad/s), ay, swa (rad): last tick
        self._beta_est_prev: float | None = None  # the estimator's sideslip one tick earlier
        self._beta_prev: float | None = None  # sideslip sensor at the previous tick (None: not fresh)
        self._slew_yaw = _Slew(c.max_yaw_accel_radps2 * dt / DEG)
        self._slew_ay = _Slew(c.max_ay_jerk_mps3 * dt)
        self._slew_ax = _Slew(c.max_ax_jerk_mps3 * dt)
        self._slew_swa = _Slew(c.max_swa_rate_radps * dt / DEG)
        self._slew_wheels = [_Slew(c.max_wheel_accel_radps2 * dt) for _ in range(4)]
        self._limited: deque[bool] = deque(maxlen=c.rate_window_cycles)
        self._window: _HeadingWindow | None = None  # since the last anchor (None: none yet)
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
        ax_mps2: float = 0.0,
        offsets: Offsets | None = None,
        beta_est_rad: float | None = None,
    ) -> PlausibilityFlags:
        """Decoded DBC values as received (deg/s, m/s^2, deg, rad/s, bar, the sideslip sensor's
        deg): the frozen check compares them exactly; ``v_mps`` is the ECU's speed estimate;
        ``offsets`` the learnt offsets (the model and steering checks use the yaw rate and ay
        less the applied offsets); ``beta_est_rad`` the estimator's sideslip at the last tick
        (with the sensor's, what tells a sliding car). A message that is not fresh this tick (lost, late) adds
        nothing: its timeout is the frame supervision's job."""
        moving = v_mps >= self.config.min_speed_mps
        frozen_yaw, frozen_ay, frozen_swa = self._frozen_checks(
            yaw_rate_dps,
            ay_mps2,
            swa_deg,
            moving=moving,
            inertial_fresh=inertial_fresh,
            steering_fresh=steering_fresh,
        )
        limited, rate, rate_ratio = self._rate_limits(
            yaw_rate_dps,
            ay_mps2,
            ax_mps2,
            swa_deg,
            wheel_speed_radps,
            moving=moving,
            inertial_fresh=inertial_fresh,
            steering_fresh=steering_fresh,
            wheels_fresh=wheels_fresh,
        )
        acc = self._accepted(yaw_rate_dps, ay_mps2, ax_mps2, swa_deg, wheel_speed_radps)
        t = self._tick(
            acc,
            offsets,
            p_act_bar=p_act_bar,
            beta_deg=beta_deg,
            beta_est_rad=beta_est_rad,
            v_mps=v_mps,
            moving=moving,
            inertial_fresh=inertial_fresh,
            steering_fresh=steering_fresh,
            wheels_fresh=wheels_fresh,
            sideslip_fresh=sideslip_fresh,
        )
        res_k, res_w, model_ratio, steering_ratio, steering = self._model_checks(t)
        model = self._disagree >= self.config.debounce_cycles
        ay_model = self._ay_disagree >= self.config.debounce_cycles
        heading_ratio = self._heading_check(t, beta_est_rad)
        heading = heading_ratio > 1.0
        dropout = self._wheel_dropout(t)
        offset = _offset_fault(offsets)

        frozen = frozen_yaw or frozen_ay or frozen_swa
        failing = frozen or model or ay_model or rate or steering or dropout or offset or heading
        pending = self._disagree or self._steer_disagree or self._ay_disagree or max(self._dropout) or limited
        plausible = not failing and not pending
        self._latch(failing=failing, plausible=plausible)
        return PlausibilityFlags(
            frozen_yaw_rate=frozen_yaw,
            frozen_ay=frozen_ay,
            frozen_swa=frozen_swa,
            yaw_rate_model=model,
            rate=rate,
            ay_model=ay_model,
            steering=steering,
            wheel_dropout=dropout,
            offset=offset,
            heading=heading,
            plausible=plausible,
            fault=self._fault,
            residual_wheels_radps=res_w,
            residual_kinematic_radps=res_k,
            accepted=acc,
            model_ratio=model_ratio,
            steering_ratio=steering_ratio,
            rate_ratio=rate_ratio,
            heading_ratio=heading_ratio,
        )

    def _frozen_checks(
        self, yaw: float, ay: float, swa: float, *, moving: bool, inertial_fresh: bool, steering_fresh: bool
    ) -> tuple[bool, bool, bool]:
        """Frozen value: each signal's run of bit-identical fresh values against the others' span
        over it; (yaw rate, ay, steering angle) frozen."""
        c = self.config
        if inertial_fresh:
            self._yaw.step(yaw, (ay, swa * DEG))
            self._ay.step(ay, (yaw * DEG, swa * DEG))
        if steering_fresh:
            self._swa.step(swa, (yaw * DEG, ay))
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
        return frozen_yaw, frozen_ay, frozen_swa

    def _rate_limits(
        self,
        yaw: float,
        ay: float,
        ax: float,
        swa: float,
        wheels: Quad,
        *,
        moving: bool,
        inertial_fresh: bool,
        steering_fresh: bool,
        wheels_fresh: bool,
    ) -> tuple[bool, bool, float]:
        """Rate of change: limit every fresh signal's step; (any limited this tick, the rate fault,
        the largest change over its limit)."""
        limited = False
        slews = (self._slew_yaw, self._slew_ay, self._slew_ax, self._slew_swa, *self._slew_wheels)
        for slew in slews:
            slew.ratio = 0.0
        if inertial_fresh:
            limited |= self._slew_yaw.step(yaw)
            limited |= self._slew_ay.step(ay)
            limited |= self._slew_ax.step(ax)
        if steering_fresh:
            limited |= self._slew_swa.step(swa)
        if wheels_fresh:
            for slew, wheel in zip(self._slew_wheels, wheels, strict=True):
                limited |= slew.step(wheel)
        self._limited.append(limited and moving)
        rate_ratio = max(slew.ratio for slew in slews)
        rate = sum(self._limited) >= self.config.rate_fault_count
        return limited, rate, rate_ratio

    def _tick(
        self,
        acc: Accepted,
        offsets: Offsets | None,
        *,
        p_act_bar: Quad,
        beta_deg: float,
        beta_est_rad: float | None,
        v_mps: float,
        moving: bool,
        inertial_fresh: bool,
        steering_fresh: bool,
        wheels_fresh: bool,
        sideslip_fresh: bool,
    ) -> _Tick:
        """The accepted signals in SI less the applied offsets, and the driving state the model
        checks depend on: quiet (quasi-steady) driving, the sideslip and its rate, sliding."""
        c, dt = self.config, self.period_s
        off_r = offsets.yaw_rate_applied_radps if offsets is not None else 0.0
        off_a = offsets.ay_applied_mps2 if offsets is not None else 0.0
        r = acc.yaw_rate_dps * DEG - off_r
        ay = acc.ay_mps2 - off_a
        swa = acc.swa_deg * DEG
        quiet_now = self._prev is not None and (
            abs(r - self._prev[0]) <= c.quiet_yaw_accel_radps2 * dt
            and abs(ay - self._prev[1]) <= c.quiet_ay_jerk_mps3 * dt
            and abs(swa - self._prev[2]) <= c.quiet_swa_rate_radps * dt
        )
        if beta_est_rad is not None and self._beta_est_prev is not None:
            quiet_now = quiet_now and abs(beta_est_rad - self._beta_est_prev) <= c.quiet_beta_rate_radps * dt
        self._beta_est_prev = beta_est_rad
        self._prev = (r, ay, swa)
        self._quiet = self._quiet + 1 if quiet_now else 0

        beta = beta_deg * DEG if sideslip_fresh and math.isfinite(beta_deg) else None
        beta_rate = None
        if beta is not None and self._beta_prev is not None:
            beta_rate = (beta - self._beta_prev) / self.period_s
        sliding = any(
            x is not None and abs(x) > c.model_max_sideslip_rad for x in (beta, self._beta_prev, beta_est_rad)
        )
        self._beta_prev = beta
        return _Tick(
            r=r,
            ay=ay,
            ax=acc.ax_mps2,
            swa=swa,
            w=acc.wheel_speed_radps,
            p_act_bar=p_act_bar,
            v=v_mps,
            moving=moving,
            quiet=self._quiet >= c.quiet_cycles,
            unbraked=max(p_act_bar) <= c.brake_free_bar,
            beta=beta,
            beta_rate=beta_rate,
            sliding=sliding,
            inertial_fresh=inertial_fresh,
            steering_fresh=steering_fresh,
            wheels_fresh=wheels_fresh,
        )

    def _model_checks(self, t: _Tick) -> tuple[float, float, float, float, bool]:
        """The model-based checks (yaw rate, ay, steering), only while moving without sliding (at
        standstill their counts restart, while sliding they hold); (kinematic and wheel residuals,
        model ratio, steering ratio: NaN where not checked; the steering fault)."""
        if t.moving and not t.sliding:
            res_k, res_w, band, model_ratio = self._yaw_rate_model(t)
            self._ay_model(t, res_w, band)
            steering_ratio = self._steering_check(t)
            return res_k, res_w, model_ratio, steering_ratio, (
                self._steer_disagree >= self.config.steering_debounce_cycles
            )
        if not t.moving:
            self._disagree = self._steer_disagree = self._ay_disagree = 0
        return math.nan, math.nan, math.nan, math.nan, False

    def _linear(self, t: _Tick) -> bool:
        """Quasi-steady driving in the steering's linear range without brake intervention."""
        return t.quiet and abs(t.ay) <= self.config.linear_ay_mps2 and t.unbraked

    def _l_eff(self, v: float) -> float:
        """The effective wheelbase l (1 + K v^2) of the linear single-track yaw rate."""
        return self.wheelbase_m * (1.0 + self.understeer * v * v)

    def _yaw_rate_model(self, t: _Tick) -> tuple[float, float, float, float]:
        """Model-based yaw rate: r against every valid reference (count the ticks it disagrees with
        all of them); (kinematic residual, wheel residual, band, nearest residual over the band)."""
        c = self.config
        res_k = t.r - _kinematic_yaw_rate(t.ay, t.ax, t.v, t.beta, t.beta_rate)
        res_w = self._wheel_residual(t.r, t.swa, t.w, t.p_act_bar, t.v, t.ay)
        delta = t.swa / self.steering_ratio
        residuals = [res_w]
        if (t.quiet and abs(t.ay) <= c.lift_ay_mps2) or t.beta_rate is not None:
            residuals.append(res_k)
        if self._linear(t):
            residuals.append(t.r - t.v * delta / self._l_eff(t.v))
        valid = [abs(x) for x in residuals if not math.isnan(x)]
        band = c.yaw_tolerance_radps + c.yaw_tolerance_rel * abs(t.r)
        model_ratio = math.nan
        if valid:
            model_ratio = min(valid) / band
        if valid and (t.inertial_fresh or t.wheels_fresh):
            if min(valid) > band:
                self._disagree += 1
            else:
                self._disagree = 0
        return res_k, res_w, band, model_ratio

    def _ay_model(self, t: _Tick, res_w: float, band: float) -> None:
        """Lateral acceleration: within the physical range, and where the wheels confirm the yaw rate
        in quasi-steady driving, ay = v r (+ the sideslip rate, small there)."""
        c = self.config
        ay_off = abs(t.ay) > c.max_abs_ay_mps2
        if t.quiet and abs(t.ay) <= c.lift_ay_mps2 and not math.isnan(res_w) and abs(res_w) <= band:
            ay_off |= abs(t.ay - t.v * t.r) > c.ay_tolerance_mps2 + c.ay_tolerance_rel * abs(t.ay)
        if t.inertial_fresh:
            self._ay_disagree = self._ay_disagree + 1 if ay_off else 0

    def _steering_check(self, t: _Tick) -> float:
        """Steering cross-check in linear driving: the steering angle against the one the linear car
        needs for its yaw rate; its residual over the band (NaN: not checked this tick)."""
        c = self.config
        if not (self._linear(t) and (t.inertial_fresh or t.steering_fresh)):
            return math.nan
        needed = self.steering_ratio * t.r * self._l_eff(t.v) / t.v
        steer_band = c.steering_tolerance_rad + c.steering_tolerance_rel * abs(needed)
        steering_ratio = abs(t.swa - needed) / steer_band
        off = steering_ratio > 1.0
        self._steer_disagree = self._steer_disagree + 1 if off else 0
        return steering_ratio

    def _wheel_dropout(self, t: _Tick) -> bool:
        """Wheel-speed dropout: an unbraked, loaded wheel far below the speed estimate for the
        debounce (a wheel that slowed while braked or unloaded: for the recovery count)."""
        c = self.config
        if t.wheels_fresh:
            for i in range(4):
                slow = t.moving and t.w[i] * self.wheel_radius_m < c.dropout_ratio * t.v
                free = t.p_act_bar[i] <= c.brake_free_bar and abs(t.ay) <= c.lift_ay_mps2
                self._slowed[i] = slow and (self._slowed[i] or not free)
                self._dropout[i] = self._dropout[i] + 1 if slow and free else 0
        return any(
            n >= (c.dropout_recovery_cycles if slowed else c.dropout_debounce_cycles)
            for n, slowed in zip(self._dropout, self._slowed, strict=True)
        )

    def _latch(self, *, failing: bool, plausible: bool) -> None:
        """The latched fault: set by any failing check, cleared after M consecutive plausible ticks."""
        if failing:
            self.events += not self._fault
            self._fault, self._plausible_run = True, 0
        elif self._fault:
            self._plausible_run = self._plausible_run + 1 if plausible else 0
            self._fault = self._plausible_run < self.recovery_cycles

    def _heading_check(self, t: _Tick, beta_est_rad: float | None) -> float:
        """Heading consistency: an anchor in quiet, linear driving without sliding; the sideslip
        sensor's, or else the estimator's, sideslip at the window's ends."""
        return self._heading(
            moving=t.moving,
            anchor=t.moving and t.quiet and not t.sliding and abs(t.ay) <= self.config.linear_ay_mps2,
            sliding=t.sliding,
            r=t.r,
            ay=t.ay,
            ax=t.ax,
            v=t.v,
            beta=t.beta if t.beta is not None else beta_est_rad,
            fresh=t.inertial_fresh,
        )

    def _heading(
        self,
        *,
        moving: bool,
        anchor: bool,
        sliding: bool,
        r: float,
        ay: float,
        ax: float,
        v: float,
        beta: float | None,
        fresh: bool,
    ) -> float:
        """Integrate the window; at an anchor judge it (its error over the band) and start the next.
        A window in which the car slid is not judged (the speed estimate and the sideslip lose
        their accuracy there, as for the instantaneous references)."""
        c, dt = self.config, self.period_s
        if not moving:
            self._window = None
            return math.nan
        b = beta if beta is not None and math.isfinite(beta) else 0.0
        w = self._window
        if w is not None and fresh:
            w.error_rad += ((ay * math.cos(b) - ax * math.sin(b)) / v - r) * dt
            w.travel_rad += abs(r) * dt
            w.span_s += dt
            w.slid |= sliding
        ratio = math.nan
        if w is not None and w.span_s > c.heading_max_window_s:
            self._window = w = None  # too long to judge: wait for the next anchor
        if anchor:
            if w is not None and w.span_s > 0.0 and not w.slid:
                band = c.heading_tolerance_rad + c.heading_tolerance_rel * w.travel_rad
                ratio = abs(w.error_rad - (b - w.beta_rad)) / band
            self._window = _HeadingWindow(beta_rad=b)
        return ratio

    def _accepted(self, yaw: float, ay: float, ax: float, swa: float, wheels: Quad) -> Accepted:
        def val(slew: _Slew, raw: float) -> float:
            return raw if slew.value is None else slew.value

        return Accepted(
            yaw_rate_dps=val(self._slew_yaw, yaw),
            ay_mps2=val(self._slew_ay, ay),
            ax_mps2=val(self._slew_ax, ax),
            swa_deg=val(self._slew_swa, swa),
            wheel_speed_radps=tuple(val(s, x) for s, x in zip(self._slew_wheels, wheels, strict=True)),  # type: ignore[arg-type]
        )

    def _wheel_residual(self, r: float, swa: float, w: Quad, p_act_bar: Quad, v: float, ay: float) -> float:
        """r minus the yaw rate of the free-rolling axle nearer to it; NaN when both axles brake or
        the free axle's mean wheel speed is off the speed estimate (a lifted wheel slowing down)."""
        rw, t, c = self.wheel_radius_m, self.track_m, self.config
        free, tol = c.brake_free_bar, c.axle_speed_tolerance_rel * v

        def usable(i: int, j: int) -> bool:
            rolling = abs(0.5 * (w[i] + w[j]) * rw - v) <= tol
            return p_act_bar[i] <= free and p_act_bar[j] <= free and rolling

        out = math.nan
        if abs(ay) > c.lift_ay_mps2:
            return out
        if usable(2, 3):
            out = r - (w[3] - w[2]) * rw / t
        if usable(0, 1):
            front = r - (w[1] - w[0]) * rw / (t * math.cos(swa / self.steering_ratio))
            out = front if math.isnan(out) or abs(front) < abs(out) else out
        return out


def _offset_fault(offsets: Offsets | None) -> bool:
    """A learnt offset beyond the sensor's specification: the learner's estimate is not applied."""
    return offsets is not None and (
        offsets.yaw_rate_estimate_radps != offsets.yaw_rate_applied_radps
        or offsets.ay_estimate_mps2 != offsets.ay_applied_mps2
    )


def _kinematic_yaw_rate(ay: float, ax: float, v: float, beta: float | None, beta_rate: float | None) -> float:
    """r = (ay cos beta - ax sin beta) / v - d beta / dt (the acceleration normal to the CG's
    velocity is v (r + d beta / dt)); ay / v without the sideslip."""
    if beta is None or beta_rate is None:
        return ay / v
    return (ay * math.cos(beta) - ax * math.sin(beta)) / v - beta_rate
