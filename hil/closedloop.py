"""The in-process closed loop: plant and controller wired directly, no bus.

Timing, as on the vehicle: the plant integrates at its own step (<= 1 ms); the
steering profile and the held pressure requests are applied every
``input_step_s`` (1 ms); the controller ticks every ``controller.period_s``
(20 ms) on the latest measurement and its request is held (zero-order hold)
until the next tick; every signal is recorded every ``record_period_s`` (10 ms).

Sensors in-process: the controller gets the plant's true signals — true speed
over ground and the TRUE sideslip angle (the on-board estimator arrives with the
ECU process). The bus harness produces the same :class:`Timeseries` from its
recording, so the R13-H evaluation and the reports do not care which loop ran.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Protocol

import numpy as np

from ecu.interface import BrakeRequest, Controller, SensorData
from hil.r13h import SisFit, SwdMetrics, json_safe
from hil.testconfig import ClosedLoopSettings
from plant.interface import Measurement, PlantInput
from plant.params import PlantParams
from plant.vehicle import Plant

StopCondition = Callable[[Measurement], bool]


class SteeringProfile(Protocol):
    """What a run's driver does: a steering-wheel angle as a function of time, over a span."""

    direction: str
    duration_s: float

    def swa_rad(self, t_s: np.ndarray | float) -> np.ndarray: ...


# CSV column -> (Timeseries field, factor from SI). One table for writing and reading back.
_QUAD = ("fl", "fr", "rl", "rr")
_CSV_COLUMNS: list[tuple[str, str, int | None, float]] = [
    ("t_s", "t_s", None, 1.0),
    ("swa_deg", "swa_rad", None, math.degrees(1.0)),
    ("yaw_rate_dps", "yaw_rate_radps", None, math.degrees(1.0)),
    ("yaw_rate_ref_dps", "yaw_rate_ref_radps", None, math.degrees(1.0)),
    ("yaw_rate_bound_dps", "yaw_rate_bound_radps", None, math.degrees(1.0)),
    ("ay_mps2", "ay_mps2", None, 1.0),
    ("ax_mps2", "ax_mps2", None, 1.0),
    ("vx_kph", "vx_mps", None, 3.6),
    ("vy_mps", "vy_mps", None, 1.0),
    ("beta_deg", "beta_rad", None, math.degrees(1.0)),
    ("alpha_r_deg", "alpha_r_rad", None, math.degrees(1.0)),
    ("delta_deg", "delta_rad", None, math.degrees(1.0)),
    ("x_m", "x_m", None, 1.0),
    ("y_m", "y_m", None, 1.0),
    ("psi_deg", "psi_rad", None, math.degrees(1.0)),
    *[(f"p_req_{w}_bar", "p_req_bar", i, 1.0) for i, w in enumerate(_QUAD)],
    *[(f"p_act_{w}_bar", "p_act_bar", i, 1.0) for i, w in enumerate(_QUAD)],
    ("esc_active", "esc_active", None, 1.0),
    ("fallback", "fallback", None, 1.0),
    ("solve_ms", "solve_ms", None, 1.0),
]


@dataclass(frozen=True)
class Timeseries:
    """Every recorded signal of one run, SI units, one row per ``record_period_s``.

    ``yaw_rate_ref_radps`` is the controller's reference (19) and ``yaw_rate_bound_radps``
    its error bound e_max; both NaN where the controller has none (passive).
    """

    t_s: np.ndarray
    swa_rad: np.ndarray
    yaw_rate_radps: np.ndarray
    yaw_rate_ref_radps: np.ndarray
    yaw_rate_bound_radps: np.ndarray
    ay_mps2: np.ndarray
    ax_mps2: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    beta_rad: np.ndarray
    alpha_r_rad: np.ndarray
    delta_rad: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    psi_rad: np.ndarray
    p_req_bar: np.ndarray  # (n, 4) FL, FR, RL, RR, as held at the plant input
    p_act_bar: np.ndarray  # (n, 4)
    esc_active: np.ndarray  # 0/1
    fallback: np.ndarray  # 0/1
    solve_ms: np.ndarray

    def __len__(self) -> int:
        return int(self.t_s.size)

    def all_finite(self) -> bool:
        """True when no state signal blew up (the optional columns may be NaN by design)."""
        optional = {"yaw_rate_ref_radps", "yaw_rate_bound_radps", "solve_ms"}
        return all(
            bool(np.all(np.isfinite(getattr(self, f.name)))) for f in fields(self) if f.name not in optional
        )

    def write_csv(self, path: Path) -> None:
        """One header row with units in the names, then one row per sample."""
        path.parent.mkdir(parents=True, exist_ok=True)
        cols = []
        for _, name, idx, factor in _CSV_COLUMNS:
            data = getattr(self, name)
            cols.append((data[:, idx] if idx is not None else data) * factor)
        table = np.column_stack(cols)
        with path.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow([c[0] for c in _CSV_COLUMNS])
            writer.writerows([["nan" if not math.isfinite(v) else f"{v:.7g}" for v in row] for row in table])

    @classmethod
    def read_csv(cls, path: Path) -> Timeseries:
        """Read back what :meth:`write_csv` wrote (for reports and comparisons)."""
        with path.open(newline="") as fh:
            header = next(csv.reader(fh))
        data = np.genfromtxt(path, delimiter=",", skip_header=1, ndmin=2)
        missing = [c[0] for c in _CSV_COLUMNS if c[0] not in header]
        if missing:
            raise ValueError(f"{path}: missing columns {', '.join(missing)}")
        col = {name: data[:, header.index(name)] for name in header}
        values: dict[str, np.ndarray] = {}
        for csv_name, name, idx, factor in _CSV_COLUMNS:
            if idx is None:
                values[name] = col[csv_name] / factor
            else:
                values.setdefault(name, np.zeros((data.shape[0], 4)))[:, idx] = col[csv_name] / factor
        return cls(**values)


class _Recorder:
    """Collects rows during a run, then freezes them into a :class:`Timeseries`."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def add(self, m: Measurement, req: BrakeRequest, p_req: tuple[float, ...], bound: float) -> None:
        self.rows.append(
            (
                m.t_s,
                m.swa_rad,
                m.yaw_rate_radps,
                req.yaw_rate_ref_radps,
                bound,
                m.ay_mps2,
                m.ax_mps2,
                m.vx_mps,
                m.vy_mps,
                m.beta_rad,
                m.alpha_r_rad,
                m.delta_rad,
                m.x_m,
                m.y_m,
                m.psi_rad,
                *p_req,
                *m.p_act_bar,
                float(req.active),
                float(req.fallback),
                req.solve_ms,
            )
        )

    def freeze(self) -> Timeseries:
        a = np.asarray(self.rows, dtype=float)
        names = [f.name for f in fields(Timeseries)]
        scalar = [n for n in names if n not in ("p_req_bar", "p_act_bar")]
        values = {n: a[:, i] for i, n in enumerate(scalar[:15])}
        values["p_req_bar"] = a[:, 15:19]
        values["p_act_bar"] = a[:, 19:23]
        values.update({n: a[:, 23 + i] for i, n in enumerate(scalar[15:])})
        return Timeseries(**values)


def sensor_data(m: Measurement, wheel_radius_m: float) -> SensorData:
    """In-process sensors: true signals, true speed over ground and TRUE sideslip."""
    return SensorData(
        t_s=m.t_s,
        swa_rad=m.swa_rad,
        yaw_rate_radps=m.yaw_rate_radps,
        ay_mps2=m.ay_mps2,
        ax_mps2=m.ax_mps2,
        v_mps=math.hypot(m.vx_mps, m.vy_mps),
        beta_rad=m.beta_rad,
        wheel_speed_mps=tuple(w * wheel_radius_m for w in m.wheel_speed_radps),  # type: ignore[arg-type]
        p_act_bar=m.p_act_bar,
    )


def _ratio(a: float, b: float, what: str) -> int:
    n = round(a / b)
    if n < 1 or abs(n * b - a) > 1e-9:
        raise ValueError(f"{what} = {a} s must be an integer multiple of input_step_s = {b} s")
    return n


class InProcessLoop:
    """Plant + controller in one process; ``run`` executes one manoeuvre from a fresh reset."""

    def __init__(
        self,
        plant_params: PlantParams,
        controller: Controller,
        settings: ClosedLoopSettings,
        *,
        yaw_rate_bound_radps: float = math.nan,
    ) -> None:
        self.plant = Plant(plant_params)
        self.controller = controller
        self.settings = settings
        self.yaw_rate_bound_radps = yaw_rate_bound_radps
        self._wheel_radius_m = plant_params.wheels.radius_m
        dt = settings.input_step_s
        self._record_every = _ratio(settings.record_period_s, dt, "record_period_s")
        self._tick_every = _ratio(controller.period_s, dt, "controller period_s")

    def run(
        self, profile: SteeringProfile, *, v0_mps: float, stop: StopCondition | None = None
    ) -> Timeseries:
        """Reset plant and controller, drive ``profile`` for its span, return the record.

        The steering angle over each input step is the profile's value at the step's
        midpoint: the zero-order hold of a continuous steering robot without the half-step lag.
        ``stop`` (checked at every recorded sample) ends the run early, e.g. an SIS at 0.55 g.
        """
        dt = self.settings.input_step_s
        n_steps = math.ceil(profile.duration_s / dt - 1e-9)
        swa = np.asarray(profile.swa_rad((np.arange(n_steps) + 0.5) * dt), dtype=float)
        m = self.plant.reset(v0_mps)
        self.controller.reset()
        rec = _Recorder()
        req = BrakeRequest()
        p_req = req.p_bar
        for k in range(n_steps):
            if k % self._tick_every == 0:
                req = self.controller.step(sensor_data(m, self._wheel_radius_m))
                p_req = tuple(float(p) for p in req.p_bar)
            if k % self._record_every == 0:
                rec.add(m, req, p_req, self.yaw_rate_bound_radps)
                if stop is not None and stop(m):
                    return rec.freeze()
            m = self.plant.step(PlantInput(float(swa[k]), p_req), dt)  # type: ignore[arg-type]
        if n_steps % self._record_every == 0:
            rec.add(m, req, p_req, self.yaw_rate_bound_radps)
        return rec.freeze()

    def finish(self) -> dict:
        """End of a series: nothing to stop in-process, and no figures beyond the runs'."""
        return {}


@dataclass(frozen=True)
class RunResult:
    """One manoeuvre: what was driven, the record, and its evaluation.

    Unpacks simply: ``timeseries, metrics = run``. ``metrics`` is an
    :class:`hil.r13h.SwdMetrics` for SWD runs, an :class:`hil.r13h.SisFit` for SIS
    runs, or the :class:`hil.r13h.MetricsError` that made the record unusable.
    """

    name: str  # e.g. "left_4.0A", "sis_left_1"
    kind: str  # "swd" or "sis"
    direction: str
    amplitude_A: float  # NaN for SIS runs
    amplitude_deg: float
    timeseries: Timeseries
    metrics: object
    wall_s: float

    def __iter__(self) -> Iterator[object]:
        yield self.timeseries
        yield self.metrics

    @property
    def passed(self) -> bool:
        """An SWD run that was evaluated, passed every criterion and never blew up."""
        m = self.metrics
        return isinstance(m, SwdMetrics) and m.passed and self.timeseries.all_finite()

    def summary_entry(self) -> dict:
        """This run's entry of ``summary.json`` (the CSV path relative to the output directory)."""
        ts, m = self.timeseries, self.metrics
        entry: dict = {
            "name": self.name,
            "direction": self.direction,
            "amplitude_A": self.amplitude_A,
            "amplitude_deg": round(self.amplitude_deg, 6),
            "J1_pct": math.nan,
            "J2_pct": math.nan,
            "yaw_rate_peak_dps": math.nan,
            "lateral_displacement_m": math.nan,
            "responsiveness_required": False,
            "pass": self.passed,
            "max_abs_beta_deg": float(np.degrees(np.max(np.abs(ts.beta_rad)))),
            "max_abs_alpha_r_deg": float(np.degrees(np.max(np.abs(ts.alpha_r_rad)))),
            # Speed over ground: a car that spun round travels backwards (vx < 0), not at a negative speed.
            "final_speed_kph": float(3.6 * np.hypot(ts.vx_mps[-1], ts.vy_mps[-1])),
            "timeseries": f"runs/{self.name}.csv",
            "all_finite": ts.all_finite(),
            "max_p_req_bar": float(np.max(ts.p_req_bar)),
            "wall_s": round(self.wall_s, 4),
        }
        if isinstance(m, SwdMetrics):
            # the CG's path in the earth frame, a cross-check of the integrated ay
            y_at = float(np.interp(m.displacement_at_s, ts.t_s, ts.y_m))
            entry.update(
                {
                    "J1_pct": m.J1_pct,
                    "J2_pct": m.J2_pct,
                    "yaw_rate_peak_dps": m.yaw_rate_peak_dps,
                    "lateral_displacement_m": m.lateral_displacement_m,
                    "lateral_displacement_path_m": m.direction_sign * (y_at - float(ts.y_m[0])),
                    "responsiveness_required": m.responsiveness_required,
                    "J1_pass": m.J1_pass,
                    "J2_pass": m.J2_pass,
                    "displacement_pass": m.displacement_pass,
                    "metrics": json.loads(m.to_json()),
                }
            )
        elif isinstance(m, SisFit):
            entry.update(json.loads(m.to_json()))
        else:
            entry["error"] = str(m)
        return json_safe(entry)  # type: ignore[return-value]

    def to_json(self) -> str:
        return json.dumps(self.summary_entry(), indent=2)
