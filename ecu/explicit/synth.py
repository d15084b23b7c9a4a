"""Explicit NMPC synthesis (seed Section 4.1): k-d partition of the parameter box, local mp-QPs.

Algorithm (one *box* = one hyper-rectangle of the orthogonal partition; boxes are independent
work units, evaluated by :func:`evaluate_box` in any order and on any worker):

1. The explored half-box ``X+ = {x in X : x[axis] >= 0}`` (point symmetry, Section 4.2) is
   split first at the planes where Mz,ref (16) is not smooth: ``e = +-e_max`` and
   ``alpha_R = +-alpha_R,max`` (where they lie inside the box).
2. Per box: IPOPT at the centre ``x0``; IPOPT at the test points — the 2^4 vertices, the 8
   face centres and ``random_points`` pseudo-random interior points (seeded by the box, so the
   result does not depend on the order of evaluation); the local mp-QP from the Taylor
   expansion about ``(z0, x0)`` (:mod:`ecu.explicit.local`); the errors eps, rho, gamma
   (definitions in :mod:`ecu.explicit.local`) of the local QP's first move at every test point.
   At a test point the explicit solution of the local mp-QP equals the local QP's solution at
   that point, so the errors are estimated with point QP solves before the explicit solution
   is computed.
3. Accept when every estimate is within its tolerance, every NLP succeeded and the explicit
   solution (:func:`ecu.explicit.mpqp.solve`) tiles the box (volume coverage within 1e-6) with
   at most ``max_box_regions`` regions (a local QP over a large box can have hundreds of
   sliver regions, which its halves mostly do not); adjacent regions are then merged where
   one law reproduces the other (:mod:`ecu.explicit.merge`) and the errors are recomputed from
   the stored affine laws. Otherwise split.
4. Splitting rule: for each axis wider than ``min_width`` (after halving), bisect the box
   there, linearise each half about its own centre (one more NLP per half) and estimate the
   worst error (relative to the tolerances) of each half at the parent's test points that lie
   in it; split the axis whose two halves give the smallest sum of worst errors (each child is
   evaluated on its own, so both count); ties go to the axis that is widest relative to the
   full box. A box that can no longer be split is accepted as
   it is and counted as ``unresolved`` in the stats.

The partition is rebuilt from the box identifiers (path from the root, ``"L"``/``"R"``), so the
law is identical whatever the number of workers or the order in which results arrive. A
checkpoint (JSON lines, one evaluated box per line, behind a header with the configuration
hash) lets an interrupted synthesis resume without re-evaluating boxes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dbc.fieldmeta import meta
from ecu.config import ControllerConfig
from ecu.explicit import artifact, local, merge, mpqp, parallel, zero

if TYPE_CHECKING:
    from ecu.ocp import Ocp, OcpSolution

DEFAULT_PATH = Path(__file__).with_name("synth.yaml")
LAW_PATH = Path(__file__).with_name("law.json")
NP = artifact.NP


@dataclass(frozen=True)
class BoxConfig:
    """The full parameter box X (both halves; symmetric in e, alpha_R and delta)."""

    e_max_radps: float = field(metadata=meta("rad/s", gt=0.0))  # |e_psidot| <= this
    alpha_r_max_rad: float = field(metadata=meta("rad", gt=0.0))  # |alpha_R| <= this
    v_min_mps: float = field(metadata=meta("m/s", gt=0.0))
    v_max_mps: float = field(metadata=meta("m/s", gt=0.0))
    delta_max_rad: float = field(metadata=meta("rad", gt=0.0))  # |delta| <= this (road wheel)

    @property
    def lo(self) -> tuple[float, ...]:
        return (-self.e_max_radps, -self.alpha_r_max_rad, self.v_min_mps, -self.delta_max_rad)

    @property
    def hi(self) -> tuple[float, ...]:
        return (self.e_max_radps, self.alpha_r_max_rad, self.v_max_mps, self.delta_max_rad)


@dataclass(frozen=True)
class ToleranceConfig:
    """Tolerances on the error estimates (definitions in ecu.explicit.local)."""

    eps: float = field(metadata=meta("relative cost error", gt=0.0))
    rho: float = field(metadata=meta("fraction of full braking force", gt=0.0))
    gamma: float = field(metadata=meta("fraction of slack scaling", gt=0.0))


@dataclass(frozen=True)
class MpQpConfig:
    """Options of the exact mp-QP solver (normalised box coordinates, [-1, 1]^4)."""

    r_min: float = field(metadata=meta("-", gt=0.0, lt=0.1))
    step: float = field(metadata=meta("-", gt=0.0, lt=0.1))
    max_regions: int = field(metadata=meta("-", ge=1))


@dataclass(frozen=True)
class SynthConfig:
    """Settings of the explicit synthesis, loaded from ``ecu/explicit/synth.yaml``."""

    box: BoxConfig
    symmetry_axis: int = field(metadata=meta("-", ge=0, le=3))
    tolerances: ToleranceConfig
    cost_floor: float = field(metadata=meta("cost units", gt=0.0))
    min_width: tuple[float, float, float, float]  # smallest box width per parameter (SI)
    max_depth: int = field(metadata=meta("-", ge=1, le=64))
    random_points: int = field(metadata=meta("-", ge=0, le=256))
    # layer 3's slack covers what merging may add
    merge_tol: float = field(
        metadata=meta("fraction of full braking force", ge=0.0, le=artifact.MAX_MERGE_TOL)
    )
    max_box_regions: int = field(metadata=meta("-", ge=1))
    hessian: str  # "lagrangian" or "cost"
    mpqp: MpQpConfig

    def __post_init__(self) -> None:
        if self.hessian not in ("lagrangian", "cost"):
            raise ValueError(f"hessian must be 'lagrangian' or 'cost', got {self.hessian!r}")
        if not self.box.v_min_mps < self.box.v_max_mps:
            raise ValueError("box.v_min_mps must be < box.v_max_mps")
        if self.symmetry_axis == 2:
            raise ValueError("symmetry_axis must be a mirrored parameter (0 e, 1 alpha_R or 3 delta), not v")
        if len(self.min_width) != NP or any(w <= 0.0 for w in self.min_width):
            raise ValueError("min_width needs 4 positive widths")


# ---------------------------------------------------------------------- boxes and results


@dataclass(frozen=True)
class Box:
    """A hyper-rectangle of the partition; ``path`` locates it in the tree ("" is the root)."""

    path: str
    lo: tuple[float, ...]
    hi: tuple[float, ...]

    @property
    def center(self) -> np.ndarray:
        c: np.ndarray = 0.5 * (np.array(self.lo) + np.array(self.hi))
        return c

    def halves(self, axis: int) -> tuple[Box, Box, float]:
        s = 0.5 * (self.lo[axis] + self.hi[axis])
        hi_l = list(self.hi)
        hi_l[axis] = s
        lo_r = list(self.lo)
        lo_r[axis] = s
        return Box(self.path + "L", self.lo, tuple(hi_l)), Box(self.path + "R", tuple(lo_r), self.hi), s


@dataclass(frozen=True)
class BoxResult:
    """Outcome of one box: accepted with its regions, or split along ``axis``."""

    path: str
    accepted: bool
    axis: int  # split axis, -1 when accepted
    worst: float  # largest error / tolerance at the test points (inf: an NLP or the mp-QP failed)
    eps: float
    rho: float
    gamma: float
    regions: list[dict[str, list]]  # A, b, F, g (explored-half coordinates, box faces dropped)
    nlp_solves: int
    nlp_failures: int
    unresolved: bool = False
    reason: str = ""
    coverage: float = 1.0
    cpu_s: float = 0.0  # process CPU time of the evaluation (not part of the law)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True, separators=(",", ":"))

    @staticmethod
    def from_json(text: str) -> BoxResult:
        return BoxResult(**json.loads(text))


# ---------------------------------------------------------------------- per-process models

_MODELS: dict[str, tuple[Any, local.LocalModel]] = {}


def _models(ccfg: ControllerConfig) -> tuple[Any, local.LocalModel]:
    """The OCP and its derivatives, built once per process and configuration."""
    from ecu.ocp import Ocp

    key = json.dumps(asdict(ccfg), sort_keys=True)
    if key not in _MODELS:
        ocp = Ocp(ccfg)
        _MODELS.clear()
        _MODELS[key] = (ocp, local.LocalModel(ocp))
    return _MODELS[key]


def test_points(box: Box, n_random: int) -> np.ndarray:
    """Vertices, centre, face centres and seeded random interior points of a box."""
    lo, hi = np.array(box.lo), np.array(box.hi)
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    corners = np.array([[(k >> i) & 1 for i in range(NP)] for k in range(2**NP)], dtype=float) * 2.0 - 1.0
    faces = np.vstack([np.eye(NP), -np.eye(NP)])
    seed = int.from_bytes(hashlib.sha256(repr((box.lo, box.hi)).encode()).digest()[:8], "little")
    rnd = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n_random, NP))
    pts: np.ndarray = c + h * np.vstack([np.zeros((1, NP)), corners, faces, rnd])
    return pts


def evaluate_box(
    box: Box, ccfg: ControllerConfig, scfg: SynthConfig, full_lo: tuple, full_hi: tuple
) -> BoxResult:
    """Evaluate one box (a pure function of its arguments; runs on any worker)."""
    t0 = time.process_time()
    res = _evaluate_box(box, ccfg, scfg, full_lo, full_hi)
    return dataclasses.replace(res, cpu_s=time.process_time() - t0)


def _evaluate_box(
    box: Box, ccfg: ControllerConfig, scfg: SynthConfig, full_lo: tuple, full_hi: tuple
) -> BoxResult:
    """Evaluate one box (a pure function of its arguments; runs on any worker)."""
    ocp, lm = _models(ccfg)
    tol = scfg.tolerances
    pts = test_points(box, scfg.random_points)
    sols = [ocp.solve(pts[0])]
    sols += [_solve_near(ocp, x, sols[0]) for x in pts[1:]]
    failures = sum(not s.success for s in sols)
    nlp = len(pts)
    if not sols[0].success:
        res = _split(
            box, scfg, ocp, lm, pts, sols, full_lo, full_hi, nlp, failures, math.inf, [], "centre NLP failed"
        )
        if res is not None:
            return res
        return _unresolved(box, nlp, failures, "centre NLP failed, cannot split further")
    lq = lm.expand(sols[0], hessian=scfg.hessian)
    errs = _errors_qp(lq, lm, pts, sols, scfg.cost_floor)
    worst = max((e.worst(tol.eps, tol.rho, tol.gamma) for e in errs if e is not None), default=math.inf)
    if failures or any(e is None for e in errs) or worst > 1.0:
        if failures:
            reason = "NLP failed at a test point"
        elif any(e is None for e in errs):
            reason = "local QP infeasible at a test point"
        else:
            reason = "tolerance"
        res = _split(box, scfg, ocp, lm, pts, sols, full_lo, full_hi, nlp, failures, worst, errs, reason)
        if res is not None:
            return res
    cap = scfg.max_box_regions + 1 if _splittable(box, scfg) else scfg.mpqp.max_regions
    sol = _explicit(lq, box, scfg, cap)
    if len(sol.regions) > scfg.max_box_regions:
        res = _split(
            box, scfg, ocp, lm, pts, sols, full_lo, full_hi, nlp, failures, worst, errs, "complexity"
        )
        if res is not None:
            return res
        if cap < scfg.mpqp.max_regions:
            sol = _explicit(lq, box, scfg, scfg.mpqp.max_regions)
    laws = [lq.law(r) for r in sol.regions]
    pieces = [(r.A, r.b, F, g) for r, (F, g) in zip(sol.regions, laws, strict=True)]
    if scfg.merge_tol > 0.0 and abs(sol.coverage - 1.0) < 1e-6:
        full = [(r.A, r.b, r.vertices, F, g) for r, (F, g) in zip(sol.regions, laws, strict=True)]
        pieces = merge.merge(full, np.array(box.lo), np.array(box.hi), np.abs(lm.f_min), scfg.merge_tol)
    errs2: list[local.Errors | None] = []
    for x, s in zip(pts, sols, strict=True):
        k = _locate(pieces, x)
        if k < 0 or not s.success:
            errs2.append(None)
            continue
        _, _, F, g = pieces[k]
        errs2.append(lm.errors(F @ x + g, s, scfg.cost_floor))
    good = [e for e in errs2 if e is not None]
    worst2 = max((e.worst(tol.eps, tol.rho, tol.gamma) for e in good), default=math.inf)
    complete = abs(sol.coverage - 1.0) < 1e-6 and len(good) == len(errs2)
    if not complete or worst2 > 1.0:
        why = "explicit solution incomplete" if not complete else "tolerance"
        res = _split(box, scfg, ocp, lm, pts, sols, full_lo, full_hi, nlp, failures, worst2, errs2, why)
        if res is not None:
            return res
    regions = [_stored_region(A, b, F, g, box) for A, b, F, g in pieces]
    return BoxResult(
        path=box.path,
        accepted=True,
        axis=-1,
        worst=worst2,
        eps=max((e.eps for e in good), default=math.inf),
        rho=max((e.rho for e in good), default=math.inf),
        gamma=max((e.gamma for e in good), default=math.inf),
        regions=regions,
        nlp_solves=nlp,
        nlp_failures=failures,
        unresolved=not complete or worst2 > 1.0,
        coverage=sol.coverage,
        reason="" if complete and worst2 <= 1.0 else "cannot split further",
    )


def _solve_near(ocp: Any, x: np.ndarray, near: Any) -> Any:
    """IPOPT at x, warm-started from a nearby solution (cold start if that fails or there is none)."""
    if near.success:
        sol = ocp.solve(x, z0=near.z, lam0=(near.lam_g, near.lam_z))
        if sol.success:
            return sol
    return ocp.solve(x)


def _errors_qp(
    lq: local.LocalQp, lm: local.LocalModel, pts: np.ndarray, sols: list, cost_floor: float
) -> list[local.Errors | None]:
    """Errors of the local QP's first move at the points (point QP solves, no explicit solution)."""
    solver = mpqp.PointSolver(lq.reduced.qp)
    out: list[local.Errors | None] = []
    for x, s in zip(pts, sols, strict=True):
        if not s.success:
            out.append(None)
            continue
        r = solver.solve(x)
        if r is None:
            out.append(None)
            continue
        u = lq.Uy @ r[0] + lq.Ux @ x + lq.u0
        out.append(lm.errors(u, s, cost_floor))
    return out


def _split(
    box: Box,
    scfg: SynthConfig,
    ocp: Ocp,
    lm: local.LocalModel,
    pts: np.ndarray,
    sols: list[OcpSolution],
    full_lo: tuple[float, ...],
    full_hi: tuple[float, ...],
    nlp: int,
    failures: int,
    worst_now: float,
    errs_now: list[local.Errors | None],
    reason: str,
) -> BoxResult | None:
    """Choose the split axis (module docstring, step 4); None when no axis can be split."""
    tol = scfg.tolerances
    width = np.array(box.hi) - np.array(box.lo)
    rel = width / (np.array(full_hi) - np.array(full_lo))
    depth = len(box.path)
    axes = [a for a in range(NP) if width[a] / 2.0 >= scfg.min_width[a] - 1e-12]
    if not axes or depth >= scfg.max_depth:
        return None
    scores = []
    for a in axes:
        halves = []
        for half in box.halves(a)[:2]:
            inside = np.all((pts >= np.array(half.lo) - 1e-12) & (pts <= np.array(half.hi) + 1e-12), axis=1)
            s0 = _solve_near(ocp, half.center, sols[0])
            nlp += 1
            if not s0.success:
                halves.append(math.inf)
                continue
            lq = lm.expand(s0, hessian=scfg.hessian)
            sub = [s for s, k in zip(sols, inside, strict=True) if k]
            errs = _errors_qp(lq, lm, pts[inside], sub, scfg.cost_floor)
            halves.append(
                max(
                    (math.inf if e is None else e.worst(tol.eps, tol.rho, tol.gamma) for e in errs),
                    default=0.0,
                )
            )
        # both children are evaluated on their own: what counts is how far each one gets
        scores.append((sum(halves), -rel[a], a))
    scores.sort()
    axis = scores[0][2]
    return BoxResult(
        path=box.path,
        accepted=False,
        axis=axis,
        worst=worst_now,
        eps=max((e.eps for e in errs_now if e is not None), default=math.nan),
        rho=max((e.rho for e in errs_now if e is not None), default=math.nan),
        gamma=max((e.gamma for e in errs_now if e is not None), default=math.nan),
        regions=[],
        nlp_solves=nlp,
        nlp_failures=failures,
        reason=reason,
    )


def _unresolved(box: Box, nlp: int, failures: int, reason: str) -> BoxResult:
    """A box without a law (the evaluator reports no region there and the ECU holds its control)."""
    return BoxResult(
        path=box.path,
        accepted=True,
        axis=-1,
        worst=math.inf,
        eps=math.inf,
        rho=math.inf,
        gamma=math.inf,
        regions=[{"A": [], "b": [], "F": [[0.0] * NP for _ in range(NP)], "g": [0.0] * NP}],
        nlp_solves=nlp,
        nlp_failures=failures,
        unresolved=True,
        reason=reason + " (zero law stored)",
        coverage=0.0,
    )


def _explicit(lq: local.LocalQp, box: Box, scfg: SynthConfig, max_regions: int) -> mpqp.MpQpSolution:
    return mpqp.solve(
        lq.reduced.qp,
        np.array(box.lo),
        np.array(box.hi),
        r_min=scfg.mpqp.r_min,
        step=scfg.mpqp.step,
        max_regions=max_regions,
    )


def _splittable(box: Box, scfg: SynthConfig) -> bool:
    width = np.array(box.hi) - np.array(box.lo)
    wide = any(width[a] / 2.0 >= scfg.min_width[a] - 1e-12 for a in range(NP))
    return wide and len(box.path) < scfg.max_depth


def _locate(pieces: list[tuple], x: np.ndarray, tol: float = 1e-7) -> int:
    for k, (A, b, _, _) in enumerate(pieces):
        if np.all(A @ x <= b + tol):
            return k
    return -1


def _stored_region(A: np.ndarray, bb: np.ndarray, F: np.ndarray, g: np.ndarray, box: Box) -> dict[str, list]:
    """Region rows without the partition's box faces (implied by the tree), as plain lists."""
    keep = []
    for a, b in zip(A, bb, strict=True):
        k = int(np.argmax(np.abs(a)))
        on_axis = abs(abs(a[k]) - 1.0) < 1e-12
        if on_axis and (
            (a[k] > 0 and abs(b - box.hi[k]) <= 1e-12 * max(1.0, abs(b)))
            or (a[k] < 0 and abs(-b - box.lo[k]) <= 1e-12 * max(1.0, abs(b)))
        ):
            continue
        keep.append((a, b))
    return {
        "A": [[float(v) for v in a] for a, _ in keep],
        "b": [float(b) for _, b in keep],
        "F": [[float(v) for v in row] for row in F],
        "g": [float(v) for v in g],
    }


# ---------------------------------------------------------------------- the driver


def explored_box(scfg: SynthConfig) -> Box:
    lo = list(scfg.box.lo)
    lo[scfg.symmetry_axis] = 0.0
    return Box("", tuple(lo), scfg.box.hi)


def forced_splits(ccfg: ControllerConfig, scfg: SynthConfig) -> list[tuple[int, float]]:
    """Planes where Mz,ref (16) has a kink: e = +-e_max, alpha_R = +-alpha_R,max."""
    return [
        (0, -ccfg.ocp.e_max_radps),
        (0, ccfg.ocp.e_max_radps),
        (1, -ccfg.ocp.alpha_r_max_rad),
        (1, ccfg.ocp.alpha_r_max_rad),
    ]


def initial_partition(
    ccfg: ControllerConfig, scfg: SynthConfig
) -> tuple[dict[str, tuple[int, float]], list[Box]]:
    """Inner nodes of the forced splits (path -> (axis, split)) and the boxes left to evaluate."""
    inner: dict[str, tuple[int, float]] = {}
    boxes = [explored_box(scfg)]
    for axis, value in forced_splits(ccfg, scfg):
        nxt = []
        for b in boxes:
            if b.lo[axis] < value < b.hi[axis]:
                inner[b.path] = (axis, value)
                hi_l = list(b.hi)
                hi_l[axis] = value
                lo_r = list(b.lo)
                lo_r[axis] = value
                nxt += [Box(b.path + "L", b.lo, tuple(hi_l)), Box(b.path + "R", tuple(lo_r), b.hi)]
            else:
                nxt.append(b)
        boxes = nxt
    return inner, boxes


class Checkpoint:
    """JSON lines: a header with the configuration hash, then one :class:`BoxResult` per line."""

    def __init__(self, path: Path | None, config_hash: str) -> None:
        self.path = path
        self.config_hash = config_hash
        self.done: dict[str, BoxResult] = {}
        if path is None:
            return
        if path.exists():
            lines = path.read_text(encoding="utf-8").splitlines()
            header = json.loads(lines[0]) if lines else {}
            if header.get("config_hash") == config_hash:
                for line in lines[1:]:
                    try:
                        r = BoxResult.from_json(line)
                    except (json.JSONDecodeError, TypeError):
                        break  # a line cut short by the interruption: everything after it is redone
                    self.done[r.path] = r
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", encoding="utf-8") as fh:
            fh.write(json.dumps({"checkpoint": "brakehil-synth", "config_hash": config_hash}) + "\n")
            for r in self.done.values():
                fh.write(r.to_json() + "\n")

    def add(self, r: BoxResult) -> None:
        self.done[r.path] = r
        if self.path is not None:
            with self.path.open("a", encoding="utf-8") as fh:
                fh.write(r.to_json() + "\n")


@dataclass
class SynthReport:
    """What a synthesis did (timings are not part of the law)."""

    boxes_evaluated: int
    boxes_from_checkpoint: int
    partitions: int
    regions: int
    depth_max: int
    unresolved: int
    nlp_solves: int
    wall_s: float
    cpu_s: float  # CPU time of all box evaluations (load independent; wall ~ cpu_s / workers)
    workers: int
    complete: bool

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)


def synthesize(
    ccfg: ControllerConfig,
    scfg: SynthConfig,
    config_hash: str,
    run_map: parallel.RunMap | None = None,
    checkpoint: Path | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    max_boxes: int | None = None,
    workers: int = 1,
) -> tuple[artifact.Law | None, SynthReport]:
    """Run the synthesis; returns the law (None when stopped by ``max_boxes``) and a report.

    ``run_map(fn, argument_tuples, expand)`` evaluates boxes and yields results as they complete,
    in any order, starting the evaluations ``expand(result)`` returns as soon as a result is in (see
    :mod:`ecu.explicit.parallel`); the default evaluates in this process. The law does not depend
    on the order (every box is keyed by its path in the tree).
    ``progress(done, total, note)``, if given, is called at the start and after every evaluated
    box: ``done`` counts the boxes evaluated or taken from the checkpoint, ``total`` the boxes
    known so far, ``note`` the evaluations under way and the worst accepted error.
    """
    t0 = time.perf_counter()
    inner, initial = initial_partition(ccfg, scfg)
    ck = Checkpoint(checkpoint, config_hash)
    full_lo, full_hi = scfg.box.lo, scfg.box.hi
    leaves: dict[str, BoxResult] = {}
    boxes: dict[str, Box] = {b.path: b for b in initial}
    count = {"evaluated": 0, "from_ck": 0, "submitted": 0}
    worst_seen = 0.0
    stopped = False

    def settle(done: list[BoxResult]) -> list[Box]:
        """Record finished boxes: a leaf, or its split and two children; the children not in the
        checkpoint are returned for evaluation (those in it are settled at once, recursively)."""
        todo: list[Box] = []
        while done:
            r = done.pop()
            box = boxes[r.path]
            if r.accepted:
                leaves[r.path] = r
                continue
            left, right, s = box.halves(r.axis)
            inner[r.path] = (r.axis, s)
            for child in (left, right):
                boxes[child.path] = child
                if child.path in ck.done:
                    count["from_ck"] += 1
                    done.append(ck.done[child.path])
                else:
                    todo.append(child)
        return todo

    def submit(todo: list[Box]) -> list[tuple]:
        """The evaluations to start (up to ``max_boxes`` in all)."""
        nonlocal stopped
        if max_boxes is not None and count["submitted"] + len(todo) > max_boxes:
            todo = todo[: max(0, max_boxes - count["submitted"])]
            stopped = True
        count["submitted"] += len(todo)
        return [(b, ccfg, scfg, full_lo, full_hi) for b in todo]

    def note() -> str:
        flying = count["submitted"] - count["evaluated"]
        return f"queued {flying}, worst accepted {worst_seen:.3f}"

    def finished(r: BoxResult) -> list[tuple]:
        """A box evaluated: checkpoint it, settle it, and start its children at once (no round
        of boxes waits for its slowest member, so every worker stays busy)."""
        nonlocal worst_seen
        ck.add(r)
        count["evaluated"] += 1
        if r.accepted and math.isfinite(r.worst):
            worst_seen = max(worst_seen, r.worst)
        more = submit(settle([r]))
        if progress is not None:
            progress(count["evaluated"] + count["from_ck"], len(boxes), note())
        return more

    from_checkpoint = [ck.done[b.path] for b in initial if b.path in ck.done]
    count["from_ck"] += len(from_checkpoint)
    first = submit([b for b in initial if b.path not in ck.done] + settle(from_checkpoint))
    if progress is not None:
        progress(count["from_ck"], len(boxes), note())
    for _ in (run_map or parallel.serial)(evaluate_box, first, finished):
        pass
    evaluated, from_ck = count["evaluated"], count["from_ck"]
    wall = time.perf_counter() - t0
    if stopped:
        cpu = sum(r.cpu_s for r in ck.done.values())
        rep = SynthReport(evaluated, from_ck, 0, 0, 0, 0, 0, wall, cpu, workers, complete=False)
        return None, rep
    law = build_law(
        ccfg,
        scfg,
        config_hash,
        inner,
        leaves,
        boxes,
        nlp_solves=sum(r.nlp_solves for r in ck.done.values() if r.path in boxes),
    )
    rep = SynthReport(
        boxes_evaluated=evaluated,
        boxes_from_checkpoint=from_ck,
        partitions=len(law.partitions),
        regions=law.n_regions,
        depth_max=law.tree.depth_max(),
        unresolved=int(law.stats["unresolved"]),
        nlp_solves=int(law.stats["nlp_solves"]),
        wall_s=wall,
        cpu_s=sum(r.cpu_s for r in ck.done.values() if r.path in boxes),
        workers=workers,
        complete=True,
    )
    return law, rep


def build_law(
    ccfg: ControllerConfig,
    scfg: SynthConfig,
    config_hash: str,
    inner: dict[str, tuple[int, float]],
    leaves: dict[str, BoxResult],
    boxes: dict[str, Box],
    nlp_solves: int = 0,
) -> artifact.Law:
    """Flatten the tree (breadth first from the root, so children follow parents) into the artifact."""
    axis, split, left, right, leaf = [], [], [], [], []
    parts: list[artifact.Partition] = []
    order = [""]
    index = {"": 0}
    k = 0
    while k < len(order):
        path = order[k]
        if path in inner:
            a, s = inner[path]
            axis.append(a)
            split.append(float(s))
            leaf.append(-1)
            for child in (path + "L", path + "R"):
                index[child] = len(order)
                order.append(child)
            left.append(index[path + "L"])
            right.append(index[path + "R"])
        else:
            r = leaves[path]
            box = boxes[path]
            axis.append(-1)
            split.append(0.0)
            left.append(-1)
            right.append(-1)
            leaf.append(len(parts))
            regs = tuple(
                artifact.Region(
                    A=np.array(g["A"], dtype=float).reshape(len(g["b"]), NP),
                    b=np.array(g["b"], dtype=float),
                    F=np.array(g["F"], dtype=float),
                    g=np.array(g["g"], dtype=float),
                )
                for g in r.regions
            )
            parts.append(artifact.Partition(lo=tuple(box.lo), hi=tuple(box.hi), regions=regs))
        k += 1
    tree = artifact.Tree(tuple(axis), tuple(split), tuple(left), tuple(right), tuple(leaf))
    acc = list(leaves.values())
    finite = [r for r in acc if math.isfinite(r.worst)]
    tol = scfg.tolerances
    stats = {
        "partitions": len(parts),
        "regions": sum(len(p.regions) for p in parts),
        "depth_max": tree.depth_max(),
        "unresolved": sum(r.unresolved for r in acc),
        "nlp_solves": nlp_solves,
        "test_point_eps_max": max((r.eps for r in finite), default=0.0),
        "test_point_rho_max": max((r.rho for r in finite), default=0.0),
        "test_point_gamma_max": max((r.gamma for r in finite), default=0.0),
    }
    b = ccfg.brakes
    sym_axis = scfg.symmetry_axis
    return artifact.Law(
        config_hash=config_hash,
        box_lo=scfg.box.lo,
        box_hi=scfg.box.hi,
        symmetry=artifact.Symmetry(axis=sym_axis, negate=(0, 1, 3), swap=(1, 0, 3, 2)),
        u_lo=tuple(b.f_min_n),
        u_hi=(0.0, 0.0, 0.0, 0.0),
        tree=tree,
        partitions=tuple(parts),
        tolerances={"eps": tol.eps, "rho": tol.rho, "gamma": tol.gamma, "cost_floor": scfg.cost_floor},
        stats=stats,
        controller=controller_constants(ccfg),
        zero_move=zero.constants(ccfg),
    )


def controller_constants(c: ControllerConfig) -> dict[str, float]:
    """The constants the C controller step needs (artifact key ``controller``)."""
    return {
        "m_kg": c.vehicle.mass_kg,
        "lf_m": c.vehicle.lf_m,
        "lr_m": c.vehicle.lr_m,
        "track_m": c.vehicle.track_m,
        "steering_ratio": c.vehicle.steering_ratio,
        "kus": c.references.understeer_gradient_rad,
        "g_mps2": c.vehicle.gravity_mps2,
        "ay_max_mps2": c.references.ay_max_mps2,
        "cm": c.references.cm,
        "ck": c.references.ck,
        "e_max_radps": c.ocp.e_max_radps,
        "alpha_max_rad": c.ocp.alpha_r_max_rad,
        "v_min_mps": c.esc.v_min_mps,
        "wheel_radius_m": c.brakes.wheel_radius_m,
        "brake_gain_front_nm_per_bar": c.brakes.gain_front_nm_per_bar,
        "brake_gain_rear_nm_per_bar": c.brakes.gain_rear_nm_per_bar,
        "p_max_bar": c.brakes.p_max_bar,
        "ts_s": c.ocp.ts_s,
    }
