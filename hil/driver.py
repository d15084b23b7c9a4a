"""The driver: steering, accelerator and brake pedal, computed from the car's state as it drives.

A :class:`Driver` implements :class:`plant.interface.Driver` (the plant node calls
``step`` with the latest :class:`~plant.interface.Measurement` every input step) and is
made of three parts, each a small block with the one verb ``command(m)``:

- lateral: :class:`OpenLoopSteer` (a steering robot: the angle as a function of time,
  e.g. an R13-H profile), :class:`PathFollower` (a human driver on a path: preview
  point, reaction time), :class:`AyTargetSteer` (ISO 4138 constant speed: steer until
  the lateral acceleration reaches its target, then hold the wheel), :class:`PreviewSteer`
  (an optimal-preview driver that knows the car's linear model: preview instants, reaction
  time; for cone tracks at the limit), each optionally
  with :class:`SteeringNoise` added and :class:`HoldFrom` freezing the wheel from an
  instant on;
- longitudinal: :class:`SpeedHold` (a PI speed controller on the accelerator up to an
  instant, then the foot off) or coasting (no ``SpeedHold``);
- driver brake: :class:`BrakeStep` (master-cylinder pressure on every caliper from an
  instant on, ramped).

The path follower is a preview driver: it predicts where the car will be when its
decision acts, takes the path's curvature a preview ahead of that point and corrects
the lateral and course errors there (:meth:`PathFollower.target`), steers that
curvature with the car's understeer compensated (``delta = (L + K_us v^2) kappa``),
updates every ``update_s`` and acts ``reaction_s`` later (a delay line), with a
steering-rate limit and the steering lock.
Everything is deterministic: the noise comes from a seeded generator.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.linalg import expm
from scipy.signal import butter, sosfiltfilt

from plant.interface import Measurement, PlantInput
from plant.params import PlantParams


@dataclass(frozen=True)
class VehicleKnowledge:
    """What a trained driver knows of the car: its linear single-track model (wheelbase, CG,
    steering ratio, understeer gradient, mass, yaw inertia, axle cornering stiffnesses)."""

    wheelbase_m: float
    lr_m: float  # CG to rear axle
    steering_ratio: float
    understeer_rad_per_mps2: float  # K_us: delta = L kappa + K_us ay
    mass_kg: float = 1800.0
    yaw_inertia_kgm2: float = 3000.0
    c_front_n_per_rad: float = 1.2e5  # front axle, the steering compliance included
    c_rear_n_per_rad: float = 1.2e5

    @classmethod
    def of(cls, params: PlantParams) -> VehicleKnowledge:
        """The linear single-track values of the plant's settings (static loads, effective stiffness)."""
        b = params.body
        length = params.wheelbase_m
        c_f = params.effective_front_cornering_stiffness()
        _, c_r = params.axle_cornering_stiffness()
        k_us = b.mass_kg / length * (b.lr_m / c_f - b.lf_m / c_r)
        return cls(length, b.lr_m, params.steering.ratio, k_us, b.mass_kg, b.yaw_inertia_kgm2, c_f, c_r)

    def single_track(self, v_mps: float) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of the linear single-track model at ``v_mps`` in a frame fixed at the car's
        present pose: states lateral position, heading, lateral velocity, yaw rate; input the
        road-wheel angle (small angles)."""
        m, iz, cf, cr = self.mass_kg, self.yaw_inertia_kgm2, self.c_front_n_per_rad, self.c_rear_n_per_rad
        a, b, v = self.wheelbase_m - self.lr_m, self.lr_m, max(v_mps, 1.0)
        A = np.array(
            [
                [0.0, v, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
                [0.0, 0.0, -(cf + cr) / (m * v), (b * cr - a * cf) / (m * v) - v],
                [0.0, 0.0, (b * cr - a * cf) / (iz * v), -(a * a * cf + b * b * cr) / (iz * v)],
            ]
        )
        return A, np.array([0.0, 0.0, cf / m, a * cf / iz])

    def swa_for_curvature(self, kappa_1pm: float, v_mps: float) -> float:
        """Steady-state steering-wheel angle (rad) for path curvature ``kappa_1pm`` at ``v_mps``."""
        return self.steering_ratio * (self.wheelbase_m + self.understeer_rad_per_mps2 * v_mps**2) * kappa_1pm


class Lateral(Protocol):
    """A steering block: the steering-wheel angle (rad) for the state ``m``."""

    def command(self, m: Measurement) -> float: ...


class Profile(Protocol):
    """A steering profile of time (the R13-H profiles of :mod:`hil.r13h` are ones)."""

    def swa_rad(self, t_s: np.ndarray | float) -> np.ndarray: ...


@dataclass
class OpenLoopSteer:
    """A steering robot: ``profile`` at the middle of each input step (as the open-loop runs)."""

    profile: Profile
    input_step_s: float

    def command(self, m: Measurement) -> float:
        return float(self.profile.swa_rad(m.t_s + 0.5 * self.input_step_s))


class DriverPath:
    """A path in the earth frame: a polyline with its arc length, nearest point and lateral error."""

    def __init__(self, x_m: np.ndarray, y_m: np.ndarray) -> None:
        self.x = np.asarray(x_m, dtype=float)
        self.y = np.asarray(y_m, dtype=float)
        if self.x.shape != self.y.shape or self.x.size < 2:
            raise ValueError("a path needs at least two points, x and y alike")
        seg = np.hypot(np.diff(self.x), np.diff(self.y))
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self.heading = np.unwrap(np.arctan2(np.gradient(self.y), np.gradient(self.x)))
        self.curvature = np.gradient(self.heading, self.s, edge_order=1)

    @classmethod
    def straight(cls, length_m: float, *, x0_m: float = -50.0, y_m: float = 0.0) -> DriverPath:
        x = np.arange(x0_m, x0_m + length_m + 1.0, 1.0)
        return cls(x, np.full(x.size, y_m))

    @classmethod
    def circle(
        cls, radius_m: float, *, lead_m: float, turns: float = 1.5, left: bool = True, entry_m: float = 0.0
    ) -> DriverPath:
        """Straight along +X up to the origin, then a circle of ``radius_m`` tangent to X there; with
        ``entry_m`` > 0 a clothoid (curvature rising linearly with arc length over ``entry_m``) from
        the origin into the circle instead of the curvature step."""
        if entry_m > 0.0:
            sign = 1.0 if left else -1.0
            ds = 0.5
            s = np.arange(-lead_m, entry_m + turns * 2.0 * math.pi * radius_m + ds, ds)
            kappa = sign / radius_m * np.clip(s / entry_m, 0.0, 1.0)
            def integral(f: np.ndarray) -> np.ndarray:  # trapezoidal, from the path's start
                return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * ds)])

            heading = integral(kappa)
            return cls(-lead_m + integral(np.cos(heading)), integral(np.sin(heading)))
        lead_x = np.arange(-lead_m, 0.0, 1.0)
        n = max(int(turns * 2.0 * math.pi * radius_m), 8)
        phi = np.linspace(0.0, turns * 2.0 * math.pi, n)
        sign = 1.0 if left else -1.0
        x = np.concatenate([lead_x, radius_m * np.sin(phi)])
        y = np.concatenate([np.zeros(lead_x.size), sign * radius_m * (1.0 - np.cos(phi))])
        return cls(x, y)

    def nearest(self, x: float, y: float, hint: int = 0, window: int = 400) -> tuple[int, float, float]:
        """Index of the segment nearest (x, y) searching from ``hint``, its arc length there, and the
        signed lateral error (positive: the point is left of the path)."""
        lo, hi = max(hint - 5, 0), min(hint + window, self.x.size - 1)
        x0, y0, x1, y1 = self.x[lo:hi], self.y[lo:hi], self.x[lo + 1 : hi + 1], self.y[lo + 1 : hi + 1]
        dx, dy = x1 - x0, y1 - y0
        seg2 = np.maximum(dx * dx + dy * dy, 1e-12)
        u = np.clip(((x - x0) * dx + (y - y0) * dy) / seg2, 0.0, 1.0)
        px, py = x0 + u * dx, y0 + u * dy
        d2 = (x - px) ** 2 + (y - py) ** 2
        j = int(np.argmin(d2))
        i = lo + j
        cross = dx[j] * (y - py[j]) - dy[j] * (x - px[j])
        return i, float(self.s[i] + u[j] * math.sqrt(seg2[j])), math.copysign(math.sqrt(d2[j]), cross)

    def heading_at(self, s_m: float) -> float:
        return float(np.interp(s_m, self.s, self.heading))

    def curvature_at(self, s_m: float) -> float:
        return float(np.interp(s_m, self.s, self.curvature))

    def point_at(self, s_m: float) -> tuple[float, float]:
        s = min(max(s_m, 0.0), float(self.s[-1]))
        return float(np.interp(s, self.s, self.x)), float(np.interp(s, self.s, self.y))

    def lateral_errors(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Signed lateral error of every point of a recorded path (m)."""
        out = np.empty(len(x_m))
        hint = 0
        for k, (x, y) in enumerate(zip(x_m, y_m, strict=True)):
            hint, _, out[k] = self.nearest(float(x), float(y), hint, window=self.x.size)
        return out


class _DelayLine:
    """A held value updated every ``update_s`` that takes effect ``delay_s`` later."""

    def __init__(self, update_s: float, delay_s: float, initial: float = 0.0) -> None:
        self.update_s = update_s
        self.n = max(round(delay_s / update_s), 0)
        self.buf: deque[float] = deque([initial] * self.n, maxlen=self.n + 1)
        self.next_t = 0.0
        self.out = initial

    def due(self, t_s: float) -> bool:
        return t_s >= self.next_t - 1e-9

    def push(self, t_s: float, value: float) -> float:
        self.next_t = t_s + self.update_s
        self.buf.append(value)
        self.out = self.buf.popleft() if len(self.buf) > self.n else value
        return self.out


@dataclass(frozen=True)
class PathFollowerSettings:
    """Preview, reaction and rate limits of the path-following driver."""

    preview_s: float = 0.1  # the path's curvature is taken this far ahead of the predicted position
    preview_min_m: float = 1.0  # ... and at least this far
    reaction_s: float = 0.1
    bandwidth_radps: float = 3.0  # of the lateral-error correction
    damping: float = 1.3
    prediction_s: float = 0.1  # on top of the reaction time: the steering and tyre lag the driver expects
    update_s: float = 0.01
    max_rate_radps: float = math.radians(800.0)
    lock_rad: float = math.radians(540.0)  # the steering wheel's lock (1.5 turns each way)


class _ReactingSteer:
    """A driver's steering: a decision (``target``) every ``update_s`` that acts ``reaction_s``
    later, followed at the steering-rate limit up to the steering lock."""

    settings: PathFollowerSettings
    _delay: _DelayLine
    _swa: float

    def target(self, m: Measurement) -> float:
        raise NotImplementedError

    def command(self, m: Measurement) -> float:
        if self._delay.due(m.t_s):
            goal = self._delay.push(m.t_s, self.target(m))
            step = self.settings.max_rate_radps * self.settings.update_s
            lock = self.settings.lock_rad
            self._swa = min(max(self._swa + min(max(goal - self._swa, -step), step), -lock), lock)
        return self._swa


class PathFollower(_ReactingSteer):
    """Preview path-following steering with reaction time (see the module docstring)."""

    def __init__(self, path: DriverPath, vehicle: VehicleKnowledge, settings: PathFollowerSettings) -> None:
        self.path, self.vehicle, self.settings = path, vehicle, settings
        self._hint = 0
        self._delay = _DelayLine(settings.update_s, settings.reaction_s)
        self._swa = 0.0

    def target(self, m: Measurement) -> float:
        """The steering angle the driver decides on now (before the reaction delay).

        From the pose the car will have when the decision acts (the reaction and lag time
        ahead, on the arc of the present yaw rate): the path's curvature at the preview
        point plus a correction of the lateral and course errors there,
        ``kappa = kappa_path - 2 zeta w / v * e_course - w^2 / v^2 * e_y`` (the error dynamics
        of a second-order system of natural frequency w), turned into an angle with the
        car's understeer."""
        st = self.settings
        v = max(math.hypot(m.vx_mps, m.vy_mps), 1.0)
        t_p = st.reaction_s + st.prediction_s
        course = m.psi_rad + m.beta_rad + 0.5 * m.yaw_rate_radps * t_p
        x_p, y_p = m.x_m + v * t_p * math.cos(course), m.y_m + v * t_p * math.sin(course)
        course_p = m.psi_rad + m.beta_rad + m.yaw_rate_radps * t_p
        self._hint, s_near, e_y = self.path.nearest(x_p, y_p, self._hint)
        e_course = math.remainder(course_p - self.path.heading_at(s_near), 2.0 * math.pi)
        kappa_ff = self.path.curvature_at(s_near + max(st.preview_min_m, v * st.preview_s))
        w = st.bandwidth_radps
        kappa = kappa_ff - 2.0 * st.damping * w / v * e_course - (w / v) ** 2 * e_y
        return self.vehicle.swa_for_curvature(kappa, v)


class PreviewSteer(_ReactingSteer):
    """An optimal-preview driver (after MacAdam's preview controller): every ``update_s`` it
    predicts the car with its linear single-track model (:meth:`VehicleKnowledge.single_track`)
    from its present lateral velocity and yaw rate, with the decisions still in the reaction
    delay acting until the end of the reaction time, then with the steady-state angle of the
    path's curvature where the car will be (feed-forward) plus one constant correction: the one
    that brings the car closest (least squares) to the path at the preview instants
    ``preview_times_s`` after the reaction time. The decision acts ``reaction_s`` later (a delay
    line) with a steering-rate limit, as :class:`PathFollower`'s."""

    def __init__(
        self,
        path: DriverPath,
        vehicle: VehicleKnowledge,
        settings: PathFollowerSettings,
        preview_times_s: tuple[float, ...],
    ) -> None:
        if not preview_times_s or min(preview_times_s) <= 0.0:
            raise ValueError("preview_times_s: at least one instant, each > 0 s")
        self.path, self.vehicle, self.settings = path, vehicle, settings
        self.preview = np.asarray(sorted(preview_times_s), dtype=float)
        self._hint = 0
        self._delay = _DelayLine(settings.update_s, settings.reaction_s)
        self._swa = 0.0
        self._cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}

    def _responses(self, v: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For the speed ``v`` (cached per 0.25 m/s): the state transition over one update step,
        its input response, and the lateral position at every preview instant after the reaction
        time per unit state at its end (n x 4) and per unit road-wheel angle held (n)."""
        key = round(v / 0.25)
        if key not in self._cache:
            a_m, b_m = self.vehicle.single_track(key * 0.25)
            aug = np.zeros((5, 5))
            aug[:4, :4], aug[:4, 4] = a_m, b_m

            def flow(t: float) -> tuple[np.ndarray, np.ndarray]:
                e = expm(aug * t)
                return e[:4, :4], e[:4, 4]

            phi_u, gam_u = flow(self.settings.update_s)
            rows = [flow(t) for t in self.preview]
            self._cache[key] = (
                phi_u,
                gam_u,
                np.array([phi[0] for phi, _ in rows]),
                np.array([gam[0] for _, gam in rows]),
            )
        return self._cache[key]

    def target(self, m: Measurement) -> float:
        """The steering-wheel angle decided now (before the reaction delay)."""
        v = max(math.hypot(m.vx_mps, m.vy_mps), 1.0)
        phi_u, gam_u, _, y_delta = self._responses(v)
        x_r = np.array([0.0, 0.0, m.vy_mps, m.yaw_rate_radps])
        for swa in self._delay.buf:  # the decisions still on their way act during the reaction time
            x_r = phi_u @ x_r + gam_u * (swa / self.vehicle.steering_ratio)
        c, s = math.cos(m.psi_rad), math.sin(m.psi_rad)
        # the car's pose at the end of the reaction time, in the present car frame
        t_r = self.settings.reaction_s
        x0, y0, h0 = v * t_r, x_r[0], x_r[1]
        ahead = x0 + v * self.preview  # the preview instants' X in the present car frame (small angles)
        self._hint, s_near, _ = self.path.nearest(m.x_m, m.y_m, self._hint)
        s_pts = s_near + np.linspace(-5.0, float(ahead[-1]) * 1.3 + 5.0, 80)
        px, py = (np.array(v_) for v_ in zip(*(self.path.point_at(float(q)) for q in s_pts), strict=True))
        dx, dy = px - m.x_m, py - m.y_m
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        order = np.argsort(lx)
        y_path = np.interp(ahead, lx[order], ly[order])
        # the feed-forward: the steady-state angle of the path's curvature where the car will be,
        # every update step from the end of the reaction time to the last preview instant
        dt = self.settings.update_s
        n = max(round(float(self.preview[-1]) / dt), 1)
        s_ff = s_near + v * (t_r + (np.arange(n) + 0.5) * dt)
        kappa = np.interp(s_ff, self.path.s, self.path.curvature)
        d_ff = (self.vehicle.wheelbase_m + self.vehicle.understeer_rad_per_mps2 * v * v) * kappa
        x = np.array([y0, h0, x_r[2], x_r[3]])
        at = np.round(self.preview / dt).astype(int)
        y_pred = np.empty(self.preview.size)
        j = 0
        for k in range(n):
            x = phi_u @ x + gam_u * d_ff[k]
            while j < at.size and at[j] == k + 1:
                y_pred[j] = x[0]
                j += 1
        y_pred[j:] = x[0]
        # a constant correction on top brings the car closest to the path at the preview instants
        delta = float(np.dot(y_delta, y_path - y_pred) / max(float(np.dot(y_delta, y_delta)), 1e-12))
        return float(self.vehicle.steering_ratio * (d_ff[0] + delta))



class AyTargetSteer:
    """ISO 4138 constant speed: from ``t_start_s`` steer to the lateral acceleration ``ay_mps2``
    (feed-forward of the linear car plus an integral trim, rate-limited), then hold the wheel
    from ``hold_from_s`` on."""

    def __init__(
        self,
        ay_mps2: float,
        vehicle: VehicleKnowledge,
        *,
        t_start_s: float,
        ramp_s: float,
        hold_from_s: float,
        trim_gain_radps_per_mps2: float = math.radians(4.0),
        update_s: float = 0.01,
    ) -> None:
        self.ay, self.vehicle = ay_mps2, vehicle
        self.t_start, self.ramp, self.hold_from = t_start_s, ramp_s, hold_from_s
        self.gain, self.update_s = trim_gain_radps_per_mps2, update_s
        self._trim = 0.0
        self._swa = 0.0
        self._next_t = 0.0

    def command(self, m: Measurement) -> float:
        t = m.t_s
        if t < self.t_start or t >= self.hold_from or t < self._next_t - 1e-9:
            return self._swa
        self._next_t = t + self.update_s
        v = max(math.hypot(m.vx_mps, m.vy_mps), 1.0)
        share = min((t - self.t_start) / self.ramp, 1.0)
        goal = share * self.ay
        if share >= 1.0:
            self._trim += self.gain * (self.ay - m.ay_mps2) * self.update_s
        self._swa = self.vehicle.swa_for_curvature(goal / v**2, v) + self._trim
        return self._swa


class SteeringNoise:
    """Band-limited Gaussian steering noise of ``rms_rad`` from ``t_start_s`` on (seeded).

    White noise at 100 Hz through a phaseless 2nd-order Butterworth low-pass at
    ``bandwidth_hz``, made zero-mean and scaled to exactly ``rms_rad`` over
    ``duration_s``, faded in over its first 0.5 s; linearly interpolated in between.
    """

    def __init__(
        self, rms_rad: float, *, bandwidth_hz: float, seed: int, t_start_s: float, duration_s: float
    ) -> None:
        fs = 100.0
        n = max(int(duration_s * fs) + 2, 16)
        white = np.random.default_rng(seed).standard_normal(n)
        sos = butter(2, bandwidth_hz, fs=fs, output="sos")
        shaped = sosfiltfilt(sos, white)
        shaped -= shaped.mean()
        shaped *= rms_rad / max(float(np.sqrt(np.mean(shaped**2))), 1e-12)
        self.t = t_start_s + np.arange(n) / fs
        self.values = shaped * np.clip((self.t - t_start_s) / 0.5, 0.0, 1.0)

    def at(self, t_s: float) -> float:
        return float(np.interp(t_s, self.t, self.values, left=0.0, right=0.0))


class WithNoise:
    """A steering block with :class:`SteeringNoise` added."""

    def __init__(self, inner: Lateral, noise: SteeringNoise) -> None:
        self.inner, self.noise = inner, noise

    def command(self, m: Measurement) -> float:
        return self.inner.command(m) + self.noise.at(m.t_s)


class HoldFrom:
    """A steering block whose angle is frozen from ``t_s`` on (ISO 7975: the wheel held at brake onset)."""

    def __init__(self, inner: Lateral, t_s: float) -> None:
        self.inner, self.t = inner, t_s
        self._held: float | None = None

    def command(self, m: Measurement) -> float:
        if m.t_s < self.t:
            return self.inner.command(m)
        if self._held is None:
            self._held = self.inner.command(m)
        return self._held


class SpeedHold:
    """PI speed controller on the accelerator (0..1) up to ``until_s``, then the foot off."""

    def __init__(self, v_ref_mps: float, *, until_s: float, kp: float = 0.3, ki: float = 0.1) -> None:
        self.v_ref, self.until, self.kp, self.ki = v_ref_mps, until_s, kp, ki
        self._integral = 0.0
        self._last_t = 0.0

    def command(self, m: Measurement) -> float:
        dt = max(m.t_s - self._last_t, 0.0)
        self._last_t = m.t_s
        if m.t_s >= self.until:
            return 0.0
        err = self.v_ref - math.hypot(m.vx_mps, m.vy_mps)
        raw = self.kp * err + self._integral
        if 0.0 < raw < 1.0 or raw * err < 0.0:  # anti-windup: integrate only inside the pedal travel
            self._integral += self.ki * err * dt
        return min(max(self.kp * err + self._integral, 0.0), 1.0)


@dataclass(frozen=True)
class BrakeStep:
    """Driver brake: ``pressure_bar`` on every caliper from ``t_s`` on, reached over ``ramp_s``."""

    t_s: float
    pressure_bar: float
    ramp_s: float = 0.15

    def pressure(self, t_s: float) -> float:
        if t_s < self.t_s:
            return 0.0
        return self.pressure_bar * min((t_s - self.t_s) / max(self.ramp_s, 1e-9), 1.0)


class Driver:
    """Steering, accelerator and brake pedal together: a :class:`plant.interface.Driver`."""

    def __init__(
        self,
        lateral: Lateral,
        duration_s: float,
        *,
        speed: SpeedHold | None = None,
        brake: BrakeStep | None = None,
    ) -> None:
        self.lateral, self.duration_s, self.speed, self.brake = lateral, duration_s, speed, brake

    def step(self, m: Measurement) -> PlantInput:
        swa = self.lateral.command(m)
        throttle = self.speed.command(m) if self.speed is not None else 0.0
        p = self.brake.pressure(m.t_s) if self.brake is not None else 0.0
        if p > 0.0:
            throttle = 0.0
        return PlantInput(swa, (p, p, p, p), throttle)
