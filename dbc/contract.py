"""The contract at the process edge: names, value tables and the SI <-> DBC signal mapping.

Every process that meets the bus (plant, ECU, harness, fault campaign) takes its
message names, wheel order, mode and fault tables from here, and converts between
its SI values and the DBC's signals only through :func:`sensor_signals` (the
plant's side), :func:`decode_sensors` (the ECU's side), :func:`request_signals` and
:func:`request_pressures`. The numbers behind the tables are the DBC's (value
tables, signal layout, ``GenMsgCycleTime``); :func:`check_period` compares a
configured period with the DBC's cycle time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from cantools.database.can import Database

from dbc import DBC_PATH, ContractError, load

WHEELS = ("FL", "FR", "RL", "RR")
Quad = tuple[float, float, float, float]

# -- message names ---------------------------------------------------------------------------
STEERING, INERTIAL, WHEEL_SPEEDS, BRAKE_PRESSURE, SIDESLIP = (
    "VEH_Steering",
    "VEH_Inertial",
    "VEH_WheelSpeeds",
    "VEH_BrakePressure",
    "VEH_Sideslip",
)
SENSOR_MESSAGES = (STEERING, INERTIAL, WHEEL_SPEEDS, BRAKE_PRESSURE, SIDESLIP)
BASE_SENSOR_MESSAGES = SENSOR_MESSAGES[:4]  # sent by every plant; VEH_Sideslip only with the optical sensor
MOTION_MESSAGES = SENSOR_MESSAGES[:3]  # what the ECU needs before it can form its sensor data
CLOCK = "HIL_Clock"
RUN_MARKER = "HIL_Run"
SESSION = "HIL_Session"  # a run's SecOC session, announced for the recording (dbc.secoc)
REQUEST, STATUS, DIAG, RX_DIAG = "ESC_BrakeRequest", "ESC_Status", "ESC_Diag", "ESC_RxDiag"
TX_MESSAGES = (REQUEST, STATUS, DIAG, RX_DIAG)  # the ECU's frames, in the order it sends them
# Messages whose content steers the brakes: E2E (and authentication) required at run time.
SAFETY_MESSAGES = (CLOCK, *SENSOR_MESSAGES, REQUEST)
AUTHENTICATED_RX = (CLOCK, *SENSOR_MESSAGES)  # what the ECU verifies (dbc.secoc); the plant sends them
AUTHENTICATED_TX = (REQUEST,)  # what the ECU signs; the plant verifies it
AUTHENTICATED = (*AUTHENTICATED_RX, *AUTHENTICATED_TX)  # every authenticated message


def auth_message(name: str) -> str:
    """The SecOC authenticator message of ``name`` (dbc.secoc: sent right after it)."""
    return f"SEC_{name}"

# -- value tables (DBC VAL_TABLE_) -----------------------------------------------------------
MODE_OFF, MODE_STANDBY, MODE_ACTIVE, MODE_DEGRADED, MODE_FAULT = range(5)  # EscMode
SIDESLIP_VALID = 1  # SensorStatus VALID
RUN_STOP, RUN_START = 0, 1  # RunState
RUN_MODE_LOCKSTEP, RUN_MODE_REALTIME = 0, 1  # RunMode
RUN_INDEX_MODULUS = 65536  # HIL_Run_Index and HIL_Clock_Run are 16 bits: a run's index wraps
NO_PARTITION, NO_REGION = 1023, 16383  # ESC_Diag: no region of the law

# -- ESC_Status fault bits -------------------------------------------------------------------
FAULT_SIGNALS = {  # the timeout fault of each received sensor message
    STEERING: "ESC_Fault_Steering",
    INERTIAL: "ESC_Fault_Inertial",
    WHEEL_SPEEDS: "ESC_Fault_WheelSpeeds",
    BRAKE_PRESSURE: "ESC_Fault_BrakePressure",
    SIDESLIP: "ESC_Fault_Sideslip",
}
FAULT_ORDER = (  # bit i of a tick record's ``faults`` is FAULT_ORDER[i]
    *FAULT_SIGNALS.values(),
    "ESC_Fault_RxFrame",
    "ESC_Fault_Law",
    "ESC_Fault_Overrun",
    "ESC_Fault_Plausibility",
    "ESC_Fault_Intrusion",
)
# Faults that report a problem with what the ECU received (a timeout, a rejected frame, an
# implausible value behind intact E2E); ESC_Fault_Law and ESC_Fault_Overrun are the ECU's own.
RX_FAULTS = (*FAULT_SIGNALS.values(), "ESC_Fault_RxFrame", "ESC_Fault_Plausibility", "ESC_Fault_Intrusion")
OVERRUN_BIT = FAULT_ORDER.index("ESC_Fault_Overrun")

DEG = math.pi / 180.0


# -- SI <-> DBC --------------------------------------------------------------------------------
class VehicleSignals(Protocol):
    """What a plant measures, SI units (``plant.interface.Measurement`` has these fields)."""

    swa_rad: float
    swa_rate_radps: float
    yaw_rate_radps: float
    ay_mps2: float
    ax_mps2: float
    vx_mps: float
    beta_rad: float
    wheel_speed_radps: tuple[float, ...]
    p_act_bar: tuple[float, ...]


def sensor_signals(m: VehicleSignals) -> dict[str, dict[str, float]]:
    """The signals of every sensor message for the measurement ``m`` (DBC units: deg, deg/s)."""
    return {
        STEERING: {"VEH_SWA": m.swa_rad / DEG, "VEH_SWA_Rate": m.swa_rate_radps / DEG},
        INERTIAL: {"VEH_YawRate": m.yaw_rate_radps / DEG, "VEH_Ay": m.ay_mps2, "VEH_Ax": m.ax_mps2},
        WHEEL_SPEEDS: {
            f"VEH_WheelSpeed_{w}": max(v, 0.0) for w, v in zip(WHEELS, m.wheel_speed_radps, strict=True)
        },
        BRAKE_PRESSURE: {f"VEH_P_{w}": v for w, v in zip(WHEELS, m.p_act_bar, strict=True)},
        SIDESLIP: {
            "VEH_Beta": m.beta_rad / DEG,
            "VEH_Vx": max(m.vx_mps, 0.0),
            "VEH_Sideslip_Status": SIDESLIP_VALID,
        },
    }


@dataclass(frozen=True, slots=True)
class SensorReading:
    """The ECU's view of the latest decoded sensor frames.

    The ``*_deg``/``*_dps`` fields are the decoded DBC values themselves (the
    plausibility monitor compares them bit for bit); the properties give SI.
    ``p_act_bar`` is zero and ``beta_deg`` NaN while their message has not arrived.
    """

    swa_deg: float
    yaw_rate_dps: float
    ay_mps2: float
    ax_mps2: float
    wheel_speed_radps: Quad
    p_act_bar: Quad
    beta_deg: float

    @property
    def swa_rad(self) -> float:
        return self.swa_deg * DEG

    @property
    def yaw_rate_radps(self) -> float:
        return self.yaw_rate_dps * DEG

    @property
    def beta_rad(self) -> float:
        return self.beta_deg * DEG


def decode_sensors(latest: dict[str, dict[str, float]]) -> SensorReading | None:
    """The reading from the latest valid signals per message; None before every motion message
    (steering, inertial, wheel speeds) has arrived. A VEH_Sideslip entry counts only when the
    receiver stored it (a frame whose status is not VALID is not a measurement)."""
    if not all(m in latest for m in MOTION_MESSAGES):
        return None
    st, ine, ws = latest[STEERING], latest[INERTIAL], latest[WHEEL_SPEEDS]
    pb, side = latest.get(BRAKE_PRESSURE), latest.get(SIDESLIP)
    return SensorReading(
        swa_deg=st["VEH_SWA"],
        yaw_rate_dps=ine["VEH_YawRate"],
        ay_mps2=ine["VEH_Ay"],
        ax_mps2=ine["VEH_Ax"],
        wheel_speed_radps=tuple(ws[f"VEH_WheelSpeed_{w}"] for w in WHEELS),  # type: ignore[arg-type]
        p_act_bar=tuple(pb[f"VEH_P_{w}"] for w in WHEELS) if pb else (0.0, 0.0, 0.0, 0.0),  # type: ignore[arg-type]
        beta_deg=side["VEH_Beta"] if side is not None else math.nan,
    )


def request_signals(p_bar: tuple[float, ...]) -> dict[str, float]:
    """ESC_BrakeRequest's signals for the caliper pressures ``p_bar`` (FL, FR, RL, RR)."""
    return {f"ESC_P_Req_{w}": v for w, v in zip(WHEELS, p_bar, strict=True)}


def request_pressures(signals: dict[str, float]) -> Quad:
    """The caliper pressures (FL, FR, RL, RR) of decoded ESC_BrakeRequest signals."""
    return tuple(float(signals[f"ESC_P_Req_{w}"]) for w in WHEELS)  # type: ignore[return-value]


def run_marker_signals(index: int, *, start: bool, realtime: bool) -> dict[str, float]:
    """HIL_Run's signals: START (``start``) or STOP of run ``index`` (its 16-bit index wraps),
    run in realtime or lockstep."""
    return {
        "HIL_Run_Index": index % RUN_INDEX_MODULUS,
        "HIL_Run_State": RUN_START if start else RUN_STOP,
        "HIL_Run_Mode": RUN_MODE_REALTIME if realtime else RUN_MODE_LOCKSTEP,
    }


# -- the period ------------------------------------------------------------------------------
class PeriodMismatch(ContractError):
    """A configured period that disagrees with the DBC's cycle time (or another configuration)."""


def cycle_time_s(name: str, db: Database | None = None) -> float:
    """``GenMsgCycleTime`` of message ``name`` in seconds."""
    msg = (db or load()).get_message_by_name(name)
    if not msg.cycle_time:
        raise PeriodMismatch(f"{DBC_PATH.name}: {name} has no GenMsgCycleTime")
    return msg.cycle_time * 1e-3


def check_period(value_s: float, what: str, message: str, *, dbc_path: Path = DBC_PATH) -> None:
    """Raise :class:`PeriodMismatch` unless ``value_s`` equals the cycle time of ``message``.

    ``what`` names the configured value and its file (e.g. ``"ecu/node.yaml period_s"``)."""
    expected = cycle_time_s(message, load(dbc_path))
    if abs(value_s - expected) > 1e-9:
        raise PeriodMismatch(
            f"{what} = {value_s * 1e3:g} ms, but {dbc_path.name} gives {message} a cycle time "
            f"(GenMsgCycleTime) of {expected * 1e3:g} ms: the two must agree"
        )


def check_same_period(a_s: float, a_what: str, b_s: float, b_what: str) -> None:
    """Raise :class:`PeriodMismatch` unless two configured periods agree (both named)."""
    if abs(a_s - b_s) > 1e-9:
        raise PeriodMismatch(
            f"{a_what} = {a_s * 1e3:g} ms, but {b_what} = {b_s * 1e3:g} ms: the two must agree"
        )
