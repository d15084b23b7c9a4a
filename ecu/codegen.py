"""C export of the explicit law: ``firmware_c/generated/enmpc_law_data.{c,h}`` from a law artifact.

The generated files are a pure function of the artifact and the storage type
(no dates, no absolute paths), so they are committed and a test checks that they
are up to date. The evaluator in ``firmware_c/src`` only ever indexes these
tables within the bounds written here, so the artifact is checked structurally
before anything is emitted: a malformed tree or an index out of range is refused
with a message naming the key, never turned into C that could read out of bounds.

Layout (all tables ``const``; indices in the smallest integer type that fits):

- tree: ``axis`` (-1 = leaf), ``split`` (storage type), ``left``/``right``/``leaf``;
- partitions: ``part_region_start[P + 1]`` into the region arrays;
- regions: ``region_row_start[R + 1]`` into ``row_ref``, ``region_law[R]``;
- half-planes, deduplicated: ``hp[H][5]`` (a, b; one cache line per row); a region's row is the
  reference ``(h << 1) | negate``, so a face two neighbouring regions share with
  opposite orientation is stored once (only bit-identical rows are merged);
- affine laws, deduplicated: ``law_rows[L][4]`` index the output rows ``urow[K][5]``
  (f, g with u_i = f.x + g), themselves deduplicated across laws;
- layer 2 search trees (``--search auto``, per partition where the worst case beats the
  sequential search): ``part_bst_root[P]`` (-1: sequential), nodes ``bst_hp`` / ``bst_left`` /
  ``bst_right`` (child < 0 is ``~leaf``), leaves ``bst_leaf_start`` into ``bst_cand`` (see
  :class:`_Bst`).

Worst-case operation count: the k-d tree descent visits at most ``depth_max`` nodes
(one comparison each); in a partition searched sequentially at most the sum of its
regions' rows are evaluated (every region rejected only at its last row, the match
found in the last one); in a partition with a search tree, the tree's depth plus all
rows of the largest leaf's candidates; then one affine law (16 multiply-adds + 4 adds).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ecu.explicit import artifact

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_LAW = Path(__file__).resolve().parent / "explicit" / "law.json"
DEFAULT_OUT = REPO_ROOT / "firmware_c" / "generated"
REGENERATE = "brakehil codegen  (or: python -m ecu.codegen)"
N_PARAMS = 4
N_OUTPUTS = 4
CONTROLLER_KEYS = artifact.CONTROLLER_KEYS  # the artifact format owns the list
STORAGE_BYTES = {"float": 4, "double": 8}
# Layer 2 per partition: "auto" builds a search tree where its worst case beats the sequential
# search; "sequential" never does.
SEARCH_MODES = ("auto", "sequential")
FLOPS_PER_NODE = 1  # one comparison
FLOPS_PER_ROW = 8  # 4 multiplies, 3 adds, 1 comparison
FLOPS_LAW = 36  # 4 x (4 multiplies + 4 adds) + 4 saturation comparisons


class CodegenError(ValueError):
    """The law artifact cannot be exported; the message names the file and the key."""


@dataclass(frozen=True)
class OperationCount:
    """Worst-case work of one evaluation, from the table structure."""

    depth_max: int  # tree nodes visited on the longest root-to-leaf path
    rows_worst: int  # half-planes evaluated in the worst partition
    rows_per_region_max: int
    regions_per_partition_max: int
    flops_worst: int

    def to_json(self) -> dict[str, int]:
        return asdict(self)


@dataclass(frozen=True)
class GeneratedLaw:
    """The two generated files and what they contain."""

    law_hash: str
    header: str
    source: str
    ops: OperationCount
    n_nodes: int
    n_partitions: int
    n_regions: int
    n_halfplanes: int
    n_row_refs: int
    n_laws: int
    table_bytes: int  # as stored, for the chosen storage type
    storage: str

    def to_json(self) -> dict[str, object]:
        return {
            "law_hash": self.law_hash,
            "storage": self.storage,
            "nodes": self.n_nodes,
            "partitions": self.n_partitions,
            "regions": self.n_regions,
            "halfplanes": self.n_halfplanes,
            "row_refs": self.n_row_refs,
            "laws": self.n_laws,
            "table_bytes": self.table_bytes,
            "ops": self.ops.to_json(),
        }

    def write(self, out_dir: Path) -> list[Path]:
        """Write the files (only those whose content changed, so make does not rebuild needlessly)."""
        out_dir.mkdir(parents=True, exist_ok=True)
        written = []
        for name, text in (("enmpc_law_data.h", self.header), ("enmpc_law_data.c", self.source)):
            path = out_dir / name
            if not path.exists() or path.read_text() != text:
                path.write_text(text)
                written.append(path)
        return written

    def is_current(self, out_dir: Path) -> bool:
        """True when the files in ``out_dir`` equal what this law generates."""
        files = (("enmpc_law_data.h", self.header), ("enmpc_law_data.c", self.source))
        return all((out_dir / n).exists() and (out_dir / n).read_text() == t for n, t in files)


def law_mapping(law: artifact.Law) -> dict:
    """The artifact as a plain mapping, ``law_hash`` included."""
    obj = law.to_mapping()
    obj["law_hash"] = law.law_hash
    return obj


# --------------------------------------------------------------------------- validation


class _Checker:
    """Structural checks with messages that name the file and the key path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, reason: str) -> CodegenError:
        return CodegenError(f"{self.source}: {key}: {reason}")

    def get(self, obj: dict, key: str, path: str) -> object:
        if not isinstance(obj, dict) or key not in obj:
            raise self.fail(f"{path}{key}", "missing")
        return obj[key]

    def floats(self, value: object, n: int | None, key: str) -> list[float]:
        if not isinstance(value, list) or (n is not None and len(value) != n):
            raise self.fail(key, f"expected a list of {n if n is not None else 'N'} numbers")
        out = []
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise self.fail(f"{key}[{i}]", f"expected a finite number, got {v!r}")
            out.append(float(v))
        return out

    def ints(self, value: object, n: int | None, key: str) -> list[int]:
        if not isinstance(value, list) or (n is not None and len(value) != n):
            raise self.fail(key, f"expected a list of {n if n is not None else 'N'} integers")
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, int):
                raise self.fail(f"{key}[{i}]", f"expected an integer, got {v!r}")
        return list(value)


def _check_tree(c: _Checker, tree: dict, n_partitions: int) -> tuple[dict[str, list], int]:
    cols = {k: c.get(tree, k, "tree.") for k in ("axis", "split", "left", "right", "leaf")}
    n = len(cols["axis"]) if isinstance(cols["axis"], list) else 0
    if n == 0:
        raise c.fail("tree.axis", "the tree has no nodes")
    t = {k: c.ints(cols[k], n, f"tree.{k}") for k in ("axis", "left", "right", "leaf")}
    t["split"] = c.floats(cols["split"], n, "tree.split")
    depth = [0] * n
    depth[0] = 1
    leaves_seen: set[int] = set()
    for i in range(n):
        if depth[i] == 0:
            raise c.fail(f"tree node {i}", "not reachable from the root")
        axis, left, right, leaf = t["axis"][i], t["left"][i], t["right"][i], t["leaf"][i]
        if axis == -1:
            if left != -1 or right != -1:
                raise c.fail(f"tree node {i}", "a leaf must have left = right = -1")
            if not 0 <= leaf < n_partitions:
                raise c.fail(f"tree.leaf[{i}]", f"partition index {leaf} outside [0, {n_partitions})")
            if leaf in leaves_seen:
                raise c.fail(f"tree.leaf[{i}]", f"partition {leaf} is the leaf of two nodes")
            leaves_seen.add(leaf)
        elif 0 <= axis < N_PARAMS:
            if leaf != -1:
                raise c.fail(f"tree.leaf[{i}]", "an inner node must have leaf = -1")
            for side, child in (("left", left), ("right", right)):
                if not i < child < n:
                    raise c.fail(f"tree.{side}[{i}]", f"child {child} must be in ({i}, {n})")
                if depth[child] != 0:
                    raise c.fail(f"tree.{side}[{i}]", f"node {child} has two parents")
                depth[child] = depth[i] + 1
        else:
            raise c.fail(f"tree.axis[{i}]", f"axis {axis} is neither -1 nor in [0, {N_PARAMS})")
    if len(leaves_seen) != n_partitions:
        missing = sorted(set(range(n_partitions)) - leaves_seen)[:5]
        raise c.fail("tree.leaf", f"partitions {missing} are not leaves of the tree")
    return t, max(depth)


def _check_law(c: _Checker, law: dict) -> None:
    if law.get("format") != "brakehil-explicit-law" or law.get("version") != 1:
        raise c.fail("format/version", "expected format 'brakehil-explicit-law', version 1")
    for key, n in (("params", N_PARAMS), ("outputs", N_OUTPUTS)):
        value = c.get(law, key, "")
        if not isinstance(value, list) or len(value) != n:
            raise c.fail(key, f"expected {n} names")


# --------------------------------------------------------------------------- C emission


def _int_type(values: list[int]) -> str:
    lo, hi = min(values, default=0), max(values, default=0)
    if lo < 0:
        for bits in (8, 16, 32):
            if -(2 ** (bits - 1)) <= lo and hi < 2 ** (bits - 1):
                return f"int{bits}_t"
    else:
        for bits in (8, 16, 32):
            if hi < 2**bits:
                return f"uint{bits}_t"
    raise CodegenError(f"index {hi} does not fit 32 bits")


def _int_size(ctype: str) -> int:
    return int(re.sub(r"\D", "", ctype)) // 8


def _lit(x: float) -> str:
    """C literal of a double that round-trips (Python's repr is the shortest exact form)."""
    text = repr(float(x))
    if "e" not in text and "." not in text:
        text += ".0"
    return text


def _rows(items: list[str], per_line: int, indent: str = "    ") -> str:
    lines = [", ".join(items[i : i + per_line]) for i in range(0, len(items), per_line)]
    return ",\n".join(indent + line for line in lines) if lines else indent + "0"


def _ident(name: str) -> str:
    return name.upper()


def u_tolerance(law: dict) -> float:
    """Layer 3 feasibility slack (N): ``tolerances.u_feas_n`` if the artifact sets it, else 1 % of the
    widest control range. An mp-QP law satisfies u_lo <= u <= u_hi up to solver noise, so a law value
    beyond this band means the evaluation is not trustworthy (seed Section 4.2, third layer)."""
    tol = law.get("tolerances", {}).get("u_feas_n")
    if tol is not None:
        return float(tol)
    return 0.01 * max(hi - lo for lo, hi in zip(law["u_lo"], law["u_hi"], strict=True))


BST_DEPTH_LIMIT = 24  # a partition's search tree is never deeper (fixed loop bound in the C)
BST_TOL = 1e-9  # a region is on a side of a hyperplane if it extends beyond it by more than this


def _region_vertices(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
    """Vertices of {x in [lo, hi] : a x <= b}, or None if it has no interior (or qhull fails).

    Computed in the unit box (x = lo + (hi - lo) s) so that the speed axis, ~100 times wider
    than the others, does not skew the Chebyshev centre or qhull's tolerances.
    """
    from scipy.optimize import linprog
    from scipy.spatial import HalfspaceIntersection, QhullError

    w = hi - lo
    eye = np.eye(N_PARAMS)
    h_mat = np.vstack([a * w, eye, -eye]) if len(b) else np.vstack([eye, -eye])
    h_vec = (
        np.concatenate([b - a @ lo, np.ones(N_PARAMS), np.zeros(N_PARAMS)])
        if len(b)
        else np.concatenate([np.ones(N_PARAMS), np.zeros(N_PARAMS)])
    )
    norm = np.linalg.norm(h_mat, axis=1)
    keep = norm > 0.0
    h_mat, h_vec = h_mat[keep] / norm[keep, None], h_vec[keep] / norm[keep]
    cheb = linprog(
        np.r_[np.zeros(N_PARAMS), -1.0],
        A_ub=np.hstack([h_mat, np.ones((len(h_vec), 1))]),
        b_ub=h_vec,
        bounds=[(None, None)] * N_PARAMS + [(0.0, None)],
        method="highs",
    )
    if cheb.status != 0 or cheb.x[-1] < 1e-9:
        return None
    try:
        hs = HalfspaceIntersection(np.hstack([h_mat, -h_vec[:, None]]), cheb.x[:N_PARAMS])
    except (QhullError, ValueError):
        return None
    return lo + w * hs.intersections


@dataclass(frozen=True)
class _Bst:
    """Binary search tree over one partition's hyperplanes (Tondel, Johansen and Bemporad 2003).

    A node tests one stored half-plane (a x <= b: left); a leaf lists the candidate regions, in
    stored order, that the C then checks row by row. A region goes to each side of a node's
    hyperplane into which it extends (by more than BST_TOL, judged by its vertices; a region
    whose vertices cannot be computed, or that lies in the hyperplane, goes to both). Because the
    regions tile the partition, the leaf that x reaches always holds a region that contains x.
    Off the regions' shared faces that region is unique, so the answer equals the sequential
    search's (and the Python reference's); ON a shared face (a set of measure zero) the tree may
    return the neighbouring region, which contains x as well and whose law agrees there up to the
    synthesis's continuity of the local mp-QP solution.
    """

    hp_ref: list[int]  # per node: (half-plane << 1)
    left: list[int]  # per node: child node (local index) or ~leaf
    right: list[int]
    leaves: list[list[int]]  # per leaf: local region indices, ascending
    worst: int  # half-planes evaluated in the worst case (node tests + candidate rows)
    depth: int  # node tests on the longest path


def _build_bst(
    region_ab: list[tuple[np.ndarray, np.ndarray]],
    region_refs: list[list[int]],
    hp_rows: list[tuple[float, ...]],
    lo: np.ndarray,
    hi: np.ndarray,
) -> _Bst | None:
    """The search tree for one partition, or None when it would not beat the sequential search."""
    n = len(region_ab)
    seq_worst = sum(len(r) for r in region_refs)
    if n < 3:
        return None
    hps = sorted({ref >> 1 for refs in region_refs for ref in refs})
    if not hps:
        return None
    planes = np.array([hp_rows[h] for h in hps])  # (H, 5): a, b
    lo_side = np.ones((len(hps), n), dtype=bool)  # region r reaches a x <= b
    hi_side = np.ones((len(hps), n), dtype=bool)  # region r reaches a x >= b
    for r, (a, b) in enumerate(region_ab):
        verts = _region_vertices(a, b, lo, hi)
        if verts is None:
            continue
        vals = verts @ planes[:, :N_PARAMS].T - planes[:, N_PARAMS]  # (V, H)
        below, above = vals.min(axis=0) < -BST_TOL, vals.max(axis=0) > BST_TOL
        flat = ~below & ~above
        lo_side[:, r] = below | flat
        hi_side[:, r] = above | flat
    rows = np.array([len(r) for r in region_refs])
    hp_ref, left, right, leaves = [], [], [], []
    worst = depth_max = 0
    stack = [(np.arange(n), 0, -1, 0)]  # candidates, depth, parent node, side (0 left, 1 right)
    while stack:
        cand, depth, parent, side = stack.pop()
        best = None
        if len(cand) > 1 and depth < BST_DEPTH_LIMIT:
            nl = lo_side[:, cand].sum(axis=1)
            nr = hi_side[:, cand].sum(axis=1)
            score = np.maximum(nl, nr) * (4 * n) + (nl + nr)
            k = int(np.argmin(score))
            if max(nl[k], nr[k]) < len(cand):
                best = k
        if best is None:
            ref = ~len(leaves)
            leaves.append(sorted(int(r) for r in cand))
            worst = max(worst, depth + int(rows[cand].sum()))
            depth_max = max(depth_max, depth)
        else:
            ref = len(hp_ref)
            hp_ref.append(hps[best] << 1)
            left.append(0)
            right.append(0)
            stack.append((cand[hi_side[best, cand]], depth + 1, ref, 1))
            stack.append((cand[lo_side[best, cand]], depth + 1, ref, 0))
        if parent >= 0:
            (left if side == 0 else right)[parent] = ref
    if worst >= seq_worst:
        return None
    return _Bst(hp_ref, left, right, leaves, worst, depth_max)


def generate(
    law: artifact.Law | dict, *, source: str = "law.json", storage: str = "double", search: str = "auto"
) -> GeneratedLaw:
    """Build the C tables for ``law`` (a validated :class:`artifact.Law`, or its mapping).

    The structural checks below repeat what the C relies on, so that no artifact, however it was
    made, can become tables the evaluator would index out of bounds. Raises CodegenError.
    """
    if isinstance(law, artifact.Law):
        law = law_mapping(law)
    if storage not in STORAGE_BYTES:
        raise CodegenError(f"storage must be one of {sorted(STORAGE_BYTES)}, got {storage!r}")
    if search not in SEARCH_MODES:
        raise CodegenError(f"search must be one of {list(SEARCH_MODES)}, got {search!r}")
    c = _Checker(source)
    _check_law(c, law)
    law_hash = str(c.get(law, "law_hash", ""))
    box_lo = c.floats(c.get(law, "box_lo", ""), N_PARAMS, "box_lo")
    box_hi = c.floats(c.get(law, "box_hi", ""), N_PARAMS, "box_hi")
    for i in range(N_PARAMS):
        if not box_lo[i] < box_hi[i]:
            raise c.fail(f"box_lo[{i}]", f"must be below box_hi[{i}]")
    u_lo = c.floats(c.get(law, "u_lo", ""), N_OUTPUTS, "u_lo")
    u_hi = c.floats(c.get(law, "u_hi", ""), N_OUTPUTS, "u_hi")
    for i in range(N_OUTPUTS):
        if not u_lo[i] <= u_hi[i]:
            raise c.fail(f"u_lo[{i}]", f"must not exceed u_hi[{i}]")

    sym = law.get("symmetry")
    half_lo, half_hi = list(box_lo), list(box_hi)
    if sym is None:
        sym_axis, negate_mask, swap = -1, 0, list(range(N_OUTPUTS))
    else:
        sym_axis = c.get(sym, "axis", "symmetry.")
        negate = c.ints(c.get(sym, "negate", "symmetry."), None, "symmetry.negate")
        swap = c.ints(c.get(sym, "swap", "symmetry."), N_OUTPUTS, "symmetry.swap")
        if sorted(swap) != list(range(N_OUTPUTS)):
            raise c.fail("symmetry.swap", "must be a permutation of 0..3")
        if any(not 0 <= i < N_PARAMS for i in negate) or sym_axis not in negate:
            raise c.fail("symmetry", "negate must hold parameter indices including axis")
        for i in negate:
            if box_lo[i] != -box_hi[i]:
                raise c.fail(f"box_lo[{i}]", "the box must be symmetric in every negated component")
        negate_mask = sum(1 << i for i in set(negate))
        half_lo[sym_axis] = 0.0

    partitions = c.get(law, "partitions", "")
    if not isinstance(partitions, list) or not partitions:
        raise c.fail("partitions", "expected a non-empty list")
    tree, depth_max = _check_tree(c, c.get(law, "tree", ""), len(partitions))

    ctrl = c.get(law, "controller", "")
    if not isinstance(ctrl, dict) or set(ctrl) != set(CONTROLLER_KEYS):
        got = set(ctrl) if isinstance(ctrl, dict) else set()
        raise c.fail(
            "controller",
            f"expected exactly {list(CONTROLLER_KEYS)}; missing {sorted(set(CONTROLLER_KEYS) - got)}, "
            f"unknown {sorted(got - set(CONTROLLER_KEYS))}",
        )
    ctrl_values = {k: c.floats([ctrl[k]], 1, f"controller.{k}")[0] for k in CONTROLLER_KEYS}

    # Deduplicate half-planes (up to orientation) and laws: exact matches only.
    hp_index: dict[tuple[float, ...], int] = {}
    hp_rows: list[tuple[float, ...]] = []
    law_index: dict[tuple[float, ...], int] = {}
    law_rows: list[tuple[float, ...]] = []
    part_region_start = [0]
    region_row_start = [0]
    row_refs: list[int] = []
    region_law: list[int] = []
    rows_worst = rows_per_region_max = regions_per_partition_max = 0
    part_seq_rows: list[int] = []
    part_ab: list[list[tuple[np.ndarray, np.ndarray]]] = []
    part_refs: list[list[list[int]]] = []
    part_box: list[tuple[np.ndarray, np.ndarray]] = []
    for p, part in enumerate(partitions):
        regions = c.get(part, "regions", f"partitions[{p}].")
        if not isinstance(regions, list) or not regions:
            raise c.fail(f"partitions[{p}].regions", "expected a non-empty list")
        part_box.append(
            (
                np.array(c.floats(c.get(part, "lo", f"partitions[{p}]."), N_PARAMS, f"partitions[{p}].lo")),
                np.array(c.floats(c.get(part, "hi", f"partitions[{p}]."), N_PARAMS, f"partitions[{p}].hi")),
            )
        )
        part_ab.append([])
        part_refs.append([])
        part_rows = 0
        for r, reg in enumerate(regions):
            key = f"partitions[{p}].regions[{r}]"
            a = c.get(reg, "A", f"{key}.")
            b = c.floats(c.get(reg, "b", f"{key}."), None, f"{key}.b")
            if not isinstance(a, list) or len(a) != len(b):
                raise c.fail(f"{key}.A", "expected one row of 4 numbers per entry of b")
            for k, row in enumerate(a):
                coeffs = (*tuple(c.floats(row, N_PARAMS, f"{key}.A[{k}]")), b[k])
                neg = tuple(-v for v in coeffs)
                if coeffs in hp_index:
                    row_refs.append(hp_index[coeffs] << 1)
                elif neg in hp_index:
                    row_refs.append((hp_index[neg] << 1) | 1)
                else:
                    hp_index[coeffs] = len(hp_rows)
                    hp_rows.append(coeffs)
                    row_refs.append(hp_index[coeffs] << 1)
            f = c.get(reg, "F", f"{key}.")
            if not isinstance(f, list) or len(f) != N_OUTPUTS:
                raise c.fail(f"{key}.F", "expected 4 rows of 4 numbers")
            flat = [v for i, row in enumerate(f) for v in c.floats(row, N_PARAMS, f"{key}.F[{i}]")]
            lkey = tuple(flat + c.floats(c.get(reg, "g", f"{key}."), N_OUTPUTS, f"{key}.g"))
            if lkey not in law_index:
                law_index[lkey] = len(law_rows)
                law_rows.append(lkey)
            region_law.append(law_index[lkey])
            part_ab[-1].append((np.array(a, dtype=float).reshape(len(b), N_PARAMS), np.array(b, dtype=float)))
            part_refs[-1].append(row_refs[region_row_start[-1] :])
            region_row_start.append(len(row_refs))
            part_rows += len(a)
            rows_per_region_max = max(rows_per_region_max, len(a))
        part_region_start.append(len(region_law))
        part_seq_rows.append(part_rows)
        regions_per_partition_max = max(regions_per_partition_max, len(regions))

    # Layer 2 search trees, concatenated; child >= 0: node, child < 0: ~leaf (global indices).
    part_bst_root: list[int] = []
    bst_hp: list[int] = []
    bst_left: list[int] = []
    bst_right: list[int] = []
    bst_leaf_start = [0]
    bst_cand: list[int] = []
    bst_depth = bst_cands_max = 0
    for p in range(len(partitions)):
        bst = None
        if search == "auto":
            bst = _build_bst(part_ab[p], part_refs[p], hp_rows, *part_box[p])
        if bst is None:
            part_bst_root.append(-1)
            rows_worst = max(rows_worst, part_seq_rows[p])
            continue
        node0, leaf0 = len(bst_hp), len(bst_leaf_start) - 1
        part_bst_root.append(node0)

        def glob(ref: int, node0: int = node0, leaf0: int = leaf0) -> int:
            return ref + node0 if ref >= 0 else ~(~ref + leaf0)

        bst_hp.extend(bst.hp_ref)
        bst_left.extend(glob(v) for v in bst.left)
        bst_right.extend(glob(v) for v in bst.right)
        for leaf in bst.leaves:
            bst_cand.extend(part_region_start[p] + r for r in leaf)
            bst_leaf_start.append(len(bst_cand))
            bst_cands_max = max(bst_cands_max, len(leaf))
        bst_depth = max(bst_depth, bst.depth)
        rows_worst = max(rows_worst, bst.worst)

    ops = OperationCount(
        depth_max=depth_max,
        rows_worst=rows_worst,
        rows_per_region_max=rows_per_region_max,
        regions_per_partition_max=regions_per_partition_max,
        flops_worst=depth_max * FLOPS_PER_NODE + rows_worst * FLOPS_PER_ROW + FLOPS_LAW,
    )
    n_nodes, n_part, n_reg = len(tree["axis"]), len(partitions), len(region_law)
    n_hp, n_laws = len(hp_rows), len(law_rows)
    # Output rows (f_i, g_i) deduplicated across laws: a wheel that does not brake (u_i = 0) or
    # brakes fully (u_i = u_lo) has the same row in many regions.
    urow_index: dict[tuple[float, ...], int] = {}
    urows: list[tuple[float, ...]] = []
    law_row_idx: list[list[int]] = []
    for lw in law_rows:
        idx = []
        for i in range(N_OUTPUTS):
            row = (*lw[i * N_PARAMS : (i + 1) * N_PARAMS], lw[N_PARAMS * N_OUTPUTS + i])
            if row not in urow_index:
                urow_index[row] = len(urows)
                urows.append(row)
            idx.append(urow_index[row])
        law_row_idx.append(idx)
    # Guard the C's bounds: at least one entry per table (C forbids empty arrays).
    hp_rows = hp_rows or [(0.0,) * (N_PARAMS + 1)]
    row_refs_c = row_refs or [0]
    n_bst_nodes, n_bst_leaves, n_trees = (
        len(bst_hp),
        len(bst_leaf_start) - 1,
        sum(r >= 0 for r in part_bst_root),
    )
    bst_hp_c, bst_left_c, bst_right_c = bst_hp or [0], bst_left or [-1], bst_right or [-1]
    bst_cand_c = bst_cand or [0]

    types = {
        "axis": _int_type(tree["axis"]),
        "child": _int_type(tree["left"] + tree["right"]),
        "leaf": _int_type(tree["leaf"]),
        "region": _int_type(part_region_start),
        "row": _int_type(region_row_start),
        "ref": _int_type(row_refs_c),
        "law": _int_type(region_law),
        "urow": _int_type([k for idx in law_row_idx for k in idx]),
        "bst_root": _int_type(part_bst_root),
        "bst_child": _int_type(bst_left_c + bst_right_c),
        "bst_hp": _int_type(bst_hp_c),
        "bst_leaf": _int_type(bst_leaf_start),
        "bst_cand": _int_type(bst_cand_c),
    }
    s = STORAGE_BYTES[storage]
    table_bytes = (
        n_nodes * (_int_size(types["axis"]) + s + 2 * _int_size(types["child"]) + _int_size(types["leaf"]))
        + len(part_region_start) * _int_size(types["region"])
        + len(region_row_start) * _int_size(types["row"])
        + len(row_refs_c) * _int_size(types["ref"])
        + n_reg * _int_size(types["law"])
        + len(hp_rows) * (N_PARAMS + 1) * s
        + n_laws * N_OUTPUTS * _int_size(types["urow"])
        + len(urows) * (N_PARAMS + 1) * s
        + 4 * N_PARAMS * 8
        + 2 * N_OUTPUTS * 8
        + N_OUTPUTS  # box, half-box, u limits, swap
        + len(part_bst_root) * _int_size(types["bst_root"])
        + len(bst_hp_c) * (_int_size(types["bst_hp"]) + 2 * _int_size(types["bst_child"]))
        + len(bst_leaf_start) * _int_size(types["bst_leaf"])
        + len(bst_cand_c) * _int_size(types["bst_cand"])
    )

    stats_comment = (
        f" *   nodes {n_nodes}, partitions {n_part}, regions {n_reg}, half-planes {n_hp} distinct\n"
        f" *   ({len(row_refs)} row references), affine laws {n_laws} distinct "
        f"({len(urows)} distinct output rows)\n"
        f" *   layer 2: search tree in {n_trees} partitions ({n_bst_nodes} nodes, {n_bst_leaves} leaves), "
        f"sequential in {n_part - n_trees}\n"
        f" * Worst-case operation count of one evaluation:\n"
        f" *   tree nodes visited     <= {ops.depth_max}\n"
        f" *   half-planes evaluated  <= {ops.rows_worst} "
        f"(<= {ops.rows_per_region_max} per region, <= {ops.regions_per_partition_max} regions)\n"
        f" *   floating-point ops     <= {ops.flops_worst}\n"
        f" * Table bytes as stored ({storage} storage): {table_bytes}\n"
    )
    banner = (
        "/*\n"
        f" * GENERATED by ecu/codegen.py from the explicit law {law_hash} -- do not edit.\n"
        f" * Regenerate: {REGENERATE}\n"
        f" * Law artifact config_hash: {law.get('config_hash', '')}\n" + stats_comment + " */\n"
    )

    h = [banner, "#ifndef ENMPC_LAW_DATA_H\n#define ENMPC_LAW_DATA_H\n\n#include <stdint.h>\n\n"]
    h.append(
        f'/** Hash of the law artifact these tables come from. */\n#define ENMPC_LAW_HASH "{law_hash}"\n\n'
    )
    h.append(
        "/* Storage type of the tables (the evaluator computes in double). Override with\n"
        " * -DENMPC_STORAGE_FLOAT or -DENMPC_STORAGE_DOUBLE. */\n"
        "#if !defined(ENMPC_STORAGE_FLOAT) && !defined(ENMPC_STORAGE_DOUBLE)\n"
        f"#define ENMPC_STORAGE_{storage.upper()}\n#endif\n"
        "#if defined(ENMPC_STORAGE_FLOAT)\ntypedef float enmpc_store_t;\n#else\n"
        "typedef double enmpc_store_t;\n#endif\n\n"
    )
    defines = [
        ("N_PARAMS", f"{N_PARAMS}u"),
        ("N_OUTPUTS", f"{N_OUTPUTS}u"),
        ("N_NODES", f"{n_nodes}u"),
        ("N_PARTITIONS", f"{n_part}u"),
        ("N_REGIONS", f"{n_reg}u"),
        ("N_HALFPLANES", f"{len(hp_rows)}u"),
        ("N_ROW_REFS", f"{len(row_refs_c)}u"),
        ("N_LAWS", f"{n_laws}u"),
        ("N_UROWS", f"{len(urows)}u"),
        ("DEPTH_MAX", f"{ops.depth_max}u"),
        ("ROWS_WORST", f"{ops.rows_worst}u"),
        ("ROWS_PER_REGION_MAX", f"{ops.rows_per_region_max}u"),
        ("REGIONS_PER_PARTITION_MAX", f"{ops.regions_per_partition_max}u"),
        ("FLOPS_WORST", f"{ops.flops_worst}u"),
        ("SYM_AXIS", f"{sym_axis}"),
        ("SYM_NEGATE_MASK", f"0x{negate_mask:02X}u"),
        ("U_TOL_N", _lit(u_tolerance(law))),
        ("N_BST_NODES", f"{len(bst_hp_c)}u"),
        ("N_BST_LEAVES", f"{len(bst_leaf_start) - 1}u"),
        ("N_BST_CANDS", f"{len(bst_cand_c)}u"),
        ("BST_DEPTH_MAX", f"{bst_depth + 1}u"),
        ("BST_CANDS_MAX", f"{max(bst_cands_max, 1)}u"),
    ]
    h.append("/* Sizes and worst-case operation counts. */\n")
    h.extend(f"#define ENMPC_{name} ({value})\n" for name, value in defines)
    h.append('\n/* Controller constants (from the artifact\'s "controller" block, SI). */\n')
    h.extend(f"#define ENMPC_CTRL_{_ident(k)} ({_lit(ctrl_values[k])})\n" for k in CONTROLLER_KEYS)
    h.append("\n")
    decls = [
        (types["axis"], "enmpc_tree_axis", "[ENMPC_N_NODES]", "split axis per node, -1 for a leaf"),
        ("enmpc_store_t", "enmpc_tree_split", "[ENMPC_N_NODES]", "go left if x[axis] <= split"),
        (types["child"], "enmpc_tree_left", "[ENMPC_N_NODES]", "left child, -1 for a leaf"),
        (types["child"], "enmpc_tree_right", "[ENMPC_N_NODES]", "right child, -1 for a leaf"),
        (types["leaf"], "enmpc_tree_leaf", "[ENMPC_N_NODES]", "partition of a leaf, -1 for inner nodes"),
        (types["region"], "enmpc_part_region_start", "[ENMPC_N_PARTITIONS + 1u]", "first region"),
        (types["row"], "enmpc_region_row_start", "[ENMPC_N_REGIONS + 1u]", "first row reference"),
        (types["ref"], "enmpc_row_ref", "[ENMPC_N_ROW_REFS]", "(half-plane << 1) | negate"),
        (types["law"], "enmpc_region_law", "[ENMPC_N_REGIONS]", "affine law of each region"),
        (
            "enmpc_store_t",
            "enmpc_hp",
            "[ENMPC_N_HALFPLANES][ENMPC_N_PARAMS + 1u]",
            "half-planes a.x <= b: a, b",
        ),
        (types["urow"], "enmpc_law_rows", "[ENMPC_N_LAWS][ENMPC_N_OUTPUTS]", "output rows of each law"),
        (
            "enmpc_store_t",
            "enmpc_urow",
            "[ENMPC_N_UROWS][ENMPC_N_PARAMS + 1u]",
            "output rows u_i = f.x + g: f, g",
        ),
        ("double", "enmpc_box_lo", "[ENMPC_N_PARAMS]", "full parameter box"),
        ("double", "enmpc_box_hi", "[ENMPC_N_PARAMS]", "full parameter box"),
        ("double", "enmpc_half_lo", "[ENMPC_N_PARAMS]", "explored half of the box"),
        ("double", "enmpc_half_hi", "[ENMPC_N_PARAMS]", "explored half of the box"),
        ("double", "enmpc_u_lo", "[ENMPC_N_OUTPUTS]", "physical control limits (N)"),
        ("double", "enmpc_u_hi", "[ENMPC_N_OUTPUTS]", "physical control limits (N)"),
        ("uint8_t", "enmpc_sym_swap", "[ENMPC_N_OUTPUTS]", "u = u'[swap] in the mirrored half"),
        (
            types["bst_root"],
            "enmpc_part_bst_root",
            "[ENMPC_N_PARTITIONS]",
            "search tree root, -1: sequential",
        ),
        (types["bst_hp"], "enmpc_bst_hp", "[ENMPC_N_BST_NODES]", "tested half-plane: a.x <= b goes left"),
        (types["bst_child"], "enmpc_bst_left", "[ENMPC_N_BST_NODES]", "child node, or ~leaf if < 0"),
        (types["bst_child"], "enmpc_bst_right", "[ENMPC_N_BST_NODES]", "child node, or ~leaf if < 0"),
        (types["bst_leaf"], "enmpc_bst_leaf_start", "[ENMPC_N_BST_LEAVES + 1u]", "first candidate of a leaf"),
        (types["bst_cand"], "enmpc_bst_cand", "[ENMPC_N_BST_CANDS]", "candidate regions (global index)"),
        ("uint32_t", "enmpc_table_bytes", "", "bytes of all tables above, as compiled"),
    ]
    h.append("/* The tables (defined in enmpc_law_data.c). */\n")
    h.extend(f"extern const {t} {n}{d}; /**< {doc} */\n" for t, n, d, doc in decls)
    h.append("\n#endif /* ENMPC_LAW_DATA_H */\n")

    def arr(ctype: str, name: str, dims: str, items: list[str], per_line: int) -> str:
        return f"const {ctype} {name}{dims} = {{\n{_rows(items, per_line)}\n}};\n\n"

    def nested(ctype: str, name: str, dims: str, rows: list[list[str]]) -> str:
        body = ",\n".join("    {" + ", ".join(r) + "}" for r in rows)
        return f"const {ctype} {name}{dims} = {{\n{body}\n}};\n\n"

    src = [banner, '#include "enmpc_law_data.h"\n\n']
    src.append(arr(types["axis"], "enmpc_tree_axis", "[ENMPC_N_NODES]", [str(v) for v in tree["axis"]], 16))
    src.append(
        arr("enmpc_store_t", "enmpc_tree_split", "[ENMPC_N_NODES]", [_lit(v) for v in tree["split"]], 4)
    )
    src.append(arr(types["child"], "enmpc_tree_left", "[ENMPC_N_NODES]", [str(v) for v in tree["left"]], 16))
    src.append(
        arr(types["child"], "enmpc_tree_right", "[ENMPC_N_NODES]", [str(v) for v in tree["right"]], 16)
    )
    src.append(arr(types["leaf"], "enmpc_tree_leaf", "[ENMPC_N_NODES]", [str(v) for v in tree["leaf"]], 16))
    src.append(
        arr(
            types["region"],
            "enmpc_part_region_start",
            "[ENMPC_N_PARTITIONS + 1u]",
            [f"{v}u" for v in part_region_start],
            12,
        )
    )
    src.append(
        arr(
            types["row"],
            "enmpc_region_row_start",
            "[ENMPC_N_REGIONS + 1u]",
            [f"{v}u" for v in region_row_start],
            12,
        )
    )
    src.append(arr(types["ref"], "enmpc_row_ref", "[ENMPC_N_ROW_REFS]", [f"{v}u" for v in row_refs_c], 12))
    src.append(arr(types["law"], "enmpc_region_law", "[ENMPC_N_REGIONS]", [f"{v}u" for v in region_law], 12))
    src.append(
        nested(
            "enmpc_store_t",
            "enmpc_hp",
            "[ENMPC_N_HALFPLANES][ENMPC_N_PARAMS + 1u]",
            [[_lit(v) for v in row] for row in hp_rows],
        )
    )
    src.append(
        nested(
            types["urow"],
            "enmpc_law_rows",
            "[ENMPC_N_LAWS][ENMPC_N_OUTPUTS]",
            [[f"{k}u" for k in idx] for idx in law_row_idx],
        )
    )
    src.append(
        nested(
            "enmpc_store_t",
            "enmpc_urow",
            "[ENMPC_N_UROWS][ENMPC_N_PARAMS + 1u]",
            [[_lit(v) for v in row] for row in urows],
        )
    )
    for name, values in (
        ("enmpc_box_lo", box_lo),
        ("enmpc_box_hi", box_hi),
        ("enmpc_half_lo", half_lo),
        ("enmpc_half_hi", half_hi),
    ):
        src.append(arr("double", name, "[ENMPC_N_PARAMS]", [_lit(v) for v in values], 4))
    src.append(arr("double", "enmpc_u_lo", "[ENMPC_N_OUTPUTS]", [_lit(v) for v in u_lo], 4))
    src.append(arr("double", "enmpc_u_hi", "[ENMPC_N_OUTPUTS]", [_lit(v) for v in u_hi], 4))
    src.append(arr("uint8_t", "enmpc_sym_swap", "[ENMPC_N_OUTPUTS]", [f"{v}u" for v in swap], 4))
    src.append(
        arr(
            types["bst_root"],
            "enmpc_part_bst_root",
            "[ENMPC_N_PARTITIONS]",
            [str(v) for v in part_bst_root],
            16,
        )
    )
    src.append(arr(types["bst_hp"], "enmpc_bst_hp", "[ENMPC_N_BST_NODES]", [f"{v}u" for v in bst_hp_c], 12))
    src.append(
        arr(types["bst_child"], "enmpc_bst_left", "[ENMPC_N_BST_NODES]", [str(v) for v in bst_left_c], 12)
    )
    src.append(
        arr(types["bst_child"], "enmpc_bst_right", "[ENMPC_N_BST_NODES]", [str(v) for v in bst_right_c], 12)
    )
    src.append(
        arr(
            types["bst_leaf"],
            "enmpc_bst_leaf_start",
            "[ENMPC_N_BST_LEAVES + 1u]",
            [f"{v}u" for v in bst_leaf_start],
            12,
        )
    )
    src.append(
        arr(types["bst_cand"], "enmpc_bst_cand", "[ENMPC_N_BST_CANDS]", [f"{v}u" for v in bst_cand_c], 12)
    )
    sizes = " +\n    ".join(f"sizeof({n})" for _, n, d, _ in decls if d)
    src.append(f"const uint32_t enmpc_table_bytes = (uint32_t)(\n    {sizes});\n")

    return GeneratedLaw(
        law_hash=law_hash,
        header="".join(h),
        source="".join(src),
        ops=ops,
        n_nodes=n_nodes,
        n_partitions=n_part,
        n_regions=n_reg,
        n_halfplanes=n_hp,
        n_row_refs=len(row_refs),
        n_laws=n_laws,
        table_bytes=table_bytes,
        storage=storage,
    )


def generate_file(law_path: Path, *, storage: str = "double", search: str = "auto") -> GeneratedLaw:
    """Load (and validate) the artifact at ``law_path`` and export it."""
    try:
        law = artifact.load(law_path)
    except artifact.LawError as exc:
        raise CodegenError(str(exc)) from None
    return generate(law, source=_display(law_path), storage=storage, search=search)


def _display(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(REPO_ROOT))
    except ValueError:
        return Path(path).name


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``python -m ecu.codegen`` and ``brakehil codegen``."""
    parser.add_argument(
        "--law", type=Path, default=DEFAULT_LAW, help="law artifact (default: ecu/explicit/law.json)"
    )
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help="output directory (default: firmware_c/generated)"
    )
    parser.add_argument(
        "--storage",
        choices=sorted(STORAGE_BYTES),
        default="double",
        help="default storage type of the tables (default: double)",
    )
    parser.add_argument(
        "--search",
        choices=SEARCH_MODES,
        default="auto",
        help="layer 2: search trees where they beat the sequential search (auto, default) or never",
    )
    parser.add_argument(
        "--check", action="store_true", help="write nothing; exit 1 if the files in --out are not up to date"
    )
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    """Generate (or check) the files; print the summary with the worst-case operation count."""
    gen = generate_file(args.law, storage=args.storage, search=args.search)
    if args.check:
        if not gen.is_current(args.out):
            print(
                f"{_display(args.out)} is out of date for law {gen.law_hash}: run brakehil codegen",
                file=sys.stderr,
            )
            return 1
    else:
        gen.write(args.out)
    if args.json:
        print(json.dumps(gen.to_json(), indent=2, sort_keys=True))
    else:
        o = gen.ops
        print(
            f"law {gen.law_hash}: {gen.n_partitions} partitions, {gen.n_regions} regions, "
            f"{gen.n_halfplanes} half-planes, {gen.n_laws} laws, "
            f"{gen.table_bytes} table bytes ({gen.storage}); "
            f"worst case {o.depth_max} nodes + {o.rows_worst} half-planes ({o.flops_worst} flops)"
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ecu.codegen", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except CodegenError as exc:
        print(f"codegen: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
