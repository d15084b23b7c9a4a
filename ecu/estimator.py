"""On-board estimation in the ECU: sensor offsets, vehicle speed, friction and the sideslip angle.

Offsets (:class:`OffsetLearner`): the yaw-rate gyro's zero-rate offset and the
lateral accelerometer's offset are learnt on line where a production ESC learns
them: at standstill (yaw rate 0, the car at rest: every wheel still and the
accelerometers reading no more than a slope, since four wheels locked by the brake
stand still too while the car slides on) and in straight driving (small
steering angle and lateral acceleration, the rear axle free-rolling: the
wheel-speed difference across the rear axle is the reference yaw rate, and the
kinematic lateral acceleration is ``v r``). A first-order filter with a short
time constant for the first ``initial_s`` of learning (the power-up learning of
a production ECU) and a long one afterwards; the offsets the ECU applies are
clipped to the sensor's specification, and the unclipped estimate is what the
plausibility monitor compares with it (an offset beyond the specification is a
sensor fault, not an offset to learn). On a banked road the accelerometer reads
the gravity component ``g sin(bank)`` on top of ``v r``: straight driving there
learns it with the offset, which is what the kinematic relation below needs.

Speed: every wheel's spin rate times the calibrated radius, corrected for the
yaw rate (a left wheel runs ``r * track / 2`` slower than the CG), then the mean
of the two fastest wheels: braked wheels run slow under ESC intervention, so
they are left out. A fastest wheel more than ``spin_tolerance_rel`` +
``spin_tolerance_mps`` above the next spins under drive torque (an unloaded inner
driven wheel behind an open differential): the next one stands in for it.

Friction: the model's tyre forces saturate at ``mu_est`` times the axle load.
``mu_est`` is never below the friction in use, ``hypot(ax, ay) / g``; when the
car is at its limit (the measured lateral acceleration falls short of the
linear single-track value for the steering angle, lagged by ``limit_lag_s``,
by more than ``limit_ratio``) it is the friction in use, and otherwise it
returns to ``mu`` with ``mu_recovery_s``.

Sideslip (used when no optical sensor is configured): a complementary filter on
the lateral velocity. The kinematic relation ``vy' = ay - r vx`` holds at any
slip (``vx`` from the wheel speeds) but drifts with the residual sensor offsets;
a single-track model with saturating tyres and the measured yaw rate gives a
drift-free estimate that is good in the linear range. The estimate integrates
the kinematics and is pulled towards the model with a time constant that grows
from ``blend_tau_linear_s`` to ``blend_tau_limit_s`` as ``hypot(ax, ay)``
approaches ``mu_est * g``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ecu.interface import Quad
from ecu.nodeconfig import EstimatorConfig, OffsetLearningConfig

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True, slots=True)
class Estimate:
    v_mps: float
    beta_rad: float
    wheel_speed_mps: Quad
    mu: float  # the friction the model saturates at


@dataclass(frozen=True, slots=True)
class Offsets:
    """The learnt offsets: ``*_applied`` clipped to the sensor's specification, ``*_estimate`` not."""

    yaw_rate_applied_radps: float
    ay_applied_mps2: float
    yaw_rate_estimate_radps: float
    ay_estimate_mps2: float
    learning: bool  # this tick was a learning tick (standstill or straight driving)


class OffsetLearner:
    """``step(...)`` once per ECU tick with the raw decoded signals; see the module text."""

    def __init__(
        self, config: OffsetLearningConfig, *, track_m: float, wheel_radius_m: float, period_s: float
    ) -> None:
        self.config = config
        self.track_m = track_m
        self.wheel_radius_m = wheel_radius_m
        self.period_s = period_s
        self.reset()

    def reset(self) -> None:
        self.yaw_rate_radps = 0.0
        self.ay_mps2 = 0.0
        self.learnt_s = 0.0

    def step(
        self, *, yaw_rate_radps: float, ay_mps2: float, swa_rad: float, v_mps: float,
        wheel_speed_radps: Quad, p_act_bar: Quad, ax_mps2: float = 0.0,
    ) -> Offsets:
        c = self.config
        reference: float | None = None
        if max(wheel_speed_radps) * self.wheel_radius_m <= c.standstill_speed_mps:
            if math.hypot(ax_mps2, ay_mps2) <= c.standstill_max_accel_mps2:
                reference = 0.0  # at rest: no yaw rate, no lateral acceleration but the road's slope
        elif (
            c.enabled
            and v_mps >= c.min_speed_mps
            and abs(swa_rad) <= c.max_swa_rad
            and abs(ay_mps2 - self.ay_mps2) <= c.max_ay_mps2
            and max(p_act_bar[2], p_act_bar[3]) <= c.brake_free_bar
        ):
            r_wheels = (wheel_speed_radps[3] - wheel_speed_radps[2]) * self.wheel_radius_m / self.track_m
            if abs(r_wheels) <= c.max_yaw_rate_radps:
                reference = r_wheels
        learning = c.enabled and reference is not None
        if learning:
            assert reference is not None
            tau = c.initial_tau_s if self.learnt_s < c.initial_s else c.tau_s
            k = min(self.period_s / tau, 1.0)
            self.yaw_rate_radps += k * (yaw_rate_radps - reference - self.yaw_rate_radps)
            self.ay_mps2 += k * (ay_mps2 - v_mps * reference - self.ay_mps2)
            self.learnt_s += self.period_s
        lim_r, lim_a = c.max_yaw_rate_offset_radps, c.max_ay_offset_mps2
        return Offsets(
            yaw_rate_applied_radps=min(max(self.yaw_rate_radps, -lim_r), lim_r),
            ay_applied_mps2=min(max(self.ay_mps2, -lim_a), lim_a),
            yaw_rate_estimate_radps=self.yaw_rate_radps,
            ay_estimate_mps2=self.ay_mps2,
            learning=learning,
        )


class Estimator:
    """``step(...)`` once per ECU tick with the latest (offset-corrected) signals."""

    def __init__(self, config: EstimatorConfig, period_s: float) -> None:
        self.config = config
        self.period_s = period_s
        c = config
        wheelbase = c.lf_m + c.lr_m
        # understeer gradient of the linear single-track model (s^2/m^2 over the wheelbase)
        self.understeer_s2pm2 = (
            c.mass_kg / wheelbase**2
            * (c.lr_m / c.cornering_stiffness_front_npr - c.lf_m / c.cornering_stiffness_rear_npr)
        )
        self.reset()

    def reset(self) -> None:
        self._vy = 0.0
        self._vy_model = 0.0
        self._ay_linear = 0.0
        self._mu = self.config.mu

    def speed(self, wheel_speed_radps: Quad, yaw_rate_radps: float) -> tuple[float, Quad]:
        c = self.config
        half = 0.5 * c.track_m * yaw_rate_radps
        corner = tuple(w * c.wheel_radius_m for w in wheel_speed_radps)
        # left wheels (FL, RL) run at v - r t/2, right wheels (FR, RR) at v + r t/2
        at_cg = (corner[0] + half, corner[1] - half, corner[2] + half, corner[3] - half)
        first, second = sorted(at_cg, reverse=True)[:2]
        if first > second * (1.0 + c.spin_tolerance_rel) + c.spin_tolerance_mps:
            first = second  # a driven wheel spinning up: the braked or slipping ones are slower
        return 0.5 * (first + second), corner  # type: ignore[return-value]

    def step(
        self, *, swa_rad: float, yaw_rate_radps: float, ay_mps2: float, wheel_speed_radps: Quad,
        ax_mps2: float = 0.0,
    ) -> Estimate:
        c, dt = self.config, self.period_s
        v, corner = self.speed(wheel_speed_radps, yaw_rate_radps)
        if v < c.min_speed_mps:
            self._vy = self._vy_model = self._ay_linear = 0.0
            return Estimate(v_mps=v, beta_rad=0.0, wheel_speed_mps=corner, mu=self._mu)
        delta = swa_rad / c.steering_ratio
        wheelbase = c.lf_m + c.lr_m
        used = math.hypot(ax_mps2, ay_mps2) / GRAVITY_MPS2
        # friction: the linear car's lateral acceleration for this steering (lagged as the car's
        # response) against the measured one
        ay_lin = v * v * delta / (wheelbase * (1.0 + self.understeer_s2pm2 * v * v))
        self._ay_linear += min(dt / c.limit_lag_s, 1.0) * (ay_lin - self._ay_linear)
        at_limit = abs(ay_mps2) > c.limit_min_ay_mps2 and (
            abs(self._ay_linear) > (1.0 + c.limit_ratio) * abs(ay_mps2)
        )
        if at_limit:
            self._mu = max(used, c.mu_min)
        else:
            self._mu += min(dt / c.mu_recovery_s, 1.0) * (c.mu - self._mu)
        self._mu = max(self._mu, used)
        mu = self._mu
        # single-track model with saturating axle forces, driven by the measured yaw rate
        fz_f = c.mass_kg * GRAVITY_MPS2 * c.lr_m / wheelbase
        fz_r = c.mass_kg * GRAVITY_MPS2 * c.lf_m / wheelbase
        vy = self._vy_model
        alpha_f = delta - math.atan2(vy + c.lf_m * yaw_rate_radps, v)
        alpha_r = -math.atan2(vy - c.lr_m * yaw_rate_radps, v)
        fy_f = _saturate(c.cornering_stiffness_front_npr * alpha_f, mu * fz_f)
        fy_r = _saturate(c.cornering_stiffness_rear_npr * alpha_r, mu * fz_r)
        self._vy_model = vy + dt * ((fy_f + fy_r) / c.mass_kg - v * yaw_rate_radps)
        # complementary filter on vy: kinematics, pulled to the model (weakly near the limit)
        level = min(used / mu, 1.0)
        tau = c.blend_tau_linear_s + (c.blend_tau_limit_s - c.blend_tau_linear_s) * level**2
        vy = self._vy + dt * (ay_mps2 - yaw_rate_radps * v)
        vy += min(dt / tau, 1.0) * (self._vy_model - vy)
        self._vy = vy
        return Estimate(v_mps=v, beta_rad=math.atan2(vy, v), wheel_speed_mps=corner, mu=mu)


def _saturate(force: float, limit: float) -> float:
    """Smooth saturation of a linear tyre force at the friction limit."""
    return limit * math.tanh(force / limit)
