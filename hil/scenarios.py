"""The manoeuvre library: YAML files in ``hil/manoeuvres/``, each run by name through the in-process loop.

A manoeuvre file names its ``kind`` (which driver and which evaluation), its
parameters (``params``, checked against the kind's dataclass below), the road
(uniform friction, split left/right, a step from one friction to another, bank),
the driver's path-following settings, the quantity the campaign's ``--amplitudes``
sets (``amplitude``: default and unit), the key metric of its heat map, and its pass
``criteria``: a list of ``{metric, le | ge | le_implicit_plus}``. ``le_implicit_plus``
compares a run with the implicit NMPC's run on the same conditions (the
no-intervention scenarios: no longer braking than the implicit NMPC + 0.02 s).

A run (:func:`run_scenario`) builds the plant for the run's road and friction level
(``mu`` scales ``environment.road_friction_scale``, so a split-mu road keeps its
ratio), drives it with :class:`hil.driver.Driver` in the in-process loop (the plant
node and the ECU node: its results are the ECU's) and computes the metrics every run
has (:func:`common_metrics`) and the scenario's own. ``brake_time_s`` and
``max_request_bar`` are taken from the ECU's requests at its ticks (brake time: ticks
with any request above 1 bar, times the tick period). ``max_yaw_rate_error_dps`` is
against the controller's reference (19) with its lateral-acceleration limit scaled by
the road's lowest friction, from the plant's road-wheel angle: the same reference for
every controller, the passive car included. The peaks of sideslip, rear slip and yaw-rate
error are taken over the samples above 5 m/s (a braked car coming to rest has a
meaningless sideslip angle).

A bad file is a :class:`hil.settings.ConfigError` naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from scipy import sparse
from scipy.optimize import linprog
from scipy.signal import butter, sosfiltfilt

from dbc import control
from dbc.bus import open_bus
from dbc.fieldmeta import meta
from dbc.secoc import SecOC
from ecu.config import DEFAULT_PATH as CONTROLLER_CONFIG
from ecu.config import ControllerConfig
from ecu.interface import Controller
from hil import controllers, settings
from hil.closedloop import InProcessLoop, StopCondition, Timeseries, timeseries_from_traces
from hil.driver import (
    AyTargetSteer,
    BrakeStep,
    Driver,
    DriverPath,
    HoldFrom,
    Lateral,
    OpenLoopSteer,
    PathFollower,
    PathFollowerSettings,
    PreviewSteer,
    SpeedHold,
    SteeringNoise,
    VehicleKnowledge,
    WithNoise,
)
from hil.harness import BusLoop
from hil.r13h import MetricsError, SwdProfile, evaluate_sis, evaluate_swd, json_safe, sis_profile, swd_profile
from hil.settings import ConfigError
from hil.testconfig import DEFAULT_PATH as R13H_PATH
from hil.testconfig import G_MPS2, ClosedLoopSettings, TestSettings
from plant import node as plant_node
from plant.interface import Measurement
from plant.params import DEFAULT_PATH as PLANT_PATH
from plant.params import PlantParams, RoadParams
from plant.vehicle import Plant

MANOEUVRE_DIR = Path(str(resources.files("hil") / "manoeuvres"))
BRAKE_THRESHOLD_BAR = 1.0  # a tick "brakes" when any request is above this
MOVING_MPS = 5.0  # the peaks of sideslip, rear slip and yaw-rate error are taken above this speed
REFERENCE_CONTROLLER = "implicit"
AMPLITUDE_UNITS = ("A", "deg", "degrms", "g", "bar")
PATH_ITERATIONS = 6  # ISO 3888-2 path: passes of the heading-aware corridor
CURVATURE_SLACK = 1.1  # a cone-track path's peak curvature may exceed the least possible by 10 %


# ----------------------------------------------------------------------------------------------
# The file format
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RoadSpec:
    """The road of a manoeuvre: friction pattern (shares of the friction level ``mu``) and bank."""

    friction: Literal["uniform", "split", "step"] = "uniform"
    left: float = field(default=1.0, metadata=meta("-", gt=0.0, le=2.0))
    right: float = field(default=1.0, metadata=meta("-", gt=0.0, le=2.0))
    step_mode: Literal["distance", "time"] = "distance"
    step_at: float = field(default=0.0, metadata=meta("m or s", ge=-1.0e4, le=1.0e4))
    after_left: float = field(default=1.0, metadata=meta("-", gt=0.0, le=2.0))
    after_right: float = field(default=1.0, metadata=meta("-", gt=0.0, le=2.0))
    bank_deg: float = field(default=0.0, metadata=meta("deg", ge=-20.0, le=20.0))

    def plant_road(self) -> RoadParams:
        left, right = (1.0, 1.0) if self.friction == "uniform" else (self.left, self.right)
        return RoadParams(
            friction_left=left,
            friction_right=right,
            friction_step="none" if self.friction != "step" else self.step_mode,
            step_at=self.step_at,
            friction_after_left=self.after_left if self.friction == "step" else left,
            friction_after_right=self.after_right if self.friction == "step" else right,
            bank_angle_rad=math.radians(self.bank_deg),
        )

    def lowest_friction(self) -> float:
        r = self.plant_road()
        return min(r.friction_left, r.friction_right, r.friction_after_left, r.friction_after_right)


@dataclass(frozen=True)
class Criterion:
    """One pass check: ``metric <= le``, ``metric >= ge``, or ``metric <= implicit's + le_implicit_plus``."""

    metric: str
    le: float | None = None
    ge: float | None = None
    le_implicit_plus: float | None = None

    def __post_init__(self) -> None:
        given = [k for k in ("le", "ge", "le_implicit_plus") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"criterion on {self.metric!r} needs exactly one of le, ge, le_implicit_plus")

    @property
    def relative(self) -> bool:
        return self.le_implicit_plus is not None


@dataclass(frozen=True)
class AmplitudeSpec:
    """What ``--amplitudes`` sets for this manoeuvre (items with this unit), and its default."""

    default: float = field(metadata={"gt": 0.0, "le": 1000.0})
    unit: Literal["A", "deg", "degrms", "g", "bar"]


@dataclass(frozen=True)
class DriverSpec:
    """The path-following driver's preview and reaction (used by the path manoeuvres)."""

    preview_s: float = field(default=0.1, metadata=meta("s", ge=0.0, le=5.0))
    preview_min_m: float = field(default=1.0, metadata=meta("m", ge=0.0, le=100.0))
    reaction_s: float = field(default=0.1, metadata=meta("s", ge=0.0, le=1.0))
    prediction_s: float = field(default=0.1, metadata=meta("s", ge=0.0, le=1.0))
    bandwidth_radps: float = field(default=3.0, metadata=meta("rad/s", gt=0.0, le=30.0))
    damping: float = field(default=1.3, metadata=meta("-", gt=0.0, le=5.0))
    max_rate_dps: float = field(default=800.0, metadata=meta("deg/s", gt=0.0, le=3000.0))
    lock_deg: float = field(default=540.0, metadata=meta("deg", gt=0.0, le=1080.0))
    # given: the optimal-preview driver (hil.driver.PreviewSteer) at these instants after its reaction
    preview_times_s: tuple[float, ...] = ()

    def follower(self, path: DriverPath, vehicle: VehicleKnowledge) -> Lateral:
        """The path-following steering of these settings: :class:`hil.driver.PreviewSteer` when
        ``preview_times_s`` are given, else :class:`hil.driver.PathFollower`."""
        if self.preview_times_s:
            return PreviewSteer(path, vehicle, self.settings(), self.preview_times_s)
        return PathFollower(path, vehicle, self.settings())

    def settings(self) -> PathFollowerSettings:
        return PathFollowerSettings(
            preview_s=self.preview_s,
            preview_min_m=self.preview_min_m,
            reaction_s=self.reaction_s,
            prediction_s=self.prediction_s,
            bandwidth_radps=self.bandwidth_radps,
            damping=self.damping,
            max_rate_radps=math.radians(self.max_rate_dps),
            lock_rad=math.radians(self.lock_deg),
        )


def _p(unit: str, default: Any, **bounds: float) -> Any:
    return field(default=default, metadata=meta(unit, **bounds))


@dataclass(frozen=True)
class SwdParams:
    """R13-H sine with dwell (the profile of ``hil/r13h.yaml``), amplitude in multiples of A.
    ``a_deg`` None: the A of ``hil/r13h.yaml`` (``campaign.a_deg``, the plant's SUV), the one the
    fault campaign steers with too."""

    a_deg: float | None = _p("deg", None, gt=0.0, le=100.0)
    direction: Literal["left", "right"] = "left"

    def a_of(self, test: TestSettings) -> float:
        """A in degrees: this manoeuvre's own, else the test settings'."""
        return test.campaign.a_deg if self.a_deg is None else self.a_deg


@dataclass(frozen=True)
class SisParams:
    """R13-H slowly increasing steer (``hil/r13h.yaml``), one direction."""

    direction: Literal["left", "right"] = "left"


@dataclass(frozen=True)
class SteadyParams:
    """ISO 4138 constant speed: ramp to the ay target (amplitude, g), trim it, hold the wheel."""

    lead_s: float = _p("s", 1.0, ge=0.0, le=10.0)
    ramp_s: float = _p("s", 2.0, gt=0.0, le=20.0)
    settle_s: float = _p("s", 4.0, ge=0.0, le=30.0)
    hold_s: float = _p("s", 3.0, gt=0.5, le=30.0)
    ay_limit_mu_share: float = _p("-", 0.85, gt=0.0, le=1.0)  # target capped at this share of mu g


@dataclass(frozen=True)
class StepSteerParams:
    """ISO 7401 step steer: a ramp at ``rate_dps`` to the amplitude (deg), then held."""

    lead_s: float = _p("s", 1.0, ge=0.5, le=10.0)
    rate_dps: float = _p("deg/s", 350.0, gt=0.0, le=2000.0)
    after_s: float = _p("s", 4.0, gt=1.0, le=30.0)


@dataclass(frozen=True)
class SineParams:
    """A single steering sine of ``frequency_hz``, amplitude in deg (a lane change)."""

    frequency_hz: float = _p("Hz", 1.0, gt=0.0, le=5.0)
    lead_s: float = _p("s", 1.0, ge=0.5, le=10.0)
    tail_s: float = _p("s", 3.0, ge=0.5, le=30.0)


@dataclass(frozen=True)
class ConeTrackParams:
    """A cone track driven by the path follower: ISO 3888-2 double lane change or a slalom.

    ``search_steps`` > 0: a bisection of the entry speed over [search_lo_kph, search_hi_kph]
    for the highest one without a cone hit (``search_steps`` runs more): ``max_clean_entry_kph``
    is the highest speed driven clean, ``min_hit_entry_kph`` the lowest driven with a hit (None:
    none was), within (hi - lo) / 2**search_steps of each other when both are found.
    """

    track: Literal["iso3888_2", "slalom"]
    vehicle_width_m: float = _p("m", 1.9, gt=1.0, le=3.0)
    front_overhang_m: float = _p("m", 0.95, ge=0.0, le=2.0)  # ahead of the front axle
    rear_overhang_m: float = _p("m", 1.0, ge=0.0, le=2.0)  # behind the rear axle
    cone_radius_m: float = _p("m", 0.15, gt=0.0, le=0.5)
    cone_spacing_m: float = _p("m", 18.0, gt=1.0, le=100.0)  # slalom
    cones: int = field(default=8, metadata={"ge": 2, "le": 50})  # slalom
    weave_m: float = _p("m", 1.5, gt=0.0, le=5.0)  # slalom: path amplitude at the cones
    lead_m: float = _p("m", 40.0, ge=5.0, le=500.0)
    path_margin_m: float = _p("m", 0.05, ge=0.0, le=1.0)  # iso3888_2: the body kept this far inside the lanes
    hold_speed: bool = False  # the accelerator holds the entry speed (else released at the start)
    search_steps: int = field(default=0, metadata={"ge": 0, "le": 10})
    search_lo_kph: float = _p("km/h", 50.0, gt=5.0, le=250.0)
    search_hi_kph: float = _p("km/h", 110.0, gt=5.0, le=250.0)


@dataclass(frozen=True)
class BrakeInTurnParams:
    """ISO 7975: a steady circle at the ay target (amplitude, g), entered along a clothoid, then a
    driver brake step with the wheel held."""

    ay_g: float = _p("g", 0.5, gt=0.0, le=1.5)
    entry_m: float = _p("m", 40.0, ge=0.0, le=500.0)  # the clothoid from the start into the circle
    settle_s: float = _p("s", 8.0, gt=1.0, le=60.0)
    ramp_s: float = _p("s", 0.15, ge=0.0, le=2.0)
    after_s: float = _p("s", 5.0, gt=1.0, le=30.0)
    ay_limit_mu_share: float = _p("-", 0.85, gt=0.0, le=1.0)


@dataclass(frozen=True)
class SplitMuBrakingParams:
    """Straight-line braking with the driver holding the lane (amplitude: driver pressure, bar)."""

    lead_s: float = _p("s", 1.0, ge=0.2, le=10.0)
    ramp_s: float = _p("s", 0.2, ge=0.0, le=2.0)
    max_s: float = _p("s", 12.0, gt=1.0, le=60.0)


@dataclass(frozen=True)
class StraightNoiseParams:
    """Straight driving (steering robot at 0) with band-limited noise (amplitude: RMS, deg)."""

    duration_s: float = _p("s", 10.0, gt=1.0, le=120.0)
    lead_s: float = _p("s", 0.5, ge=0.0, le=10.0)
    bandwidth_hz: float = _p("Hz", 2.0, gt=0.05, le=20.0)
    seed: int = field(default=1, metadata={"ge": 0})


PARAMS: dict[str, type[Any]] = {
    "swd": SwdParams,
    "sis": SisParams,
    "steady_state": SteadyParams,
    "step_steer": StepSteerParams,
    "sine": SineParams,
    "cone_track": ConeTrackParams,
    "brake_in_turn": BrakeInTurnParams,
    "split_mu_braking": SplitMuBrakingParams,
    "straight_noise": StraightNoiseParams,
}


@dataclass(frozen=True)
class ManoeuvreHeader:
    """The keys of a manoeuvre file other than ``params`` (checked by :func:`load_manoeuvre`)."""

    name: str
    kind: Literal[
        "swd",
        "sis",
        "steady_state",
        "step_steer",
        "sine",
        "cone_track",
        "brake_in_turn",
        "split_mu_braking",
        "straight_noise",
    ]
    description: str
    speed_kph: float = field(metadata=meta("km/h", gt=5.0, le=250.0))
    key_metric: str
    criteria: tuple[Criterion, ...]
    amplitude: AmplitudeSpec | None = None
    road: RoadSpec = field(default_factory=RoadSpec)
    driver: DriverSpec = field(default_factory=DriverSpec)


@dataclass(frozen=True)
class Manoeuvre:
    """A loaded, validated manoeuvre file."""

    header: ManoeuvreHeader
    params: Any  # the kind's dataclass from PARAMS
    path: Path
    text_hash: str

    @property
    def name(self) -> str:
        return self.header.name

    @property
    def relative(self) -> bool:
        """Some criterion compares with the implicit NMPC's run of the same conditions."""
        return any(c.relative for c in self.header.criteria)


def load_manoeuvre(path: Path) -> Manoeuvre:
    """Read and check one manoeuvre file; ConfigError names the file and the key."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(path, "", f"cannot read: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(path, "", f"malformed YAML: {getattr(exc, 'problem', exc)}") from None
    if not isinstance(data, dict):
        raise ConfigError(path, "", "top level must be a mapping")
    body = {k: v for k, v in data.items() if k != "params"}
    for key, cls in (("amplitude", AmplitudeSpec), ("road", RoadSpec), ("driver", DriverSpec)):
        if isinstance(body.get(key), dict):  # checked on its own first: the message names its own key
            _nested(cls, body[key], path, key)
    header = settings.from_mapping(ManoeuvreHeader, body, path)
    if header.name != path.stem:
        raise ConfigError(path, "name", f"must be the file's name {path.stem!r}, got {header.name!r}")
    params: Any = _nested(PARAMS[header.kind], data.get("params", {}) or {}, path, "params")
    if header.amplitude is None and header.kind not in ("sis", "cone_track"):
        raise ConfigError(path, "amplitude", f"a {header.kind} manoeuvre needs amplitude: {{default, unit}}")
    for i, c in enumerate(header.criteria):
        if c.metric not in KNOWN_METRICS[header.kind] and c.metric not in COMMON_METRICS:
            raise ConfigError(
                path,
                f"criteria[{i}].metric",
                f"unknown metric {c.metric!r} for a {header.kind} manoeuvre; known: "
                + ", ".join((*COMMON_METRICS, *KNOWN_METRICS[header.kind])),
            )
    return Manoeuvre(header, params, path, hashlib.sha256(text.encode()).hexdigest()[:16])


def _nested(cls: type[Any], data: Any, path: Path, key: str) -> Any:
    """``data`` as ``cls``, a ConfigError naming ``key.<inner key>``."""
    try:
        return settings.from_mapping(cls, data, path)
    except ConfigError as exc:
        raise ConfigError(path, f"{key}.{exc.key}" if exc.key else key, exc.reason) from None


def library(directory: Path = MANOEUVRE_DIR) -> dict[str, Manoeuvre]:
    """Every manoeuvre file of ``directory`` by name."""
    return {p.stem: load_manoeuvre(p) for p in sorted(directory.glob("*.yaml"))}


def resolve(names: list[str], directory: Path = MANOEUVRE_DIR) -> list[Manoeuvre]:
    """The manoeuvres named (``all`` = every one); ValueError names an unknown one."""
    lib = library(directory)
    if names == ["all"]:
        return list(lib.values())
    unknown = [n for n in names if n not in lib]
    if unknown:
        raise ValueError(f"unknown manoeuvre(s) {', '.join(unknown)}; the library has {', '.join(lib)}")
    return [lib[n] for n in names]


COMMON_METRICS = (
    "max_beta_deg",
    "max_alpha_r_deg",
    "max_yaw_rate_error_dps",
    "speed_loss_kph",
    "brake_time_s",
    "max_request_bar",
    "degraded_ticks",
)
KNOWN_METRICS: dict[str, tuple[str, ...]] = {
    "swd": ("r13h_pass", "J1_pct", "J2_pct", "lateral_displacement_m", "yaw_overshoot_dps"),
    "sis": ("sis_fit", "A_deg", "max_ay_g"),
    "steady_state": ("ay_target_g", "ay_hold_g", "ay_error_pct", "swa_hold_deg"),
    "step_steer": ("yaw_rate_steady_dps", "yaw_rate_response_s", "yaw_rate_overshoot_pct", "ay_steady_g"),
    "sine": ("yaw_rate_peak_dps", "lateral_offset_m", "final_heading_deg"),
    "cone_track": (
        "cones_hit",
        "max_lateral_error_m",
        "exit_speed_kph",
        "max_clean_entry_kph",
        "min_hit_entry_kph",
    ),
    "brake_in_turn": (
        "ay_target_g",
        "ay_before_g",
        "yaw_rate_ratio_1s",
        "beta_1s_deg",
        "lateral_deviation_1s_m",
        "decel_1s_g",
        "swa_rate_rms_dps",
        "swa_osc_rms_deg",
        "swa_held_deg",
        "stopping_distance_m",
    ),
    "split_mu_braking": (
        "stopping_distance_m",
        "max_heading_deg",
        "max_lateral_deviation_m",
        "max_swa_deg",
        "swa_rms_deg",
        "swa_rate_rms_dps",
        "swa_osc_rms_deg",
    ),
    "straight_noise": ("swa_rms_deg", "final_lateral_offset_m"),
}


# ----------------------------------------------------------------------------------------------
# Running one scenario
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: manoeuvre, friction level, controller, speed and amplitude."""

    scenario: str
    mu: float
    controller: str
    speed_kph: float
    amplitude: float | None  # in the manoeuvre's amplitude unit; None: it has none
    amplitude_unit: str | None

    @property
    def run_id(self) -> str:
        amp = "" if self.amplitude is None else f"_{self.amplitude:g}{self.amplitude_unit}"
        return f"{self.scenario}_mu{self.mu:g}_{self.speed_kph:g}kph{amp}_{self.controller}"

    @property
    def cell(self) -> tuple[str, float, float, float | None]:
        """The conditions without the controller (runs of one cell are compared)."""
        return (self.scenario, self.mu, self.speed_kph, self.amplitude)


@dataclass(frozen=True)
class Check:
    """One evaluated criterion."""

    metric: str
    value: float | None
    limit: float
    op: Literal["le", "ge"]
    relative: bool
    ok: bool

    def why(self) -> str:
        word = "<=" if self.op == "le" else ">="
        rel = f" (implicit + {self.limit:g})" if self.relative else ""
        v = "n/a" if self.value is None else f"{self.value:.4g}"
        return f"{self.metric} {v} not {word} {self.limit:.4g}{rel}"


@dataclass
class ScenarioResult:
    """One run: its spec, record, metrics and the checks of its criteria (relative ones once judged)."""

    spec: RunSpec
    timeseries: Timeseries
    metrics: dict[str, float | None]
    checks: list[Check]
    wall_s: float
    cpu_s: float
    extra: dict[str, Any] = field(default_factory=dict)  # path, cones for the figures
    transport: str = "in-process"  # or the bus's log channel (udp:GROUP:PORT, vcan0, ...)
    bus_failures: list[str] = field(default_factory=list)  # the bus checks' failures (hil.harness.BusRun)

    @property
    def passed(self) -> bool:
        return all(c.ok for c in self.checks) and self.timeseries.all_finite() and not self.bus_failures

    @property
    def why(self) -> list[str]:
        out = [c.why() for c in self.checks if not c.ok]
        if not self.timeseries.all_finite():
            out.append("non-finite state")
        return out + self.bus_failures

    def entry(self) -> dict[str, Any]:
        """The run's entry of ``summary.json``."""
        s = self.spec
        return json_safe(
            {
                "id": s.run_id,
                "scenario": s.scenario,
                "mu": s.mu,
                "controller": s.controller,
                "speed_kph": s.speed_kph,
                "amplitude": s.amplitude,
                "amplitude_unit": s.amplitude_unit,
                "pass": self.passed,
                "why": self.why,
                **self.metrics,
                "checks": [asdict(c) for c in self.checks],
                "transport": self.transport,
                "bus_failures": self.bus_failures,
                "wall_s": round(self.wall_s, 3),
                "cpu_s": round(self.cpu_s, 3),
            }
        )  # type: ignore[return-value]


def plant_params_for(base: PlantParams, manoeuvre: Manoeuvre, mu: float) -> PlantParams:
    """The plant of a run: the manoeuvre's road pattern on the friction level ``mu``."""
    env = replace(base.environment, road_friction_scale=mu)
    return replace(base, environment=env, road=manoeuvre.header.road.plant_road())


_BASE: dict[str, Any] = {}


# Controllers whose construction costs more than a run's share: the explicit law is loaded, checked
# and hashed (about a second of CPU), the C library opened. One per process, reset before every run
# (its state is the C firmware's, which ``reset`` re-initialises in full).
REUSED_CONTROLLERS = frozenset({"explicit"})
_CONTROLLERS: dict[str, Controller] = {}


def _controller(name: str) -> Controller:
    """The controller block of a run: a fresh one, or this process's one reset for the names of
    ``REUSED_CONTROLLERS``."""
    if name not in REUSED_CONTROLLERS:
        return controllers.make_controller(name)
    block = _CONTROLLERS.get(name)
    if block is None:
        block = _CONTROLLERS[name] = controllers.make_controller(name)
    block.reset()
    return block


def _defaults() -> tuple[PlantParams, TestSettings, ControllerConfig]:
    if not _BASE:
        _BASE["plant"] = settings.load(PlantParams, PLANT_PATH)
        _BASE["test"] = settings.load(TestSettings, R13H_PATH)
        _BASE["ctrl"] = settings.load(ControllerConfig, CONTROLLER_CONFIG)
    return _BASE["plant"], _BASE["test"], _BASE["ctrl"]


@dataclass(frozen=True)
class BusOption:
    """The bus a scenario runs over (``--bus``/``--channel``), resolved where the run executes
    (udp without a channel: a port of that process, so parallel workers do not hear each other)."""

    kind: str
    channel: str | None = None


class DrivenBusLoop(BusLoop):
    """A scenario's closed loop over a CAN bus, lockstep: the ECU as its own process
    (:class:`hil.harness.NodeSession`) and the plant node with the driver in the loop in this
    process (the driver is the plant side's model, as on a HIL bench), every frame recorded.

    Same ``run_driven`` as :class:`hil.closedloop.InProcessLoop`; every run is checked as
    the series' bus runs are (:meth:`hil.harness.BusLoop.check_recording`: frame checks, lost
    frames, ECU faults) and ``failures`` lists what failed, except ``release_at_end`` (a
    scenario ends with its manoeuvre, when the ESC may still be braking; a series' run ends
    after the car has settled) and, in a run where the driver brakes, the pressure checks that
    take the actual pressure for the response to the ESC's requests alone
    (``DRIVER_BRAKE_EXEMPT``: the driver's pressure is on the calipers too).
    The plant waits up to ``LOCKSTEP_ANSWER_S`` for the ECU's answer to a tick and the recording
    up to ``DRAIN_TIMEOUT_S`` for the run's last frames, so a loaded machine changes no result.
    """

    PLANT_PROCESS = False
    LOCKSTEP_ANSWER_S = 30.0
    DRAIN_TIMEOUT_S = 30.0  # the recorder's thread may be starved on a loaded machine: no loss then
    EXEMPT = ("release_at_end",)
    DRIVER_BRAKE_EXEMPT = ("no_pressure_while_inactive", "delay_and_lag")

    def __init__(
        self,
        controller: str,
        bus: BusOption,
        closed_loop: ClosedLoopSettings,
        *,
        plant_params: PlantParams,
        record_dir: Path,
        yaw_rate_bound_radps: float,
    ) -> None:
        super().__init__(
            controller,
            bus=bus.kind,
            channel=bus.channel,
            mode="lockstep",
            record_dir=record_dir,
            plant_params=plant_params,
            yaw_rate_bound_radps=yaw_rate_bound_radps,
        )
        self.node_config = dataclasses.replace(
            self.plant_node,
            input_step_s=closed_loop.input_step_s,
            record_period_s=closed_loop.record_period_s,
            answer_timeout_s=max(self.plant_node.answer_timeout_s, self.LOCKSTEP_ANSWER_S),
        )
        self.ecu_trace: dict[str, np.ndarray] = {}
        self.node: plant_node.PlantNode | None = None
        self.driver_braked: list[bool] = []  # per run: the driver's brake pedal was used

    def start(self) -> DrivenBusLoop:
        if not self._started:
            super().start()  # the recording and the ECU process (PLANT_PROCESS is False)
            self.node = plant_node.PlantNode(
                Plant(self.plant_params), self.node_config, open_bus(self.spec), secoc=SecOC(self.key)
            )
            self.node.session_seed = bytes.fromhex(self.session.session_seed)  # as the run command's
            self.node.start()
        return self

    def close(self) -> None:
        if self.node is not None:
            self.node.stop()
            self.node.bus.shutdown()  # type: ignore[union-attr]
            self.node = None
        super().close()

    def run_driven(
        self,
        driver: Driver,
        *,
        v0_mps: float,
        plant_params: PlantParams | None = None,
        stop: StopCondition | None = None,
    ) -> Timeseries:
        self.start()
        self.driver_braked.append(driver.brake is not None)
        assert self.node is not None and self.session.ecu is not None
        index = len(self.runs)
        if plant_params is not None:
            self.node.set_params(plant_params)
        trace = self.work_dir / f"run{index:03d}.ecu.npz"
        self.memory.take()  # frames between runs are in bus.log but belong to no run
        self.session.marker(index, start=True)
        time.sleep(0.02)  # the marker reaches every receiver before the run's frames
        command = control.RunCommand(run=index, trace=str(trace), session=self.session.session_seed)
        self.session.ecu.send(command)
        self.session.ecu.wait(control.Started, 30.0)
        report, rows = self.node.run_driven(index, driver, v0_mps, stop=stop)
        self.session.ecu.send(control.StopCommand(wait=True))
        ecu_report = self.session.ecu.report(30.0)
        self.session.marker(index, start=False)
        p = plant_node.trace_arrays(rows)
        self.ecu_trace = dict(np.load(trace))
        self.check_recording(index, json.loads(report.to_json()), ecu_report, p, self.ecu_trace)
        return timeseries_from_traces(p, self.ecu_trace, yaw_rate_bound_radps=self.yaw_rate_bound_radps)

    @property
    def failures(self) -> list[str]:
        """What failed in the bus checks of every run so far (``run N: why``)."""
        out = []
        for r, braked in zip(self.runs, self.driver_braked, strict=True):
            exempt = self.EXEMPT + (self.DRIVER_BRAKE_EXEMPT if braked else ())
            for check, why in r.failures():
                if not (check == "pressure" and why.split(" ", 1)[0] in exempt):
                    out.append(f"bus run {r.index}: {why}")
        return out


def run_scenario(
    manoeuvre: Manoeuvre,
    spec: RunSpec,
    *,
    plant_params: PlantParams | None = None,
    test: TestSettings | None = None,
    bus: BusOption | None = None,
    record_dir: Path | None = None,
) -> ScenarioResult:
    """Run ``spec`` (its controller, friction level, speed and amplitude) and evaluate it:
    in-process, or over ``bus`` (:class:`DrivenBusLoop`; ``record_dir`` receives bus.log and the
    ECU's stderr and traces, default a new temporary directory).

    The relative criteria (``le_implicit_plus``) are left for :func:`judge_relative`; their
    checks are not in the result until then.
    """
    base, test0, ctrl = _defaults()
    plant_params = plant_params or base
    test = test or test0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    params = plant_params_for(plant_params, manoeuvre, spec.mu)
    bound = controllers.yaw_rate_error_bound_radps(spec.controller)
    loop: InProcessLoop | DrivenBusLoop
    if bus is None:
        block = _controller(spec.controller)
        loop = InProcessLoop(params, block, test.closed_loop, yaw_rate_bound_radps=bound)
        tick_s, transport = loop.ecu.controller.period_s, "in-process"
    else:
        where = record_dir if record_dir is not None else Path(tempfile.mkdtemp(prefix="brakehil-scenario-"))
        loop = DrivenBusLoop(
            spec.controller, bus, test.closed_loop, plant_params=params, record_dir=where,
            yaw_rate_bound_radps=bound,
        )
        tick_s, transport = loop.ecu_node.period_s, loop.spec.log_channel
    try:
        ctx = _Context(manoeuvre, spec, params, test, loop)
        ts, metrics, extra = RUNNERS[manoeuvre.header.kind](ctx)
    finally:
        loop.finish()
    mu_low = spec.mu * manoeuvre.header.road.lowest_friction()
    degraded = float(loop.runs[-1].ecu.get("degraded_ticks", 0))
    metrics = {**common_metrics(ts, loop.ecu_trace, degraded, tick_s, ctrl, mu_low), **metrics}
    checks = [absolute_check(c, metrics) for c in manoeuvre.header.criteria if not c.relative]
    failures = loop.failures if isinstance(loop, DrivenBusLoop) else []
    return ScenarioResult(
        spec, ts, metrics, checks, time.perf_counter() - wall0, time.process_time() - cpu0, extra,
        transport, failures,
    )


def absolute_check(c: Criterion, metrics: dict[str, float | None]) -> Check:
    v = metrics.get(c.metric)
    limit = float(c.le if c.le is not None else c.ge)  # type: ignore[arg-type]
    op: Literal["le", "ge"] = "le" if c.le is not None else "ge"
    ok = v is not None and math.isfinite(v) and (v <= limit if op == "le" else v >= limit)
    return Check(c.metric, v, limit, op, False, bool(ok))


def judge_relative(
    manoeuvre: Manoeuvre, metrics: dict[str, Any], reference: dict[str, Any] | None
) -> list[Check]:
    """The checks of the relative criteria of a run's ``metrics`` against the implicit run's
    (``reference``; None: not available, the check fails and says so)."""
    out = []
    for c in manoeuvre.header.criteria:
        if not c.relative:
            continue
        v = metrics.get(c.metric)
        ref = None if reference is None else reference.get(c.metric)
        margin = float(c.le_implicit_plus)  # type: ignore[arg-type]
        limit = math.nan if ref is None else float(ref) + margin
        ok = v is not None and ref is not None and float(v) <= limit + 1e-9
        out.append(Check(c.metric, v, limit if ref is not None else margin, "le", True, bool(ok)))
    return out


def common_metrics(
    ts: Timeseries,
    ecu_trace: dict[str, np.ndarray],
    degraded_ticks: float,
    tick_s: float,
    ctrl: ControllerConfig,
    mu_low: float,
) -> dict[str, float | None]:
    """The metrics of every run (see the module docstring) from its record, the ECU's trace of
    its last drive, the ECU's degraded ticks and the tick period."""
    v = np.maximum(np.hypot(ts.vx_mps, ts.vy_mps), 1.0)
    ref = ctrl.references
    lin = v / (ctrl.vehicle.wheelbase_m + ref.understeer_gradient_rad * v * v / ctrl.vehicle.gravity_mps2)
    lin = lin * ts.delta_rad
    pmax = mu_low * ref.ay_max_mps2 / v
    r_ref = ref.cm * pmax * (2.0 / math.pi) * np.arctan(ref.ck * lin / pmax * (math.pi / 2.0))
    p_ecu = ecu_trace.get("p_req_bar", np.zeros((0, 4)))
    braking = int(np.sum(np.max(p_ecu, axis=1) > BRAKE_THRESHOLD_BAR)) if p_ecu.size else 0
    v_ground = np.hypot(ts.vx_mps, ts.vy_mps)
    moving = v_ground >= MOVING_MPS  # sideslip and slip angles of a car coming to rest mean nothing

    def peak(x: np.ndarray) -> float:
        return float(np.degrees(np.max(np.abs(x[moving])))) if np.any(moving) else 0.0

    return {
        "max_beta_deg": peak(ts.beta_rad),
        "max_alpha_r_deg": peak(ts.alpha_r_rad),
        "max_yaw_rate_error_dps": peak(ts.yaw_rate_radps - r_ref),
        "speed_loss_kph": float(3.6 * (v_ground[0] - v_ground[-1])),
        "brake_time_s": round(braking * tick_s, 6),
        "max_request_bar": float(np.max(p_ecu)) if p_ecu.size else 0.0,
        "degraded_ticks": degraded_ticks,
    }


# ----------------------------------------------------------------------------------------------
# The kinds
# ----------------------------------------------------------------------------------------------


@dataclass
class _Context:
    manoeuvre: Manoeuvre
    spec: RunSpec
    params: PlantParams
    test: TestSettings
    loop: InProcessLoop | DrivenBusLoop

    @property
    def v0(self) -> float:
        return self.spec.speed_kph / 3.6

    @property
    def amplitude(self) -> float:
        a = self.spec.amplitude
        if a is None:
            raise ValueError(f"{self.manoeuvre.name}: no amplitude")
        return a

    @property
    def vehicle(self) -> VehicleKnowledge:
        return VehicleKnowledge.of(self.params)

    @property
    def dt(self) -> float:
        return self.test.closed_loop.input_step_s

    def drive(self, driver: Driver, stop: Callable[[Measurement], bool] | None = None) -> Timeseries:
        return self.loop.run_driven(driver, v0_mps=self.v0, plant_params=self.params, stop=stop)


Outcome = tuple[Timeseries, dict[str, float | None], dict[str, Any]]


def _window(ts: Timeseries, t0: float, t1: float) -> np.ndarray:
    return (ts.t_s >= t0) & (ts.t_s <= t1)


STEERING_OSC_HZ = 1.0  # a driver's corrections on a circle or a straight lie below this


def steering_metrics(ts: Timeseries, window: np.ndarray) -> dict[str, float | None]:
    """How calmly the driver steered over ``window`` (a mask of the record): the RMS of the
    steering-wheel rate (deg/s) and the RMS of the steering-wheel angle's content above
    ``STEERING_OSC_HZ`` (deg; a 2nd-order Butterworth high-pass run forward and backward): an
    oscillating driver has both large, a driver holding a circle or a lane has both small."""
    t, swa = ts.t_s[window], np.degrees(ts.swa_rad[window])
    if t.size < 32:
        return {"swa_rate_rms_dps": None, "swa_osc_rms_deg": None}
    rate = np.gradient(swa, t)
    fs = 1.0 / float(np.median(np.diff(t)))
    sos = butter(2, STEERING_OSC_HZ, btype="highpass", fs=fs, output="sos")
    osc = sosfiltfilt(sos, swa - np.polyval(np.polyfit(t - t[0], swa, 1), t - t[0]))
    return {
        "swa_rate_rms_dps": float(np.sqrt(np.mean(rate**2))),
        "swa_osc_rms_deg": float(np.sqrt(np.mean(osc**2))),
    }


def yaw_overshoot_dps(ts: Timeseries, t0_s: float, direction_sign: float) -> float:
    """The largest yaw rate towards the first steer's side after the completion of steer T0 (deg/s,
    0 when there is none): how far the car swings back past straight ahead after the second lobe."""
    after = ts.t_s >= t0_s
    if not np.any(after):
        return 0.0
    return max(0.0, float(np.degrees(np.max(direction_sign * ts.yaw_rate_radps[after]))))


def _run_swd(ctx: _Context) -> Outcome:
    p: SwdParams = ctx.manoeuvre.params
    test = ctx.test
    amp_deg = ctx.amplitude * p.a_of(test)
    profile: SwdProfile = swd_profile(test.swd, test.criteria, amp_deg, p.direction)
    ts = ctx.drive(Driver(OpenLoopSteer(profile, ctx.dt), profile.duration_s))
    m: dict[str, float | None] = {"r13h_pass": 0.0, "J1_pct": None, "J2_pct": None}
    m["lateral_displacement_m"] = None
    m["yaw_overshoot_dps"] = None
    try:
        sm = evaluate_swd(
            ts.t_s,
            ts.swa_rad,
            ts.yaw_rate_radps,
            ts.ay_mps2,
            amplitude_A=ctx.amplitude,
            filters=test.filters,
            criteria=test.criteria,
        )
        m.update(
            r13h_pass=float(sm.passed),
            J1_pct=sm.J1_pct,
            J2_pct=sm.J2_pct,
            lateral_displacement_m=sm.lateral_displacement_m,
            yaw_overshoot_dps=yaw_overshoot_dps(ts, sm.t0_s, sm.direction_sign),
        )
    except MetricsError:
        pass
    return ts, m, {}


def _run_sis(ctx: _Context) -> Outcome:
    p: SisParams = ctx.manoeuvre.params
    test = ctx.test
    profile = sis_profile(test.sis, p.direction)
    limit = test.sis.ay_stop_g * G_MPS2
    driver = Driver(OpenLoopSteer(profile, ctx.dt), profile.duration_s)
    ts = ctx.drive(driver, lambda m: abs(m.ay_mps2) >= limit)
    m: dict[str, float | None] = {"sis_fit": 0.0, "A_deg": None}
    m["max_ay_g"] = float(np.max(np.abs(ts.ay_mps2)) / G_MPS2)
    try:
        fit = evaluate_sis(
            ts.t_s, ts.swa_rad, ts.ay_mps2, direction=p.direction, t_steer_s=profile.t_start_s,
            filters=test.filters, sis=test.sis,
        )
        m.update(sis_fit=1.0, A_deg=fit.A_deg)
    except MetricsError:
        pass
    return ts, m, {}


def _ay_target(ctx: _Context, ay_g: float, share: float) -> float:
    mu_low = ctx.spec.mu * ctx.manoeuvre.header.road.lowest_friction()
    return min(ay_g, share * mu_low)


def _run_steady(ctx: _Context) -> Outcome:
    p: SteadyParams = ctx.manoeuvre.params
    ay_g = _ay_target(ctx, ctx.amplitude, p.ay_limit_mu_share)
    hold_from = p.lead_s + p.ramp_s + p.settle_s
    duration = hold_from + p.hold_s
    steer = AyTargetSteer(
        ay_g * G_MPS2, ctx.vehicle, t_start_s=p.lead_s, ramp_s=p.ramp_s, hold_from_s=hold_from
    )
    ts = ctx.drive(Driver(steer, duration, speed=SpeedHold(ctx.v0, until_s=duration)))
    w = _window(ts, hold_from, duration)
    ay = float(np.mean(np.abs(ts.ay_mps2[w])) / G_MPS2)
    return ts, {
        "ay_target_g": ay_g,
        "ay_hold_g": ay,
        "ay_error_pct": 100.0 * abs(ay - ay_g) / ay_g,
        "swa_hold_deg": float(np.degrees(np.mean(ts.swa_rad[w]))),
    }, {}


@dataclass(frozen=True)
class _RampProfile:
    t_start_s: float
    rate_radps: float
    amplitude_rad: float

    def swa_rad(self, t_s: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        return np.clip(self.rate_radps * (t - self.t_start_s), 0.0, self.amplitude_rad)


@dataclass(frozen=True)
class _SineProfile:
    t_start_s: float
    frequency_hz: float
    amplitude_rad: float

    def swa_rad(self, t_s: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t_s, dtype=float) - self.t_start_s
        inside = (t >= 0.0) & (t < 1.0 / self.frequency_hz)
        return np.where(inside, self.amplitude_rad * np.sin(2.0 * math.pi * self.frequency_hz * t), 0.0)


def _run_step_steer(ctx: _Context) -> Outcome:
    p: StepSteerParams = ctx.manoeuvre.params
    amp = math.radians(ctx.amplitude)
    prof = _RampProfile(p.lead_s, math.radians(p.rate_dps), amp)
    t_half = p.lead_s + 0.5 * amp / prof.rate_radps
    duration = p.lead_s + amp / prof.rate_radps + p.after_s
    ts = ctx.drive(Driver(OpenLoopSteer(prof, ctx.dt), duration, speed=SpeedHold(ctx.v0, until_s=duration)))
    r = ts.yaw_rate_radps
    steady = float(np.mean(r[_window(ts, duration - 1.0, duration)]))
    peak = float(np.max(r)) if steady >= 0 else float(np.min(r))
    after = ts.t_s >= t_half
    reached = np.nonzero(after & (np.abs(r) >= 0.9 * abs(steady)))[0]
    response = float(ts.t_s[reached[0]] - t_half) if reached.size and abs(steady) > 1e-3 else None
    return ts, {
        "yaw_rate_steady_dps": math.degrees(steady),
        "yaw_rate_response_s": response,
        "yaw_rate_overshoot_pct": 100.0 * (peak / steady - 1.0) if abs(steady) > 1e-3 else None,
        "ay_steady_g": float(np.mean(ts.ay_mps2[_window(ts, duration - 1.0, duration)]) / G_MPS2),
    }, {}


def _run_sine(ctx: _Context) -> Outcome:
    p: SineParams = ctx.manoeuvre.params
    prof = _SineProfile(p.lead_s, p.frequency_hz, math.radians(ctx.amplitude))
    duration = p.lead_s + 1.0 / p.frequency_hz + p.tail_s
    ts = ctx.drive(Driver(OpenLoopSteer(prof, ctx.dt), duration))
    return ts, {
        "yaw_rate_peak_dps": float(np.degrees(np.max(np.abs(ts.yaw_rate_radps)))),
        "lateral_offset_m": float(ts.y_m[-1] - ts.y_m[0]),
        "final_heading_deg": float(np.degrees(ts.psi_rad[-1])),
    }, {}


def _differences(n: int, order: int, h: float) -> sparse.csr_matrix:
    """The ``order``-th finite differences of n samples spaced ``h``, as a sparse matrix."""
    d = sparse.eye(n, format="csr")
    for _ in range(order):
        d = d[1:] - d[:-1]
    return (d / h**order).tocsr()


def corridor_path(xs: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> DriverPath:
    """A drivable path y(x) through a corridor (``lower <= y <= upper`` at every X of the evenly
    spaced ``xs``), from two linear programmes: the least possible peak curvature (|y''|), then,
    with the curvature held within ``CURVATURE_SLACK`` times that peak, the least total
    variation of the curvature's rate (L1 norm of the 4th differences): a curvature that ramps
    (as a clothoid's) rather than steps, at no more than the slack above the least peak."""
    n, h = xs.size, float(xs[1] - xs[0])
    bounds = [
        (lo if np.isfinite(lo) else None, max(up, lo + 1e-6) if np.isfinite(up) else None)
        for lo, up in zip(lower, upper, strict=True)
    ]
    d2 = _differences(n, 2, h)
    m2 = d2.shape[0]
    col = sparse.csr_matrix(np.ones((m2, 1)))
    peak = linprog(  # min t with -t <= y'' <= t
        np.r_[np.zeros(n), 1.0],
        A_ub=sparse.vstack([sparse.hstack([d2, -col]), sparse.hstack([-d2, -col])]),
        b_ub=np.zeros(2 * m2),
        bounds=[*bounds, (0.0, None)],
        method="highs",
    )
    if not peak.success:
        raise ValueError(f"no path through the corridor: {peak.message}")
    cap = CURVATURE_SLACK * float(peak.x[-1])
    d4 = _differences(n, 4, h)
    m4 = d4.shape[0]
    eye, zero = sparse.eye(m4), sparse.csr_matrix((m2, m4))
    smooth = linprog(  # min sum s with -s <= D4 y <= s, |y''| <= cap
        np.r_[np.zeros(n), np.ones(m4)],
        A_ub=sparse.vstack(
            [sparse.hstack([d4, -eye]), sparse.hstack([-d4, -eye]), sparse.hstack([d2, zero]),
             sparse.hstack([-d2, zero])]
        ),
        b_ub=np.r_[np.zeros(2 * m4), np.full(2 * m2, cap)],
        bounds=[*bounds, *[(0.0, None)] * m4],
        method="highs",
    )
    return DriverPath(xs, (smooth if smooth.success else peak).x[:n])


def _iso3888_2(p: ConeTrackParams, params: PlantParams) -> tuple[DriverPath, np.ndarray, float]:
    """The ISO 3888-2 track: a path through its lanes, the cones (n x 2, each cone's inner edge on
    the lane boundary) and the track's end X.

    The path is the smoothest one (:func:`corridor_path`) on which the car's body keeps
    ``path_margin_m`` (at most half the room a lane leaves beside the body) inside every lane:
    for each CG position, every point of a lane boundary
    (every 0.5 m) that the body spans bounds the CG so that the body's side at that X, along
    the path's heading there, stays inside. The heading comes from the previous solution
    (``PATH_ITERATIONS`` passes from a straight car, averaged), so that a car yawed out of a
    lane may have its CG beyond the lane while its rear still passes the last cones."""
    width_m = p.vehicle_width_m
    w1, w3, w5 = 1.1 * width_m + 0.25, width_m + 1.0, max(1.3 * width_m + 0.25, 3.0)
    y3 = w1 / 2.0 + 1.0 + w3 / 2.0
    y5 = -w1 / 2.0 + w5 / 2.0
    x0_m = p.lead_m  # the car starts at X = 0, the entry lane's centre line
    lanes = [
        (x0_m, x0_m + 12.0, 0.0, w1),
        (x0_m + 25.5, x0_m + 36.5, y3, w3),
        (x0_m + 49.0, x0_m + 61.0, y5, w5),
    ]
    end = x0_m + 61.0
    xs = np.arange(-10.0, end + 60.0, 0.5)
    cones, edges = [], []
    for x0, x1, yc, w in lanes:
        for x in np.linspace(x0, x1, max(int((x1 - x0) / 3.0) + 1, 2)):
            cones += [(x, yc - w / 2.0 - p.cone_radius_m), (x, yc + w / 2.0 + p.cone_radius_m)]
        # the margin: path_margin_m, at most half the room the lane leaves beside the body
        inset = min(p.path_margin_m, 0.25 * (w - width_m))
        edges += [(x, yc - w / 2.0 + inset, yc + w / 2.0 - inset) for x in np.arange(x0, x1 + 1e-9, 0.5)]
    ex, e_lo, e_hi = (np.asarray(c)[:, None] for c in zip(*edges, strict=True))
    front = params.body.lf_m + p.front_overhang_m
    rear = params.body.lr_m + p.rear_overhang_m
    half = 0.5 * width_m
    psi = np.zeros(xs.size)
    path = DriverPath(xs, np.zeros(xs.size))
    for _ in range(PATH_ITERATIONS):
        c, t = np.cos(psi)[None, :], np.tan(psi)[None, :]
        spans = (xs[None, :] - rear * c <= ex) & (ex <= xs[None, :] + front * c)  # edge point x CG sample
        rise = (ex - xs[None, :]) * t  # the body side's lateral rise from the CG's X to the edge point's
        lower = np.max(np.where(spans, e_lo + half / c - rise, -np.inf), axis=0)
        upper = np.min(np.where(spans, e_hi - half / c - rise, np.inf), axis=0)
        lower[xs < 0.0], upper[xs < 0.0] = 0.0, 0.0  # the approach on the entry lane's centre
        lower[xs > end + 30.0], upper[xs > end + 30.0] = y5, y5  # and on the exit lane's after it
        path = corridor_path(xs, lower, upper)
        psi = 0.5 * (psi + np.arctan(np.gradient(path.y, xs)))
    return path, np.asarray(cones), end


def _slalom(p: ConeTrackParams) -> tuple[DriverPath, np.ndarray, float]:
    x_first = p.lead_m  # the car starts at X = 0 on the cones' line
    x_last = x_first + p.cone_spacing_m * (p.cones - 1)
    xs = np.arange(-10.0, x_last + 80.0, 0.5)
    # the weave y = A cos(pi (x - x_first) / spacing) passes the cones (at y = 0) left and right in turn
    inside = (xs >= x_first - 0.5 * p.cone_spacing_m) & (xs <= x_last + 0.5 * p.cone_spacing_m)
    ys = np.where(inside, p.weave_m * np.cos(math.pi * (xs - x_first) / p.cone_spacing_m), 0.0)
    cones = np.column_stack([x_first + np.arange(p.cones) * p.cone_spacing_m, np.zeros(p.cones)])
    return DriverPath(xs, ys), cones, x_last


def cones_hit(ts: Timeseries, cones: np.ndarray, p: ConeTrackParams, params: PlantParams) -> int:
    """Cones the car's outline (a rectangle) touched at any recorded sample."""
    front = params.body.lf_m + p.front_overhang_m
    rear = params.body.lr_m + p.rear_overhang_m
    half = 0.5 * p.vehicle_width_m
    dx = cones[None, :, 0] - ts.x_m[:, None]
    dy = cones[None, :, 1] - ts.y_m[:, None]
    c, s = np.cos(ts.psi_rad)[:, None], np.sin(ts.psi_rad)[:, None]
    xb, yb = c * dx + s * dy, -s * dx + c * dy
    ex = np.maximum(np.maximum(xb - front, -rear - xb), 0.0)
    ey = np.maximum(np.abs(yb) - half, 0.0)
    touched = np.hypot(ex, ey) <= p.cone_radius_m
    return int(np.sum(np.any(touched, axis=0)))


def _run_cone_track(ctx: _Context) -> Outcome:
    p: ConeTrackParams = ctx.manoeuvre.params
    if p.track == "iso3888_2":
        path, cones, x_end = _iso3888_2(p, ctx.params)
    else:
        path, cones, x_end = _slalom(p)

    def drive(v0: float) -> Timeseries:
        follower = ctx.manoeuvre.header.driver.follower(path, ctx.vehicle)
        duration = (x_end + 30.0) / max(v0 * 0.5, 1.0)
        speed = SpeedHold(v0, until_s=duration if p.hold_speed else 0.0)
        return ctx.loop.run_driven(
            Driver(follower, duration, speed=speed),
            v0_mps=v0,
            plant_params=ctx.params,
            stop=lambda m: m.x_m > x_end + 30.0 or math.hypot(m.vx_mps, m.vy_mps) < 1.0,
        )

    clean: float | None = None  # the highest entry speed driven without a cone hit
    hit: float | None = None  # the lowest entry speed driven with one
    if p.search_steps > 0:
        lo, hi = p.search_lo_kph, p.search_hi_kph
        for _ in range(p.search_steps):
            mid = 0.5 * (lo + hi)
            if cones_hit(drive(mid / 3.6), cones, p, ctx.params) == 0:
                lo = clean = mid
            else:
                hi = hit = mid
    ts = drive(ctx.v0)
    err = path.lateral_errors(ts.x_m, ts.y_m)
    return ts, {
        "cones_hit": float(cones_hit(ts, cones, p, ctx.params)),
        "max_lateral_error_m": float(np.max(np.abs(err))),
        "exit_speed_kph": float(3.6 * math.hypot(ts.vx_mps[-1], ts.vy_mps[-1])),
        "max_clean_entry_kph": clean,
        "min_hit_entry_kph": hit,
    }, {"path": (path.x.tolist(), path.y.tolist()), "cones": cones.tolist()}


def _run_brake_in_turn(ctx: _Context) -> Outcome:
    p: BrakeInTurnParams = ctx.manoeuvre.params
    ay_g = _ay_target(ctx, p.ay_g, p.ay_limit_mu_share)
    radius = ctx.v0**2 / (ay_g * G_MPS2)
    path = DriverPath.circle(radius, lead_m=20.0, turns=1.2, entry_m=p.entry_m)
    t_b = p.settle_s
    follower = ctx.manoeuvre.header.driver.follower(path, ctx.vehicle)
    driver = Driver(
        HoldFrom(follower, t_b),
        t_b + p.after_s,
        speed=SpeedHold(ctx.v0, until_s=t_b),
        brake=BrakeStep(t_b, ctx.amplitude, p.ramp_s),
    )
    ts = ctx.drive(driver, lambda m: m.t_s > t_b and math.hypot(m.vx_mps, m.vy_mps) < 0.5)
    r_b = float(np.interp(t_b, ts.t_s, ts.yaw_rate_radps))
    r_1 = float(np.interp(t_b + 1.0, ts.t_s, ts.yaw_rate_radps))
    i_b = int(np.searchsorted(ts.t_s, t_b))
    seg = np.hypot(np.diff(ts.x_m[i_b:]), np.diff(ts.y_m[i_b:]))
    stopped = math.hypot(ts.vx_mps[-1], ts.vy_mps[-1]) < 1.0
    i_1 = int(np.searchsorted(ts.t_s, t_b + 1.0))
    lat = path.lateral_errors(ts.x_m[i_1 : i_1 + 1], ts.y_m[i_1 : i_1 + 1]) if i_1 < len(ts) else [math.nan]
    before = _window(ts, t_b - 1.0, t_b)
    v = np.hypot(ts.vx_mps, ts.vy_mps)
    v_b, v_1 = float(np.interp(t_b, ts.t_s, v)), float(np.interp(t_b + 1.0, ts.t_s, v))
    held = ts.t_s >= t_b + 0.05
    return ts, {
        "ay_target_g": ay_g,
        "ay_before_g": float(np.mean(ts.ay_mps2[before]) / G_MPS2),
        "yaw_rate_ratio_1s": r_1 / r_b if abs(r_b) > 1e-3 else None,
        "beta_1s_deg": math.degrees(float(np.interp(t_b + 1.0, ts.t_s, ts.beta_rad))),
        "lateral_deviation_1s_m": float(lat[0]),
        "decel_1s_g": (v_b - v_1) / G_MPS2 if i_1 < len(ts) else None,
        # the circle's second half, before the brake: the driver holds it without oscillating
        **steering_metrics(ts, _window(ts, 0.5 * t_b, t_b)),
        "swa_held_deg": float(np.degrees(np.ptp(ts.swa_rad[held]))) if np.any(held) else None,
        "stopping_distance_m": float(np.sum(seg)) if stopped else None,
    }, {"path": (path.x.tolist(), path.y.tolist())}


def _run_split_mu(ctx: _Context) -> Outcome:
    p: SplitMuBrakingParams = ctx.manoeuvre.params
    path = DriverPath.straight(ctx.v0 * p.max_s + 100.0)
    follower = ctx.manoeuvre.header.driver.follower(path, ctx.vehicle)
    driver = Driver(
        follower,
        p.max_s,
        speed=SpeedHold(ctx.v0, until_s=p.lead_s),
        brake=BrakeStep(p.lead_s, ctx.amplitude, p.ramp_s),
    )
    ts = ctx.drive(driver, lambda m: m.t_s > p.lead_s and math.hypot(m.vx_mps, m.vy_mps) < 0.5)
    i_b = int(np.searchsorted(ts.t_s, p.lead_s))
    stopped = math.hypot(ts.vx_mps[-1], ts.vy_mps[-1]) < 1.0
    seg = np.hypot(np.diff(ts.x_m[i_b:]), np.diff(ts.y_m[i_b:]))
    swa = ts.swa_rad[i_b:]
    return ts, {
        "stopping_distance_m": float(np.sum(seg)) if stopped else None,
        "max_heading_deg": float(np.degrees(np.max(np.abs(ts.psi_rad)))),
        "max_lateral_deviation_m": float(np.max(np.abs(ts.y_m))),
        "max_swa_deg": float(np.degrees(np.max(np.abs(swa)))),
        "swa_rms_deg": float(np.degrees(np.sqrt(np.mean(swa**2)))),
        # while braking above 5 m/s: the driver counter-steers the split brakes without oscillating
        **steering_metrics(ts, (ts.t_s >= p.lead_s) & (np.hypot(ts.vx_mps, ts.vy_mps) > 5.0)),
    }, {"path": ([0.0, float(np.max(ts.x_m))], [0.0, 0.0])}


@dataclass(frozen=True)
class _Zero:
    def swa_rad(self, t_s: np.ndarray | float) -> np.ndarray:
        return np.zeros_like(np.asarray(t_s, dtype=float))


def _run_straight_noise(ctx: _Context) -> Outcome:
    p: StraightNoiseParams = ctx.manoeuvre.params
    noise = SteeringNoise(
        math.radians(ctx.amplitude),
        bandwidth_hz=p.bandwidth_hz,
        seed=p.seed,
        t_start_s=p.lead_s,
        duration_s=p.duration_s - p.lead_s,
    )
    steer: Lateral = WithNoise(OpenLoopSteer(_Zero(), ctx.dt), noise)
    ts = ctx.drive(Driver(steer, p.duration_s))
    w = ts.t_s >= p.lead_s
    return ts, {
        "swa_rms_deg": float(np.degrees(np.sqrt(np.mean(ts.swa_rad[w] ** 2)))),
        "final_lateral_offset_m": float(ts.y_m[-1]),
    }, {}


RUNNERS: dict[str, Callable[[_Context], Outcome]] = {
    "swd": _run_swd,
    "sis": _run_sis,
    "steady_state": _run_steady,
    "step_steer": _run_step_steer,
    "sine": _run_sine,
    "cone_track": _run_cone_track,
    "brake_in_turn": _run_brake_in_turn,
    "split_mu_braking": _run_split_mu,
    "straight_noise": _run_straight_noise,
}


def planned_drive_s(manoeuvre: Manoeuvre, speed_kph: float) -> float:
    """About how many seconds of driving a run of ``manoeuvre`` at ``speed_kph`` simulates (the
    campaign starts the longest runs first; an estimate from the kind's parameters, not a result)."""
    p, v = manoeuvre.params, max(speed_kph / 3.6, 1.0)
    test = _defaults()[1]
    kind = manoeuvre.header.kind
    if kind == "swd":
        return swd_profile(test.swd, test.criteria, p.a_of(test), p.direction).duration_s
    if kind == "sis":
        return sis_profile(test.sis, p.direction).duration_s
    if kind == "steady_state":
        return float(p.lead_s + p.ramp_s + p.settle_s + p.hold_s)
    if kind == "step_steer":
        return float(p.lead_s + 0.2 + p.after_s)
    if kind == "sine":
        return float(p.lead_s + 1.0 / p.frequency_hz + p.tail_s)
    if kind == "cone_track":
        length = p.lead_m + (61.0 if p.track == "iso3888_2" else p.cone_spacing_m * (p.cones - 1)) + 30.0
        return float((1 + p.search_steps) * length / v)
    if kind == "brake_in_turn":
        return float(p.settle_s + p.after_s)
    if kind == "split_mu_braking":
        return float(min(p.lead_s + v / (0.3 * G_MPS2), p.max_s))
    return float(getattr(p, "duration_s", 10.0))
