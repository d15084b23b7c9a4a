"""Local mp-QP approximation of the mp-NLP (24)-(25) about one NLP solution, and its error measures.

Taylor expansion (seed Section 4.1) about ``(z0, x0)`` with ``z0 = z*(x0)`` from IPOPT:

- cost: second order, ``1/2 dz' H dz + (grad_z V + H_zx (x - x0))' dz``. ``H`` and ``H_zx`` are
  the second derivatives of the Lagrangian ``V + lam_g' G`` at the NLP's multipliers (the
  constraint curvature of the tyre model is what makes the first-order sensitivity of the QP
  equal that of the NLP); if its reduced Hessian is not positive definite the cost Hessian
  ``V_zz`` is used instead (``hessian: cost`` in synth.yaml selects it always);
- constraints: first order, ``G(z0, x0) + G_z dz + G_x (x - x0)``, the equalities (dynamics)
  eliminated (:func:`ecu.explicit.mpqp.eliminate_equalities`), the bounds on z kept.

Decision variables are scaled by the OCP's ``z_scale`` (forces in units of their bound, slacks
and states in units of their scaling factors) so that the QP is well conditioned.

Error measures at a parameter x, for the law's first move ``u_hat`` (saturated to the force
bounds, as the evaluator does) against the NLP solution ``z*`` with first move ``u*``. The move
``u_hat`` defines a feasible point of the NLP: the states follow from the forward-Euler dynamics
and the slacks are the least ones that satisfy (20)-(21). With ``V(u, x)`` the NLP cost of that
point, ``N_s,i(u)`` its slacks and ``f_min,j`` the force at the maximum caliper pressure:

- ``eps(x) = (V(u_hat, x) - V(u*, x)) / max(V(u*, x), V_floor)`` — relative cost error (both
  costs of the point the move defines, so IPOPT's interior-point residual on the slacks cancels;
  ``V_floor``, ``cost_floor`` in synth.yaml, keeps it absolute where the optimal cost is small —
  V ranges over orders of magnitude across the box, so an absolute bound would be meaningless);
- ``rho(x) = max_j |u_hat_j - u*_j| / |f_min,j|`` — solution error, as a fraction of the full
  braking force of the wheel;
- ``gamma(x) = max(max_{s,i} max(0, N_s,i(u_hat) - N_s,i(u*)) / N_sc,s,  max_j max(0, h_j(u_hat, x)) / F)``
  — additional violation of the soft bounds (20)-(21) over the horizon caused by the
  approximation, in units of the slack scaling factors, and violation of the hard inequality
  rows ``h_j <= 0`` of G (the tyre-capacity rows ``-Fl_j - Dl_j <= 0``) in units of
  ``F = max_j |f_min,j|``; the force bounds themselves cannot be violated (the output is saturated).

Hard rows in the local QP: a linearised tyre capacity ``Dl_j(x)`` extrapolated across a box can
turn negative (a wheel predicted to lift off) and make the local QP infeasible although the NLP
is not. The local QP therefore carries an exact-penalty slack ``s_j >= 0`` per hard row
(``h_j / F <= s_j``, cost ``PENALTY_LIN s_j + PENALTY_QUAD s_j^2 / 2``; the linear weight exceeds
any multiplier, so ``s = 0`` wherever the linearised row can be met); gamma measures what is left.

The same functions serve the synthesis (at the test points of a box) and ``brakehil validate``
(at fresh random points), so the two report the same quantities.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
import scipy.linalg as sla

from ecu import model, references
from ecu.explicit import artifact, mpqp
from ecu.ocp import Ocp, OcpSolution

NU = artifact.NU
PENALTY_LIN = 100.0  # exact-penalty weight of a hard-row slack (unit: hard_scale newtons), >> any multiplier
PENALTY_QUAD = 1.0  # keeps the local QP strictly convex in the penalty slacks


@dataclass(frozen=True)
class Errors:
    """Error measures at one point (definitions in the module docstring)."""

    eps: float
    rho: float
    gamma: float

    def worst(self, eps_tol: float, rho_tol: float, gamma_tol: float) -> float:
        """The largest error relative to its tolerance (<= 1: within tolerance)."""
        return max(self.eps / eps_tol, self.rho / rho_tol, self.gamma / gamma_tol)


@dataclass(frozen=True)
class LocalQp:
    """The local mp-QP of one box, and the affine map from its variable to the first move."""

    reduced: mpqp.Reduced  # mp-QP in the reduced, scaled variable y; parameter x (SI)
    Uy: np.ndarray  # (4, ny): u = Uy y + Ux x + u0
    Ux: np.ndarray  # (4, 4)
    u0: np.ndarray  # (4,)
    hessian: str  # "lagrangian" or "cost" (what was used)

    def law(self, region: mpqp.CriticalRegion) -> tuple[np.ndarray, np.ndarray]:
        """(F, g) of the first move ``u = F x + g`` in a region of the reduced problem."""
        return self.Uy @ region.Z + self.Ux, self.Uy @ region.z0 + self.u0


class LocalModel:
    """CasADi derivatives of the OCP, built once per configuration (per worker process)."""

    def __init__(self, ocp: Ocp) -> None:
        if ocp.index.nc != 1:
            raise ValueError(f"the explicit law needs nc_steps = 1 (one first move), got {ocp.index.nc}")
        self.ocp = ocp
        z, xp = ocp.z_sym, ocp.p_sym
        lam = ca.SX.sym("lam", ocp.ng)
        lag = ocp.cost_expr + ca.dot(lam, ocp.g_expr)
        grad_v = ca.gradient(ocp.cost_expr, z)
        h_l = ca.hessian(lag, z)[0]
        h_v = ca.hessian(ocp.cost_expr, z)[0]
        h_zx = ca.jacobian(ca.gradient(lag, z), xp)
        h_zx_v = ca.jacobian(grad_v, xp)
        self._taylor = ca.Function(
            "taylor",
            [z, xp, lam],
            [
                grad_v,
                h_l,
                h_zx,
                h_v,
                h_zx_v,
                ocp.g_expr,
                ca.jacobian(ocp.g_expr, z),
                ca.jacobian(ocp.g_expr, xp),
            ],
        )
        self._rollout = self._build_rollout()
        self.u_slice = ocp.index.u_step(0)
        self.f_min = np.array(ocp.cfg.brakes.f_min_n, dtype=float)
        sc = ocp.cfg.scaling
        self.n_scale = np.tile([sc.n_e_radps, sc.n_alpha_r_rad], ocp.index.np_steps)
        # rows of G that contain a slack are the soft constraints (20)-(21); the other
        # inequality rows are hard (tyre capacity, in newtons)
        sp = ca.jacobian(ocp.g_expr, z).sparsity()
        dep = np.zeros((ocp.ng, ocp.nz), dtype=bool)
        for r, c in zip(*sp.get_triplet(), strict=True):
            dep[r, c] = True
        self._soft_rows = np.asarray(dep[:, ocp.index.n].any(axis=1))
        self._hard_rows = ~self._soft_rows & (ocp.lbg != ocp.ubg)
        self.hard_scale = float(np.max(np.abs(self.f_min)))

    def _build_rollout(self) -> ca.Function:
        """(u, x_p) -> (z, V): the NLP point the first move u defines (states simulated, least slacks)."""
        ocp, cfg = self.ocp, self.ocp.cfg
        u = ca.SX.sym("u", NU)
        xp = ca.SX.sym("xp", 4)
        x, p = references.state_from_xp(xp, cfg)
        psi_ref = references.psidot_ref(xp[2], xp[3], cfg)
        z: list[Any] = [None] * ocp.nz  # every entry is set below (ca.vertcat rejects a None)
        idx = ocp.index
        for k in range(NU):
            z[idx.u.start + k] = u[k]
        for i in range(1, idx.np_steps + 1):
            x = model.euler_step(x, u, p, cfg)
            xs = idx.x_step(i)
            z[xs.start], z[xs.start + 1] = x[0], x[1]
            e_i = psi_ref - x[1]
            alpha_i = -x[0] + x[1] * cfg.vehicle.lr_m / xp[2]
            ns = idx.n_step(i)
            z[ns.start] = ca.fmax(0, ca.fabs(e_i) - cfg.ocp.e_max_radps)
            z[ns.start + 1] = ca.fmax(0, ca.fabs(alpha_i) - cfg.ocp.alpha_r_max_rad)
        zz = ca.vertcat(*z)
        return ca.Function("rollout", [u, xp], [zz, ocp.cost_fn(zz, xp)])

    # ------------------------------------------------------------------ local mp-QP
    def expand(self, sol: OcpSolution, hessian: str = "lagrangian") -> LocalQp:
        """The local mp-QP about the NLP solution ``sol`` (parameter x in SI, box given later)."""
        ocp = self.ocp
        z0, x0 = sol.z, sol.xp
        gv, hl, hzx, hv, hzx_v, g0, jz, jx = (
            np.asarray(a, dtype=float) for a in self._taylor(z0, x0, sol.lam_g)
        )
        gv = gv.ravel()
        g0 = g0.ravel()
        D = ocp.z_scale
        eq = ocp.lbg == ocp.ubg
        up = ~eq & np.isfinite(ocp.ubg)
        lo = ~eq & np.isfinite(ocp.lbg)
        # inequalities G dzeta <= w + S x
        G = [jz[up] * D, -jz[lo] * D]
        w = [ocp.ubg[up] - g0[up] + jx[up] @ x0, -(ocp.lbg[lo] - g0[lo]) - jx[lo] @ x0]
        S = [-jx[up], jx[lo]]
        nz = ocp.nz
        for i in range(nz):
            if np.isfinite(ocp.ubz[i]):
                row = np.zeros(nz)
                row[i] = 1.0
                G.append(row[None])
                w.append(np.array([(ocp.ubz[i] - z0[i]) / D[i]]))
                S.append(np.zeros((1, 4)))
            if np.isfinite(ocp.lbz[i]):
                row = np.zeros(nz)
                row[i] = -1.0
                G.append(row[None])
                w.append(np.array([(z0[i] - ocp.lbz[i]) / D[i]]))
                S.append(np.zeros((1, 4)))
        Gm, wm, Sm = np.vstack(G), np.concatenate(w), np.vstack(S)
        E = jz[eq] * D
        e = -g0[eq] + jx[eq] @ x0
        T = -jx[eq]
        # hard rows (no slack in them: the tyre-capacity rows) get an exact-penalty slack in the
        # local QP, so that a linearisation extrapolated too far cannot make it infeasible
        hard = np.flatnonzero(~self._soft_rows[up])
        nh = len(hard)
        Gm = np.hstack([Gm, np.zeros((len(Gm), nh))])
        for k, r in enumerate(hard):
            Gm[r] /= self.hard_scale
            wm[r] /= self.hard_scale
            Sm[r] /= self.hard_scale
            Gm[r, nz + k] = -1.0
        Gs = np.hstack([np.zeros((nh, nz)), -np.eye(nh)])
        Gm = np.vstack([Gm, Gs])
        wm = np.concatenate([wm, np.zeros(nh)])
        Sm = np.vstack([Sm, np.zeros((nh, 4))])
        E = np.hstack([E, np.zeros((len(E), nh))])
        used = hessian
        for kind in ("lagrangian", "cost") if hessian == "lagrangian" else ("cost",):
            H = (D[:, None] * (hl if kind == "lagrangian" else hv)) * D[None, :]
            Hx = D[:, None] * (hzx if kind == "lagrangian" else hzx_v)
            f = D * gv - Hx @ x0
            H = sla.block_diag(0.5 * (H + H.T), PENALTY_QUAD * np.eye(nh))
            Hx = np.vstack([Hx, np.zeros((nh, 4))])
            f = np.concatenate([f, PENALTY_LIN * np.ones(nh)])
            red = mpqp.eliminate_equalities(H, f, Hx, Gm, wm, Sm, E, e, T)
            eig = np.linalg.eigvalsh(red.qp.H)
            used = kind
            if eig[0] > 1e-9 * max(1.0, eig[-1]):
                break
        else:
            # cost Hessian singular on the null space: a tiny proximal term keeps the QP strictly convex
            Hr = red.qp.H + 1e-8 * max(1.0, eig[-1]) * np.eye(len(eig))
            red = mpqp.Reduced(
                mpqp.MpQp(Hr, red.qp.f, red.qp.F, red.qp.G, red.qp.w, red.qp.S), red.Y, red.Yx, red.y0
            )
        red = mpqp.Reduced(red.qp, red.Y[:nz], red.Yx[:nz], red.y0[:nz])
        us = self.u_slice
        Dz = D[:, None]
        Uy = (Dz * red.Y)[us]
        Ux = (Dz * red.Yx)[us]
        u0 = (z0 + D * red.y0)[us]
        return LocalQp(reduced=red, Uy=Uy, Ux=Ux, u0=u0, hessian=used)

    # ------------------------------------------------------------------ errors
    def saturate(self, u: np.ndarray) -> np.ndarray:
        clipped: np.ndarray = np.clip(u, self.f_min, 0.0)
        return clipped

    def point(self, u: np.ndarray, xp: np.ndarray) -> tuple[np.ndarray, float]:
        """(z, V) of the NLP point the first move u defines at x_p."""
        z, v = self._rollout(u, xp)
        return np.asarray(z, dtype=float).ravel(), float(v)

    def errors(self, u_hat: np.ndarray, sol: OcpSolution, cost_floor: float) -> Errors:
        """eps, rho, gamma of the (saturated) move ``u_hat`` against the NLP solution ``sol``."""
        u_hat = self.saturate(np.asarray(u_hat, dtype=float))
        z_hat, v_hat = self.point(u_hat, sol.xp)
        z_star, v_star = self.point(self.saturate(sol.u0), sol.xp)
        ns = self.ocp.index.n
        extra = (z_hat[ns] - z_star[ns]) / self.n_scale
        hard = np.asarray(self.ocp.g_fn(z_hat, sol.xp), dtype=float).ravel()[self._hard_rows]
        hard_viol = (hard - self.ocp.ubg[self._hard_rows]) / self.hard_scale
        return Errors(
            eps=(v_hat - v_star) / max(v_star, cost_floor),
            rho=float(np.max(np.abs(u_hat - sol.u0) / np.abs(self.f_min))),
            gamma=float(max(0.0, np.max(extra), np.max(hard_viol, initial=0.0))),
        )
