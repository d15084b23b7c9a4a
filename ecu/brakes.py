"""Longitudinal tyre force <-> caliper pressure request, per wheel FL, FR, RL, RR.

The NMPC decides longitudinal tyre forces Fl (N, <= 0); the electro-hydraulic
unit takes caliper pressures (bar). At the wheel, quasi-statically, the brake
torque equals the tyre force times the wheel radius, so

    p = -Fl * r_wheel / gain_axle,   saturated to [0, p_max]
    Fl = -p * gain_axle / r_wheel

with gain_axle the caliper's torque per pressure (Nm/bar). Requests below the
deadband are sent as 0 bar: the hydraulic unit cannot resolve them, and an
interior-point solution that sits on the bound Fl = 0 is only zero to within
the solver tolerance.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ecu.config import ControllerConfig

Quad = tuple[float, float, float, float]


def _gains(cfg: ControllerConfig) -> np.ndarray:
    b = cfg.brakes
    return np.array(
        [b.gain_front_nm_per_bar, b.gain_front_nm_per_bar, b.gain_rear_nm_per_bar, b.gain_rear_nm_per_bar]
    )


def _quad(values: Sequence[float], name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.size != 4:
        raise ValueError(f"{name}: expected 4 values (FL, FR, RL, RR), got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: values must be finite, got {arr.tolist()}")
    return arr


def pressure_from_force(fx_n: Sequence[float], cfg: ControllerConfig) -> Quad:
    """Caliper pressure requests (bar) for the longitudinal tyre forces ``fx_n`` (N, <= 0)."""
    fx = _quad(fx_n, "fx_n")
    p = -fx * cfg.brakes.wheel_radius_m / _gains(cfg)
    p = np.clip(p, 0.0, cfg.brakes.p_max_bar) + 0.0  # + 0.0 turns -0.0 into 0.0
    p[p < cfg.brakes.p_deadband_bar] = 0.0
    return (float(p[0]), float(p[1]), float(p[2]), float(p[3]))


def force_from_pressure(p_bar: Sequence[float], cfg: ControllerConfig) -> Quad:
    """Longitudinal tyre forces (N, <= 0) that the caliper pressures ``p_bar`` produce."""
    p = np.clip(_quad(p_bar, "p_bar"), 0.0, cfg.brakes.p_max_bar)
    fx = -p * _gains(cfg) / cfg.brakes.wheel_radius_m + 0.0
    return (float(fx[0]), float(fx[1]), float(fx[2]), float(fx[3]))
