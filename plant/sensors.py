"""The vehicle's sensors: what the production sensor set reports of the plant's true motion.

The plant (:class:`plant.vehicle.Plant`) gives the true state; the plant node
sends what the car's sensors make of it, once per sensor frame:

- Yaw-rate gyro: ``r + offset + drift_rate * t + noise``, quantised to its LSB.
  White noise per frame, a constant offset, and a slow linear drift (warm-up).
- Accelerometers (ax, ay): ``a + offset + noise``, quantised. ``a`` is the
  plant's specific force in the road plane (tyre and air forces over the mass),
  which is what an accelerometer reads: on a banked road it differs from the
  kinematic acceleration ``v r`` by the gravity component ``g sin(bank)``, as on
  the car. The inertial cluster's frames are ``latency_s`` old (its filter delay).
- Steering-angle sensor: ``swa + offset`` quantised to its resolution; its rate
  signal quantised to the rate resolution.
- Wheel-speed sensors: a tone wheel of ``teeth`` teeth with a small pitch error
  per tooth (fixed for the run) and edge-period measurement. The ECU sensor
  electronics time-stamp every tooth edge; a frame reports the mean speed
  between the first and the last edge of its window. With fewer than two edges
  in the window (low speed) it reports the last edge-to-edge speed, bounded by
  one pitch over the time since the last edge, and 0 after ``standstill_s``
  without an edge. So at high speed the error is the pitch error spread over
  the edges of a window, and at low speed the value steps with every tooth.

Deterministic: one generator per run, seeded with ``seed``; the same configuration,
seed and manoeuvre give the same frames, whatever the run's index. ``enabled: false`` passes the
true values through (the node's frames are then the perfect sensors').

A :class:`SensorFault` (:meth:`SensorSet.inject`, the fault campaign's sensor classes) alters
what one sensor reports from its onset for its duration, after the sensor model: the frames
then carry the faulty value with intact E2E and authentication, as from a faulty sensor. Its
random values (a noise burst) come from a generator seeded with the fault's own seed, so the
healthy sensor errors of a faulty run equal the fault-free run's frame by frame.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from dbc.contract import DEG, WHEELS
from dbc.fieldmeta import meta
from plant.interface import Measurement


@dataclass(frozen=True)
class GyroConfig:
    """Yaw-rate gyro of the inertial cluster."""

    noise_rms_dps: float = field(metadata=meta("deg/s", ge=0.0, le=5.0))  # white noise per frame
    offset_dps: float = field(metadata=meta("deg/s", ge=-20.0, le=20.0))  # constant zero-rate offset
    drift_dps_per_s: float = field(metadata=meta("deg/s per s", ge=-1.0, le=1.0))  # slow linear drift
    lsb_dps: float = field(metadata=meta("deg/s", ge=0.0, le=1.0))  # quantisation step (0: none)


@dataclass(frozen=True)
class AccelConfig:
    """One accelerometer axis of the inertial cluster."""

    noise_rms_mps2: float = field(metadata=meta("m/s^2", ge=0.0, le=2.0))
    offset_mps2: float = field(metadata=meta("m/s^2", ge=-2.0, le=2.0))
    lsb_mps2: float = field(metadata=meta("m/s^2", ge=0.0, le=0.5))


@dataclass(frozen=True)
class SteeringSensorConfig:
    """Steering-angle sensor on the column."""

    offset_deg: float = field(metadata=meta("deg", ge=-20.0, le=20.0))  # residual after calibration
    resolution_deg: float = field(metadata=meta("deg", ge=0.0, le=5.0))
    rate_resolution_dps: float = field(metadata=meta("deg/s", ge=0.0, le=50.0))


@dataclass(frozen=True)
class WheelSensorConfig:
    """Active wheel-speed sensor on a tone wheel (each of the four wheels)."""

    teeth: int = field(metadata=meta("-", ge=4, le=200))
    pitch_error_rms: float = field(metadata=meta("share of a pitch", ge=0.0, le=0.2))  # per tooth
    standstill_s: float = field(metadata=meta("s", gt=0.0, le=5.0))  # no edge for this long -> 0


@dataclass(frozen=True)
class SensorConfig:
    """The production sensor set (``sensors`` in plant/node.yaml)."""

    enabled: bool
    seed: int = field(metadata=meta("-", ge=0))
    latency_s: float = field(metadata=meta("s", ge=0.0, le=0.1))  # inertial cluster delay, x sensor_period_s
    yaw_rate: GyroConfig
    ax: AccelConfig
    ay: AccelConfig
    steering: SteeringSensorConfig
    wheel_speed: WheelSensorConfig

    def summary(self) -> dict[str, object]:
        """The configuration as plain values (for a run's summary.json)."""
        return dataclasses.asdict(self)


def _quantise(x: float, step: float) -> float:
    return round(x / step) * step if step > 0.0 else x


class WheelSpeedSensor:
    """Edge timing on the four tone wheels, between consecutive frames (see the module text)."""

    def __init__(self, config: WheelSensorConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.pitch = 2.0 * math.pi / config.teeth
        errors = rng.normal(0.0, config.pitch_error_rms, size=(4, config.teeth)) * self.pitch
        errors -= errors.mean(axis=1, keepdims=True)  # the teeth still close the circle
        # edge k of wheel i sits at angle k * pitch + errors[i, k]; every wheel starts at a random
        # phase of its tone wheel
        self.edges = np.arange(config.teeth) * self.pitch + errors
        self.angle = rng.uniform(0.0, 2.0 * math.pi, size=4)
        self.t_prev: float | None = None
        self.omega_prev = np.zeros(4)
        self.last_edge_t = np.zeros(4)
        self.last_speed = np.zeros(4)

    def step(self, t: float, omega: tuple[float, ...]) -> tuple[float, float, float, float]:
        """The four reported spin rates (rad/s, >= 0) at time ``t`` for the true rates ``omega``."""
        w_now = np.abs(np.asarray(omega, dtype=float))
        if self.t_prev is None:  # the first frame: the electronics have settled on the true speed
            self.t_prev, self.omega_prev = t, w_now
            self.last_speed = w_now.copy()
            for i in range(4):  # the last edge passed at the true speed
                below = self.edges[i][self.edges[i] <= self.angle[i]]
                behind = self.angle[i] - (below[-1] if below.size else self.edges[i][-1] - 2.0 * math.pi)
                self.last_edge_t[i] = t - behind / w_now[i] if w_now[i] > 0.0 else t
            return tuple(float(v) for v in w_now)  # type: ignore[return-value]
        t0, dt = self.t_prev, t - self.t_prev
        for i in range(4):
            a0 = self.angle[i]
            a1 = a0 + 0.5 * (self.omega_prev[i] + w_now[i]) * dt  # uniform speed over the window
            self.angle[i] = a1
            times = self._edge_times(i, a0, a1, t0, dt)
            if times and times[0] - self.last_edge_t[i] < self.config.standstill_s:
                # n edges since the last one: n pitches (the electronics count nominal pitches)
                self.last_speed[i] = len(times) * self.pitch / (times[-1] - self.last_edge_t[i])
                self.last_edge_t[i] = times[-1]
            elif times:  # the first edges after a standstill: a speed needs two of them
                if len(times) >= 2:
                    self.last_speed[i] = (len(times) - 1) * self.pitch / (times[-1] - times[0])
                self.last_edge_t[i] = times[-1]
            else:
                since = t - self.last_edge_t[i]
                if since >= self.config.standstill_s:
                    self.last_speed[i] = 0.0
                else:
                    self.last_speed[i] = min(self.last_speed[i], self.pitch / since)
        self.t_prev, self.omega_prev = t, w_now
        return tuple(float(v) for v in self.last_speed)  # type: ignore[return-value]

    def _edge_times(self, i: int, a0: float, a1: float, t0: float, dt: float) -> list[float]:
        """Times of the edges of wheel ``i`` at angles in (a0, a1], the wheel turning uniformly."""
        if a1 <= a0:
            return []
        turn = 2.0 * math.pi
        k0 = math.floor(a0 / turn)
        times = []
        for k in range(k0 - 1, math.floor(a1 / turn) + 2):
            for e in self.edges[i]:
                a = k * turn + e
                if a0 < a <= a1:
                    times.append(t0 + (a - a0) / (a1 - a0) * dt)
        return sorted(times)


SENSOR_FAULT_KINDS = (
    "stuck",  # the value reported at the onset, held
    "offset",  # + value (deg/s, deg)
    "drift",  # + value x time since the onset (deg/s per s)
    "gain",  # x value
    "noise",  # + white noise of value rms (deg/s, deg) per frame
    "dropout",  # wheel speed of ``wheel`` reported as 0 (a sensor or its wiring lost)
)
# the faultable signals: Measurement field, and the factor from the fault's unit to SI
SENSOR_FAULT_SIGNALS = {
    "yaw_rate": ("yaw_rate_radps", DEG),
    "swa": ("swa_rad", DEG),
    "wheel_speed": ("", 1.0),
}


@dataclass(frozen=True)
class SensorFault:
    """One sensor's fault: ``kind`` on ``signal`` from ``start_s`` for ``duration_s`` (run time);
    ``value`` in the signal's unit (deg/s or deg; drift deg/s per s; gain a factor); ``wheel``
    for a wheel-speed dropout (FL, FR, RL, RR)."""

    kind: str
    signal: str
    start_s: float
    duration_s: float
    value: float = 0.0
    wheel: str = "FL"
    seed: int = 1

    def __post_init__(self) -> None:
        if self.kind not in SENSOR_FAULT_KINDS:
            raise ValueError(
                f"sensor fault: unknown kind {self.kind!r} (one of {', '.join(SENSOR_FAULT_KINDS)})"
            )
        if self.signal not in SENSOR_FAULT_SIGNALS:
            raise ValueError(
                f"sensor fault: unknown signal {self.signal!r} (one of {', '.join(SENSOR_FAULT_SIGNALS)})"
            )
        if (self.kind == "dropout") != (self.signal == "wheel_speed"):
            raise ValueError("sensor fault: dropout is the wheel-speed fault (and its only one)")
        if self.wheel not in WHEELS:
            raise ValueError(f"sensor fault: wheel {self.wheel!r} (one of {', '.join(WHEELS)})")
        if not (self.duration_s > 0.0 and self.start_s >= 0.0 and math.isfinite(self.value)):
            raise ValueError("sensor fault: duration > 0, start >= 0, a finite value")

    def active(self, t_s: float) -> bool:
        return self.start_s - 1e-9 <= t_s < self.start_s + self.duration_s - 1e-9


class SensorSet:
    """The production sensor set: ``reset(run)`` at the start of a run, then ``measure(m)`` per frame."""

    def __init__(self, config: SensorConfig, sensor_period_s: float) -> None:
        self.config = config
        n = config.latency_s / sensor_period_s
        self.latency_frames = round(n)
        if abs(self.latency_frames - n) > 1e-9:
            raise ValueError(
                f"sensors.latency_s = {config.latency_s} s must be a multiple of "
                f"sensor_period_s = {sensor_period_s} s"
            )
        self.reset(0)

    def reset(self, run: int = 0) -> None:
        """A new run (``run`` is its index): every run starts from the same seed, so a run's frames
        depend on the configuration and its own manoeuvre only (a fault campaign compares a faulty
        run with the fault-free one, tick by tick)."""
        del run
        rng = np.random.default_rng(self.config.seed)
        self.rng = rng
        self.wheels = WheelSpeedSensor(self.config.wheel_speed, rng)
        self.inertial: list[tuple[float, float, float]] = []
        fault = getattr(self, "fault", None)
        self.inject(fault)

    def inject(self, fault: SensorFault | None) -> None:
        """Apply ``fault`` from the next run on (None: healthy sensors); its account starts afresh:
        ``fault_onset_s`` (the first faulty frame's time) and ``fault_frames``."""
        self.fault = fault
        self.fault_onset_s: float | None = None
        self.fault_frames = 0
        self._fault_rng = np.random.default_rng(fault.seed if fault is not None else 0)
        self._held: float | None = None

    def measure(self, m: Measurement) -> Measurement:
        """What the sensors report at the true state ``m`` (with the injected fault, if active)."""
        out = self._sense(m)
        f = self.fault
        if f is None or not f.active(m.t_s):
            return out
        if self.fault_onset_s is None:
            self.fault_onset_s = m.t_s
        self.fault_frames += 1
        if f.signal == "wheel_speed":
            i = WHEELS.index(f.wheel)
            w = out.wheel_speed_radps
            return dataclasses.replace(out, wheel_speed_radps=(*w[:i], 0.0, *w[i + 1 :]))  # type: ignore[arg-type]
        name, si = SENSOR_FAULT_SIGNALS[f.signal]
        x = float(getattr(out, name))
        if f.kind == "stuck":
            self._held = x if self._held is None else self._held
            x = self._held
        elif f.kind == "offset":
            x += f.value * si
        elif f.kind == "drift":
            x += f.value * si * (m.t_s - self.fault_onset_s)
        elif f.kind == "gain":
            x *= f.value
        else:  # noise
            x += f.value * si * float(self._fault_rng.standard_normal())
        return dataclasses.replace(out, **{name: x})  # type: ignore[arg-type]  # a scalar field

    def _sense(self, m: Measurement) -> Measurement:
        c = self.config
        if not c.enabled:
            return m
        g, ax, ay, st = c.yaw_rate, c.ax, c.ay, c.steering
        noise = self.rng.standard_normal(3)
        yaw = m.yaw_rate_radps / DEG + g.offset_dps + g.drift_dps_per_s * m.t_s + g.noise_rms_dps * noise[0]
        a_x = m.ax_mps2 + ax.offset_mps2 + ax.noise_rms_mps2 * noise[1]
        a_y = m.ay_mps2 + ay.offset_mps2 + ay.noise_rms_mps2 * noise[2]
        self.inertial.append(
            (_quantise(yaw, g.lsb_dps), _quantise(a_x, ax.lsb_mps2), _quantise(a_y, ay.lsb_mps2))
        )
        if len(self.inertial) > self.latency_frames + 1:
            self.inertial.pop(0)
        yaw_q, ax_q, ay_q = self.inertial[0]
        swa = _quantise(m.swa_rad / DEG + st.offset_deg, st.resolution_deg)
        swa_rate = _quantise(m.swa_rate_radps / DEG, st.rate_resolution_dps)
        wheels = self.wheels.step(m.t_s, m.wheel_speed_radps)
        return dataclasses.replace(
            m,
            yaw_rate_radps=yaw_q * DEG,
            ax_mps2=ax_q,
            ay_mps2=ay_q,
            swa_rad=swa * DEG,
            swa_rate_radps=swa_rate * DEG,
            wheel_speed_radps=wheels,
        )
