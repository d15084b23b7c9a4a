"""The explicit-law artifact (format ``brakehil-explicit-law``, version 1) and its reference evaluator.

The artifact is what the off-line synthesis (:mod:`ecu.explicit.synth`) hands to the C code
generator and to the ECU: an orthogonal k-d partition of the explored half of the parameter box,
and per partition the critical regions of the local mp-QP with their affine laws. It is one JSON
file, ``ecu/explicit/law.json``, committed so that no synthesis is needed to run the HIL.

Format::

    {
      "format": "brakehil-explicit-law", "version": 1,
      "config_hash": hash of (controller config, synthesis config) the law was made from,
      "law_hash":    sha256 hex[:16] of the canonical JSON of the object WITHOUT "law_hash",
      "params":  ["e_psidot_radps", "alpha_r_rad", "v_mps", "delta_rad"],   x_p, SI
      "outputs": ["fx_fl_n", "fx_fr_n", "fx_rl_n", "fx_rr_n"],               first move U(t_k), N
      "box_lo", "box_hi": the FULL parameter box (both halves), 4 floats each,
      "symmetry": {"axis": a, "negate": [...], "swap": [4 ints]},
      "u_lo", "u_hi": physical force limits, 4 floats each (u_hi = 0: brakes only),
      "tree": {"axis", "split", "left", "right", "leaf"}: one entry per node, root = node 0,
              children have larger indices than their parent; a leaf has axis = left = right = -1,
              split = 0.0 and leaf = its partition index; an inner node has leaf = -1,
      "partitions": [{"lo", "hi", "regions": [{"A", "b", "F", "g"}, ...]}, ...],
      "tolerances": {"eps", "rho", "gamma"} and optionally "cost_floor": the synthesis's error bounds
              (the layer 3 slack of the C is not stored: Law.u_feas_n derives it from u_lo, u_hi),
      "stats": {"partitions", "regions", "depth_max", ...},
      "controller": constants of the C controller step (:data:`CONTROLLER_KEYS`, floats),
      "zero_move": optional, the constants of layer 0 (:data:`ecu.explicit.zero.KEYS`, floats)
    }

Canonical JSON: ``json.dumps(obj, sort_keys=True, indent=None, separators=(",", ":"))``; floats are
written by Python's ``repr`` and so round-trip exactly; the same law always gives the same bytes.

Evaluation (this module is the reference; the C evaluator must give the same partition, region
and outputs for the same input):

1. any non-finite input -> ``FLAG_NAN_INPUT``, no output;
   layer 0 (only with a ``zero_move`` block): if :func:`ecu.explicit.zero.zero_move` holds at the
   unclamped x (the NLP's optimum is proven within ``bound_n`` of 0 on every wheel), the output is
   exactly 0 N, partition = region = -1, flags ``FLAG_ZERO_MOVE`` (and ``FLAG_CLAMPED`` if x is
   outside the box); no further step runs. Otherwise its per-wheel bounds b_j limit step 6;
2. clamp x to [box_lo, box_hi]; if anything moved -> ``FLAG_CLAMPED``;
3. point symmetry (seed Section 4.2): if ``x[axis] < 0`` negate the components listed in
   ``negate`` (``FLAG_MIRRORED``, informational) — the law was explored for ``x[axis] >= 0`` only;
4. descend the k-d tree from node 0: left when ``x[axis] <= split``, else right;
5. sequential search of the partition's regions in stored order; the first region whose every
   row satisfies ``A_i . x <= b_i + 1e-9`` wins (dot products summed left to right over the four
   parameters, in double); none -> ``FLAG_NO_REGION``, no output;
6. ``u = F x + g`` (again summed left to right, ``g`` added last); if mirrored, ``u = u[swap]``
   (FL<->FR, RL<->RR); then ``u_j = max(u_j, -b_j)`` with layer 0's bounds (``FLAG_ZERO_BOUND``
   if anything moved; no bound without a ``zero_move`` block);
7. saturate u to [u_lo, u_hi]; if anything moved -> ``FLAG_SATURATED``.

"No output" means the caller holds its previous control (seed Section 4.2, third layer).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dbc.contract import WHEELS
from ecu.errors import InputFileError
from ecu.explicit import zero
from ecu.firmware_abi import (
    FLAG_CLAMPED,
    FLAG_MIRRORED,
    FLAG_NAN_INPUT,
    FLAG_NO_REGION,
    FLAG_SATURATED,
    FLAG_ZERO_BOUND,
    FLAG_ZERO_MOVE,
    NP,
    NU,
)

FORMAT = "brakehil-explicit-law"
VERSION = 1
# NP parameters x_p and NU outputs (first-move longitudinal forces, one per wheel): ecu.firmware_abi
REGION_TOL = 1e-9  # a point is in a region when A x <= b + REGION_TOL
# Layer 3 (the C): the law's u may leave [u_lo, u_hi] by this fraction of the widest control range
# before the evaluation counts as infeasible (see Law.u_feas_n). Region merging
# (ecu/explicit/merge.py) lets a merged region's law depart from the absorbed region's by up to
# the synthesis's merge_tol of the full braking force, so a merged law may leave the bounds by as
# much near the absorbed region's faces: the slack covers the largest merge_tol the synthesis
# accepts (MAX_MERGE_TOL) plus the solver noise.
MAX_MERGE_TOL = 0.09
U_FEAS_FRACTION = MAX_MERGE_TOL + zero.U_FEAS_FRACTION

PARAMS = ("e_psidot_radps", "alpha_r_rad", "v_mps", "delta_rad")
OUTPUTS = tuple(f"fx_{w.lower()}_n" for w in WHEELS)  # ("fx_fl_n", "fx_fr_n", "fx_rl_n", "fx_rr_n")
TOLERANCE_KEYS = ("eps", "rho", "gamma")  # plus the optional "cost_floor"
CONTROLLER_KEYS = (
    "m_kg",
    "lf_m",
    "lr_m",
    "track_m",
    "steering_ratio",
    "kus",
    "g_mps2",
    "ay_max_mps2",
    "cm",
    "ck",
    "e_max_radps",
    "alpha_max_rad",
    "v_min_mps",
    "wheel_radius_m",
    "brake_gain_front_nm_per_bar",
    "brake_gain_rear_nm_per_bar",
    "p_max_bar",
    "ts_s",
)



class LawError(InputFileError):
    """A law artifact is malformed or stale; the message names file, key and reason."""


@dataclass(frozen=True)
class Symmetry:
    """Point symmetry of the OCP (seed Section 4.2): only ``x[axis] >= 0`` is explored."""

    axis: int
    negate: tuple[int, ...]
    swap: tuple[int, int, int, int]


@dataclass(frozen=True)
class Region:
    """A critical region ``{x : A x <= b}`` (inside its partition box) with the law ``u = F x + g``."""

    A: np.ndarray  # (m, 4)
    b: np.ndarray  # (m,)
    F: np.ndarray  # (4, 4)
    g: np.ndarray  # (4,)

    def contains(self, x: tuple[float, ...] | list[float]) -> bool:
        for row, bi in zip(self.A.tolist(), self.b.tolist(), strict=True):
            if _dot(row, x) > bi + REGION_TOL:
                return False
        return True


@dataclass(frozen=True)
class Partition:
    """One orthogonal box of the k-d partition and the critical regions that tile it."""

    lo: tuple[float, ...]
    hi: tuple[float, ...]
    regions: tuple[Region, ...]


@dataclass(frozen=True)
class Tree:
    """The k-d tree in flat arrays (root = node 0), exactly as stored."""

    axis: tuple[int, ...]
    split: tuple[float, ...]
    left: tuple[int, ...]
    right: tuple[int, ...]
    leaf: tuple[int, ...]

    def depth_max(self) -> int:
        depth = [0] * len(self.axis)
        for i in range(len(self.axis)):  # children have larger indices, so one pass suffices
            if self.axis[i] >= 0:
                depth[self.left[i]] = depth[self.right[i]] = depth[i] + 1
        return max(depth)


@dataclass(frozen=True)
class Evaluation:
    """Result of one evaluation; unpacks as ``(u, partition, region, flags)``."""

    u: np.ndarray | None  # None when the caller must hold its previous control
    partition: int  # -1 when not determined (non-finite input)
    region: int  # -1 when no region was found
    flags: int

    def __iter__(self) -> Iterator[np.ndarray | int | None]:  # tuple-like unpacking
        return iter((self.u, self.partition, self.region, self.flags))


@dataclass(frozen=True)
class Law:
    """A loaded, validated explicit law; evaluate it with :meth:`evaluate`."""

    config_hash: str
    box_lo: tuple[float, ...]
    box_hi: tuple[float, ...]
    symmetry: Symmetry
    u_lo: tuple[float, ...]
    u_hi: tuple[float, ...]
    tree: Tree
    partitions: tuple[Partition, ...]
    tolerances: dict[str, float] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)
    controller: dict[str, float] = field(default_factory=dict)
    zero_move: dict[str, float] | None = None  # layer 0 constants; None: no layer 0

    # ------------------------------------------------------------------ geometry
    @property
    def explored_lo(self) -> tuple[float, ...]:
        """Lower corner of the explored half-box (``x[axis] >= 0``)."""
        lo = list(self.box_lo)
        lo[self.symmetry.axis] = 0.0
        return tuple(lo)

    @property
    def explored_hi(self) -> tuple[float, ...]:
        return tuple(self.box_hi)

    @property
    def n_regions(self) -> int:
        return sum(len(p.regions) for p in self.partitions)

    @property
    def u_feas_n(self) -> float:
        """Layer 3 feasibility slack (N): :data:`U_FEAS_FRACTION` of the widest control range.

        An mp-QP law satisfies u_lo <= u <= u_hi up to solver noise, and a merged region's law up
        to the merge tolerance besides, so the C treats a value beyond this band as an
        untrustworthy evaluation and holds the previous control (seed Section 4.2, third layer);
        inside the band u is saturated. Derived from the limits, not stored.
        """
        return U_FEAS_FRACTION * max(hi - lo for lo, hi in zip(self.u_lo, self.u_hi, strict=True))

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, x: Any) -> Evaluation:
        """Evaluate the law at the parameter ``x`` (full box, SI); see the module docstring."""
        xs = [float(v) for v in np.asarray(x, dtype=float).reshape(-1)]
        if len(xs) != NP:
            raise ValueError(f"x must have {NP} components, got {len(xs)}")
        if not all(math.isfinite(v) for v in xs):
            return Evaluation(None, -1, -1, FLAG_NAN_INPUT)
        flags = 0
        raw = list(xs)
        for i in range(NP):
            c = min(max(xs[i], self.box_lo[i]), self.box_hi[i])
            if c != xs[i]:
                flags |= FLAG_CLAMPED
                xs[i] = c
        bounds = zero.wheel_bounds(raw, self.zero_move)
        if zero.answers(bounds, self.zero_move):
            return Evaluation(np.zeros(NU), -1, -1, flags | FLAG_ZERO_MOVE)
        mirrored = xs[self.symmetry.axis] < 0.0
        if mirrored:
            flags |= FLAG_MIRRORED
            for i in self.symmetry.negate:
                xs[i] = -xs[i]
        partition = self.locate(xs)
        region = -1
        for k, reg in enumerate(self.partitions[partition].regions):
            if reg.contains(xs):
                region = k
                break
        if region < 0:
            return Evaluation(None, partition, -1, flags | FLAG_NO_REGION)
        reg = self.partitions[partition].regions[region]
        u = [_dot(row, xs) + gi for row, gi in zip(reg.F.tolist(), reg.g.tolist(), strict=True)]
        if mirrored:
            u = [u[j] for j in self.symmetry.swap]
        if zero.limit(u, bounds):
            flags |= FLAG_ZERO_BOUND
        for j in range(NU):
            c = min(max(u[j], self.u_lo[j]), self.u_hi[j])
            if c != u[j]:
                flags |= FLAG_SATURATED
                u[j] = c
        return Evaluation(np.array(u), partition, region, flags)

    def locate(self, x: list[float]) -> int:
        """Partition index of an explored-half point by descending the k-d tree."""
        t, node = self.tree, 0
        while t.axis[node] >= 0:
            node = t.left[node] if x[t.axis[node]] <= t.split[node] else t.right[node]
        return t.leaf[node]

    # ------------------------------------------------------------------ (de)serialisation
    def to_mapping(self) -> dict[str, Any]:
        """Plain JSON-compatible mapping without ``law_hash`` (``zero_move`` only when set)."""
        out = {
            "format": FORMAT,
            "version": VERSION,
            "config_hash": self.config_hash,
            "params": list(PARAMS),
            "outputs": list(OUTPUTS),
            "box_lo": [float(v) for v in self.box_lo],
            "box_hi": [float(v) for v in self.box_hi],
            "symmetry": {
                "axis": int(self.symmetry.axis),
                "negate": [int(i) for i in self.symmetry.negate],
                "swap": [int(i) for i in self.symmetry.swap],
            },
            "u_lo": [float(v) for v in self.u_lo],
            "u_hi": [float(v) for v in self.u_hi],
            "tree": {
                "axis": [int(v) for v in self.tree.axis],
                "split": [float(v) for v in self.tree.split],
                "left": [int(v) for v in self.tree.left],
                "right": [int(v) for v in self.tree.right],
                "leaf": [int(v) for v in self.tree.leaf],
            },
            "partitions": [
                {
                    "lo": [float(v) for v in p.lo],
                    "hi": [float(v) for v in p.hi],
                    "regions": [
                        {
                            "A": [[float(a) for a in row] for row in r.A.tolist()],
                            "b": [float(v) for v in r.b.tolist()],
                            "F": [[float(a) for a in row] for row in r.F.tolist()],
                            "g": [float(v) for v in r.g.tolist()],
                        }
                        for r in p.regions
                    ],
                }
                for p in self.partitions
            ],
            "tolerances": {k: float(v) for k, v in self.tolerances.items()},
            "stats": _plain(self.stats),
            "controller": {k: float(v) for k, v in self.controller.items()},
        }
        if self.zero_move is not None:
            out["zero_move"] = {k: float(v) for k, v in self.zero_move.items()}
        return out

    @property
    def law_hash(self) -> str:
        return _hash(self.to_mapping())

    def dumps(self) -> str:
        """Canonical JSON text, ``law_hash`` included."""
        obj = self.to_mapping()
        obj["law_hash"] = _hash(obj)
        return canonical_json(obj)

    def save(self, path: str | Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(self.dumps() + "\n", encoding="utf-8")
        tmp.replace(path)

    def check_config(self, expected_hash: str, path: str | Path = "<law>") -> None:
        """Raise :class:`LawError` when the law was made from another configuration."""
        if self.config_hash != expected_hash:
            raise LawError(
                path,
                "config_hash",
                f"law made from configuration {self.config_hash}, current configuration is "
                f"{expected_hash}: the law is stale, run brakehil synth",
            )


# ---------------------------------------------------------------------- loading


def load(path: str | Path) -> Law:
    """Load and validate a law artifact; every problem raises :class:`LawError` naming file and key."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise LawError(path, "", f"cannot read: {exc.strerror}; run brakehil synth") from None
    except UnicodeDecodeError as exc:
        raise LawError(path, "", f"not UTF-8 text (byte {exc.start} is not valid UTF-8)") from None
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LawError(
            path, "", f"malformed JSON: line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    except RecursionError:
        raise LawError(path, "", "JSON nested too deeply to be a law artifact") from None
    return from_mapping(obj, path)


def from_mapping(obj: Any, path: str | Path = "<mapping>") -> Law:
    """Validate a parsed artifact and build the :class:`Law`."""
    v = _Validator(path)
    if not isinstance(obj, dict):
        raise LawError(path, "", "top level must be a JSON object")
    known = {
        "format",
        "version",
        "config_hash",
        "law_hash",
        "params",
        "outputs",
        "box_lo",
        "box_hi",
        "symmetry",
        "u_lo",
        "u_hi",
        "tree",
        "partitions",
        "tolerances",
        "stats",
        "controller",
    }
    unknown = sorted(set(obj) - known - {"zero_move"})
    if unknown:
        raise LawError(path, ", ".join(unknown), "unknown key")
    for key in sorted(known):
        if key not in obj:
            raise LawError(path, key, "missing key")
    if obj["format"] != FORMAT:
        raise LawError(path, "format", f"expected {FORMAT!r}, got {obj['format']!r}")
    if obj["version"] != VERSION or isinstance(obj["version"], bool):
        raise LawError(path, "version", f"unsupported version {obj['version']!r} (this code reads {VERSION})")
    if list(obj["params"]) != list(PARAMS):
        raise LawError(path, "params", f"expected {list(PARAMS)}, got {obj['params']!r}")
    if list(obj["outputs"]) != list(OUTPUTS):
        raise LawError(path, "outputs", f"expected {list(OUTPUTS)}, got {obj['outputs']!r}")
    config_hash = v.string(obj["config_hash"], "config_hash")
    law_hash = v.string(obj["law_hash"], "law_hash")
    box_lo = v.floats(obj["box_lo"], "box_lo", NP)
    box_hi = v.floats(obj["box_hi"], "box_hi", NP)
    for i in range(NP):
        if not box_lo[i] < box_hi[i]:
            raise LawError(path, f"box_lo[{i}]", f"must be < box_hi[{i}] ({box_lo[i]!r} >= {box_hi[i]!r})")
    sym = v.mapping(obj["symmetry"], "symmetry", {"axis", "negate", "swap"})
    axis = v.integer(sym["axis"], "symmetry.axis", 0, NP - 1)
    negate = tuple(
        v.integer(n, f"symmetry.negate[{k}]", 0, NP - 1)
        for k, n in enumerate(v.seq(sym["negate"], "symmetry.negate"))
    )
    if axis not in negate or len(set(negate)) != len(negate):
        raise LawError(path, "symmetry.negate", f"must list distinct components including axis {axis}")
    for i in negate:
        if box_lo[i] != -box_hi[i]:
            raise LawError(path, f"box_lo[{i}]", "a negated component needs a symmetric box (lo = -hi)")
    swaps = [
        v.integer(n, f"symmetry.swap[{k}]", 0, NU - 1)
        for k, n in enumerate(v.seq(sym["swap"], "symmetry.swap", NU))
    ]
    swap = (swaps[0], swaps[1], swaps[2], swaps[3])
    if sorted(swap) != list(range(NU)):
        raise LawError(path, "symmetry.swap", f"must be a permutation of 0..{NU - 1}, got {list(swap)}")
    u_lo = v.floats(obj["u_lo"], "u_lo", NU)
    u_hi = v.floats(obj["u_hi"], "u_hi", NU)
    for j in range(NU):
        if not u_lo[j] <= u_hi[j]:
            raise LawError(path, f"u_lo[{j}]", "must be <= u_hi")
    partitions = _partitions(v, obj["partitions"])
    tree = _tree(v, obj["tree"], len(partitions))
    tolerances = v.float_map(
        obj["tolerances"], "tolerances", required=TOLERANCE_KEYS, optional=("cost_floor",)
    )
    controller = v.float_map(obj["controller"], "controller", required=CONTROLLER_KEYS)
    zero_move = None
    if "zero_move" in obj:
        zero_move = v.float_map(obj["zero_move"], "zero_move", required=zero.KEYS)
        steps = zero_move["np_steps"]
        if steps != int(steps) or not 1 <= steps <= zero.NP_STEPS_MAX:
            raise LawError(
                path, "zero_move.np_steps", f"must be an integer in 1..{zero.NP_STEPS_MAX}, got {steps!r}"
            )
    if not isinstance(obj["stats"], dict):
        raise LawError(path, "stats", "must be an object")
    law = Law(
        config_hash=config_hash,
        box_lo=box_lo,
        box_hi=box_hi,
        symmetry=Symmetry(axis, negate, swap),
        u_lo=u_lo,
        u_hi=u_hi,
        tree=tree,
        partitions=partitions,
        tolerances=tolerances,
        stats=dict(obj["stats"]),
        controller=controller,
        zero_move=zero_move,
    )
    _check_boxes(law, path)
    actual = law.law_hash
    if actual != law_hash:
        raise LawError(
            path, "law_hash", f"stored {law_hash}, content hashes to {actual} (file edited by hand?)"
        )
    return law


def _partitions(v: _Validator, data: Any) -> tuple[Partition, ...]:
    parts = []
    for p, item in enumerate(v.seq(data, "partitions")):
        key = f"partitions[{p}]"
        item = v.mapping(item, key, {"lo", "hi", "regions"})
        lo = v.floats(item["lo"], f"{key}.lo", NP)
        hi = v.floats(item["hi"], f"{key}.hi", NP)
        regions = []
        for r, reg in enumerate(v.seq(item["regions"], f"{key}.regions")):
            rkey = f"{key}.regions[{r}]"
            reg = v.mapping(reg, rkey, {"A", "b", "F", "g"})
            b = v.floats(reg["b"], f"{rkey}.b")
            rows = v.seq(reg["A"], f"{rkey}.A", len(b))
            A = np.array([v.floats(row, f"{rkey}.A[{i}]", NP) for i, row in enumerate(rows)], dtype=float)
            F = np.array(
                [
                    v.floats(row, f"{rkey}.F[{i}]", NP)
                    for i, row in enumerate(v.seq(reg["F"], f"{rkey}.F", NU))
                ]
            )
            g = v.floats(reg["g"], f"{rkey}.g", NU)
            regions.append(
                Region(A.reshape(len(b), NP), np.array(b, dtype=float), F, np.array(g, dtype=float))
            )
        if not regions:
            raise LawError(v.path, f"{key}.regions", "a partition needs at least one region")
        parts.append(Partition(lo, hi, tuple(regions)))
    if not parts:
        raise LawError(v.path, "partitions", "must not be empty")
    return tuple(parts)


def _tree(v: _Validator, data: Any, n_partitions: int) -> Tree:
    t = v.mapping(data, "tree", {"axis", "split", "left", "right", "leaf"})
    n = len(v.seq(t["axis"], "tree.axis"))
    if n == 0:
        raise LawError(v.path, "tree.axis", "the tree needs at least the root")
    axis = tuple(v.integer(a, f"tree.axis[{i}]", -1, NP - 1) for i, a in enumerate(t["axis"]))
    split = v.floats(t["split"], "tree.split", n)
    left = tuple(
        v.integer(a, f"tree.left[{i}]", -1, n - 1) for i, a in enumerate(v.seq(t["left"], "tree.left", n))
    )
    right = tuple(
        v.integer(a, f"tree.right[{i}]", -1, n - 1) for i, a in enumerate(v.seq(t["right"], "tree.right", n))
    )
    leaf = tuple(
        v.integer(a, f"tree.leaf[{i}]", -1, n_partitions - 1)
        for i, a in enumerate(v.seq(t["leaf"], "tree.leaf", n))
    )
    parents = [0] * n
    seen_leaf = [0] * n_partitions
    for i in range(n):
        if axis[i] < 0:
            if left[i] != -1 or right[i] != -1 or leaf[i] < 0:
                raise LawError(v.path, f"tree[{i}]", "a leaf needs left = right = -1 and a partition index")
            if seen_leaf[leaf[i]]:
                raise LawError(v.path, f"tree.leaf[{i}]", f"partition {leaf[i]} is the leaf of two nodes")
            seen_leaf[leaf[i]] += 1
        else:
            if leaf[i] != -1:
                raise LawError(v.path, f"tree.leaf[{i}]", "an inner node needs leaf = -1")
            for side, child in (("left", left[i]), ("right", right[i])):
                if child <= i:
                    raise LawError(
                        v.path, f"tree.{side}[{i}]", f"child {child} must have a larger index than {i}"
                    )
                parents[child] += 1
    for i in range(1, n):
        if parents[i] != 1:
            raise LawError(v.path, f"tree[{i}]", f"node has {parents[i]} parents (must be exactly 1)")
    for p, count in enumerate(seen_leaf):
        if count != 1:
            raise LawError(v.path, f"partitions[{p}]", "is the leaf of no tree node")
    return Tree(axis, split, left, right, leaf)


def _check_boxes(law: Law, path: str | Path) -> None:
    """Every partition's box must be the cell the tree assigns to its leaf (one pass, parents first)."""
    t = law.tree
    # every node's cell is set (from its one parent, which has a smaller index) before it is read
    lo: list[list[float]] = [[] for _ in t.axis]
    hi: list[list[float]] = [[] for _ in t.axis]
    lo[0], hi[0] = list(law.explored_lo), list(law.explored_hi)
    for i in range(len(t.axis)):
        a = t.axis[i]
        if a < 0:
            part = law.partitions[t.leaf[i]]
            if tuple(lo[i]) != part.lo or tuple(hi[i]) != part.hi:
                raise LawError(
                    path,
                    f"partitions[{t.leaf[i]}]",
                    f"box {part.lo}..{part.hi} is not the tree cell {tuple(lo[i])}..{tuple(hi[i])}",
                )
            continue
        s = t.split[i]
        if not lo[i][a] < s < hi[i][a]:
            raise LawError(path, f"tree.split[{i}]", f"{s!r} outside the cell ({lo[i][a]!r}, {hi[i][a]!r})")
        lo[t.left[i]], hi[t.left[i]] = list(lo[i]), [*hi[i][:a], s, *hi[i][a + 1 :]]
        lo[t.right[i]], hi[t.right[i]] = [*lo[i][:a], s, *lo[i][a + 1 :]], list(hi[i])


class _Validator:
    """Type checks that name the offending key."""

    def __init__(self, path: str | Path) -> None:
        self.path = path

    def fail(self, key: str, reason: str) -> LawError:
        return LawError(self.path, key, reason)

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"expected a non-empty string, got {value!r}")
        return value

    def seq(self, value: Any, key: str, length: int | None = None) -> list:
        if not isinstance(value, list):
            raise self.fail(key, f"expected a list, got {type(value).__name__}")
        if length is not None and len(value) != length:
            raise self.fail(key, f"expected {length} entries, got {len(value)}")
        return value

    def number(self, value: Any, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(key, f"expected a finite number, got {value!r}")
        return float(value)

    def floats(self, value: Any, key: str, length: int | None = None) -> tuple[float, ...]:
        return tuple(self.number(x, f"{key}[{i}]") for i, x in enumerate(self.seq(value, key, length)))

    def integer(self, value: Any, key: str, lo: int, hi: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"expected an integer, got {value!r}")
        if not lo <= value <= hi:
            raise self.fail(key, f"must be in [{lo}, {hi}], got {value}")
        return value

    def mapping(self, value: Any, key: str, keys: set[str]) -> dict:
        if not isinstance(value, dict):
            raise self.fail(key, f"expected an object, got {type(value).__name__}")
        unknown = sorted(set(value) - keys)
        if unknown:
            raise self.fail(f"{key}.{unknown[0]}", "unknown key")
        missing = sorted(keys - set(value))
        if missing:
            raise self.fail(f"{key}.{missing[0]}", "missing key")
        return value

    def float_map(
        self, value: Any, key: str, required: tuple[str, ...], optional: tuple[str, ...] = ()
    ) -> dict[str, float]:
        """An object of finite numbers with exactly the ``required`` keys, and any ``optional`` ones."""
        if not isinstance(value, dict):
            raise self.fail(key, f"expected an object, got {type(value).__name__}")
        for name in required:
            if name not in value:
                raise self.fail(f"{key}.{name}", "missing key")
        unknown = sorted(set(value) - set(required) - set(optional))
        if unknown:
            raise self.fail(f"{key}.{unknown[0]}", "unknown key")
        return {k: self.number(x, f"{key}.{k}") for k, x in value.items()}


# ---------------------------------------------------------------------- helpers


def _dot(row: list[float], x: list[float] | tuple[float, ...]) -> float:
    """Left-to-right sum of products: the summation order the C evaluator uses too."""
    s = 0.0
    for a, xi in zip(row, x, strict=True):
        s += a * xi
    return s


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _plain(x) for k, x in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(x) for x in value]
    if isinstance(value, np.integer | bool):
        return value if isinstance(value, bool) else int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, indent=None, separators=(",", ":"))


def _hash(obj: dict[str, Any]) -> str:
    body = {k: x for k, x in obj.items() if k != "law_hash"}
    return hashlib.sha256(canonical_json(body).encode()).hexdigest()[:16]
