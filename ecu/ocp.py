"""The optimal control problem (14)-(23) as one parametric NLP (24)-(25), solved by IPOPT.

Built once per configuration with CasADi SX symbols; the parameter is
x_p = [e, alpha_R, v, delta] (Section 3.1.4), the decision vector z = [U, N, X]
(Section 3.2):

- ``U``: longitudinal tyre forces [FlFL, FlFR, FlRL, FlRR] at t_k ... t_k+Nc-1 (N);
  after t_k+Nc-1 the last one is held up to t_f;
- ``N``: slacks [N_e, N_alpha] at t_k+1 ... t_k+Np (rad/s, rad), >= 0 (22)-(23);
- ``X``: states [beta, psidot] at t_k+1 ... t_k+Np, tied to x(t_k) by forward-Euler
  equalities x_{i+1} = x_i + ts f(x_i, u_i, p) (Section 3.2); x(t_k) follows from x_p
  through the inverse state transformation.

Discretisation of the cost (14). The integral over [t_k, t_f] is approximated by the
right-rectangle rule with step ts: the input terms are evaluated with the force held
on each interval [t_i, t_i+1) and the slack terms at the interval ends t_k+1 ... t_k+Np,

    V = ts * sum_{i=0}^{Np-1} L_U(u_i, x_p) + ts * sum_{i=1}^{Np} L_N(N_i).

The slacks at t_k are fixed by x_p (N_e(t_k) = max(0, |e(t_k)| - e_max), the same for
alpha_R) and carry no decision: the soft constraints (20)-(21) at t_k hold by that
choice, they enter the problem through Mz,ref (16), and the right-rectangle rule
gives them no cost weight. They are therefore not part of z.

Constraints G (lbg <= g <= ubg; equalities have lbg == ubg == 0):

- ``2 Np`` dynamics equalities, in the order of X;
- for every i = 1..Np, the four soft-constraint rows (20)-(21)
  ``e_i - e_max - N_e,i <= 0``, ``-e_i - e_max - N_e,i <= 0``,
  ``alpha_i - alpha_max - N_alpha,i <= 0``, ``-alpha_i - alpha_max - N_alpha,i <= 0``,
  with e_i = psidot_ref(v, delta) - psidot_i (v and delta constant over the horizon)
  and alpha_i = -beta_i + psidot_i lR / v (13);
- for every force block j = 0..Nc-1, four tyre-capacity rows ``-Fl_ij - Dl_ij(x_j) <= 0``
  with Dl (11) at the state where the block starts (x(t_k), fixed by x_p, for Nc = 1).
  Not in the seed: a friction brake cannot make the tyre transmit more than its peak
  longitudinal force (a larger request only locks the wheel), and beyond -Dl the linear
  envelope (10) would let a braked wheel's lateral force shrink past zero and reverse.

Simple bounds on z: forces in [F_min_axle, 0] with F_min the force at p_max
(friction brakes only, Section 3.1.3), slacks >= 0, states free.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from typing import Any

import casadi as ca
import numpy as np

from ecu import model, references
from ecu.config import ControllerConfig
from ecu.firmware_abi import NP, NU  # parameters (x_p) and inputs (a force per wheel), shared with the C

NX = 2  # states
INF = float("inf")


@dataclass(frozen=True)
class OcpIndex:
    """Where U, N and X sit in z (slices), plus the per-step layout."""

    u: slice  # Nc blocks of [FL, FR, RL, RR]
    n: slice  # Np blocks of [N_e, N_alpha]
    x: slice  # Np blocks of [beta, psidot]
    nc: int
    np_steps: int

    def u_step(self, i: int) -> slice:
        """Forces applied on the interval [t_k+i, t_k+i+1) (held after Nc - 1)."""
        j = min(i, self.nc - 1)
        return slice(self.u.start + NU * j, self.u.start + NU * (j + 1))

    def n_step(self, i: int) -> slice:
        """Slacks at t_k+i, i = 1..Np."""
        return slice(self.n.start + 2 * (i - 1), self.n.start + 2 * i)

    def x_step(self, i: int) -> slice:
        """State at t_k+i, i = 1..Np."""
        return slice(self.x.start + NX * (i - 1), self.x.start + NX * i)


@dataclass(frozen=True)
class OcpSolution:
    """One IPOPT solve of the parametric NLP at a given x_p."""

    xp: np.ndarray
    z: np.ndarray
    u0: np.ndarray  # forces applied at t_k: FL, FR, RL, RR (N, <= 0)
    # Multipliers in CasADi's convention: positive where an upper bound is active,
    # negative where a lower bound is active, 0 for inactive rows (equalities: free sign).
    # lam_z is in the units of z (IPOPT's scaled multipliers are mapped back).
    lam_g: np.ndarray  # multipliers of g
    lam_z: np.ndarray  # multipliers of the simple bounds on z
    cost: float
    success: bool
    status: str
    iterations: int
    solve_s: float

    def to_json(self) -> str:
        data = asdict(self)
        for key, value in data.items():
            if isinstance(value, np.ndarray):
                data[key] = value.tolist()
        return json.dumps(data, sort_keys=True)


def mirror_xp(xp: Any) -> np.ndarray:
    """Point symmetry of Section 4.2: e, alpha_R and delta change sign, v does not."""
    e, alpha_r, v, delta = np.asarray(xp, dtype=float).reshape(4)
    return np.array([-e, -alpha_r, v, -delta])


class Ocp:
    """The parametric NLP of the seed's NMPC, built once; ``solve(xp)`` runs IPOPT."""

    def __init__(self, cfg: ControllerConfig) -> None:
        self.cfg = cfg
        o = cfg.ocp
        nc, n_p = o.nc_steps, o.np_steps
        nu_total, nn_total, nx_total = NU * nc, 2 * n_p, NX * n_p
        self.nz = nu_total + nn_total + nx_total
        self.index = OcpIndex(
            u=slice(0, nu_total),
            n=slice(nu_total, nu_total + nn_total),
            x=slice(nu_total + nn_total, self.nz),
            nc=nc,
            np_steps=n_p,
        )
        self.z_sym = ca.SX.sym("z", self.nz)
        self.p_sym = ca.SX.sym("xp", NP)
        self.cost_expr, self.g_expr, lbg, ubg = self._build(self.z_sym, self.p_sym)
        self.lbg, self.ubg = np.asarray(lbg, dtype=float), np.asarray(ubg, dtype=float)
        self.ng = self.lbg.size
        self.lbz, self.ubz = self._bounds()
        self.cost_fn = ca.Function("V", [self.z_sym, self.p_sym], [self.cost_expr])
        self.g_fn = ca.Function("G", [self.z_sym, self.p_sym], [self.g_expr])
        # IPOPT works on z / z_scale (forces in units of their bound, slacks in units of
        # their scaling factors): in newtons the cost is so flat that the barrier keeps an
        # inactive brake several newtons off its bound. The exposed expressions stay in SI.
        self.z_scale = self._variable_scale()
        zeta = ca.SX.sym("zeta", self.nz)
        scaled = ca.Function("VG", [self.z_sym, self.p_sym], [self.cost_expr, self.g_expr])
        cost_s, g_s = scaled(zeta * ca.DM(self.z_scale), self.p_sym)
        nlp = {"x": zeta, "p": self.p_sym, "f": cost_s, "g": g_s}
        self._cold = ca.nlpsol("ocp_cold", "ipopt", nlp, self._options(warm=False))
        self._warm = ca.nlpsol("ocp_warm", "ipopt", nlp, self._options(warm=True))

    # -- construction -------------------------------------------------------------------------

    def _build(self, z: ca.SX, xp: ca.SX) -> tuple[ca.SX, ca.SX, list[float], list[float]]:
        cfg, idx = self.cfg, self.index
        ocp, w, sc, ref = cfg.ocp, cfg.weights, cfg.scaling, cfg.references
        e0, alpha0, v, delta = xp[0], xp[1], xp[2], xp[3]
        x0, p = references.state_from_xp(xp, cfg)
        fx_target = references.fx_ref(cfg)
        mz_target = references.mz_ref(e0, alpha0, cfg)
        psi_ref = references.psidot_ref(v, delta, cfg)
        half_d = 0.5 * cfg.vehicle.track_m
        b = ref.b_ref

        cost = ca.SX(0.0)
        g: list[ca.SX] = []
        lbg: list[float] = []
        ubg: list[float] = []
        x_prev = x0
        for i in range(ocp.np_steps):
            u = z[idx.u_step(i)]
            fl_fl, fl_fr, fl_rl, fl_rr = u[0], u[1], u[2], u[3]
            mz = half_d * (fl_fr + fl_rr - fl_fl - fl_rl)
            stage_u = (
                w.r_fx / sc.u_fx_n**2 * (fx_target - (fl_fl + fl_fr + fl_rl + fl_rr)) ** 2
                + w.r_mz / sc.u_mz_nm**2 * (mz_target - mz) ** 2
                + w.r_b / sc.u_b_n**2 * ((1.0 - b) * fl_fl - b * fl_rl) ** 2
                + w.r_b / sc.u_b_n**2 * ((1.0 - b) * fl_fr - b * fl_rr) ** 2
            )
            cost += ocp.ts_s * stage_u
            x_next = z[idx.x_step(i + 1)]
            g.append(x_next - model.euler_step(x_prev, u, p, cfg))
            lbg += [0.0] * NX
            ubg += [0.0] * NX
            x_prev = x_next
        for i in range(1, ocp.np_steps + 1):
            n_e, n_a = z[idx.n_step(i)][0], z[idx.n_step(i)][1]
            beta_i, psidot_i = z[idx.x_step(i)][0], z[idx.x_step(i)][1]
            e_i = psi_ref - psidot_i
            alpha_i = -beta_i + psidot_i * cfg.vehicle.lr_m / v
            cost += ocp.ts_s * (
                w.q_e / sc.n_e_radps**2 * n_e**2 + w.q_alpha_r / sc.n_alpha_r_rad**2 * n_a**2
            )
            g.append(
                ca.vertcat(
                    e_i - ocp.e_max_radps - n_e,
                    -e_i - ocp.e_max_radps - n_e,
                    alpha_i - ocp.alpha_r_max_rad - n_a,
                    -alpha_i - ocp.alpha_r_max_rad - n_a,
                )
            )
            lbg += [-INF] * 4
            ubg += [0.0] * 4
        for j in range(ocp.nc_steps):
            x_j = x0 if j == 0 else z[idx.x_step(j)]
            dl = model.peak_longitudinal_forces(x_j, p, cfg)
            u = z[idx.u_step(j)]
            g.append(ca.vertcat(*[-u[w_i] - dl[w_i] for w_i in range(NU)]))
            lbg += [-INF] * NU
            ubg += [0.0] * NU
        return cost, ca.vertcat(*g), lbg, ubg

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lbz = np.full(self.nz, -INF)
        ubz = np.full(self.nz, INF)
        f_min = np.array(self.cfg.brakes.f_min_n)
        lbz[self.index.u] = np.tile(f_min, self.index.nc)
        ubz[self.index.u] = 0.0
        lbz[self.index.n] = 0.0
        return lbz, ubz

    def _variable_scale(self) -> np.ndarray:
        sc = self.cfg.scaling
        scale = np.ones(self.nz)
        scale[self.index.u] = np.tile(np.abs(np.array(self.cfg.brakes.f_min_n)), self.index.nc)
        scale[self.index.n] = np.tile([sc.n_e_radps, sc.n_alpha_r_rad], self.index.np_steps)
        scale[self.index.x] = np.tile([sc.n_alpha_r_rad, sc.n_e_radps], self.index.np_steps)
        return scale

    def _options(self, warm: bool) -> dict[str, Any]:
        ip = self.cfg.ocp.ipopt
        opts: dict[str, Any] = {
            "ipopt.tol": ip.tol,
            "ipopt.acceptable_tol": ip.acceptable_tol,
            "ipopt.max_iter": ip.max_iter,
            "ipopt.mu_init": ip.mu_init,
            # V is an integral over Np * ts: per unit time it is O(1) for O(1) scaled terms.
            "ipopt.obj_scaling_factor": 1.0 / (self.cfg.ocp.ts_s * self.cfg.ocp.np_steps),
            # Bounds exactly as stated: no brake force above 0 N or beyond the force at p_max.
            "ipopt.bound_relax_factor": 0.0,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": False,
            "error_on_fail": False,
        }
        if warm:
            opts.update(
                {
                    "ipopt.warm_start_init_point": "yes",
                    "ipopt.mu_init": ip.warm_start_mu_init,
                    "ipopt.warm_start_bound_push": ip.warm_start_bound_push,
                    "ipopt.warm_start_mult_bound_push": ip.warm_start_mult_bound_push,
                }
            )
        return opts

    # -- solving ------------------------------------------------------------------------------

    def initial_guess(self, xp: Any) -> np.ndarray:
        """No braking, the states of the free response and the slacks that make it feasible."""
        cfg, idx = self.cfg, self.index
        xp = np.asarray(xp, dtype=float).reshape(NP)
        x, p = references.state_from_xp(xp, cfg)
        psi_ref = float(references.psidot_ref(p[0], p[1], cfg))
        z = np.zeros(self.nz)
        for i in range(1, cfg.ocp.np_steps + 1):
            x = model.euler_step(x, np.zeros(NU), p, cfg)
            z[idx.x_step(i)] = x
            e_i = psi_ref - x[1]
            alpha_i = -x[0] + x[1] * cfg.vehicle.lr_m / p[0]
            z[idx.n_step(i)] = [
                float(references.violation_e(e_i, cfg)),
                float(references.violation_alpha_r(alpha_i, cfg)),
            ]
        return z

    def solve(
        self,
        xp: Any,
        z0: np.ndarray | None = None,
        lam0: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> OcpSolution:
        """Solve the NLP at ``xp``.

        ``z0`` is the initial guess (default :meth:`initial_guess`); ``lam0 = (lam_g, lam_z)``
        from a previous solution switches IPOPT to its warm-start mode.
        """
        xp = np.asarray(xp, dtype=float).reshape(NP)
        if not np.all(np.isfinite(xp)):
            raise ValueError(f"x_p must be finite, got {xp.tolist()}")
        if xp[2] <= 0.0:
            raise ValueError(f"x_p speed must be > 0 m/s, got {xp[2]}")
        z_init = self.initial_guess(xp) if z0 is None else np.asarray(z0, dtype=float).reshape(self.nz)
        d = self.z_scale
        args: dict[str, Any] = {
            "x0": z_init / d, "p": xp, "lbx": self.lbz / d, "ubx": self.ubz / d,
            "lbg": self.lbg, "ubg": self.ubg,
        }
        solver = self._cold
        if lam0 is not None:
            solver = self._warm
            lam_g0, lam_z0 = lam0
            args["lam_g0"], args["lam_x0"] = lam_g0, np.asarray(lam_z0, dtype=float) * d
        t0 = time.perf_counter()
        out = solver(**args)
        solve_s = time.perf_counter() - t0
        stats = solver.stats()
        z = np.asarray(out["x"], dtype=float).reshape(-1) * d
        success = bool(stats.get("success", False)) and bool(np.all(np.isfinite(z)))
        return OcpSolution(
            xp=xp,
            z=z,
            u0=z[self.index.u_step(0)].copy(),
            lam_g=np.asarray(out["lam_g"], dtype=float).reshape(-1),
            lam_z=np.asarray(out["lam_x"], dtype=float).reshape(-1) / d,
            cost=float(out["f"]),
            success=success,
            status=str(stats.get("return_status", "unknown")),
            iterations=int(stats.get("iter_count", -1)),
            solve_s=solve_s,
        )

    def mirror_z(self, z: Any) -> np.ndarray:
        """Left/right mirror of a decision vector: forces FL<->FR, RL<->RR; states negated."""
        zm: np.ndarray = np.asarray(z, dtype=float).reshape(self.nz).copy()
        u = zm[self.index.u].reshape(-1, NU)
        zm[self.index.u] = u[:, [1, 0, 3, 2]].reshape(-1)
        zm[self.index.x] = -zm[self.index.x]
        return zm
