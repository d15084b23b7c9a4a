"""The explicit law as the firmware stores it: 16-bit tables in partition-normalised coordinates.

The artifact (:mod:`ecu.explicit.artifact`) keeps the synthesis's regions in double precision
and physical units. :func:`pack` turns it into the tables the C evaluator reads, and
:class:`PackedLaw` evaluates those tables with the C evaluator's arithmetic, so that the C can
be checked against it point by point (same partition, same region, same u).

Per partition, x is mapped to ``xi = (x - c) * s`` with ``c`` the box centre and ``s`` the
reciprocal half-width (both stored as float, exact in double): the box becomes ``[-1, 1]^4``
whatever the units of the parameter (the speed axis is a hundred times wider than the others).

- A face ``a . xi <= b`` is scaled to ``max |a_i| = 1`` (then ``|b| <= 4`` for a face that
  cuts the box) and stored as int16 ``(A_i, B) = round(Q a_i, Q b / 4)``. A region's faces are
  tested in integers: ``xi`` is quantised once, ``X_i = trunc(xi_i 2^XI_BITS)``, and a point is
  on a face's inside when ``sum A_i X_i - 4 B 2^XI_BITS <= FACE_TOL 2^XI_BITS`` (exact in int64,
  so the C gets the same answer in any order and on a core without double precision). Rounding
  moves a face by at most ``4 / Q`` over the box and the quantisation by less than ``2 / Q``,
  together less than ``FACE_TOL / Q``: no point of a region is lost to rounding. Faces
  that two neighbouring regions share with opposite orientation, equal to within
  ``MERGE_TOL`` after rounding, are stored once (tolerance-based face merging): the two
  regions then meet on the very same stored plane. Merging moves the absorbed face by up to
  ``8 MERGE_TOL / Q`` (7e-4 of a half-width); where it meets a third region a sliver that
  narrow may open, and a point there gets no output (the previous control); ``brakehil law info
  --tables`` counts the points without output in the artifact and in the tables.
- An output row ``u_j = f . xi + g`` is stored as int16 ``q`` with a power-of-two exponent
  ``e``: ``u_j = (sum q_i xi_i + q_g) * 2^e``; the exponent gives each row the full 16 bits
  (error <= 2^-15 of the row's largest coefficient per term). Rows whose value stays within
  ``ZERO_N`` of 0 over the whole box (a wheel that does not brake) become exact zeros, and
  equal rows are stored once. A region refers to a row by ``(e - urow_exp_min) << bits | row``
  in 16 bits: the row index takes the bits the number of rows needs, the exponent the rest,
  and a row whose exponent would be lower than those bits reach is stored at the lowest one
  (error <= 2^(urow_exp_min - 1) N per term; ``urow_raised`` counts those rows, ``brakehil law
  info --tables`` prints both). ``urow_pow2`` holds ``2^e``, so the C scales by an exact
  multiplication.
- Layer 1: the k-d tree is entered through a grid. Its lines on each axis are the tree's
  splits of its first ``D`` levels (``D`` the largest giving at most ``GRID_CELLS`` cells), and
  each cell holds the deepest node whose box contains the cell: x's cell is found by counting,
  per axis, the lines x lies beyond (``x > line``, the tree's own test, so a point on a line
  goes where the tree sends it), with no branch, and the descent goes on from that node. Nodes
  no cell starts at or below are not stored. :meth:`PackedLaw.nodes_visited` counts the nodes a
  descent visits (``brakehil law info --tables``: mean and maximum, from the grid and from the
  root).
- Layer 2: the regions of a partition are searched in stored order (``search="sequential"``,
  the compact form), or, with ``search="tree"`` (the default), partitions whose sequential
  search would evaluate more than ``tree_rows`` half-planes get a binary search tree over their
  stored faces (Tondel, Johansen and Bemporad 2003), split until every leaf's tests plus its
  candidates' rows are within ``tree_rows`` (or no face divides it, or it is ``TREE_DEPTH_LIMIT``
  deep); a leaf lists its candidate regions in stored order,
  as steps from one to the next (the first from region 0), so that a byte holds each while no
  step exceeds 255 (a larger step widens the table to 16 bits).
  Splitting further costs memory fast: the faces of an mp-QP partition cut through most of its
  regions, so each region is listed in many leaves (``tree_rows=0``, trees down to single
  regions, takes many times the sequential tables).

Regions are stored largest first within their partition (the sequential search then finds the
likely ones first; ``region_source`` maps a stored region back to the artifact's index). The
evaluation otherwise follows :mod:`ecu.explicit.artifact` (layer 0, clamping, symmetry, k-d tree, first
region in stored order, saturation), with the same flags.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import linprog
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError, cKDTree

from ecu import firmware_abi as abi
from ecu.explicit import artifact, zero

NP, NU = artifact.NP, artifact.NU
Q = 32767  # face coefficient scale: |A_i| <= Q
FACE_TOL = 8.0  # membership slack, in units of 1/Q of the normalised face (2.4e-4 of a half-width)
MERGE_TOL = 3  # faces whose int16 rows differ by at most this are one face
XI_BITS = 16  # region tests: X_i = trunc(xi_i 2^XI_BITS), |X_i| <= 2^16 inside the partition
XI_SCALE = float(1 << XI_BITS)
XI_Q_LIMIT = float(1 << 24)  # X is clamped to this (only a malformed table's point gets near it)
FACE_B_Q = -(4 << XI_BITS)  # the factor of B in the integer face test
FACE_TOL_Q = int(FACE_TOL) << XI_BITS  # FACE_TOL in the integer test's units
ZERO_N = 0.5  # an output row within this many newtons of 0 over its box is stored as 0
SEARCH_MODES = ("sequential", "tree")
DEFAULT_SEARCH = "tree"
# With search="tree": the layer 2 work aimed at, in evaluated half-planes (tree tests included). A
# partition whose sequential search has more rows gets a tree, split until every leaf's tests
# plus its candidates' rows are within it (or no face divides a leaf any further, or it is
# TREE_DEPTH_LIMIT deep).
TREE_ROWS = 175
# A split is chosen to minimise the larger side's rows plus this share of both sides' rows: the
# regions a face cuts are listed on both sides, so a weight above 0 (a purely balanced split)
# prefers faces that cut few regions and lists fewer leaf candidates.
TREE_SHARE_WEIGHT = 0.5
# A search tree is never deeper. Its tests count in a leaf's rows, so the row budget, not this,
# ends the splitting; the split score's preference for faces that cut few regions peels a few
# regions off at a time and makes deep, unbalanced trees in partitions of a few hundred regions,
# which a limit near log2 of their rows would leave over the budget. The C's loop bound is the
# depth the tables reach (ENMPC_SEARCH_DEPTH_MAX), not this.
TREE_DEPTH_LIMIT = 64
# A region goes to each side of a search-tree plane it extends beyond by more than this (units
# of 1/Q, above the numerical error of its vertices).
TREE_MARGIN = 1e-3
# Flash the tables of one road's law may take (a brake-ECU-class MCU has 2-8 MB; all roads' laws
# together at most 4 MiB): the budget the synthesis tolerances are chosen for.
TABLE_BUDGET_BYTES = 1 << 20
# The worst case of one evaluation a law's tables may have: k-d tree nodes (from the entry grid's
# cell) plus half-planes (OperationCount.depth_max + rows_worst).
WORST_CASE_BUDGET = 250
GRID_CELLS = 1024  # layer 1 entry grid: at most this many cells (one byte each below 256 nodes)
GRID_PAD = float(np.finfo(np.float64).max)  # pads an axis's grid lines: no finite x is beyond it


FLOPS_PER_NODE = 1  # a k-d tree node: one comparison
# a region row: 5 int64 multiplies, 4 adds, the orientation, 1 comparison (a search-tree test,
# 4 multiplies, 3 adds and 1 comparison in double, is counted the same)
FLOPS_PER_ROW = 11
FLOPS_LAW = 44  # 4 x (4 multiplies + 4 adds) + 4 saturation comparisons + xi (4 + 4)


@dataclass(frozen=True)
class OperationCount:
    """Worst-case work of one evaluation, from the table structure.

    The entry grid costs a fixed count (one comparison per grid line, the cell index); the k-d
    descent from the cell's node visits at most ``depth_max`` nodes; in a partition searched
    sequentially at most the sum of its regions' rows are evaluated (every region tested in full,
    the match found in the last one), in a partition with a search tree the largest over its
    leaves of the leaf's depth plus all rows of its candidates; then one affine law.
    """

    depth_max: int  # k-d tree nodes visited on the longest path from an entry-grid cell's node
    rows_worst: int  # half-planes evaluated in the worst partition (search-tree tests included)
    rows_per_region_max: int
    regions_per_partition_max: int
    candidates_max: int  # regions searched in the worst partition or search-tree leaf
    flops_worst: int  # arithmetic operations of the whole evaluation, at most (layer 0 included)
    zero_move_flops: int = 0  # of which layer 0 (0: the law has none)

    def to_json(self) -> dict[str, int]:
        return asdict(self)


@dataclass(frozen=True)
class PackedLaw:
    """The firmware's tables (numpy arrays of the stored types) and their evaluation."""

    law_hash: str
    box_lo: np.ndarray  # (4,) float64
    box_hi: np.ndarray
    half_lo: np.ndarray  # explored half
    sym_axis: int  # -1: no symmetry
    negate: tuple[int, ...]
    swap: tuple[int, ...]
    u_lo: np.ndarray  # (4,) float64
    u_hi: np.ndarray
    # layer 1: entry grid and k-d tree
    grid_line: np.ndarray  # (4, lines) float64: per axis, ascending, padded with GRID_PAD
    grid_stride: np.ndarray  # (4,): cell = sum stride_a * (lines of axis a that x is beyond)
    grid_node: np.ndarray  # (cells,): the node the descent starts from
    tree_axis: np.ndarray  # int
    tree_split: np.ndarray  # float64
    tree_left: np.ndarray
    tree_right: np.ndarray
    tree_leaf: np.ndarray
    # partitions
    part_c: np.ndarray  # (P, 4) float32: box centre
    part_s: np.ndarray  # (P, 4) float32: 1 / half-width
    part_region_start: np.ndarray  # (P + 1,)
    # regions
    region_row_start: np.ndarray  # (R + 1,) into row_ref
    row_ref: np.ndarray  # (face << 1) | negate
    region_urow: np.ndarray  # (R, 4): the region's output rows, (e - urow_exp_min) << urow_bits | row
    region_source: np.ndarray  # (R,) the region's index in its partition in the artifact (not stored)
    face: np.ndarray  # (H, 5) int16: A (4), B
    urow: np.ndarray  # (K, 5) int16: q (4), q_g
    urow_bits: int  # bits of the row index in a region_urow entry
    urow_exp_min: int
    urow_pow2: np.ndarray  # 2^e for e = urow_exp_min, urow_exp_min + 1, ... (float64, exact)
    # layer 2 search trees
    part_tree_root: np.ndarray  # (P,) global node index, -1: sequential search
    tree_face: np.ndarray  # face tested per node: sum A_i xi_i <= 4 B goes left
    tree_lo: np.ndarray  # child node (global index), or ~leaf if < 0
    tree_hi: np.ndarray
    leaf_start: np.ndarray  # (leaves + 1,) into leaf_step
    # candidate regions (index inside the partition), ascending per leaf, as steps: a leaf's k-th
    # candidate is the sum of its first k + 1 steps
    leaf_step: np.ndarray
    ops: OperationCount
    search_depth: int  # search-tree node tests on the longest path (0: no tree)
    urow_raised: int  # distinct output rows stored at urow_exp_min, above their own exponent (not stored)
    zero_move: dict[str, float] | None = None  # layer 0 constants (generated as defines, not tables)

    # ------------------------------------------------------------------ sizes
    def tables(self) -> dict[str, np.ndarray]:
        """Every stored table by name (the C arrays ``enmpc_<name>``)."""
        return {
            name: getattr(self, name)
            for name in (
                "grid_line",
                "grid_stride",
                "grid_node",
                "tree_axis",
                "tree_split",
                "tree_left",
                "tree_right",
                "tree_leaf",
                "part_c",
                "part_s",
                "part_region_start",
                "region_row_start",
                "row_ref",
                "region_urow",
                "face",
                "urow",
                "urow_pow2",
                "part_tree_root",
                "tree_face",
                "tree_lo",
                "tree_hi",
                "leaf_start",
                "leaf_step",
            )
        }

    @property
    def table_bytes(self) -> int:
        """Bytes of the law's tables as stored (box, limits and swap included)."""
        fixed = 4 * NP * 8 + 2 * NU * 8 + NU  # box, half-box (lo, hi), u limits, swap
        return fixed + sum(int(a.nbytes) for a in self.tables().values())

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, x: npt.ArrayLike) -> artifact.Evaluation:
        """One point; see :meth:`evaluate_batch`."""
        u, part, reg, flags = self.evaluate_batch(np.asarray(x, dtype=float).reshape(1, NP))
        return artifact.Evaluation(
            None if np.isnan(u[0, 0]) else u[0], int(part[0]), int(reg[0]), int(flags[0])
        )

    def evaluate_batch(
        self, x: np.ndarray, *, saturate: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """u (NaN rows: no output), partition, region (in its partition), flags, for every row of x.

        The arithmetic is the C evaluator's: integer region tests on the same quantised point,
        doubles summed left to right elsewhere, the same tolerances.
        ``saturate=False`` returns the affine law's value before saturation (what the C's layer 3
        judges); the flags are the same either way.
        """
        x = np.array(x, dtype=float).reshape(-1, NP)
        n = len(x)
        u = np.full((n, NU), np.nan)
        part = np.full(n, -1, dtype=np.int64)
        reg = np.full(n, -1, dtype=np.int64)
        flags = np.zeros(n, dtype=np.int64)
        finite, xs, clamped, mirrored = self.explored(x)
        flags[~finite] = abi.FLAG_NAN_INPUT
        flags[clamped] |= abi.FLAG_CLAMPED
        zm = np.zeros(n, dtype=bool)
        bounds = np.full((n, NU), np.inf)
        if self.zero_move is not None:
            for i in np.flatnonzero(finite):
                bounds[i] = zero.wheel_bounds(x[i], self.zero_move)
                zm[i] = zero.answers(tuple(bounds[i]), self.zero_move)
            u[zm] = 0.0
            flags[zm] |= abi.FLAG_ZERO_MOVE
        mirrored = mirrored & ~zm
        flags[mirrored] |= abi.FLAG_MIRRORED
        idx = np.flatnonzero(finite & ~zm)
        part[idx] = self._locate(xs[idx])
        for p in np.unique(part[idx]):
            sel = idx[part[idx] == p]
            xi = (xs[sel] - self.part_c[p].astype(float)) * self.part_s[p].astype(float)
            reg[sel] = self._region(int(p), xi)
            ok = sel[reg[sel] >= 0]
            if ok.size:
                first = int(self.part_region_start[p])
                u[ok] = self._affine(first + reg[ok], xi[reg[sel] >= 0])
        flags[finite & ~zm & (reg < 0)] |= abi.FLAG_NO_REGION
        m = mirrored & (reg >= 0)
        u[m] = u[m][:, list(self.swap)]
        found = reg >= 0
        limited = found & np.any(u < -bounds, axis=1)
        u[found] = np.maximum(u[found], -bounds[found])
        flags[limited] |= abi.FLAG_ZERO_BOUND
        has = ~np.isnan(u[:, 0])
        sat = np.clip(u[has], self.u_lo, self.u_hi)
        flags[np.flatnonzero(has)[np.any(sat != u[has], axis=1)]] |= abi.FLAG_SATURATED
        if saturate:
            u[has] = sat
        return u, part, reg, flags

    def nodes_visited(self, x: np.ndarray) -> np.ndarray:
        """k-d tree nodes the C's descent visits (the leaf included) for each row of x (finite)."""
        finite, xs, _, _ = self.explored(np.array(x, dtype=float).reshape(-1, NP))
        if not finite.all():
            raise ValueError("nodes_visited needs finite points")
        return self._descend(xs)[1]

    def explored(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(finite rows, x clamped to the box and mapped to the explored half, clamped rows,
        mirrored rows)."""
        finite = np.all(np.isfinite(x), axis=1)
        xs = np.clip(np.where(finite[:, None], x, 0.0), self.box_lo, self.box_hi)
        clamped = finite & np.any(xs != x, axis=1)
        if self.sym_axis >= 0:
            mirrored = finite & (xs[:, self.sym_axis] < 0.0)
        else:
            mirrored = np.zeros(len(x), bool)
        for i in self.negate:
            xs[mirrored, i] = -xs[mirrored, i]
        return finite, xs, clamped, mirrored

    def _locate(self, xs: np.ndarray) -> np.ndarray:
        return self._descend(xs)[0]

    def _descend(self, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(partition, nodes visited) per point: entry grid, then the k-d tree from the cell's node."""
        beyond = xs[:, :, None] > self.grid_line[None, :, :]  # (points, axis, line)
        cell = beyond.sum(axis=2) @ self.grid_stride.astype(np.int64)
        node = self.grid_node[cell].astype(np.int64)
        visited = np.ones(len(xs), dtype=np.int64)
        for _ in range(self.ops.depth_max):
            axis = self.tree_axis[node].astype(np.int64)
            inner = axis >= 0
            if not inner.any():
                break
            k = np.flatnonzero(inner)
            go_left = xs[k, axis[k]] <= self.tree_split[node[k]]
            node[k] = np.where(go_left, self.tree_left[node[k]], self.tree_right[node[k]])
            visited[k] += 1
        return self.tree_leaf[node].astype(np.int64), visited

    def _outside(self, refs: np.ndarray, xq: np.ndarray) -> np.ndarray:
        """(points, refs): is each quantised point outside each (possibly negated) face, slack included."""
        f = self.face[refs >> 1].astype(np.int64)
        d = xq @ f[:, :NP].T + f[:, NP] * FACE_B_Q
        neg = (refs & 1).astype(bool)
        outside: np.ndarray = np.where(neg, -d, d) > FACE_TOL_Q
        return outside

    def _holds(self, p: int, xi: np.ndarray) -> np.ndarray:
        """(points, regions of p): does each region hold each point."""
        xq = np.clip(xi * XI_SCALE, -XI_Q_LIMIT, XI_Q_LIMIT).astype(np.int64)  # truncates toward 0
        r0, r1 = int(self.part_region_start[p]), int(self.part_region_start[p + 1])
        starts = self.region_row_start[r0 : r1 + 1].astype(np.int64)
        refs = self.row_ref[starts[0] : starts[-1]].astype(np.int64)
        if refs.size == 0:
            return np.ones((len(xi), r1 - r0), dtype=bool)
        outside = self._outside(refs, xq)
        counts = np.add.reduceat(outside, np.minimum(starts[:-1] - starts[0], refs.size - 1), axis=1)
        counts[:, starts[1:] == starts[:-1]] = 0  # a region without rows holds everywhere
        holds: np.ndarray = counts == 0
        return holds

    def _region(self, p: int, xi: np.ndarray) -> np.ndarray:
        holds = self._holds(p, xi)
        root = int(self.part_tree_root[p])
        if root >= 0:
            leaf = self._tree_leaf(root, xi)
            allowed = np.zeros_like(holds)
            for lf in np.unique(leaf):
                steps = self.leaf_step[self.leaf_start[lf] : self.leaf_start[lf + 1]]
                cand = np.cumsum(steps, dtype=np.int64)
                allowed[np.ix_(leaf == lf, cand)] = True
            holds &= allowed
        first = np.argmax(holds, axis=1)
        return np.where(holds.any(axis=1), first, -1)

    def _tree_leaf(self, root: int, xi: np.ndarray) -> np.ndarray:
        node = np.full(len(xi), root, dtype=np.int64)
        leaf = np.full(len(xi), -1, dtype=np.int64)
        for _ in range(self.search_depth):
            k = np.flatnonzero(leaf < 0)
            if k.size == 0:
                break
            f = self.face[self.tree_face[node[k]].astype(np.int64)].astype(float)
            lo = _dot(f, xi[k]) <= 4.0 * f[:, 4]
            nxt = np.where(lo, self.tree_lo[node[k]], self.tree_hi[node[k]]).astype(np.int64)
            done = nxt < 0
            leaf[k[done]] = ~nxt[done]
            node[k[~done]] = nxt[~done]
        return leaf

    def _affine(self, regions: np.ndarray, xi: np.ndarray) -> np.ndarray:
        refs = self.region_urow[regions].astype(np.int64)  # (n, 4)
        q = self.urow[refs & ((1 << self.urow_bits) - 1)].astype(float)  # (n, 4, 5)
        u: np.ndarray = (_dot(q, xi[:, None, :]) + q[..., 4]) * self.urow_pow2[refs >> self.urow_bits]
        return u


def _dot(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """sum c_i x_i over the first four entries of the last axis, left to right (as the C sums)."""
    s: np.ndarray = (
        (c[..., 0] * x[..., 0] + c[..., 1] * x[..., 1]) + c[..., 2] * x[..., 2]
    ) + c[..., 3] * x[..., 3]
    return s


# ---------------------------------------------------------------------- packing


def pack(law: artifact.Law, *, search: str = DEFAULT_SEARCH, tree_rows: int = TREE_ROWS) -> PackedLaw:
    """The firmware tables for ``law`` (deterministic: same law, same tables)."""
    if search not in SEARCH_MODES:
        raise ValueError(f"search must be one of {list(SEARCH_MODES)}, got {search!r}")
    if tree_rows < 0:
        raise ValueError(f"tree_rows must be >= 0, got {tree_rows}")
    sym = law.symmetry
    half_lo = np.array(law.explored_lo)
    part_c = np.zeros((len(law.partitions), NP), dtype=np.float32)
    part_s = np.zeros((len(law.partitions), NP), dtype=np.float32)
    faces: list[np.ndarray] = []  # canonical int rows, before merging
    refs: list[int] = []  # (raw face << 1) | negate
    face_part: list[int] = []
    region_row_start, part_region_start = [0], [0]
    raw_urows: list[np.ndarray] = []  # each region's output rows (f, g) in xi, before storage
    region_source: list[int] = []
    for p, part in enumerate(law.partitions):
        lo, hi = np.array(part.lo), np.array(part.hi)
        part_c[p] = (0.5 * (lo + hi)).astype(np.float32)
        part_s[p] = (2.0 / (hi - lo)).astype(np.float32)
        c, s = part_c[p].astype(float), part_s[p].astype(float)
        for k in _by_volume(part):
            reg = part.regions[k]
            region_source.append(k)
            rows_xi = []
            for a, b in zip(reg.A, reg.b, strict=True):
                an, bn = a / s, b - a @ c  # a . x <= b  <=>  an . xi <= bn
                scale = np.max(np.abs(an))
                if scale == 0.0:
                    continue
                an, bn = an / scale, bn / scale
                if bn >= np.sum(np.abs(an)):
                    continue  # holds on the whole box: redundant
                rows_xi.append((an, bn))
            for an, bn in rows_xi:
                lead = int(np.argmax(np.abs(an) >= 1.0 - 1e-12))
                neg = an[lead] < 0.0
                sign = -1.0 if neg else 1.0
                faces.append(np.r_[np.rint(sign * an * Q), np.rint(sign * bn * Q / 4.0)].astype(np.int64))
                face_part.append(p)
                refs.append(((len(faces) - 1) << 1) | int(neg))
            region_row_start.append(len(refs))
            raw_urows.extend(np.r_[reg.F[j] / s, reg.F[j] @ c + reg.g[j]] for j in range(NU))
        part_region_start.append(len(raw_urows) // NU)

    face_of, face_table = _merge_faces(faces, face_part)
    row_ref = np.array([(int(face_of[r >> 1]) << 1) | (r & 1) for r in refs], dtype=np.int64)

    # layer 2 search trees where the sequential search is long
    n_part = len(law.partitions)
    part_tree_root = np.full(n_part, -1, dtype=np.int64)
    trees = _TreeTable()
    rows_worst = cands_max = 0
    for p in range(n_part):
        r0, r1 = part_region_start[p], part_region_start[p + 1]
        region_rows = [row_ref[region_row_start[r] : region_row_start[r + 1]] for r in range(r0, r1)]
        seq = sum(len(r) for r in region_rows)
        found = None
        if search == "tree" and seq > tree_rows:
            found = trees.build(region_rows, face_table, tree_rows)
        if found is None:
            rows_worst, cands_max = max(rows_worst, seq), max(cands_max, r1 - r0)
        else:
            part_tree_root[p] = found[0]
            rows_worst, cands_max = max(rows_worst, found[1]), max(cands_max, found[2])

    urows = _OutputRows(raw_urows)
    region_urow = urows.refs.reshape(-1, NU)
    grid = _EntryGrid(law.tree, GRID_CELLS)
    zm_flops = 0 if law.zero_move is None else zero.flops(int(law.zero_move["np_steps"]))
    ops = OperationCount(
        depth_max=grid.depth_max,
        rows_worst=rows_worst,
        rows_per_region_max=max(
            region_row_start[r + 1] - region_row_start[r] for r in range(len(region_source))
        ),
        regions_per_partition_max=max(len(p.regions) for p in law.partitions),
        candidates_max=cands_max,
        flops_worst=grid.line.size
        + 2 * NP
        + grid.depth_max * FLOPS_PER_NODE
        + rows_worst * FLOPS_PER_ROW
        + FLOPS_LAW
        + zm_flops,
        zero_move_flops=zm_flops,
    )
    return PackedLaw(
        law_hash=law.law_hash,
        box_lo=np.array(law.box_lo),
        box_hi=np.array(law.box_hi),
        half_lo=half_lo,
        sym_axis=sym.axis,
        negate=tuple(sym.negate),
        swap=tuple(sym.swap),
        u_lo=np.array(law.u_lo),
        u_hi=np.array(law.u_hi),
        grid_line=grid.line,
        grid_stride=_smallest(grid.stride),
        grid_node=_smallest(grid.node),
        tree_axis=_smallest(grid.axis),
        tree_split=grid.split,
        tree_left=_smallest(grid.left),
        tree_right=_smallest(grid.right),
        tree_leaf=_smallest(grid.leaf),
        part_c=part_c,
        part_s=part_s,
        part_region_start=_smallest(part_region_start),
        region_row_start=_smallest(region_row_start),
        row_ref=_smallest(row_ref),
        region_urow=_smallest(region_urow),
        region_source=np.array(region_source, dtype=np.int64),
        face=face_table.astype(np.int16),
        urow=urows.q,
        urow_bits=urows.bits,
        urow_exp_min=urows.exp_min,
        urow_pow2=np.ldexp(1.0, np.arange(urows.exp_min, urows.exp_max + 1)),
        part_tree_root=_smallest(part_tree_root),
        tree_face=_smallest(trees.face or [0]),
        tree_lo=_smallest(trees.lo or [-1]),
        tree_hi=_smallest(trees.hi or [-1]),
        leaf_start=_smallest(trees.leaf_start),
        leaf_step=_smallest(trees.steps() or [0]),
        ops=ops,
        search_depth=trees.depth,
        urow_raised=urows.raised,
        zero_move=None if law.zero_move is None else dict(law.zero_move),
    )


class _EntryGrid:
    """Layer 1 as stored: the entry grid over the k-d tree, and the nodes reachable from it.

    Lines: per axis, the distinct splits of the tree's nodes above depth ``D``, for the largest
    ``D`` with at most ``max_cells`` cells. A cell (open below, closed above on each axis, as the
    tree's ``x <= split`` test) starts at the deepest node containing it: the descent from the
    root would pass exactly the nodes above it, on the side of each that the cell is on. The
    nodes kept are those reachable from a cell's node, renumbered in their order (children still
    after their parent).
    """

    def __init__(self, t: artifact.Tree, max_cells: int) -> None:
        axis, split = np.array(t.axis), np.array(t.split, dtype=float)
        left, right = np.array(t.left), np.array(t.right)
        depth = np.zeros(len(axis), dtype=np.int64)
        for node in np.flatnonzero(axis >= 0):  # children have larger indices than their parent
            depth[left[node]] = depth[right[node]] = depth[node] + 1
        lines = [np.zeros(0)] * NP
        for d in range(1, int(depth.max()) + 1):
            more = [np.unique(split[(axis == a) & (depth < d)]) for a in range(NP)]
            if math.prod(len(v) + 1 for v in more) > max_cells:
                break
            lines = more
        dims = [len(v) + 1 for v in lines]
        width = max(1, max(len(v) for v in lines))
        self.line = np.full((NP, width), GRID_PAD)
        for a, v in enumerate(lines):
            self.line[a, : len(v)] = v
        self.stride = np.array([math.prod(dims[a + 1 :]) for a in range(NP)], dtype=np.int64)
        edges = [np.r_[-np.inf, v, np.inf] for v in lines]
        start = np.zeros(math.prod(dims), dtype=np.int64)
        for cell in range(len(start)):
            idx = [(cell // int(self.stride[a])) % dims[a] for a in range(NP)]
            n = 0
            while axis[n] >= 0:
                a = axis[n]
                if edges[a][idx[a] + 1] <= split[n]:
                    n = left[n]
                elif edges[a][idx[a]] >= split[n]:
                    n = right[n]
                else:
                    break
            start[cell] = n
        keep = np.zeros(len(axis), dtype=bool)
        keep[start] = True
        for i in range(len(axis)):  # a kept node keeps its children
            if keep[i] and axis[i] >= 0:
                keep[left[i]] = keep[right[i]] = True
        new = np.cumsum(keep) - 1
        below = np.zeros(len(axis), dtype=np.int64)  # nodes on the longest path down from a node
        for i in range(len(axis) - 1, -1, -1):
            below[i] = 1 + (max(below[left[i]], below[right[i]]) if axis[i] >= 0 else 0)
        self.node = new[start]
        self.depth_max = int(below[start].max())
        inner = axis[keep] >= 0
        self.axis = axis[keep]
        self.split = np.where(inner, split[keep], 0.0)
        self.left = np.where(inner, new[left[keep]], -1)
        self.right = np.where(inner, new[right[keep]], -1)
        self.leaf = np.array(t.leaf)[keep]


def _by_volume(part: artifact.Partition) -> list[int]:
    """The partition's regions, largest first (ties: artifact order).

    The sequential search returns the first region that holds x; the regions tile the box, so the
    order changes the answer only in the slack bands along shared faces, and the work: a point
    is most likely in a large region, which is then found after the fewest rejected rows.
    """
    lo, hi = np.array(part.lo), np.array(part.hi)
    vol = []
    for reg in part.regions:
        v = _region_vertices(reg.A, reg.b, lo, hi)
        try:
            vol.append(ConvexHull((v - lo) / (hi - lo)).volume if v is not None else 0.0)
        except (QhullError, ValueError):
            vol.append(0.0)
    return sorted(range(len(vol)), key=lambda k: (-vol[k], k))


def _smallest(values: npt.ArrayLike) -> np.ndarray:
    """An integer array in the smallest type that holds the values (unsigned when none is negative)."""
    a = np.asarray(values, dtype=np.int64)
    lo, hi = (int(a.min()), int(a.max())) if a.size else (0, 0)
    for t in (np.uint8, np.uint16, np.uint32) if lo >= 0 else (np.int8, np.int16, np.int32):
        info = np.iinfo(t)
        if info.min <= lo and hi <= info.max:
            return a.astype(t)
    raise ValueError(f"index range [{lo}, {hi}] does not fit 32 bits")


class _OutputRows:
    """The distinct stored output rows and each raw row's 16-bit reference (see the module doc)."""

    def __init__(self, raw: list[np.ndarray]) -> None:
        nominal = [self._exponent(c) for c in raw]  # None: a zero row
        n_distinct = len({self._key(c, e) for c, e in zip(raw, nominal, strict=True)})
        self.bits = max(1, (n_distinct - 1).bit_length())
        if self.bits > 15:
            raise ValueError(f"{n_distinct} distinct output rows: a 16-bit reference holds 32,768")
        used = [e for e in nominal if e is not None] or [0]
        self.exp_max = max(used)
        self.exp_min = max(min(used), self.exp_max - (1 << (16 - self.bits)) + 1)
        index: dict[tuple[int, ...], int] = {}
        rows: list[tuple[int, ...]] = []
        refs = []
        raised: set[int] = set()
        for c, e0 in zip(raw, nominal, strict=True):
            e = self.exp_min if e0 is None else max(e0, self.exp_min)
            key = self._key(c, None if e0 is None else e)
            if key not in index:
                index[key] = len(rows)
                rows.append(key)
            if e0 is not None and e0 < self.exp_min:
                raised.add(index[key])
            refs.append(((e - self.exp_min) << self.bits) | index[key])
        self.q = np.array(rows, dtype=np.int16).reshape(-1, NP + 1)
        self.refs = np.array(refs, dtype=np.int64)
        self.raised = len(raised)  # distinct rows stored above their own exponent

    @staticmethod
    def _exponent(c: np.ndarray) -> int | None:
        """The exponent that gives the row's largest coefficient 15 bits (None: a zero row)."""
        if np.sum(np.abs(c)) < ZERO_N:
            return None
        e = math.frexp(float(np.max(np.abs(c))))[1] - 15  # max |c| / 2^e in [2^14, 2^15)
        return e + 1 if np.any(np.abs(np.rint(np.ldexp(c, -e))) > Q) else e

    @staticmethod
    def _key(c: np.ndarray, e: int | None) -> tuple[int, ...]:
        """The int16 mantissas of row ``c`` at exponent ``e`` (None, a zero row: all zero)."""
        if e is None:
            return (0,) * (NP + 1)
        return tuple(int(v) for v in np.rint(np.ldexp(c, -e)))


def _merge_faces(faces: list[np.ndarray], face_part: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Merge faces of one partition whose rows differ by <= MERGE_TOL; (raw -> stored, table)."""
    if not faces:
        return np.zeros(0, dtype=np.int64), np.zeros((1, NP + 1), dtype=np.int64)
    rows = np.array(faces, dtype=np.int64)
    part = np.array(face_part, dtype=np.int64)
    # the partition index as a far-away sixth coordinate keeps partitions apart
    pts = np.hstack([rows, (part * (4 * Q + 10 * MERGE_TOL))[:, None]]).astype(float)
    pairs = cKDTree(pts).query_pairs(r=MERGE_TOL, p=np.inf, output_type="ndarray")
    n = len(rows)
    graph = (
        coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) else None
    )
    if graph is None:
        labels = np.arange(n)
    else:
        _, labels = connected_components(graph, directed=False)
    # stored order: first appearance; each merged face is the first member's row
    first: dict[int, int] = {}
    table: list[np.ndarray] = []
    face_of = np.zeros(n, dtype=np.int64)
    for i in range(n):
        lab = int(labels[i])
        if lab not in first:
            first[lab] = len(table)
            table.append(rows[i])
        face_of[i] = first[lab]
    return face_of, np.array(table, dtype=np.int64)


def _region_vertices(A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
    """Vertices of {x in [lo, hi] : A x <= b}, or None if it has no interior (or qhull fails).

    Computed in the unit box (x = lo + (hi - lo) t) so that qhull's tolerances fit every axis.
    """
    w = hi - lo
    eye = np.eye(NP)
    h_mat = np.vstack([A * w, eye, -eye]) if len(b) else np.vstack([eye, -eye])
    h_vec = (
        np.concatenate([b - A @ lo, np.ones(NP), np.zeros(NP)])
        if len(b)
        else np.r_[np.ones(NP), np.zeros(NP)]
    )
    norm = np.linalg.norm(h_mat, axis=1)
    keep = norm > 0.0
    h_mat, h_vec = h_mat[keep] / norm[keep, None], h_vec[keep] / norm[keep]
    cheb = linprog(
        np.r_[np.zeros(NP), -1.0],
        A_ub=np.hstack([h_mat, np.ones((len(h_vec), 1))]),
        b_ub=h_vec,
        bounds=[(None, None)] * NP + [(0.0, None)],
        method="highs",
    )
    if cheb.status != 0 or cheb.x[-1] < 1e-9:
        return None
    try:
        hs = HalfspaceIntersection(np.hstack([h_mat, -h_vec[:, None]]), cheb.x[:NP])
    except (QhullError, ValueError):
        return None
    vertices: np.ndarray = lo + w * hs.intersections
    return vertices


class _TreeTable:
    """The search trees of all partitions, concatenated (children after their parent)."""

    def __init__(self) -> None:
        self.face: list[int] = []
        self.lo: list[int] = []
        self.hi: list[int] = []
        self.leaf_start = [0]
        self.cand: list[int] = []
        self.depth = 0

    def steps(self) -> list[int]:
        """The leaves' candidates as steps from the previous one (the first from 0)."""
        out: list[int] = []
        for a, b in zip(self.leaf_start[:-1], self.leaf_start[1:], strict=True):
            out.extend(np.diff(self.cand[a:b], prepend=0).tolist())
        return out

    def build(
        self, region_rows: list[np.ndarray], face_table: np.ndarray, budget: int
    ) -> tuple[int, int, int] | None:
        """Add one partition's tree: (root node, worst-case rows, most candidates), or None (and
        nothing added) when it would not beat the sequential search.

        A leaf is split while its tests plus its candidates' rows exceed ``budget`` (0: until no face
        divides it) and it is less than ``TREE_DEPTH_LIMIT`` deep. A node tests a stored face without
        slack (``sum A_i xi_i <= 4 B`` goes to ``lo``); a region goes to each side it extends into by
        more than ``TREE_MARGIN``, judged by the vertices of the region as stored (rounded, merged
        faces; a region whose vertices cannot be computed goes to both). A point inside a stored
        region reaches a leaf that lists it, or one whose region across the tested face holds it (it
        is then within ``TREE_MARGIN`` of that face); only a point in a sliver that rounding opened
        between stored regions (where faces that met in one edge no longer do, a few 1e-4 of a
        half-width wide) can reach a leaf without a region that holds it, and gets no output (the
        previous control).
        """
        n = len(region_rows)
        nrows = np.array([len(r) for r in region_rows], dtype=np.int64)
        seq_worst = int(nrows.sum())
        faces = sorted({int(ref) >> 1 for refs in region_rows for ref in refs})
        if n < 2 or not faces:
            return None
        planes = face_table[faces].astype(float)
        lo_side = np.ones((len(faces), n), dtype=bool)
        hi_side = np.ones((len(faces), n), dtype=bool)
        one = np.ones(NP)
        for r, refs in enumerate(region_rows):
            rows = face_table[refs >> 1].astype(float) * np.where(refs & 1, -1.0, 1.0)[:, None]
            xi = _region_vertices(rows[:, :NP], 4.0 * rows[:, NP], -one, one)
            if xi is None:
                continue
            vals = xi @ planes[:, :NP].T - 4.0 * planes[:, NP]  # (V, faces), units of 1/Q
            below, above = vals.min(axis=0) < -TREE_MARGIN, vals.max(axis=0) > TREE_MARGIN
            flat = ~below & ~above  # in the plane: both sides
            lo_side[:, r] = below | flat
            hi_side[:, r] = above | flat
        face_l: list[int] = []
        lo_l: list[int] = []
        hi_l: list[int] = []
        leaves: list[list[int]] = []
        worst = depth_max = 0
        stack = [(np.arange(n), 0, -1, 0)]  # candidates, depth, parent, side (0 lo, 1 hi)
        while stack:
            cand, depth, parent, side = stack.pop()
            total = int(nrows[cand].sum())
            best = None
            if len(cand) > 1 and depth + total > budget and depth < TREE_DEPTH_LIMIT:
                rl = lo_side[:, cand].astype(np.int64) @ nrows[cand]
                rr = hi_side[:, cand].astype(np.int64) @ nrows[cand]
                larger = np.maximum(rl, rr)
                score = np.where(larger < total, larger + TREE_SHARE_WEIGHT * (rl + rr), np.inf)
                k = int(np.argmin(score))
                if np.isfinite(score[k]):
                    best = k
            if best is None:
                ref = ~len(leaves)
                leaves.append(sorted(int(r) for r in cand))
                worst = max(worst, depth + total)
                depth_max = max(depth_max, depth)
            else:
                ref = len(face_l)
                face_l.append(faces[best])
                lo_l.append(0)
                hi_l.append(0)
                stack.append((cand[hi_side[best, cand]], depth + 1, ref, 1))
                stack.append((cand[lo_side[best, cand]], depth + 1, ref, 0))
            if parent >= 0:
                (lo_l if side == 0 else hi_l)[parent] = ref
        if worst >= seq_worst:
            return None
        node0, leaf0 = len(self.face), len(self.leaf_start) - 1

        def glob(ref: int) -> int:
            return ref + node0 if ref >= 0 else ~(~ref + leaf0)

        self.face.extend(face_l)
        self.lo.extend(glob(v) for v in lo_l)
        self.hi.extend(glob(v) for v in hi_l)
        for leaf in leaves:
            self.cand.extend(leaf)
            self.leaf_start.append(len(self.cand))
        self.depth = max(self.depth, depth_max)
        return node0, worst, max(len(leaf) for leaf in leaves)
