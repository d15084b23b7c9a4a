"""Settings of the ECU's stability controller: the prediction model, the references and the OCP.

These are the ECU's own copy of the vehicle data (seed Table 1 and the values the
prediction model needs besides it). They are deliberately independent of the
plant's configuration: the prediction model is a design model, the plant is the
"real" vehicle, and a mismatch between the two is part of what the closed loop
must tolerate.

Units are SI, except where a key says otherwise: angles of the OCP bounds are
given in degrees in the YAML (``*_deg``, ``*_dps``) because Table 2 states them
so; the properties ending in ``_rad`` / ``_radps`` convert them once. Brake
gains are per caliper in Nm/bar, pressures in bar (the brake interface unit).

Load with ``hil.settings.load(ControllerConfig, DEFAULT_PATH)``; ecu/ itself never
imports hil/.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from dbc.fieldmeta import meta

DEFAULT_PATH = Path(__file__).with_name("controller.yaml")


@dataclass(frozen=True)
class VehicleConfig:
    """Rigid-body and suspension data of the prediction model (seed Table 1 + roll geometry)."""

    mass_kg: float = field(metadata=meta("kg", gt=0.0))
    yaw_inertia_kgm2: float = field(metadata=meta("kg m^2", gt=0.0))
    lf_m: float = field(metadata=meta("m", gt=0.0))
    lr_m: float = field(metadata=meta("m", gt=0.0))
    track_m: float = field(metadata=meta("m", gt=0.0))
    roll_stiffness_front_nmprad: float = field(metadata=meta("Nm/rad", gt=0.0))
    roll_stiffness_rear_nmprad: float = field(metadata=meta("Nm/rad", gt=0.0))
    roll_centre_height_front_m: float = field(metadata=meta("m", ge=0.0, lt=2.0))
    roll_centre_height_rear_m: float = field(metadata=meta("m", ge=0.0, lt=2.0))
    cg_to_roll_axis_m: float = field(metadata=meta("m", ge=0.0, lt=2.0))
    gravity_mps2: float = field(metadata=meta("m/s^2", gt=0.0))
    steering_ratio: float = field(metadata=meta("-", gt=1.0))

    @property
    def wheelbase_m(self) -> float:
        return self.lf_m + self.lr_m

    @property
    def fz_static_n(self) -> tuple[float, float, float, float]:
        """Static wheel loads FL, FR, RL, RR from the CG position (symmetric left/right)."""
        front = 0.5 * self.mass_kg * self.gravity_mps2 * self.lr_m / self.wheelbase_m
        rear = 0.5 * self.mass_kg * self.gravity_mps2 * self.lf_m / self.wheelbase_m
        return (front, front, rear, rear)


@dataclass(frozen=True)
class TyreConfig:
    """Simplified Magic Formula (9) and linear friction envelope (10)-(11), per axle."""

    mu_lateral: float = field(metadata=meta("-", gt=0.0, le=2.0))  # Ds = mu_lateral * Fz
    mu_longitudinal: float = field(metadata=meta("-", gt=0.0, le=2.0))  # Dl = mu_lp * Fz (11)
    bs_front: float = field(metadata=meta("1/rad", gt=0.0))
    bs_rear: float = field(metadata=meta("1/rad", gt=0.0))
    cs_front: float = field(metadata=meta("-", gt=0.0, lt=2.0))
    cs_rear: float = field(metadata=meta("-", gt=0.0, lt=2.0))
    cls_front: float = field(metadata=meta("-", ge=0.0, le=2.0))
    cls_rear: float = field(metadata=meta("-", ge=0.0, le=2.0))
    fz_min_n: float = field(metadata=meta("N", gt=0.0))


@dataclass(frozen=True)
class ReferenceConfig:
    """Reference generation (15)-(19) and the gains of Mz,ref (16)."""

    ax_ref_mps2: float = field(metadata=meta("m/s^2", ge=-15.0, le=0.0))
    understeer_gradient_rad: float = field(metadata=meta("rad per g", ge=0.0, lt=0.5))  # Kus of (17)
    ay_max_mps2: float = field(metadata=meta("m/s^2", gt=0.0, le=20.0))
    cm: float = field(metadata=meta("-", gt=0.0))
    ck: float = field(metadata=meta("-", gt=0.0))
    k_e: float = field(metadata=meta("-", ge=0.0))
    k_alpha_r: float = field(metadata=meta("-", ge=0.0))
    b_ref: float = field(metadata=meta("-", ge=0.0, le=1.0))


@dataclass(frozen=True)
class WeightConfig:
    """Weights of the terms of the cost function (14)."""

    r_fx: float = field(metadata=meta("-", ge=0.0))
    r_mz: float = field(metadata=meta("-", ge=0.0))
    r_b: float = field(metadata=meta("-", ge=0.0))
    q_e: float = field(metadata=meta("-", ge=0.0))
    q_alpha_r: float = field(metadata=meta("-", ge=0.0))


@dataclass(frozen=True)
class ScalingConfig:
    """Scaling factors of (14) and (16), in the unit of the quantity they scale."""

    u_fx_n: float = field(metadata=meta("N", gt=0.0))
    u_mz_nm: float = field(metadata=meta("Nm", gt=0.0))
    u_b_n: float = field(metadata=meta("N", gt=0.0))
    n_e_radps: float = field(metadata=meta("rad/s", gt=0.0))
    n_alpha_r_rad: float = field(metadata=meta("rad", gt=0.0))


@dataclass(frozen=True)
class IpoptConfig:
    """IPOPT options the implicit NMPC and the explicit synthesis rely on."""

    tol: float = field(metadata=meta("-", gt=0.0, lt=1e-2))
    acceptable_tol: float = field(metadata=meta("-", gt=0.0, lt=1.0))
    max_iter: int = field(metadata=meta("-", ge=1))
    mu_init: float = field(metadata=meta("-", gt=0.0))  # cold start
    warm_start_mu_init: float = field(metadata=meta("-", gt=0.0))  # warm start (closed loop)
    warm_start_bound_push: float = field(metadata=meta("-", gt=0.0, lt=1.0))
    warm_start_mult_bound_push: float = field(metadata=meta("-", gt=0.0, lt=1.0))


@dataclass(frozen=True)
class OcpConfig:
    """Table 2 settings plus the solver options."""

    ts_s: float = field(metadata=meta("s", gt=0.0, le=0.2))
    np_steps: int = field(metadata=meta("-", ge=1, le=50))
    nc_steps: int = field(metadata=meta("-", ge=1, le=50))
    e_max_dps: float = field(metadata=meta("deg/s", gt=0.0, le=90.0))
    alpha_r_max_deg: float = field(metadata=meta("deg", gt=0.0, le=30.0))
    ipopt: IpoptConfig

    @property
    def e_max_radps(self) -> float:
        return math.radians(self.e_max_dps)

    @property
    def alpha_r_max_rad(self) -> float:
        return math.radians(self.alpha_r_max_deg)


@dataclass(frozen=True)
class BrakeConfig:
    """Longitudinal tyre force <-> caliper pressure: F = -p * gain / r (per caliper)."""

    gain_front_nm_per_bar: float = field(metadata=meta("Nm/bar", gt=0.0))
    gain_rear_nm_per_bar: float = field(metadata=meta("Nm/bar", gt=0.0))
    wheel_radius_m: float = field(metadata=meta("m", gt=0.0, lt=1.0))
    p_max_bar: float = field(metadata=meta("bar", gt=0.0, le=300.0))
    p_deadband_bar: float = field(metadata=meta("bar", ge=0.0, lt=10.0))

    @property
    def f_min_front_n(self) -> float:
        """Most negative front longitudinal force the brakes can ask for (at p_max)."""
        return -self.p_max_bar * self.gain_front_nm_per_bar / self.wheel_radius_m

    @property
    def f_min_rear_n(self) -> float:
        return -self.p_max_bar * self.gain_rear_nm_per_bar / self.wheel_radius_m

    @property
    def f_min_n(self) -> tuple[float, float, float, float]:
        """Lower force bound per wheel, FL, FR, RL, RR."""
        return (self.f_min_front_n, self.f_min_front_n, self.f_min_rear_n, self.f_min_rear_n)


@dataclass(frozen=True)
class EscConfig:
    """When the controller is allowed to intervene."""

    v_min_mps: float = field(metadata=meta("m/s", gt=0.0))


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the ECU's NMPC needs, loaded from ``ecu/controller.yaml``."""

    vehicle: VehicleConfig
    tyre: TyreConfig
    references: ReferenceConfig
    ocp: OcpConfig
    weights: WeightConfig
    scaling: ScalingConfig
    brakes: BrakeConfig
    esc: EscConfig

    def __post_init__(self) -> None:
        # Cross-field checks that field metadata cannot express; the loader turns
        # ValueError into a ConfigError naming the file.
        if self.ocp.nc_steps > self.ocp.np_steps:
            raise ValueError(
                f"ocp.nc_steps ({self.ocp.nc_steps}) must not exceed ocp.np_steps ({self.ocp.np_steps})"
            )
