"""Implicit NMPC: the OCP solved on line by IPOPT at every 20 ms tick (seed Section 5, Figure 4).

This is the benchmark for the explicit law. Per tick:

1. below ``esc.v_min_mps`` the ESC is passive (zero request, warm start dropped);
2. steering-wheel angle -> road-wheel angle with the ECU's steering ratio;
3. x_p = [e, alpha_R, v, delta] from yaw rate, sideslip, speed and steering angle;
4. IPOPT, warm-started from the previous tick's primal and dual solution;
5. the forces at t_k -> caliper pressures (saturated to [0, p_max]).

If IPOPT does not report success, the previous command is held, the request is
flagged ``fallback=True``, the failure is counted in ``diag["ipopt_failures"]``
and the next tick starts cold (a failed iterate is no warm start). A non-finite
sensor value (speed, steering, yaw rate, sideslip) is handled the same way and
counted in ``diag["bad_inputs"]``.

The sideslip angle is taken from ``SensorData.beta_rad`` (the plant's true value
in-process; an on-board estimate in the ECU process). A missing sideslip is an
error, not a silent zero: the OCP's initial state needs it.
"""

from __future__ import annotations

import math

import numpy as np

from ecu import brakes, references
from ecu.config import ControllerConfig
from ecu.interface import ZERO_QUAD, BrakeRequest, SensorData
from ecu.ocp import Ocp, OcpSolution


class ImplicitNmpc:
    """Controller block (``period_s``, ``reset()``, ``step(SensorData) -> BrakeRequest``)."""

    def __init__(self, cfg: ControllerConfig, ocp: Ocp | None = None) -> None:
        self.cfg = cfg
        self.period_s = cfg.ocp.ts_s
        self.ocp = ocp if ocp is not None else Ocp(cfg)
        self.reset()

    def reset(self) -> None:
        """Forget the warm start, the held command and the counters (start of a run)."""
        self._last: OcpSolution | None = None
        self._held_p: tuple[float, float, float, float] = ZERO_QUAD
        self._held_fx: tuple[float, float, float, float] = ZERO_QUAD
        self.failures = 0
        self.solves = 0
        self.bad_inputs = 0

    def _solve(self, xp: np.ndarray) -> OcpSolution:
        if self._last is None:
            return self.ocp.solve(xp)
        return self.ocp.solve(xp, z0=self._last.z, lam0=(self._last.lam_g, self._last.lam_z))

    def step(self, sensors: SensorData) -> BrakeRequest:
        """One controller tick: measurements in, caliper pressure requests out."""
        if sensors.beta_rad is None:
            raise ValueError(
                "ImplicitNmpc: SensorData.beta_rad is None; the NMPC needs the sideslip angle "
                "(true value in-process, or an estimator's output)"
            )
        v = sensors.v_mps
        delta = sensors.swa_rad / self.cfg.vehicle.steering_ratio
        values = (v, delta, sensors.yaw_rate_radps, sensors.beta_rad)
        if not all(math.isfinite(x) for x in values):
            # A corrupted signal is not a reason to release or to slam the brakes: hold.
            self.bad_inputs += 1
            self._last = None
            return self._hold(psi_ref=math.nan, solve_ms=math.nan, iterations=0, xp=None)
        if v < self.cfg.esc.v_min_mps:
            self._last = None
            self._held_p, self._held_fx = ZERO_QUAD, ZERO_QUAD
            return BrakeRequest(diag=self._diag(iterations=0))
        psi_ref = float(references.psidot_ref(v, delta, self.cfg))
        xp = references.xp_from_state(sensors.beta_rad, sensors.yaw_rate_radps, v, delta, self.cfg)
        sol = self._solve(xp)
        self.solves += 1
        solve_ms = sol.solve_s * 1e3
        if not sol.success:
            self.failures += 1
            self._last = None
            return self._hold(psi_ref=psi_ref, solve_ms=solve_ms, iterations=sol.iterations, xp=xp)
        self._last = sol
        fx = tuple(float(min(0.0, f)) for f in sol.u0)
        p_bar = brakes.pressure_from_force(fx, self.cfg)
        self._held_p, self._held_fx = p_bar, (fx[0], fx[1], fx[2], fx[3])
        return BrakeRequest(
            p_bar=p_bar,
            active=any(p > 0.0 for p in p_bar),
            fallback=False,
            fx_n=self._held_fx,
            yaw_rate_ref_radps=psi_ref,
            solve_ms=solve_ms,
            diag=self._diag(iterations=sol.iterations, xp=xp, cost=sol.cost),
        )

    def _hold(self, psi_ref: float, solve_ms: float, iterations: int, xp: np.ndarray | None) -> BrakeRequest:
        """The previous command again, flagged as a fallback."""
        return BrakeRequest(
            p_bar=self._held_p,
            active=any(p > 0.0 for p in self._held_p),
            fallback=True,
            fx_n=self._held_fx,
            yaw_rate_ref_radps=psi_ref,
            solve_ms=solve_ms,
            diag=self._diag(iterations=iterations, xp=xp),
        )

    def _diag(
        self, iterations: int, xp: np.ndarray | None = None, cost: float = math.nan
    ) -> dict[str, float]:
        diag = {
            "ipopt_failures": float(self.failures),
            "ipopt_solves": float(self.solves),
            "bad_inputs": float(self.bad_inputs),
            "ipopt_iterations": float(iterations),
            "cost": cost,
        }
        if xp is not None:
            diag["e_radps"] = float(xp[0])
            diag["alpha_r_rad"] = float(xp[1])
            diag["mz_ref_nm"] = float(references.mz_ref(float(xp[0]), float(xp[1]), self.cfg))
        return diag
