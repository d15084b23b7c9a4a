"""On-line road-friction estimation in the ECU from the signals it has.

The estimate ``mu`` is the road's peak friction in the controller's convention
(``tyre.mu_lateral`` of ``ecu/controller.yaml``: 1.0 = dry asphalt). Three sources,
each a statement about the road that the measured signals support:

- **Utilised friction** (a lower bound, always): the tyres deliver the acceleration
  ``hypot(ax, ay)`` of the car, so the road offers at least ``hypot(ax, ay) / g``
  (low-pass filtered over ``accel_filter_s``: gyro and accelerometer noise must not
  raise the bound). ``mu`` never sits below it.
- **Saturated tyres** (lateral, any speed above ``min_speed_mps``): the car delivers
  less lateral acceleration than the linear single-track model asks for at the
  measured speed and road-wheel angle (``|ay| < saturation_ratio * |ay_linear|``
  while ``|ay|`` is at least ``plateau_share`` of its highest over the last
  ``plateau_window_s``: the front axle is at its limit; a car whose ``|ay|`` falls
  behind an unwinding steer lags the model without any tyre at its limit), or its
  sideslip grows (``|ay / v - r| > sideslip_rate_radps``: the rear axle is). The
  tyres then deliver nearly their peak, so ``mu`` moves to ``utilised / peak_share`` with the time constant
  ``tau_saturated_s``, downwards or upwards.
- **Slipping braked wheels**: a wheel whose brake pressure exceeds
  ``min_pressure_bar`` and whose longitudinal slip exceeds ``slip_threshold`` is at
  or past its peak. The road's force on the slipping wheels is the car's ``m |ax|``
  less the rolling wheels' forces (brake torque ``p * gain`` less ``I dw/dt``, over
  ``r``); over their load (static plus the load transfer of ``ax`` and ``ay``) it is
  the friction on their side of the car. Each side keeps its own value (a split-mu
  road), and the vehicle's estimate takes the mean of the two sides, or the one side
  that has one. Only in straight braking (``|ay|`` and ``|r| v`` at most
  ``straight_ay_mps2`` for ``straight_hold_s``): in a turn the lateral forces add to the
  deceleration, and a steering reversal passes through ``ay = 0`` with the tyres' lateral
  forces at their peak (front against rear: the yaw moment that turns the car round).

**Fallback when nothing excites the tyres.** The estimate starts at ``nominal_mu``
(dry: an ESC that assumed a low friction would intervene in ordinary driving on a
dry road). After the last excitation the estimate is held for ``hold_s``, then
relaxes towards ``nominal_mu`` with the time constant ``relax_tau_s`` (the car may
have left the low-friction patch; a new saturation sets it again within a few
ticks). ``confidence`` is 1 at an excitation and decays as ``exp(-t / hold_s)``;
it is 0 until the first excitation.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from ecu.config import ControllerConfig
from ecu.estimator import GRAVITY_MPS2
from ecu.interface import BrakeRequest, Controller, SensorData
from ecu.nodeconfig import EstimatorConfig, FrictionConfig

PEAK_RISE = 1.03  # a saturation's highest utilised friction "rises" when it grows by more than 3 % in a tick


@dataclass(frozen=True, slots=True)
class FrictionEstimate:
    mu: float  # the vehicle's road friction (controller convention, 1.0 = dry)
    mu_side: tuple[float, float]  # left, right: from slipping braked wheels (NaN: none yet)
    utilised: float  # hypot(ax, ay) / g, filtered: a lower bound of mu
    confidence: float  # 1 at an excitation, decaying with hold_s; 0 before the first
    source: str  # what set mu at this tick: "nominal", "utilised", "lateral", "brake", "hold", "relax"


@dataclass(frozen=True)
class VehicleGeometry:
    """What the estimator needs of the vehicle (the ECU's own calibration)."""

    mass_kg: float
    lf_m: float
    lr_m: float
    track_m: float
    yaw_inertia_kgm2: float
    wheel_radius_m: float
    steering_ratio: float

    @classmethod
    def of(cls, estimator: EstimatorConfig, yaw_inertia_kgm2: float) -> VehicleGeometry:
        """The ECU's vehicle data: its estimator's calibration and the controller's yaw inertia."""
        e = estimator
        return cls(e.mass_kg, e.lf_m, e.lr_m, e.track_m, yaw_inertia_kgm2, e.wheel_radius_m, e.steering_ratio)


class FrictionEstimator:
    """``step(sensors)`` once per ECU tick with the tick's inputs (SensorData)."""

    def __init__(self, config: FrictionConfig, vehicle: VehicleGeometry, period_s: float) -> None:
        self.config, self.vehicle, self.period_s = config, vehicle, period_s
        self.reset()

    def reset(self) -> None:
        self._mu = self.config.nominal_mu
        self._utilised = 0.0
        self._side = [math.nan, math.nan]
        self._since_excited = math.inf
        self._wheel_prev: tuple[float, ...] | None = None
        self._vy = self._r = 0.0  # the linear single-track model's state
        self._straight_s = 0.0  # how long the car has been driving straight
        self._departed = 0
        self._episode_peak = 0.0  # the highest utilised friction of the saturation under way
        self._peak_age = 0  # ticks since it last rose
        window = max(1, round(self.config.plateau_window_s / self.period_s))
        self._ay_recent: deque[float] = deque(maxlen=window)  # |ay| of the last plateau_window_s

    def step(self, s: SensorData) -> FrictionEstimate:
        c, dt = self.config, self.period_s
        a = math.hypot(s.ax_mps2, s.ay_mps2) / GRAVITY_MPS2
        self._utilised += (a - self._utilised) * min(dt / c.accel_filter_s, 1.0)
        utilised = self._utilised
        source = "hold"
        excited = False
        if s.v_mps >= c.min_speed_mps:
            q = self._linear_ratio(s)
            self._departed = self._departed + 1 if q < c.saturation_ratio else 0
            straight = (
                abs(s.ay_mps2) <= c.straight_ay_mps2 and abs(s.yaw_rate_radps) * s.v_mps <= c.straight_ay_mps2
            )
            self._straight_s = self._straight_s + dt if straight else 0.0
            braked = self._straight_s >= c.straight_hold_s - 1e-9 and self._braked_wheels(s)
            if braked:
                excited, source = True, "brake"
                self._mu = max(self._side_mean(), utilised)  # a slipping wheel measures its friction
            elif self._departed >= c.debounce_ticks:
                excited, source = True, "lateral"
                if utilised > PEAK_RISE * self._episode_peak:
                    self._episode_peak, self._peak_age = max(self._episode_peak, utilised), 0
                else:
                    self._peak_age += 1
                target = self._episode_peak / c.peak_share
                # lowered only once the saturated car's force has stopped rising (a plateau of
                # debounce_ticks): at a steering reversal the force passes through zero while
                # the model leads it, and the rising force is not yet the road's peak
                if target > self._mu or self._peak_age >= c.debounce_ticks:
                    self._mu += (target - self._mu) * min(dt / c.tau_saturated_s, 1.0)
            if self._departed == 0:
                self._episode_peak, self._peak_age = 0.0, 0
        if excited:
            self._since_excited = 0.0
        else:
            self._since_excited += dt
            if math.isinf(self._since_excited):
                source = "nominal"
            elif self._since_excited > c.hold_s:
                source = "relax"
                self._mu += (c.nominal_mu - self._mu) * min(dt / c.relax_tau_s, 1.0)
                self._side = [
                    v + (c.nominal_mu - v) * min(dt / c.relax_tau_s, 1.0) if math.isfinite(v) else v
                    for v in self._side
                ]
        if utilised > self._mu:
            self._mu, source = utilised, "utilised"
        self._mu = min(max(self._mu, c.min_mu), c.nominal_mu)
        confidence = 0.0 if math.isinf(self._since_excited) else math.exp(-self._since_excited / c.hold_s)
        return FrictionEstimate(
            mu=self._mu,
            mu_side=(self._side[0], self._side[1]),
            utilised=utilised,
            confidence=confidence,
            source=source,
        )

    def _linear_ratio(self, s: SensorData) -> float:
        """Advance the linear single-track model one tick and return how far short of it the car
        is: ``q = |ay| / |ay_linear|`` (the front axle saturating) or ``|r_linear| / |r|`` when the
        yaw rate runs beyond the model's (the rear axle saturating), the smaller of the two; 1
        when the model asks for too little to judge (``|ay_linear| < min_ay_linear_mps2``)."""
        c, veh = self.config, self.vehicle
        v = s.v_mps
        delta = s.swa_rad / veh.steering_ratio
        mz = self._brake_yaw_moment(s)
        # cornering stiffness follows the axle load (the longitudinal load transfer of braking)
        transfer = s.ax_mps2 * c.cg_height_m / GRAVITY_MPS2  # share of the weight times wheelbase
        cf = c.cornering_stiffness_front_npr * max(1.0 - transfer / veh.lr_m, 0.2)
        cr = c.cornering_stiffness_rear_npr * max(1.0 + transfer / veh.lf_m, 0.2)
        stiffness = cf + cr
        n = max(1, math.ceil(self.period_s * stiffness / (veh.mass_kg * v) / 0.2))  # stable Euler steps
        h = self.period_s / n
        vy, r, ay_lin = self._vy, self._r, 0.0
        for _ in range(n):
            fyf = cf * (delta - (vy + veh.lf_m * r) / v)
            fyr = -cr * (vy - veh.lr_m * r) / v
            vy += h * ((fyf + fyr) / veh.mass_kg - v * r)
            r += h * (veh.lf_m * fyf - veh.lr_m * fyr + mz) / veh.yaw_inertia_kgm2
            ay_lin = (fyf + fyr) / veh.mass_kg
        self._vy, self._r = vy, r
        ay = abs(s.ay_mps2)
        self._ay_recent.append(ay)
        if abs(ay_lin) < c.min_ay_linear_mps2:
            return 1.0
        q = 1.0
        # the front axle at its limit delivers nearly the highest lateral acceleration of the last
        # plateau_window_s; a car whose |ay| has fallen well below it follows a falling demand with
        # its own lag (the steer unwinding), it is not short of grip
        if ay >= c.plateau_share * max(self._ay_recent):
            q = min(ay / abs(ay_lin), 1.0)
        if s.yaw_rate_radps * r > 0.0 and abs(s.yaw_rate_radps) > abs(r):
            q = min(q, abs(r) / abs(s.yaw_rate_radps))
        return q

    def _brake_yaw_moment(self, s: SensorData) -> float:
        """The yaw moment of the measured brake pressures (left wheels turn the car left when braked)."""
        c, veh = self.config, self.vehicle
        f = [
            s.p_act_bar[i]
            * (c.brake_gain_front_nm_per_bar if i < 2 else c.brake_gain_rear_nm_per_bar)
            / veh.wheel_radius_m
            for i in range(4)
        ]
        return 0.5 * veh.track_m * ((f[1] + f[3]) - (f[0] + f[2]))

    def _braked_wheels(self, s: SensorData) -> bool:
        """Update each side's friction from its slipping braked wheels; True if any.

        A slipping (or locked) wheel's brake torque says nothing about the road (a locked
        caliper only reacts what the road gives), but the car's deceleration does: the road's
        force on the slipping wheels is ``m |ax|`` less the forces of the rolling wheels (their
        brake torque, less ``I dw/dt``, over ``r``), shared in proportion to their loads."""
        c, veh = self.config, self.vehicle
        wheelbase = veh.lf_m + veh.lr_m
        weight = veh.mass_kg * GRAVITY_MPS2
        dfz_long = veh.mass_kg * s.ax_mps2 * c.cg_height_m / wheelbase  # + on the rear when ax > 0
        dfz_lat = veh.mass_kg * s.ay_mps2 * c.cg_height_m / veh.track_m  # + on the right when ay > 0
        half_r = 0.5 * veh.track_m * s.yaw_rate_radps
        prev, self._wheel_prev = self._wheel_prev, tuple(s.wheel_speed_mps)
        rolling_force = slipping_load = 0.0
        slipping_sides = set()
        for i in range(4):
            front, left = i < 2, i % 2 == 0
            gain = c.brake_gain_front_nm_per_bar if front else c.brake_gain_rear_nm_per_bar
            w_dot = (
                0.0 if prev is None else (s.wheel_speed_mps[i] - prev[i]) / veh.wheel_radius_m / self.period_s
            )
            # the wheel centre's speed over ground (left wheels run r t/2 slower than the CG)
            v_wheel = s.v_mps - half_r if left else s.v_mps + half_r
            slip = 1.0 - s.wheel_speed_mps[i] / v_wheel if v_wheel >= c.min_speed_mps else 0.0
            if s.p_act_bar[i] >= c.min_pressure_bar and slip >= c.slip_threshold:
                static = weight * (veh.lr_m if front else veh.lf_m) / wheelbase / 2
                fz = static + (-dfz_long if front else dfz_long) / 2 + (-dfz_lat if left else dfz_lat) / 2
                slipping_load += max(fz, 0.05 * weight)
                slipping_sides.add(0 if left else 1)
            else:  # rolling: the road's force is the brake torque less what decelerates the wheel
                torque = s.p_act_bar[i] * gain + c.wheel_inertia_kgm2 * w_dot
                rolling_force += max(torque, 0.0) / veh.wheel_radius_m
        if not slipping_sides:
            return False
        remainder = max(veh.mass_kg * -s.ax_mps2 - rolling_force, 0.0)
        for k in slipping_sides:
            self._side[k] = remainder / slipping_load
        return True

    def _side_mean(self) -> float:
        known = [v for v in self._side if math.isfinite(v)]
        return sum(known) / len(known) if known else self.config.nominal_mu


# The friction levels a scheduled controller has a member for: dry, wet, snow-covered, ice-like.
SCHEDULE_LEVELS = (1.0, 0.7, 0.5, 0.3)
# A member is taken for a road of at least its level divided by this margin. Measured with the
# implicit NMPC (SWD, in-process, dry-road A): the member one level below the road's friction
# keeps the sideslip lower than the matching one (mu 0.5, 5A: 3.0 deg with the 0.5 member, 2.1 with
# the 0.3 member; mu 0.7, 6.5A: 9.1 deg with the 0.7 member, 3.4 with the 0.5 member; dry 6.5A:
# 4.5 deg with the dry member, 3.3 with the 0.7 member), at no cost in speed: the prediction
# model's tyres are the plant's at nominal load, and the plant's peak friction falls with load.
SCHEDULE_MARGIN = 0.8


def config_for_friction(cfg: ControllerConfig, mu: float) -> ControllerConfig:
    """The controller's settings on a road of friction ``mu`` (1.0 = the dry road they are calibrated
    for): the tyre peaks of (9) and (11) and the lateral-acceleration limit of the reference (18)
    scale with it."""
    tyre = replace(
        cfg.tyre, mu_lateral=cfg.tyre.mu_lateral * mu, mu_longitudinal=cfg.tyre.mu_longitudinal * mu
    )
    refs = replace(cfg.references, ay_max_mps2=cfg.references.ay_max_mps2 * mu)
    return replace(cfg, tyre=tyre, references=refs)


class FrictionScheduled:
    """Controller block: one member per friction level (built when first needed), and at every tick
    the member of the highest level at or below ``margin * SensorData.mu_est`` (the lowest level
    below them all; the top level while the estimate is at or above it: no evidence of a lower
    friction). A lower level is taken at once; a higher one only when the estimate has cleared
    it by ``hysteresis`` (the top level: reached it) for ``raise_ticks`` ticks in a row (1 s: not
    within one manoeuvre, no chattering at an estimate on a boundary). A member taken over starts
    afresh (its memory is of another road). Without an estimate the level stays (dry at the start)."""

    def __init__(
        self,
        make: Callable[[float], Controller],
        levels: Sequence[float] = SCHEDULE_LEVELS,
        margin: float = SCHEDULE_MARGIN,
        hysteresis: float = 0.05,
        raise_ticks: int = 50,
    ) -> None:
        if not levels:
            raise ValueError("FrictionScheduled needs at least one friction level")
        self.levels = tuple(sorted(levels, reverse=True))
        self.margin, self.hysteresis, self.raise_ticks = margin, hysteresis, raise_ticks
        self._make = make
        self._members: dict[float, Controller] = {}
        first = self._member(self.levels[0])
        self.period_s = first.period_s
        self.reset()

    def _member(self, level: float) -> Controller:
        if level not in self._members:
            member = self._make(level)
            if self._members and member.period_s != self.period_s:
                raise ValueError(
                    f"friction level {level}: period {member.period_s} s, the others {self.period_s} s"
                )
            self._members[level] = member
        return self._members[level]

    def reset(self) -> None:
        self.level = self.levels[0]
        self.switches = 0
        self._raise_ticks = 0
        for m in self._members.values():
            m.reset()

    def select(self, mu_est: float | None) -> float:
        """The level for ``mu_est`` (with the hysteresis against the current one)."""
        if mu_est is None or not math.isfinite(mu_est):
            return self.level
        target = self.margin * mu_est
        top = mu_est >= self.levels[0]
        if top:
            target = self.levels[0]  # no evidence of a lower friction: the top level (dry)
        want = next((lv for lv in self.levels if lv <= target), self.levels[-1])
        if want > self.level:
            # the top level is cleared by an estimate at or above it (it cannot exceed it by more)
            cleared = top or target >= want + self.hysteresis
            self._raise_ticks = self._raise_ticks + 1 if cleared else 0
            if self._raise_ticks < self.raise_ticks:
                return self.level
            self._raise_ticks = 0  # the next raise counts its own ticks
            return want
        self._raise_ticks = 0
        return want

    def step(self, sensors: SensorData) -> BrakeRequest:
        level = self.select(sensors.mu_est)
        if level != self.level:
            self.level, self.switches = level, self.switches + 1
            self._member(level).reset()
        request = self._member(level).step(sensors)
        diag = {**request.diag, "friction_level": level, "friction_switches": float(self.switches)}
        return replace(request, diag=diag)
