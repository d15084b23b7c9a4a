"""Validation of a law against the NLP at fresh random parameters (``brakehil validate``).

Sample sets (seeded, uniform):

- ``box``: the law's full box (both halves, so the symmetry mapping is exercised too);
- ``nominal``: near-nominal driving, :data:`NOMINAL` (|e| <= 2 deg/s, |alpha_R| <= 1.5 deg,
  |delta| <= 2.5 deg, v 14-23 m/s), where a stability controller should not brake.

At each sample IPOPT solves the NLP (cold start; in ``workers`` processes) and the law gives its
first move: by default the deployed C tables (``evaluator = "c"``: ``enmpc_law_evaluate`` of the
compiled library, which must have been generated from the same law), or the Python reference
evaluator of the artifact (``"artifact"``). A C evaluation that falls back to the previous
control (no region, or layer 3) counts as a point without output, like the artifact's "no
output". The errors are eps (cost), rho (solution, a fraction of the wheel's full braking
force) and gamma exactly as the synthesis defines them (:mod:`ecu.explicit.local`); a sample is
within tolerance when all three are within the law's tolerances. Samples where IPOPT fails are
reported and left out of the statistics.

Interventions, per sample (pressures p = -F r / gain per wheel, the brake gains of the law's
controller block):

- a nuisance point: the NLP applies no brake force (every |F| <= :data:`NLP_ZERO_N`) but the law
  asks for more than :data:`NUISANCE_BAR` on some wheel;
- a missed intervention: the NLP brakes (some |F| > :data:`NLP_BRAKES_N`) and the law asks for
  less than :data:`MISSED_N` on every wheel (``missed_no_output``: of which points without
  output, where the previous control, 0 here, is held; ``missed_zero_move``: of which points
  layer 0 answered).

Jumps of the law (C or artifact, no NLP), as a fraction of the wheel's full braking force, the
largest over the wheels, measured at every sample: across e = 0 (the law at e = +eta and -eta,
the other parameters unchanged), across each face of the sample's partition that lies inside
the explored half-box (the sample moved onto the face, the law just inside and just outside;
only where both points lie in the sample set),
and across the boundary of layer 0 (from the sample along a random direction, 5 % of the box
widths long; where layer 0 answers at one end and not at the other the boundary is bracketed
by bisection to 1e-9 of the segment). Each kind reports its largest jump and where.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from dbc.contract import DEG
from ecu.config import ControllerConfig
from ecu.explicit import artifact, local, parallel
from ecu.firmware_abi import FLAG_FALLBACK, FLAG_ZERO_MOVE

# the near-nominal set: (lo, hi) of e (rad/s), alpha_R (rad), v (m/s), delta (rad)
NOMINAL = ((-2.0 * DEG, 2.0 * DEG), (-1.5 * DEG, 1.5 * DEG), (14.0, 23.0), (-2.5 * DEG, 2.5 * DEG))
SETS = ("box", "nominal")
EVALUATORS = ("c", "artifact")
NLP_ZERO_N = 50.0  # the NLP applies no brake force: every |F| at most this
NUISANCE_BAR = 0.5  # ... and the law asks for more than this on some wheel
NLP_BRAKES_N = 1000.0  # the NLP brakes: some |F| above this
MISSED_N = 100.0  # ... and the law asks for less than this on every wheel
ETA = 1e-9  # half-width of a jump measurement, a fraction of the box width of the axis
ZERO_SEGMENT = 0.05  # layer 0 boundary search: segment length, a fraction of the box widths
BISECTIONS = 30
CHUNK = 50  # NLP solves per task in a worker process


@dataclass
class Jump:
    """The largest jump of one kind and where it is (the two points either side)."""

    max: float = 0.0
    x_minus: list[float] = field(default_factory=list)
    x_plus: list[float] = field(default_factory=list)
    measured: int = 0  # point pairs compared

    def update(self, jumps: np.ndarray, xm: np.ndarray, xp: np.ndarray) -> None:
        self.measured += len(jumps)
        if len(jumps) and float(np.max(jumps)) > self.max:
            k = int(np.argmax(jumps))
            self.max = float(jumps[k])
            self.x_minus, self.x_plus = xm[k].tolist(), xp[k].tolist()


@dataclass
class ValidationResult:
    samples: int
    within_tolerance_fraction: float
    cost_error_max: float
    cost_error_p99: float
    solution_error_max: float
    solution_error_p99: float
    constraint_violation_max: float
    tolerances: dict[str, float]
    nlp_failures: int
    no_output: int
    seed: int
    law_hash: str
    evaluator: str = "artifact"
    set: str = "box"
    cost_error_p50: float = float("nan")
    solution_error_p50: float = float("nan")
    zero_move_points: int = 0  # samples where layer 0 answered (the law gave exactly 0)
    nlp_zero_points: int = 0  # samples where the NLP applies no brake force
    nlp_braking_points: int = 0  # samples where the NLP brakes (some |F| > NLP_BRAKES_N)
    nuisance_points: int = 0
    nuisance_max_bar: float = 0.0
    nuisance_nlp_max_n: float = 0.0  # the NLP's largest |F| at the nuisance points
    missed_interventions: int = 0
    missed_no_output: int = 0  # of which points without output (the previous control, 0 here, held)
    missed_zero_move: int = 0  # of which points layer 0 answered (0 by construction)
    jump_max: float = 0.0  # the largest of the jumps below
    jump_where: dict[str, Any] = field(default_factory=dict)  # kind, x_minus, x_plus
    jumps: dict[str, Jump] = field(default_factory=dict)  # e0, partition_faces, zero_layer
    sets: dict[str, ValidationResult] = field(default_factory=dict)  # per set, with --set both

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=True)


def bounds(law: artifact.Law, set_name: str) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of the sample set ``set_name`` (``box`` or ``nominal``)."""
    if set_name == "box":
        return np.array(law.box_lo), np.array(law.box_hi)
    if set_name == "nominal":
        return np.array([r[0] for r in NOMINAL]), np.array([r[1] for r in NOMINAL])
    raise ValueError(f"unknown sample set {set_name!r}; expected one of {', '.join(SETS)}")


def sample(law: artifact.Law, set_name: str, samples: int, seed: int) -> np.ndarray:
    """``samples`` uniform points of ``set_name`` (``box`` or ``nominal``), seeded."""
    rng = np.random.default_rng(seed)
    lo, hi = bounds(law, set_name)
    return rng.uniform(lo, hi, size=(samples, artifact.NP))


class LawEvaluator:
    """The law's first move at many points: the C library (``"c"``) or the artifact."""

    def __init__(self, law: artifact.Law, evaluator: str, lib_path: Any = None) -> None:
        if evaluator not in EVALUATORS:
            raise ValueError(f"unknown evaluator {evaluator!r}; expected one of {', '.join(EVALUATORS)}")
        self.law, self.name = law, evaluator
        self._fw = None
        if evaluator == "c":
            from ecu.firmware import Firmware

            self._fw = Firmware(lib_path, expected_law_hash=law.law_hash)

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u (n, 4), NaN rows where the law gives no output; layer 0 answered, per row)."""
        x = np.asarray(x, dtype=float).reshape(-1, artifact.NP)
        if self._fw is not None:
            res = self._fw.evaluate_batch(x)
            u = res.u.copy()
            u[(res.flags & FLAG_FALLBACK) != 0] = np.nan
            return u, (res.flags & FLAG_ZERO_MOVE) != 0
        u = np.full((len(x), artifact.NU), np.nan)
        zm = np.zeros(len(x), dtype=bool)
        for k, row in enumerate(x):
            ev = self.law.evaluate(row)
            if ev.u is not None:
                u[k] = ev.u
            zm[k] = (ev.flags & FLAG_ZERO_MOVE) != 0
        return u, zm


_OCP: dict[str, Any] = {}


def _solve_chunk(ccfg: ControllerConfig, points: np.ndarray, start: int) -> tuple[int, list]:
    """IPOPT at each point (cold start), in a worker process that builds its OCP once."""
    from ecu.ocp import Ocp

    key = repr(ccfg)
    if key not in _OCP:
        _OCP.clear()
        _OCP[key] = Ocp(ccfg)
    return start, [_OCP[key].solve(x) for x in points]


def solve_all(
    lm: local.LocalModel, points: np.ndarray, workers: int, progress: Callable[[int], None] | None = None
) -> list:
    """The NLP's solution at every point, in order (``workers`` > 1: a process pool)."""
    if workers <= 1:
        out = []
        for x in points:
            out.append(lm.ocp.solve(x))
            if progress is not None:
                progress(len(out))
        return out
    tasks = [(lm.ocp.cfg, points[s : s + CHUNK], s) for s in range(0, len(points), CHUNK)]
    sols: list = [None] * len(points)
    done = 0
    with parallel.ProcessPool(workers) as pool:
        for start, chunk in pool(_solve_chunk, tasks):
            sols[start : start + len(chunk)] = chunk
            done += len(chunk)
            if progress is not None:
                progress(done)
    return sols


def _jump(u_a: np.ndarray, u_b: np.ndarray, full: np.ndarray) -> np.ndarray:
    """Largest |u_a - u_b| / full force over the wheels; pairs with a missing output give 0."""
    j = np.max(np.abs(u_a - u_b) / full, axis=1)
    return np.where(np.isfinite(j), j, 0.0)


def jumps(
    law: artifact.Law, ev: LawEvaluator, points: np.ndarray, seed: int, set_name: str = "box"
) -> dict[str, Jump]:
    """The three jump measurements of the module docstring at ``points`` of ``set_name``: only
    pairs inside the set's bounds count (the sample moved onto a face outside them is skipped,
    the layer-0 segments are clipped to them)."""
    full = np.abs(np.array(law.u_lo))
    lo, hi = np.array(law.box_lo), np.array(law.box_hi)
    width = hi - lo
    set_lo, set_hi = bounds(law, set_name)
    ax = law.symmetry.axis
    out = {"e0": Jump(), "partition_faces": Jump(), "zero_layer": Jump()}

    xm, xp = points.copy(), points.copy()
    xm[:, ax], xp[:, ax] = -ETA * width[ax], ETA * width[ax]
    out["e0"].update(_jump(ev(xm)[0], ev(xp)[0], full), xm, xp)

    half_lo, half_hi = np.array(law.explored_lo), np.array(law.explored_hi)
    xs = np.clip(points, lo, hi)
    neg = xs[:, ax] < 0.0
    for i in law.symmetry.negate:
        xs[neg, i] = -xs[neg, i]
    parts = [law.partitions[law.locate(list(x))] for x in xs]
    face_m, face_p = [], []
    for x, p, flip in zip(xs, parts, neg, strict=True):
        for axis in range(artifact.NP):
            for face in (p.lo[axis], p.hi[axis]):
                if not half_lo[axis] < face < half_hi[axis]:
                    continue
                m, q = x.copy(), x.copy()
                m[axis], q[axis] = face - ETA * width[axis], face + ETA * width[axis]
                if flip:  # back to the sample's own half, where the set's bounds apply
                    for i in law.symmetry.negate:
                        m[i], q[i] = -m[i], -q[i]
                if np.all((m >= set_lo) & (m <= set_hi) & (q >= set_lo) & (q <= set_hi)):
                    face_m.append(m)
                    face_p.append(q)
    if face_m:
        fm, fp = np.array(face_m), np.array(face_p)
        out["partition_faces"].update(_jump(ev(fm)[0], ev(fp)[0], full), fm, fp)

    rng = np.random.default_rng(seed + 1)
    step = rng.normal(size=points.shape)
    step *= ZERO_SEGMENT * width / np.linalg.norm(step, axis=1, keepdims=True)
    a, b = points.copy(), np.clip(points + step, set_lo, set_hi)
    za, zb = ev(a)[1], ev(b)[1]
    cross = za != zb
    a, b, za = a[cross], b[cross], za[cross]
    for _ in range(BISECTIONS):
        mid = 0.5 * (a + b)
        zm = ev(mid)[1]
        same = zm == za
        a = np.where(same[:, None], mid, a)
        b = np.where(same[:, None], b, mid)
    if len(a):
        out["zero_layer"].update(_jump(ev(a)[0], ev(b)[0], full), a, b)
    return out


def validate(
    law: artifact.Law,
    lm: local.LocalModel,
    samples: int,
    seed: int,
    progress: Callable[[int, int, str], None] | None = None,
    *,
    set_name: str = "box",
    evaluator: str | LawEvaluator = "artifact",
    workers: int = 1,
    lib_path: Any = None,
) -> ValidationResult:
    """Compare the law with the NLP at ``samples`` random points of ``set_name`` (module docstring).

    ``set_name="both"`` validates ``box`` and ``nominal`` (``samples`` each, seeds ``seed`` and
    ``seed + 1``): the result's figures are over both, and ``sets`` holds each set's own.
    ``progress(done, samples, note)``, if given, is called as the NLP solves come in.
    """
    ev = evaluator if isinstance(evaluator, LawEvaluator) else LawEvaluator(law, evaluator, lib_path)
    names = SETS if set_name == "both" else (set_name,)
    per: dict[str, ValidationResult] = {}
    every: list[_Point] = []
    for k, name in enumerate(names):
        pts = sample(law, name, samples, seed + k)
        res, points = _validate_points(law, lm, ev, pts, seed + k, progress, workers, name)
        per[name] = res
        every += points
    if len(per) == 1:
        return per[names[0]]
    rs = list(per.values())
    both = _summary(
        law, every, sum(r.samples for r in rs), sum(r.nlp_failures for r in rs), seed, ev.name, "both"
    )
    merged = {}
    for kind in rs[0].jumps:
        best = max((r.jumps[kind] for r in rs), key=lambda jmp: jmp.max)
        merged[kind] = Jump(best.max, best.x_minus, best.x_plus, sum(r.jumps[kind].measured for r in rs))
    _set_jumps(both, merged)
    both.sets = per
    return both


@dataclass
class _Point:
    eps: float | None
    rho: float | None
    gamma: float | None
    ok: bool
    nlp_max: float
    law_u: np.ndarray  # NaN: no output
    zero: bool


def _validate_points(
    law: artifact.Law,
    lm: local.LocalModel,
    ev: LawEvaluator,
    pts: np.ndarray,
    seed: int,
    progress: Callable[[int, int, str], None] | None,
    workers: int,
    name: str,
) -> tuple[ValidationResult, list[_Point]]:
    n = len(pts)
    note = f"{name}, {ev.name} law"
    sols = solve_all(lm, pts, workers, None if progress is None else lambda d: progress(d, n, note))
    u_all, zero_all = ev(pts)
    tol = law.tolerances
    floor = tol.get("cost_floor", 0.0)
    points: list[_Point] = []
    failures = 0
    for sol, u, z in zip(sols, u_all, zero_all, strict=True):
        if not sol.success:
            failures += 1
            continue
        nlp_max = float(np.max(np.abs(sol.u0)))
        if np.isnan(u[0]):
            points.append(_Point(None, None, None, False, nlp_max, u, bool(z)))
            continue
        e = lm.errors(u, sol, floor)
        ok = e.eps <= tol["eps"] and e.rho <= tol["rho"] and e.gamma <= tol["gamma"]
        points.append(_Point(e.eps, e.rho, e.gamma, ok, nlp_max, u, bool(z)))
    res = _summary(law, points, n, failures, seed, ev.name, name)
    _set_jumps(res, jumps(law, ev, pts, seed, name))
    return res, points


def _pressures_bar(law: artifact.Law, u: np.ndarray) -> np.ndarray:
    c = law.controller
    gain = np.array([c["brake_gain_front_nm_per_bar"]] * 2 + [c["brake_gain_rear_nm_per_bar"]] * 2)
    p: np.ndarray = np.maximum(0.0, -u * c["wheel_radius_m"] / gain)
    return p


def _summary(
    law: artifact.Law, points: list[_Point], samples: int, failures: int, seed: int, evaluator: str, name: str
) -> ValidationResult:
    def stat(values: list[float], q: float | None = None) -> float:
        if not values:
            return float("nan")
        return float(np.max(values) if q is None else np.percentile(values, q))

    eps = [p.eps for p in points if p.eps is not None]
    rho = [p.rho for p in points if p.rho is not None]
    gamma = [p.gamma for p in points if p.gamma is not None]
    nuis_bar, nuis_nlp, nlp_zero, braking, missed, missed_hole, missed_zero = [], [], 0, 0, 0, 0, 0
    for p in points:
        law_u = np.nan_to_num(p.law_u, nan=0.0)  # no output: the C holds the previous control (0 here)
        if p.nlp_max <= NLP_ZERO_N:
            nlp_zero += 1
            bar = float(np.max(_pressures_bar(law, law_u)))
            if bar > NUISANCE_BAR:
                nuis_bar.append(bar)
                nuis_nlp.append(p.nlp_max)
        if p.nlp_max > NLP_BRAKES_N:
            braking += 1
            if float(np.max(np.abs(law_u))) < MISSED_N:
                missed += 1
                missed_hole += p.eps is None
                missed_zero += p.zero
    return ValidationResult(
        samples=samples,
        within_tolerance_fraction=float(np.mean([p.ok for p in points])) if points else float("nan"),
        cost_error_max=stat(eps),
        cost_error_p99=stat(eps, 99.0),
        cost_error_p50=stat(eps, 50.0),
        solution_error_max=stat(rho),
        solution_error_p99=stat(rho, 99.0),
        solution_error_p50=stat(rho, 50.0),
        constraint_violation_max=stat(gamma),
        tolerances=dict(law.tolerances),
        nlp_failures=failures,
        no_output=sum(p.eps is None for p in points),
        seed=seed,
        law_hash=law.law_hash,
        evaluator=evaluator,
        set=name,
        zero_move_points=sum(p.zero for p in points),
        nlp_zero_points=nlp_zero,
        nlp_braking_points=braking,
        nuisance_points=len(nuis_bar),
        nuisance_max_bar=max(nuis_bar, default=0.0),
        nuisance_nlp_max_n=max(nuis_nlp, default=0.0),
        missed_interventions=missed,
        missed_no_output=missed_hole,
        missed_zero_move=missed_zero,
    )


def _set_jumps(res: ValidationResult, j: dict[str, Jump]) -> None:
    res.jumps = j
    kind = max(j, key=lambda k: j[k].max)
    res.jump_max = j[kind].max
    res.jump_where = {"kind": kind, "x_minus": j[kind].x_minus, "x_plus": j[kind].x_plus}
