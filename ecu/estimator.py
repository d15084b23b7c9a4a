"""On-board estimation in the ECU: vehicle speed from the wheel speeds, and the sideslip angle.

Speed: every wheel's spin rate times the calibrated radius, corrected for the
yaw rate (a left wheel runs ``r * track / 2`` slower than the CG), then the mean
of the two fastest wheels: braked wheels run slow under ESC intervention, so
they are left out.

Sideslip (used when no optical sensor is configured): a complementary filter.
The kinematic relation ``beta_dot = ay / v - r`` holds at any slip but drifts
with sensor offsets; a single-track model with saturating tyres and the measured
yaw rate gives a drift-free estimate that is good in the linear range. The
estimate integrates the kinematics and is pulled towards the model with a time
constant that grows from ``blend_tau_linear_s`` to ``blend_tau_limit_s`` as
``|ay|`` approaches ``mu * g``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ecu.interface import Quad
from ecu.nodeconfig import EstimatorConfig

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True, slots=True)
class Estimate:
    v_mps: float
    beta_rad: float
    wheel_speed_mps: Quad


class Estimator:
    """``step(...)`` once per ECU tick with the latest decoded signals."""

    def __init__(self, config: EstimatorConfig, period_s: float) -> None:
        self.config = config
        self.period_s = period_s
        self._beta = 0.0
        self._vy_model = 0.0

    def reset(self) -> None:
        self._beta = 0.0
        self._vy_model = 0.0

    def speed(self, wheel_speed_radps: Quad, yaw_rate_radps: float) -> tuple[float, Quad]:
        c = self.config
        half = 0.5 * c.track_m * yaw_rate_radps
        corner = tuple(w * c.wheel_radius_m for w in wheel_speed_radps)
        # left wheels (FL, RL) run at v - r t/2, right wheels (FR, RR) at v + r t/2
        at_cg = (corner[0] + half, corner[1] - half, corner[2] + half, corner[3] - half)
        fastest = sorted(at_cg, reverse=True)[:2]
        return 0.5 * (fastest[0] + fastest[1]), corner  # type: ignore[return-value]

    def step(
        self, *, swa_rad: float, yaw_rate_radps: float, ay_mps2: float, wheel_speed_radps: Quad
    ) -> Estimate:
        c, dt = self.config, self.period_s
        v, corner = self.speed(wheel_speed_radps, yaw_rate_radps)
        if v < c.min_speed_mps:
            self._beta, self._vy_model = 0.0, 0.0
            return Estimate(v_mps=v, beta_rad=0.0, wheel_speed_mps=corner)
        # single-track model with saturating axle forces, driven by the measured yaw rate
        delta = swa_rad / c.steering_ratio
        wheelbase = c.lf_m + c.lr_m
        fz_f = c.mass_kg * GRAVITY_MPS2 * c.lr_m / wheelbase
        fz_r = c.mass_kg * GRAVITY_MPS2 * c.lf_m / wheelbase
        vy = self._vy_model
        alpha_f = delta - math.atan2(vy + c.lf_m * yaw_rate_radps, v)
        alpha_r = -math.atan2(vy - c.lr_m * yaw_rate_radps, v)
        fy_f = _saturate(c.cornering_stiffness_front_npr * alpha_f, c.mu * fz_f)
        fy_r = _saturate(c.cornering_stiffness_rear_npr * alpha_r, c.mu * fz_r)
        self._vy_model = vy + dt * ((fy_f + fy_r) / c.mass_kg - v * yaw_rate_radps)
        beta_model = math.atan2(self._vy_model, v)
        # complementary filter: kinematics, pulled to the model (weakly near the limit)
        level = min(abs(ay_mps2) / (c.mu * GRAVITY_MPS2), 1.0)
        tau = c.blend_tau_linear_s + (c.blend_tau_limit_s - c.blend_tau_linear_s) * level**2
        beta = self._beta + dt * (ay_mps2 / v - yaw_rate_radps)
        beta += min(dt / tau, 1.0) * (beta_model - beta)
        self._beta = beta
        return Estimate(v_mps=v, beta_rad=beta, wheel_speed_mps=corner)


def _saturate(force: float, limit: float) -> float:
    """Smooth saturation of a linear tyre force at the friction limit."""
    return limit * math.tanh(force / limit)
