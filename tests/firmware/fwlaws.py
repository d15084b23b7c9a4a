"""Synthetic explicit laws for the firmware tests (real format, made without a synthesis).

:func:`random_law` builds a k-d tree over the explored half of a realistic x_p box; each
partition is cut by a few random hyperplanes into the sign-pattern cells that are non-empty
inside its box (checked by LP), so the regions tile the box exactly and neighbouring regions
share faces with opposite orientation (what the generator's deduplication merges). Laws are
random affine maps kept mostly inside the force limits; some regions share the zero law.
"""

from __future__ import annotations

import itertools
import json
import math
import subprocess
from pathlib import Path

import numpy as np
from scipy.optimize import linprog
from synthetic_law import synthetic_law

from ecu import codegen
from ecu.config import ControllerConfig
from ecu.explicit import artifact, packed, roads
from ecu.explicit.synth import controller_constants

REPO = Path(__file__).resolve().parents[2]
FIRMWARE_DIR = REPO / "firmware_c"
GOLDEN_DIR = Path(__file__).resolve().parent / "golden"


def committed_law_hashes() -> frozenset[str]:
    """The stored ``law_hash`` of every committed law artifact (the dry law and the roads' laws)."""
    return frozenset(json.loads(r.law_path.read_text())["law_hash"] for r in roads.synthesised())


def controller_block(c: ControllerConfig) -> dict[str, float]:
    """The artifact's ``controller`` constants for a ControllerConfig (as the synthesis writes them)."""
    return controller_constants(c)


def _nonempty(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """True if {x in [lo, hi] : a x <= b - margin} has an interior point (LP on a shrunken set)."""
    margin = 1e-6
    res = linprog(np.zeros(4), A_ub=a, b_ub=b - margin, bounds=list(zip(lo, hi, strict=True)), method="highs")
    return res.status == 0


def random_law(
    seed: int = 1,
    depth: int = 4,
    cuts: int = 3,
    controller: dict[str, float] | None = None,
    gap: bool = False,
    infeasible: bool = False,
) -> artifact.Law:
    """A random, valid law; ``gap`` drops a region (a hole), ``infeasible`` makes one law leave u's limits."""
    rng = np.random.default_rng(seed)
    base = synthetic_law()
    ctrl = dict(controller if controller is not None else base.controller)
    box_lo = np.array([-0.6, -0.25, 5.0, -0.12])
    box_hi = np.array([0.6, 0.25, 25.0, 0.12])
    p_max = ctrl["p_max_bar"]
    gains = [ctrl["brake_gain_front_nm_per_bar"]] * 2 + [ctrl["brake_gain_rear_nm_per_bar"]] * 2
    u_lo = np.array([-g * p_max / ctrl["wheel_radius_m"] for g in gains])
    half_lo = box_lo.copy()
    half_lo[0] = 0.0

    axis, split, left, right, leaf, cells = [], [], [], [], [], []
    # Preorder with an explicit stack: children always get larger indices than their parent.
    stack = [(half_lo, box_hi.copy(), 0, None, None)]
    while stack:
        lo, hi, d, parent, side = stack.pop()
        node = len(axis)
        if parent is not None:
            (left if side == "l" else right)[parent] = node
        if d < depth:
            ax = int(rng.integers(0, 4))
            s = float(lo[ax] + (hi[ax] - lo[ax]) * rng.uniform(0.3, 0.7))
            axis.append(ax), split.append(s), left.append(-1), right.append(-1), leaf.append(-1)
            hi_l, lo_r = hi.copy(), lo.copy()
            hi_l[ax], lo_r[ax] = s, s
            stack.append((lo_r, hi.copy(), d + 1, node, "r"))
            stack.append((lo.copy(), hi_l, d + 1, node, "l"))
        else:
            axis.append(-1), split.append(0.0), left.append(-1), right.append(-1)
            leaf.append(len(cells))
            cells.append((lo, hi))

    zero_f, zero_g = np.zeros((4, 4)), np.zeros(4)
    partitions = []
    for p, (lo, hi) in enumerate(cells):
        planes = []
        for _ in range(cuts):
            a = rng.normal(size=4) / (hi - lo)
            a /= np.linalg.norm(a)
            x0 = lo + (hi - lo) * rng.uniform(0.25, 0.75, size=4)
            planes.append((a, float(a @ x0)))
        regions = []
        for signs in itertools.product((1.0, -1.0), repeat=cuts):
            a = np.array([s * pl[0] for s, pl in zip(signs, planes, strict=True)])
            b = np.array([s * pl[1] for s, pl in zip(signs, planes, strict=True)])
            if not _nonempty(a, b, lo, hi):
                continue
            kind = rng.uniform()
            if kind < 0.3:
                f, g = zero_f.copy(), zero_g.copy()
            elif kind < 0.4:  # slightly above u_hi = 0 (within layer 3's band): saturated
                f, g = zero_f.copy(), 0.003 * (-u_lo)
            else:
                # u = F x + g kept inside [u_lo, 0] over the box (mostly): g at mid-range, small F
                span = hi - lo
                f = -rng.uniform(0.0, 0.15, size=(4, 4)) * (-u_lo)[:, None] / (4.0 * span)[None, :]
                g = u_lo * rng.uniform(0.2, 0.5, size=4) - f @ lo
            regions.append(artifact.Region(a, b, f, g))
        if gap and p == 1 and len(regions) > 1:
            regions.pop()
        if infeasible and p == 2:
            r = regions[0]
            regions[0] = artifact.Region(r.A, r.b, r.F, r.g + 3.0 * u_lo)
        partitions.append(artifact.Partition(tuple(map(float, lo)), tuple(map(float, hi)), tuple(regions)))

    tree = artifact.Tree(tuple(axis), tuple(split), tuple(left), tuple(right), tuple(leaf))
    return artifact.Law(
        config_hash=f"random-{seed}",
        box_lo=tuple(map(float, box_lo)),
        box_hi=tuple(map(float, box_hi)),
        symmetry=artifact.Symmetry(axis=0, negate=(0, 1, 3), swap=(1, 0, 3, 2)),
        u_lo=tuple(map(float, u_lo)),
        u_hi=(0.0, 0.0, 0.0, 0.0),
        tree=tree,
        partitions=tuple(partitions),
        tolerances={"eps": 1.0, "rho": 1.0, "gamma": 1.0},
        stats={
            "partitions": len(partitions),
            "regions": sum(len(p.regions) for p in partitions),
            "depth_max": tree.depth_max(),
        },
        controller=ctrl,
    )


def random_points(law: artifact.Law, n: int, seed: int, widen: float = 0.1) -> np.ndarray:
    """Uniform points in the full box widened by ``widen`` of its width per side (some get clamped)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array(law.box_lo), np.array(law.box_hi)
    w = hi - lo
    return lo - widen * w + (1.0 + 2.0 * widen) * w * rng.uniform(size=(n, 4))


def adversarial_points(law: artifact.Law) -> np.ndarray:
    """NaN, +-Inf, huge, tiny and signed-zero values, box edges and corners, exact split values."""
    lo, hi = np.array(law.box_lo), np.array(law.box_hi)
    mid = 0.5 * (lo + hi)
    specials = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -5e-324, 0.0, -0.0, 1e-300]
    pts = []
    for i in range(4):
        for v in specials:
            x = mid.copy()
            x[i] = v
            pts.append(x)
    for corner in itertools.product(*zip(lo, hi, strict=True)):
        c = np.array(corner)
        pts.append(c)
        pts.append(np.nextafter(c, c + np.sign(c - mid)))  # one ulp outside
        pts.append(np.nextafter(c, mid))  # one ulp inside
    t = law.tree
    for node, ax in enumerate(t.axis):
        if ax < 0:
            continue
        for s in (t.split[node], np.nextafter(t.split[node], -np.inf), np.nextafter(t.split[node], np.inf)):
            for sgn in (1.0, -1.0):
                x = mid.copy()
                x[ax] = sgn * s
                pts.append(x)
    for p in law.partitions:  # partition corners (region faces meet there)
        for corner in itertools.product(*zip(p.lo, p.hi, strict=True)):
            pts.append(np.array(corner))
    return np.array(pts, dtype=float)


def build(
    law: artifact.Law,
    out: Path,
    target: str = "all",
    search: str = codegen.DEFAULT_SEARCH,
    tree_rows: int = packed.TREE_ROWS,
) -> Path:
    """Generate the tables for ``law`` into ``out`` and run ``make TARGET``; returns the build directory."""
    gen_dir, build_dir = out / "generated", out / "build"
    codegen.generate(law, source="test-law", search=search, tree_rows=tree_rows).write(gen_dir)
    subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE_DIR), target, f"GEN_DIR={gen_dir}", f"BUILD_DIR={build_dir}"],
        check=True,
        capture_output=True,
        text=True,
    )
    return build_dir
