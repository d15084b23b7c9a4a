"""What the ECU's controller blocks receive and return at every tick.

SI units inside; brake pressures in bar at the brake interface. Wheel order:
FL, FR, RL, RR.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

from dbc.contract import REQUEST, cycle_time_s

Quad = tuple[float, float, float, float]
ZERO_QUAD: Quad = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class SensorData:
    """Signals available to the ECU at a tick (decoded from the bus, or taken in-process)."""

    t_s: float
    swa_rad: float  # steering-wheel angle (the ECU applies its own steering ratio)
    yaw_rate_radps: float
    ay_mps2: float
    ax_mps2: float
    v_mps: float  # vehicle speed over ground (estimated from wheel speeds on the bus)
    beta_rad: float | None = None  # sideslip: sensor or estimator; None when unknown
    wheel_speed_mps: Quad = ZERO_QUAD
    p_act_bar: Quad = ZERO_QUAD
    mu_est: float | None = None  # road friction (1.0 = dry), the ECU's estimate; None: not estimated


@dataclass(frozen=True, slots=True)
class BrakeRequest:
    """Caliper pressure requests and what the controller knew when it made them."""

    p_bar: Quad = ZERO_QUAD  # requests, always within [0, p_max]
    active: bool = False  # intervention active (any request > 0)
    fallback: bool = False  # previous control held (solver failure / no region / bad input)
    fx_n: Quad = ZERO_QUAD  # longitudinal tyre forces the law asked for (<= 0)
    yaw_rate_ref_radps: float = math.nan  # reference (19), for plots
    solve_ms: float = math.nan  # compute time of the law at this tick
    diag: dict[str, float] = field(default_factory=dict)  # block-specific diagnostics


class Controller(Protocol):
    """One step verb for every controller block (passive, implicit, explicit)."""

    period_s: float

    def reset(self) -> None: ...

    def step(self, sensors: SensorData) -> BrakeRequest: ...


class PassiveController:
    """ESC off: never requests pressure. It runs at the ECU tick, the DBC's ESC_BrakeRequest cycle
    (a class attribute, so that a subclass has it without calling ``__init__``)."""

    period_s: float = cycle_time_s(REQUEST)

    def reset(self) -> None:
        pass

    def step(self, sensors: SensorData) -> BrakeRequest:
        return BrakeRequest()
