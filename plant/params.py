"""Settings of the high-fidelity vehicle plant (frozen dataclasses, loaded from YAML).

The values live in ``plant/vehicle.yaml``, each with its source or reasoning.
The range metadata here rejects physically meaningless values at load time
(``hil.settings.load`` checks ``gt``/``ge``/``lt``/``le``); it is deliberately
wider than any plausible car so that it never hides a legitimate variant.

Helpers such as :meth:`PlantParams.static_wheel_loads` and
:meth:`PlantParams.axle_cornering_stiffness` give the inputs of textbook
formulas (single-track model, coasting resistance) so that tests can compare
the integrated plant with physics computed independently of the integrator.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from dbc.fieldmeta import meta

DEFAULT_PATH = Path(__file__).with_name("vehicle.yaml")


def _num(unit: str, default: Any = dataclasses.MISSING, **bounds: float) -> Any:
    """A float field with a unit and range bounds (keys gt/ge/lt/le), optionally with a default."""
    return field(default=default, metadata=meta(unit, **bounds))


@dataclass(frozen=True)
class BodyParams:
    """Rigid body, geometry and the quasi-static load-transfer model."""

    mass_kg: float = _num("kg", gt=300.0, le=10000.0)
    yaw_inertia_kgm2: float = _num("kg m^2", gt=100.0, le=50000.0)
    lf_m: float = _num("m", gt=0.3, le=4.0)  # CG to front axle
    lr_m: float = _num("m", gt=0.3, le=4.0)  # CG to rear axle
    track_front_m: float = _num("m", gt=0.8, le=2.5)
    track_rear_m: float = _num("m", gt=0.8, le=2.5)
    cg_height_m: float = _num("m", gt=0.1, le=1.5)
    roll_centre_height_front_m: float = _num("m", ge=-0.2, le=1.0)
    roll_centre_height_rear_m: float = _num("m", ge=-0.2, le=1.0)
    roll_stiffness_front_nm_per_rad: float = _num("Nm/rad", gt=1000.0, le=1.0e6)
    roll_stiffness_rear_nm_per_rad: float = _num("Nm/rad", gt=1000.0, le=1.0e6)
    load_transfer_lag_s: float = _num("s", gt=0.0, le=0.5)


@dataclass(frozen=True)
class SteeringParams:
    """Steering-wheel angle to road-wheel angle (both front wheels alike)."""

    ratio: float = _num("-", gt=5.0, le=40.0)
    compliance_rad_per_n: float = _num("rad/N", ge=0.0, le=1.0e-4)  # front lateral-force compliance steer


@dataclass(frozen=True)
class WheelParams:
    """Wheel spin and rolling resistance."""

    radius_m: float = _num("m", gt=0.15, le=0.7)  # effective rolling radius
    inertia_front_kgm2: float = _num("kg m^2", gt=0.1, le=10.0)
    inertia_rear_kgm2: float = _num("kg m^2", gt=0.1, le=10.0)
    rolling_resistance_coeff: float = _num("-", ge=0.0, le=0.05)


@dataclass(frozen=True)
class EnvironmentParams:
    """Road, air and gravity."""

    gravity_mps2: float = _num("m/s^2", gt=9.7, le=9.9)
    air_density_kgpm3: float = _num("kg/m^3", gt=0.5, le=1.5)
    drag_area_m2: float = _num("m^2", ge=0.0, le=5.0)  # Cd * frontal area
    road_friction_scale: float = _num("-", gt=0.05, le=1.5)  # MF lambda_mu on both directions


@dataclass(frozen=True)
class PowertrainParams:
    """One traction motor driving the wheels through differentials (no gearbox).

    Full-load map of the motor: ``T_max(w) = min(T_peak, P_peak / w)`` up to
    ``max_speed_rpm``, zero above it (peak torque at and below standstill). The
    throttle (0..1) scales it: ``T = throttle * T_max(w_motor)``. The reduction
    ``gear_ratio`` and the ``efficiency`` lead it to the differentials, all of which
    are open: every driven wheel of an axle gets the same torque, and a centre
    differential (``awd``) splits it between the axles in the fixed ratio
    ``awd_front_share``. So each wheel gets a fixed share ``s_i`` of the axle torque and
    the motor turns at ``gear_ratio * sum(s_i * w_i)`` (the power balance of open
    differentials). The rotor inertia is left out: it would couple the driven
    wheels through the differential, and with no throttle there is no drag torque.
    """

    layout: Literal["fwd", "rwd", "awd"]
    awd_front_share: float = _num("-", ge=0.0, le=1.0)  # torque share of the front axle, awd only
    peak_torque_nm: float = _num("Nm", gt=0.0, le=2000.0)  # at the motor shaft
    peak_power_kw: float = _num("kW", gt=0.0, le=1000.0)  # at the motor shaft
    max_speed_rpm: float = _num("rpm", gt=1000.0, le=30000.0)  # no torque above it
    gear_ratio: float = _num("-", gt=1.0, le=30.0)  # motor speed / differential carrier speed
    efficiency: float = _num("-", gt=0.5, le=1.0)  # reduction gear and differentials

    def wheel_shares(self) -> tuple[float, float, float, float]:
        """Share of the drive torque at each wheel FL, FR, RL, RR (they add up to 1)."""
        front = {"fwd": 1.0, "rwd": 0.0, "awd": self.awd_front_share}[self.layout]
        return 0.5 * front, 0.5 * front, 0.5 * (1.0 - front), 0.5 * (1.0 - front)

    def max_motor_torque_nm(self, motor_speed_radps: float) -> float:
        """The full-load map T_max at this motor speed (Nm)."""
        if motor_speed_radps > self.max_speed_rpm * math.pi / 30.0:
            return 0.0
        if motor_speed_radps <= 0.0:
            return self.peak_torque_nm
        return min(self.peak_torque_nm, 1000.0 * self.peak_power_kw / motor_speed_radps)


@dataclass(frozen=True)
class RoadParams:
    """Road friction per wheel side and position, and the bank angle.

    The friction values scale ``environment.road_friction_scale`` (so a campaign
    can set the surface's level there and a manoeuvre its pattern here): the left
    wheels (FL, RL) see ``friction_left``, the right ones ``friction_right``. With
    ``friction_step`` = ``distance`` a wheel sees ``friction_after_left/right`` once its
    centre's earth-frame X has reached ``step_at`` (m; a line across a road that runs
    along X, so the front wheels reach it first); with ``time`` every wheel switches
    when the simulated time reaches ``step_at`` (s).

    The road plane is tilted about the earth X axis by ``bank_angle_rad``, positive
    when its left side (+Y) is higher. Gravity then has the in-plane component
    ``g sin(bank)`` toward -Y, which enters the body-frame equations of motion, and
    the normal load is ``m g cos(bank)``. The accelerometer signals (Measurement ax,
    ay) are the specific forces (tyre and air forces over mass): at rest on a bank
    the tyres hold the car and ay reads ``g sin(bank)``.
    """

    friction_left: float = _num("-", 1.0, gt=0.0, le=2.0)
    friction_right: float = _num("-", 1.0, gt=0.0, le=2.0)
    friction_step: Literal["none", "distance", "time"] = "none"
    step_at: float = _num("m or s", 0.0, ge=-1.0e6, le=1.0e6)
    friction_after_left: float = _num("-", 1.0, gt=0.0, le=2.0)
    friction_after_right: float = _num("-", 1.0, gt=0.0, le=2.0)
    bank_angle_rad: float = _num("rad", 0.0, ge=-0.35, le=0.35)  # +-20 deg


@dataclass(frozen=True)
class TyreParams:
    """Magic Formula 5.2 subset (no camber, no shifts), ISO sign conventions.

    All shifts (S_H, S_V, and the combined-slip shift r_By3) are left out, so
    the tyre is left/right symmetric and left and right manoeuvres mirror.
    Pure slip: the usual B, C, D, E factors with load dependence through
    ``dfz = (Fz - fz_nominal) / fz_nominal``. Combined slip: the cosine
    weighting functions G_xa (longitudinal force reduced by slip angle) and
    G_yk (lateral force reduced by longitudinal slip). Transient slip: first
    order relaxation lengths, with MF-Tyre's slip-velocity damping at low speed.
    """

    fz_nominal_n: float = _num("N", gt=500.0, le=20000.0)
    pcx1: float = _num("-", gt=1.0, le=2.5)
    pdx1: float = _num("-", gt=0.1, le=2.5)
    pdx2: float = _num("-", ge=-1.0, le=0.5)
    pex1: float = _num("-", ge=-10.0, le=1.0)
    pex2: float = _num("-", ge=-10.0, le=10.0)
    pex3: float = _num("-", ge=-10.0, le=10.0)
    pex4: float = _num("-", ge=-1.0, le=1.0)
    pkx1: float = _num("-", gt=1.0, le=100.0)
    pkx2: float = _num("-", ge=-50.0, le=50.0)
    pkx3: float = _num("-", ge=-5.0, le=5.0)
    pcy1: float = _num("-", gt=0.5, le=2.5)
    pdy1: float = _num("-", gt=0.1, le=2.5)
    pdy2: float = _num("-", ge=-1.0, le=0.5)
    pey1: float = _num("-", ge=-10.0, le=1.0)
    pey2: float = _num("-", ge=-10.0, le=10.0)
    pky1: float = _num("-", gt=1.0, le=100.0)  # positive here: Ky > 0 in this sign convention
    pky2: float = _num("-", gt=0.2, le=10.0)
    rbx1: float = _num("-", gt=0.0, le=100.0)
    rbx2: float = _num("-", ge=-100.0, le=100.0)
    rcx1: float = _num("-", gt=0.0, le=3.0)
    rby1: float = _num("-", gt=0.0, le=100.0)
    rby2: float = _num("-", ge=-100.0, le=100.0)
    rcy1: float = _num("-", gt=0.0, le=3.0)
    relaxation_long_m: float = _num("m", gt=0.01, le=2.0)
    relaxation_lat_m: float = _num("m", gt=0.01, le=2.0)
    low_speed_mps: float = _num("m/s", gt=0.0, le=10.0)  # MF-Tyre VXLOW: damping fades out above it
    low_speed_damping_ns_per_m: float = _num("N s/m", ge=0.0, le=1.0e5)  # at nominal load

    def cornering_stiffness(self, fz_n: float) -> float:
        """Pure-slip cornering stiffness dFy/dalpha at alpha = 0 (N/rad), MF 5.2 K_y.

        Independent of the road friction scale: MF 5.2 does not scale K_y with lambda_mu.
        """
        if fz_n <= 0.0:
            return 0.0
        fz0 = self.fz_nominal_n
        return self.pky1 * fz0 * math.sin(2.0 * math.atan(fz_n / (self.pky2 * fz0)))


@dataclass(frozen=True)
class BrakeParams:
    """Electro-hydraulic brake unit, per caliper, and the pressure -> torque gains."""

    gain_front_nm_per_bar: float = _num("Nm/bar", gt=0.0, le=100.0)
    gain_rear_nm_per_bar: float = _num("Nm/bar", gt=0.0, le=100.0)
    transport_delay_s: float = _num("s", ge=0.0, le=0.2)
    time_constant_s: float = _num("s", gt=0.0, le=1.0)
    build_rate_bar_per_s: float = _num("bar/s", gt=0.0, le=1.0e5)
    release_rate_bar_per_s: float = _num("bar/s", gt=0.0, le=1.0e5)
    p_max_bar: float = _num("bar", gt=0.0, le=400.0)


@dataclass(frozen=True)
class IntegrationParams:
    """Fixed-step RK4 settings."""

    dt_s: float = _num("s", gt=0.0, le=0.001)
    slip_speed_floor_mps: float = _num("m/s", gt=0.0, le=5.0)  # relaxation damping floor at standstill
    relaxation_floor_ratio: float = _num("-", gt=0.05, le=1.0)  # shortest relaxation length / nominal


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant needs; one YAML file, ``plant/vehicle.yaml``."""

    body: BodyParams
    steering: SteeringParams
    wheels: WheelParams
    environment: EnvironmentParams
    tyre_front: TyreParams
    tyre_rear: TyreParams
    brakes: BrakeParams
    integration: IntegrationParams
    powertrain: PowertrainParams
    road: RoadParams = field(default_factory=RoadParams)

    @property
    def wheelbase_m(self) -> float:
        return self.body.lf_m + self.body.lr_m

    def static_wheel_loads(self) -> tuple[float, float]:
        """Static vertical load per front wheel and per rear wheel (N), level road, at rest (no bank)."""
        b, g = self.body, self.environment.gravity_mps2
        length = self.wheelbase_m
        return b.mass_kg * g * b.lr_m / (2.0 * length), b.mass_kg * g * b.lf_m / (2.0 * length)

    def axle_cornering_stiffness(self) -> tuple[float, float]:
        """Front and rear axle cornering stiffness (N/rad) at static load: 2 * K_y(Fz_static).

        The front value is the tyres' own; the steering compliance acts on top
        of it (see :meth:`effective_front_cornering_stiffness`).
        """
        fz_f, fz_r = self.static_wheel_loads()
        return 2.0 * self.tyre_front.cornering_stiffness(fz_f), 2.0 * self.tyre_rear.cornering_stiffness(fz_r)

    def effective_front_cornering_stiffness(self) -> float:
        """Front axle stiffness seen from the steering wheel: C_F / (1 + c_steer * C_F).

        The road-wheel angle is reduced by ``compliance * Fy_front_axle``, which
        puts the compliance in series with the tyres.
        """
        c_f, _ = self.axle_cornering_stiffness()
        return c_f / (1.0 + self.steering.compliance_rad_per_n * c_f)

    def delay_steps(self) -> int:
        """EHB transport delay in integration steps; the delay must be a multiple of dt."""
        n = round(self.brakes.transport_delay_s / self.integration.dt_s)
        if abs(n * self.integration.dt_s - self.brakes.transport_delay_s) > 1e-9:
            raise ValueError(
                f"brakes.transport_delay_s = {self.brakes.transport_delay_s} s is not a multiple of "
                f"integration.dt_s = {self.integration.dt_s} s"
            )
        return n
