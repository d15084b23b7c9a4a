"""Settings of the ECU process (timing, frame supervision, degraded mode, estimators, plausibility).

Plain frozen dataclasses (``ecu`` never imports ``hil``); the harness loads
:data:`DEFAULT_PATH` with ``hil.settings.load(NodeConfig, path)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from dbc.contract import REQUEST, check_period
from dbc.fieldmeta import meta

DEFAULT_PATH = Path(__file__).with_name("node.yaml")

SIDESLIP_SOURCES = ("sensor", "estimator")


@dataclass(frozen=True)
class SupervisionConfig:
    """Timeouts and the degraded mode (the ECU's reaction to missing sensor frames)."""

    timeout_cycles: int = field(metadata=meta("ECU cycles", ge=1, le=50))  # N: ticks without a valid frame
    recovery_cycles: int = field(metadata=meta("ECU cycles", ge=1, le=500))  # M: valid ticks to recover
    ramp_down_bar_per_s: float = field(metadata=meta("bar/s", ge=100.0, le=1.0e4))  # degraded: release rate
    # (>= 100 bar/s: a degraded ECU releases a full 180 bar request within 1.8 s)
    p_max_bar: float = field(metadata=meta("bar", gt=0.0, le=250.0))  # request clamp (DBC range is 0..250)


@dataclass(frozen=True)
class EstimatorConfig:
    """Speed from wheel speeds and the on-board sideslip estimator (ecu/estimator.py)."""

    wheel_radius_m: float = field(metadata=meta("m", gt=0.15, le=0.7))  # the ECU's calibration
    spin_tolerance_rel: float = field(metadata=meta("-", ge=0.0, le=1.0))  # the fastest wheel spins when it
    spin_tolerance_mps: float = field(metadata=meta("m/s", ge=0.0, le=10.0))  # is this much above the next
    track_m: float = field(metadata=meta("m", gt=0.5, le=3.0))
    lf_m: float = field(metadata=meta("m", gt=0.0, le=5.0))
    lr_m: float = field(metadata=meta("m", gt=0.0, le=5.0))
    mass_kg: float = field(metadata=meta("kg", gt=0.0))
    steering_ratio: float = field(metadata=meta("-", gt=1.0))
    cornering_stiffness_front_npr: float = field(metadata=meta("N/rad", gt=0.0))  # per axle
    cornering_stiffness_rear_npr: float = field(metadata=meta("N/rad", gt=0.0))
    mu: float = field(metadata=meta("-", gt=0.0, le=2.0))  # friction for the tyre-force saturation
    blend_tau_linear_s: float = field(metadata=meta("s", gt=0.0, le=100.0))  # pull to the model, linear range
    blend_tau_limit_s: float = field(metadata=meta("s", gt=0.0, le=100.0))  # ... near the friction limit
    min_speed_mps: float = field(metadata=meta("m/s", gt=0.0, le=20.0))  # below: beta = 0
    mu_min: float = field(metadata=meta("-", gt=0.0, le=2.0))  # the friction estimate's floor
    mu_recovery_s: float = field(metadata=meta("s", gt=0.0, le=100.0))  # away from the limit: back to mu
    limit_lag_s: float = field(metadata=meta("s", gt=0.0, le=2.0))  # the linear car's response lag
    limit_ratio: float = field(metadata=meta("-", gt=0.0, le=10.0))  # linear ay above (1 + this) x ay: limit
    limit_min_ay_mps2: float = field(metadata=meta("m/s^2", ge=0.0, le=20.0))  # below: never at the limit


@dataclass(frozen=True)
class OffsetLearningConfig:
    """Yaw-rate and lateral-acceleration offsets learnt at standstill and in straight driving."""

    enabled: bool
    initial_tau_s: float = field(metadata=meta("s", gt=0.0, le=100.0))  # first initial_s of learning
    initial_s: float = field(metadata=meta("s", ge=0.0, le=1000.0))
    tau_s: float = field(metadata=meta("s", gt=0.0, le=1.0e4))  # afterwards
    standstill_speed_mps: float = field(metadata=meta("m/s", ge=0.0, le=1.0))  # every wheel slower: at rest
    standstill_max_accel_mps2: float = field(metadata=meta("m/s^2", gt=0.0, le=5.0))  # and hypot(ax, ay)
    min_speed_mps: float = field(metadata=meta("m/s", gt=0.0, le=50.0))  # straight driving: at least
    max_swa_rad: float = field(metadata=meta("rad", gt=0.0, le=1.0))  # ... with at most this steering
    max_ay_mps2: float = field(metadata=meta("m/s^2", gt=0.0, le=5.0))  # ... this corrected ay
    max_yaw_rate_radps: float = field(metadata=meta("rad/s", gt=0.0, le=0.5))  # ... this wheel yaw rate
    brake_free_bar: float = field(metadata=meta("bar", ge=0.0, le=50.0))  # ... and the rear axle unbraked
    max_yaw_rate_offset_radps: float = field(metadata=meta("rad/s", gt=0.0, le=0.5))  # sensor spec
    max_ay_offset_mps2: float = field(metadata=meta("m/s^2", gt=0.0, le=5.0))  # sensor spec (+ bank)


@dataclass(frozen=True)
class PlausibilityConfig:
    """Sensor plausibility monitors (ecu/plausibility.py): values that E2E cannot vouch for.

    Frozen value: a signal whose decoded value stays identical, bit for bit, for K fresh
    frames while the car is moving and an independent signal shows dynamics. Model: the
    yaw rate against the rear wheel-speed difference and against ay / v.
    """

    min_speed_mps: float = field(metadata=meta("m/s", gt=0.0, le=30.0))  # below: no check (references weak)
    frozen_yaw_rate_frames: int = field(metadata=meta("ECU cycles", ge=2, le=500))  # K for the yaw rate
    frozen_ay_frames: int = field(metadata=meta("ECU cycles", ge=2, le=500))  # K for ay
    frozen_swa_frames: int = field(metadata=meta("ECU cycles", ge=2, le=5000))  # K for the steering angle
    activity_ay_mps2: float = field(metadata=meta("m/s^2", gt=0.0, le=20.0))  # ay span counted as dynamics
    activity_yaw_rate_radps: float = field(metadata=meta("rad/s", gt=0.0, le=2.0))  # yaw-rate span, ditto
    activity_swa_rad: float = field(metadata=meta("rad", gt=0.0, le=10.0))  # steering span, ditto
    yaw_tolerance_radps: float = field(metadata=meta("rad/s", gt=0.0, le=2.0))  # band around each reference
    yaw_tolerance_rel: float = field(metadata=meta("-", ge=0.0, le=2.0))  # ... plus this share of |r|
    debounce_cycles: int = field(metadata=meta("ECU cycles", ge=1, le=100))  # N: disagreeing cycles -> fault
    model_max_sideslip_rad: float = field(metadata=meta("rad", gt=0.0, le=1.0))  # beyond: no model check
    brake_free_bar: float = field(metadata=meta("bar", ge=0.0, le=50.0))  # above: the wheel is no reference
    axle_speed_tolerance_rel: float = field(metadata=meta("-", gt=0.0, le=1.0))  # axle mean vs speed estimate
    # references valid only in quasi-steady driving: yaw acceleration and ay jerk (over one tick) below
    quiet_yaw_accel_radps2: float = field(metadata=meta("rad/s^2", gt=0.0, le=20.0))
    quiet_ay_jerk_mps3: float = field(metadata=meta("m/s^3", gt=0.0, le=500.0))
    quiet_swa_rate_radps: float = field(metadata=meta("rad/s", gt=0.0, le=50.0))
    quiet_beta_rate_radps: float = field(metadata=meta("rad/s", gt=0.0, le=50.0))  # estimator's sideslip rate
    quiet_cycles: int = field(metadata=meta("ECU cycles", ge=1, le=500))  # ... for this many ticks
    linear_ay_mps2: float = field(metadata=meta("m/s^2", gt=0.0, le=10.0))  # the steering's linear range
    lift_ay_mps2: float = field(metadata=meta("m/s^2", gt=0.0, le=20.0))  # above: a wheel may lift
    # rate-of-change limits (one tick): a faster change is limited to this rate and counted
    max_yaw_accel_radps2: float = field(metadata=meta("rad/s^2", gt=0.0, le=100.0))
    max_ay_jerk_mps3: float = field(metadata=meta("m/s^3", gt=0.0, le=5000.0))
    max_ax_jerk_mps3: float = field(metadata=meta("m/s^3", gt=0.0, le=5000.0))
    max_swa_rate_radps: float = field(metadata=meta("rad/s", gt=0.0, le=100.0))
    max_wheel_accel_radps2: float = field(metadata=meta("rad/s^2", gt=0.0, le=1.0e5))
    rate_window_cycles: int = field(metadata=meta("ECU cycles", ge=1, le=500))  # violations counted over
    rate_fault_count: int = field(metadata=meta("-", ge=1, le=500))  # this many in the window -> fault
    max_abs_ay_mps2: float = field(metadata=meta("m/s^2", gt=0.0, le=30.0))  # beyond any tyre's grip
    ay_tolerance_mps2: float = field(metadata=meta("m/s^2", gt=0.0, le=10.0))  # ay against v r ...
    ay_tolerance_rel: float = field(metadata=meta("-", ge=0.0, le=2.0))  # ... plus this share of |ay|
    # steering cross-check: the steering angle against the one the yaw rate needs (linear car)
    steering_tolerance_rad: float = field(metadata=meta("rad", gt=0.0, le=2.0))
    steering_tolerance_rel: float = field(metadata=meta("-", ge=0.0, le=2.0))
    steering_debounce_cycles: int = field(metadata=meta("ECU cycles", ge=1, le=500))
    # wheel-speed dropout: an unbraked wheel below this share of the speed estimate
    dropout_ratio: float = field(metadata=meta("-", gt=0.0, lt=1.0))
    dropout_debounce_cycles: int = field(metadata=meta("ECU cycles", ge=1, le=500))
    dropout_recovery_cycles: int = field(metadata=meta("ECU cycles", ge=1, le=500))  # after braked/unloaded
    heading_tolerance_rad: float = field(metadata=meta("rad", gt=0.0, le=1.0))  # heading consistency ...
    heading_tolerance_rel: float = field(metadata=meta("-", ge=0.0, le=1.0))  # ... + this share of yaw travel
    heading_max_window_s: float = field(metadata=meta("s", gt=0.0, le=60.0))  # longest window judged


@dataclass(frozen=True)
class FrictionConfig:
    """The road-friction estimator (ecu/friction.py)."""

    nominal_mu: float = field(metadata=meta("-", gt=0.0, le=2.0))  # start value and fallback (dry)
    min_mu: float = field(metadata=meta("-", gt=0.0, le=1.0))  # the estimate never goes below
    min_speed_mps: float = field(metadata=meta("m/s", gt=0.0, le=30.0))  # below: no update
    accel_filter_s: float = field(metadata=meta("s", gt=0.0, le=2.0))  # low-pass of hypot(ax, ay)
    cornering_stiffness_front_npr: float = field(metadata=meta("N/rad", gt=0.0))  # linear model, per axle
    cornering_stiffness_rear_npr: float = field(metadata=meta("N/rad", gt=0.0))
    debounce_ticks: int = field(metadata=meta("ECU cycles", ge=1, le=50))  # departures in a row
    min_ay_linear_mps2: float = field(metadata=meta("m/s^2", gt=0.0, le=10.0))  # excitation to judge
    saturation_ratio: float = field(metadata=meta("-", gt=0.0, lt=1.0))  # |ay| / |ay_linear| below
    plateau_share: float = field(metadata=meta("-", ge=0.0, le=1.0))  # |ay| / its recent peak at least
    plateau_window_s: float = field(metadata=meta("s", gt=0.0, le=5.0))  # that recent peak's window
    peak_share: float = field(metadata=meta("-", gt=0.5, le=1.0))  # utilised / peak in a deep saturation
    tau_saturated_s: float = field(metadata=meta("s", gt=0.0, le=5.0))  # move to a saturated value
    min_pressure_bar: float = field(metadata=meta("bar", ge=0.0, le=100.0))  # a braked wheel
    slip_threshold: float = field(metadata=meta("-", gt=0.0, lt=1.0))  # a wheel at or past its peak
    straight_ay_mps2: float = field(metadata=meta("m/s^2", gt=0.0, le=5.0))  # braking: straight below
    straight_hold_s: float = field(metadata=meta("s", ge=0.0, le=5.0))  # ... for at least this long
    cg_height_m: float = field(metadata=meta("m", gt=0.0, le=2.0))  # for the load transfer
    yaw_inertia_kgm2: float = field(metadata=meta("kg m^2", gt=0.0))  # the linear model's
    brake_gain_front_nm_per_bar: float = field(metadata=meta("Nm/bar", gt=0.0))
    brake_gain_rear_nm_per_bar: float = field(metadata=meta("Nm/bar", gt=0.0))
    wheel_inertia_kgm2: float = field(metadata=meta("kg m^2", ge=0.0, le=10.0))  # wheel + brake disc
    hold_s: float = field(metadata=meta("s", gt=0.0, le=600.0))  # keep the last excited estimate
    relax_tau_s: float = field(metadata=meta("s", gt=0.0, le=600.0))  # then back to nominal_mu


@dataclass(frozen=True)
class WheelSlipConfig:
    """The brake ECU's wheel-slip limitation (ecu/slip.py)."""

    enabled: bool
    release_slip: float = field(metadata=meta("-", gt=0.0, lt=1.0))  # braked wheel beyond: release
    reapply_slip: float = field(metadata=meta("-", ge=0.0, lt=1.0))  # below: the ceiling rises again
    release_factor: float = field(metadata=meta("-", ge=0.0, lt=1.0))  # ceiling = this x actual pressure
    reapply_bar_per_s: float = field(metadata=meta("bar/s", gt=0.0, le=1.0e5))
    brake_free_bar: float = field(metadata=meta("bar", ge=0.0, le=50.0))  # more actual pressure: braked
    min_speed_mps: float = field(metadata=meta("m/s", gt=0.0, le=20.0))  # below: no slip control

    def __post_init__(self) -> None:
        if self.reapply_slip >= self.release_slip:
            raise ValueError(
                f"reapply_slip ({self.reapply_slip}) must be below release_slip ({self.release_slip})"
            )


@dataclass(frozen=True)
class NodeConfig:
    """The ECU process."""

    period_s: float = field(metadata=meta("s", ge=0.001, le=0.1))  # tick period (= the DBC's request cycle)
    realtime_phase_s: float = field(metadata=meta("s", ge=0.0, lt=0.01))  # tick offset after sensor frames
    sideslip_source: str  # "sensor" (VEH_Sideslip) or "estimator"
    supervision: SupervisionConfig
    estimator: EstimatorConfig
    offset_learning: OffsetLearningConfig
    plausibility: PlausibilityConfig
    friction: FrictionConfig
    wheel_slip: WheelSlipConfig

    def __post_init__(self) -> None:
        check_period(self.period_s, "period_s", REQUEST)  # the tick is ESC_BrakeRequest's cycle
        if self.sideslip_source not in SIDESLIP_SOURCES:
            raise ValueError(
                f"sideslip_source must be one of {SIDESLIP_SOURCES}, got {self.sideslip_source!r}"
            )
