"""C export of the explicit law: ``firmware_c/generated/enmpc_law_data.{c,h}`` from a law artifact.

The generated files are a pure function of the artifact and the layer 2 layout
(``--search``, ``--tree-rows``; no dates, no absolute paths), so they are committed and a
test checks that they are up to date. The evaluator in ``firmware_c/src`` only ever indexes these
tables within the bounds written here, so the artifact is checked structurally
before anything is emitted: a malformed tree or an index out of range is refused
with a message naming the key, never turned into C that could read out of bounds.

The tables are those of :mod:`ecu.explicit.packed` (16-bit, in partition-normalised
coordinates; read its docstring), written as ``const`` C arrays named ``enmpc_<table>``, each
integer table in the smallest type that holds it. By default (``--search tree``) a partition
whose sequential search would evaluate more than ``--tree-rows`` half-planes gets a layer 2
search tree split to that budget; ``--search sequential`` gives the smallest tables.

Worst-case operation count: the k-d tree descent, from the node of x's cell in the entry
grid (a fixed count of comparisons, one per grid line), visits at most ``depth_max`` nodes
(one comparison each); in a partition searched sequentially at most the sum of its
regions' rows are evaluated (every region tested in full, the match found in the last
one); in a partition with a search tree, the largest over its leaves of the leaf's depth
plus all rows of its candidates; then one affine law (16 multiply-adds + 4 adds).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ecu.explicit import artifact, packed

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_LAW = Path(__file__).resolve().parent / "explicit" / "law.json"
DEFAULT_OUT = REPO_ROOT / "firmware_c" / "generated"
REGENERATE = "brakehil codegen  (or: python -m ecu.codegen)"
N_PARAMS = 4
N_OUTPUTS = 4
CONTROLLER_KEYS = artifact.CONTROLLER_KEYS  # the artifact format owns the list
SEARCH_MODES = packed.SEARCH_MODES
DEFAULT_SEARCH = packed.DEFAULT_SEARCH
FLOPS_PER_NODE = 1  # one comparison
# a region row: 5 int64 multiplies, 4 adds, the orientation, 1 comparison (a search-tree test,
# 4 multiplies, 3 adds and 1 comparison in double, is counted the same)
FLOPS_PER_ROW = 11
FLOPS_LAW = 44  # 4 x (4 multiplies + 4 adds) + 4 saturation comparisons + xi (4 + 4)


class CodegenError(ValueError):
    """The law artifact cannot be exported; the message names the file and the key."""


@dataclass(frozen=True)
class OperationCount:
    """Worst-case work of one evaluation, from the table structure."""

    depth_max: int  # tree nodes visited on the longest path from an entry-grid cell's node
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
    table_bytes: int  # as stored
    search: str

    def to_json(self) -> dict[str, object]:
        return {
            "law_hash": self.law_hash,
            "search": self.search,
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


def _check_tree(c: _Checker, tree: dict, n_partitions: int) -> None:
    """Every node reachable once from the root, children after parents, each partition one leaf."""
    cols = {k: c.get(tree, k, "tree.") for k in ("axis", "split", "left", "right", "leaf")}
    n = len(cols["axis"]) if isinstance(cols["axis"], list) else 0
    if n == 0:
        raise c.fail("tree.axis", "the tree has no nodes")
    t = {k: c.ints(cols[k], n, f"tree.{k}") for k in ("axis", "left", "right", "leaf")}
    t["split"] = c.floats(cols["split"], n, "tree.split")
    reached = [False] * n
    reached[0] = True
    leaves_seen: set[int] = set()
    for i in range(n):
        if not reached[i]:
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
                if reached[child]:
                    raise c.fail(f"tree.{side}[{i}]", f"node {child} has two parents")
                reached[child] = True
        else:
            raise c.fail(f"tree.axis[{i}]", f"axis {axis} is neither -1 nor in [0, {N_PARAMS})")
    if len(leaves_seen) != n_partitions:
        missing = sorted(set(range(n_partitions)) - leaves_seen)[:5]
        raise c.fail("tree.leaf", f"partitions {missing} are not leaves of the tree")


def _check_law(c: _Checker, law: dict) -> None:
    if law.get("format") != "brakehil-explicit-law" or law.get("version") != 1:
        raise c.fail("format/version", "expected format 'brakehil-explicit-law', version 1")
    for key, n in (("params", N_PARAMS), ("outputs", N_OUTPUTS)):
        value = c.get(law, key, "")
        if not isinstance(value, list) or len(value) != n:
            raise c.fail(key, f"expected {n} names")


# --------------------------------------------------------------------------- C emission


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


def generate(
    law: artifact.Law | dict,
    *,
    source: str = "law.json",
    search: str = DEFAULT_SEARCH,
    tree_rows: int = packed.TREE_ROWS,
) -> GeneratedLaw:
    """Build the C tables for ``law`` (a validated :class:`artifact.Law`, or its mapping).

    The structural checks below repeat what the C relies on, so that no artifact, however it was
    made, can become tables the evaluator would index out of bounds. Raises CodegenError.
    """
    law_obj = law if isinstance(law, artifact.Law) else None
    if isinstance(law, artifact.Law):
        law = law_mapping(law)
    if search not in SEARCH_MODES:
        raise CodegenError(f"search must be one of {list(SEARCH_MODES)}, got {search!r}")
    if isinstance(tree_rows, bool) or not isinstance(tree_rows, int) or tree_rows < 0:
        raise CodegenError(f"tree_rows must be an integer >= 0, got {tree_rows!r}")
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
    _check_tree(c, c.get(law, "tree", ""), len(partitions))

    ctrl = c.get(law, "controller", "")
    if not isinstance(ctrl, dict) or set(ctrl) != set(CONTROLLER_KEYS):
        got = set(ctrl) if isinstance(ctrl, dict) else set()
        raise c.fail(
            "controller",
            f"expected exactly {list(CONTROLLER_KEYS)}; missing {sorted(set(CONTROLLER_KEYS) - got)}, "
            f"unknown {sorted(got - set(CONTROLLER_KEYS))}",
        )
    ctrl_values = {k: c.floats([ctrl[k]], 1, f"controller.{k}")[0] for k in CONTROLLER_KEYS}

    # Per region: the rows and laws the packing reads (checked here, with the key, for a mapping).
    for p, part in enumerate(partitions):
        regions = c.get(part, "regions", f"partitions[{p}].")
        if not isinstance(regions, list) or not regions:
            raise c.fail(f"partitions[{p}].regions", "expected a non-empty list")
        for key in ("lo", "hi"):
            c.floats(c.get(part, key, f"partitions[{p}]."), N_PARAMS, f"partitions[{p}].{key}")
        for r, reg in enumerate(regions):
            key = f"partitions[{p}].regions[{r}]"
            a = c.get(reg, "A", f"{key}.")
            b = c.floats(c.get(reg, "b", f"{key}."), None, f"{key}.b")
            if not isinstance(a, list) or len(a) != len(b):
                raise c.fail(f"{key}.A", "expected one row of 4 numbers per entry of b")
            for k, row in enumerate(a):
                c.floats(row, N_PARAMS, f"{key}.A[{k}]")
            f = c.get(reg, "F", f"{key}.")
            if not isinstance(f, list) or len(f) != N_OUTPUTS:
                raise c.fail(f"{key}.F", "expected 4 rows of 4 numbers")
            for i, row in enumerate(f):
                c.floats(row, N_PARAMS, f"{key}.F[{i}]")
            c.floats(c.get(reg, "g", f"{key}."), N_OUTPUTS, f"{key}.g")
    if law_obj is None:
        try:
            law_obj = artifact.from_mapping(law, source)
        except artifact.LawError as exc:
            raise CodegenError(str(exc)) from None
    pk = packed.pack(law_obj, search=search, tree_rows=tree_rows)
    o = pk.ops
    depth_max = o.depth_max
    grid_flops = pk.grid_line.size + 2 * N_PARAMS  # one comparison per line, the cell index
    ops = OperationCount(
        depth_max=depth_max,
        rows_worst=o.rows_worst,
        rows_per_region_max=o.rows_per_region_max,
        regions_per_partition_max=o.regions_per_partition_max,
        flops_worst=grid_flops + depth_max * FLOPS_PER_NODE + o.rows_worst * FLOPS_PER_ROW + FLOPS_LAW,
    )
    n_nodes, n_part, n_reg = len(pk.tree_axis), len(pk.part_c), len(pk.region_urow)
    n_trees = int(np.sum(pk.part_tree_root >= 0))
    n_laws = len({tuple(int(k) for k in row) for row in pk.region_urow})
    n_leaves = len(pk.leaf_start) - 1

    grid_dims = " x ".join(str(int(np.sum(v < packed.GRID_PAD)) + 1) for v in pk.grid_line)
    stats_comment = (
        f" *   entry grid {len(pk.grid_node)} cells ({grid_dims}), "
        f"k-d nodes {n_nodes}, partitions {n_part}, regions {n_reg}, faces {len(pk.face)} distinct\n"
        f" *   ({len(pk.row_ref)} row references), affine laws {n_laws} distinct "
        f"({len(pk.urow)} distinct output rows)\n"
        f" *   layer 2: search tree in {n_trees} partitions ({len(pk.tree_face) if n_trees else 0} nodes, "
        f"{n_leaves} leaves), sequential in {n_part - n_trees}\n"
        f" * Worst-case operation count of one evaluation:\n"
        f" *   tree nodes visited     <= {ops.depth_max} (after the entry grid)\n"
        f" *   half-planes evaluated  <= {ops.rows_worst} "
        f"(<= {ops.rows_per_region_max} per region, <= {ops.regions_per_partition_max} regions)\n"
        f" *   arithmetic ops         <= {ops.flops_worst}\n"
        f" * Table bytes as stored (16-bit faces and laws): {pk.table_bytes}\n"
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
    defines = [
        ("N_PARAMS", f"{N_PARAMS}u"),
        ("N_OUTPUTS", f"{N_OUTPUTS}u"),
        ("GRID_LINES", f"{pk.grid_line.shape[1]}u"),
        ("N_GRID_CELLS", f"{len(pk.grid_node)}u"),
        ("N_NODES", f"{n_nodes}u"),
        ("N_PARTITIONS", f"{n_part}u"),
        ("N_REGIONS", f"{n_reg}u"),
        ("N_FACES", f"{len(pk.face)}u"),
        ("N_ROW_REFS", f"{len(pk.row_ref)}u"),
        ("N_LAWS", f"{n_laws}u"),
        ("N_UROWS", f"{len(pk.urow)}u"),
        ("DEPTH_MAX", f"{ops.depth_max}u"),
        ("ROWS_WORST", f"{ops.rows_worst}u"),
        ("ROWS_PER_REGION_MAX", f"{ops.rows_per_region_max}u"),
        ("REGIONS_PER_PARTITION_MAX", f"{ops.regions_per_partition_max}u"),
        ("FLOPS_WORST", f"{ops.flops_worst}u"),
        ("SYM_AXIS", f"{sym_axis}"),
        ("SYM_NEGATE_MASK", f"0x{negate_mask:02X}u"),
        ("U_TOL_N", _lit(u_tolerance(law))),
        ("XI_SCALE", _lit(packed.XI_SCALE)),
        ("XI_Q_LIMIT", _lit(packed.XI_Q_LIMIT)),
        ("FACE_B_Q", f"{packed.FACE_B_Q}"),
        ("FACE_TOL_Q", f"{packed.FACE_TOL_Q}"),
        ("UROW_BITS", f"{pk.urow_bits}u"),
        ("UROW_INDEX_MASK", f"{(1 << pk.urow_bits) - 1}u"),
        ("UROW_EXP_MIN", f"{pk.urow_exp_min}"),
        ("N_UROW_EXPS", f"{len(pk.urow_pow2)}u"),
        ("N_TREE_NODES", f"{len(pk.tree_face)}u"),
        ("N_LEAVES", f"{n_leaves}u"),
        ("N_LEAF_CANDS", f"{len(pk.leaf_step)}u"),
        ("SEARCH_DEPTH_MAX", f"{max(pk.search_depth, 1)}u"),
        ("LEAF_CANDS_MAX", f"{max(pk.ops.candidates_max, 1)}u"),
    ]
    h.append("/* Sizes and worst-case operation counts. */\n")
    h.extend(f"#define ENMPC_{name} ({value})\n" for name, value in defines)
    h.append('\n/* Controller constants (from the artifact\'s "controller" block, SI). */\n')
    h.extend(f"#define ENMPC_CTRL_{_ident(k)} ({_lit(ctrl_values[k])})\n" for k in CONTROLLER_KEYS)
    h.append("\n")
    t = pk.tables()
    decls = [
        ("grid_line", "[ENMPC_N_PARAMS][ENMPC_GRID_LINES]", "grid lines per axis, ascending; DBL_MAX pads"),
        ("grid_stride", "[ENMPC_N_PARAMS]", "cell = sum stride * (lines x is beyond)"),
        ("grid_node", "[ENMPC_N_GRID_CELLS]", "k-d node the descent starts from"),
        ("tree_axis", "[ENMPC_N_NODES]", "split axis per node, -1 for a leaf"),
        ("tree_split", "[ENMPC_N_NODES]", "go left if x[axis] <= split"),
        ("tree_left", "[ENMPC_N_NODES]", "left child, -1 for a leaf"),
        ("tree_right", "[ENMPC_N_NODES]", "right child, -1 for a leaf"),
        ("tree_leaf", "[ENMPC_N_NODES]", "partition of a leaf, -1 for inner nodes"),
        ("part_c", "[ENMPC_N_PARTITIONS][ENMPC_N_PARAMS]", "partition box centre"),
        ("part_s", "[ENMPC_N_PARTITIONS][ENMPC_N_PARAMS]", "1 / half-width: xi = (x - c) * s"),
        ("part_region_start", "[ENMPC_N_PARTITIONS + 1u]", "first region of each partition"),
        ("region_row_start", "[ENMPC_N_REGIONS + 1u]", "first row reference of each region"),
        ("row_ref", "[ENMPC_N_ROW_REFS]", "(face << 1) | negate"),
        ("region_urow", "[ENMPC_N_REGIONS][ENMPC_N_OUTPUTS]", "output rows: e << ENMPC_UROW_BITS | row"),
        ("face", "[ENMPC_N_FACES][ENMPC_N_PARAMS + 1u]", "faces sum A_i xi_i <= 4 B: A, B"),
        ("urow", "[ENMPC_N_UROWS][ENMPC_N_PARAMS + 1u]", "output rows u = (q . xi + q_g) 2^e: q, q_g"),
        ("urow_pow2", "[ENMPC_N_UROW_EXPS]", "2^(ENMPC_UROW_EXP_MIN + e)"),
        ("part_tree_root", "[ENMPC_N_PARTITIONS]", "search tree root, -1: sequential"),
        ("tree_face", "[ENMPC_N_TREE_NODES]", "face tested: sum A_i xi_i <= 4 B goes to lo"),
        ("tree_lo", "[ENMPC_N_TREE_NODES]", "child node, or ~leaf if < 0"),
        ("tree_hi", "[ENMPC_N_TREE_NODES]", "child node, or ~leaf if < 0"),
        ("leaf_start", "[ENMPC_N_LEAVES + 1u]", "first candidate of each leaf"),
        ("leaf_step", "[ENMPC_N_LEAF_CANDS]", "candidate regions in the partition, as steps from the last"),
    ]
    fixed = [
        ("double", "box_lo", "[ENMPC_N_PARAMS]", "full parameter box", pk.box_lo),
        ("double", "box_hi", "[ENMPC_N_PARAMS]", "full parameter box", pk.box_hi),
        ("double", "half_lo", "[ENMPC_N_PARAMS]", "explored half of the box", half_lo),
        ("double", "half_hi", "[ENMPC_N_PARAMS]", "explored half of the box", half_hi),
        ("double", "u_lo", "[ENMPC_N_OUTPUTS]", "physical control limits (N)", u_lo),
        ("double", "u_hi", "[ENMPC_N_OUTPUTS]", "physical control limits (N)", u_hi),
        ("uint8_t", "sym_swap", "[ENMPC_N_OUTPUTS]", "u = u'[swap] in the mirrored half", swap),
    ]
    h.append("/* The tables (defined in enmpc_law_data.c). */\n")
    h.extend(f"extern const {_ctype(t[n])} enmpc_{n}{d}; /**< {doc} */\n" for n, d, doc in decls)
    h.extend(f"extern const {ct} enmpc_{n}{d}; /**< {doc} */\n" for ct, n, d, doc, _ in fixed)
    h.append("extern const uint32_t enmpc_table_bytes; /**< bytes of all tables above, as compiled */\n")
    h.append("\n#endif /* ENMPC_LAW_DATA_H */\n")

    src = [banner, '#include "enmpc_law_data.h"\n\n']
    for n, d, _ in decls:
        src.append(_array(_ctype(t[n]), f"enmpc_{n}", d, t[n]))
    for ct, n, d, _, values in fixed:
        src.append(
            _array(ct, f"enmpc_{n}", d, np.asarray(values, dtype=float if ct == "double" else np.uint8))
        )
    names = [f"enmpc_{n}" for n, _, _ in decls] + [f"enmpc_{n}" for _, n, _, _, _ in fixed]
    sizes = " +\n    ".join(f"sizeof({n})" for n in names)
    src.append(f"const uint32_t enmpc_table_bytes = (uint32_t)(\n    {sizes});\n")

    return GeneratedLaw(
        law_hash=law_hash,
        header="".join(h),
        source="".join(src),
        ops=ops,
        n_nodes=n_nodes,
        n_partitions=n_part,
        n_regions=n_reg,
        n_halfplanes=len(pk.face),
        n_row_refs=len(pk.row_ref),
        n_laws=n_laws,
        table_bytes=pk.table_bytes,
        search=search,
    )


_CTYPES = {
    np.dtype(np.int8): "int8_t",
    np.dtype(np.uint8): "uint8_t",
    np.dtype(np.int16): "int16_t",
    np.dtype(np.uint16): "uint16_t",
    np.dtype(np.int32): "int32_t",
    np.dtype(np.uint32): "uint32_t",
    np.dtype(np.float32): "float",
    np.dtype(np.float64): "double",
}


def _ctype(a: np.ndarray) -> str:
    return _CTYPES[a.dtype]


def _item(v, ctype: str) -> str:
    if ctype in ("float", "double"):
        return _lit(float(v)) + ("f" if ctype == "float" else "")
    return f"{int(v)}u" if ctype.startswith("u") else str(int(v))


def _array(ctype: str, name: str, dims: str, values: np.ndarray) -> str:
    """One ``const`` C array; 2-D tables one row per line."""
    if values.ndim == 2:
        body = ",\n".join("    {" + ", ".join(_item(v, ctype) for v in row) + "}" for row in values)
    else:
        body = _rows([_item(v, ctype) for v in values], 12 if ctype not in ("float", "double") else 4)
    return f"const {ctype} {name}{dims} = {{\n{body}\n}};\n\n"


def generate_file(
    law_path: Path, *, search: str = DEFAULT_SEARCH, tree_rows: int = packed.TREE_ROWS
) -> GeneratedLaw:
    """Load (and validate) the artifact at ``law_path`` and export it."""
    try:
        law = artifact.load(law_path)
    except artifact.LawError as exc:
        raise CodegenError(str(exc)) from None
    return generate(law, source=_display(law_path), search=search, tree_rows=tree_rows)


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
        "--search",
        choices=SEARCH_MODES,
        default=DEFAULT_SEARCH,
        help="layer 2: search trees in the partitions whose sequential search is longer than "
        "--tree-rows (default), or the sequential search everywhere (the smallest tables)",
    )
    parser.add_argument(
        "--tree-rows",
        type=int,
        default=packed.TREE_ROWS,
        metavar="N",
        help=f"with --search tree: the half-planes (tree tests included) one search may evaluate; "
        f"a larger partition gets a tree, split until each leaf is within N "
        f"(default {packed.TREE_ROWS}; 0: split as far as the faces allow)",
    )
    parser.add_argument(
        "--check", action="store_true", help="write nothing; exit 1 if the files in --out are not up to date"
    )
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    """Generate (or check) the files; print the summary with the worst-case operation count."""
    if args.tree_rows < 0:
        raise CodegenError(f"--tree-rows must be >= 0, got {args.tree_rows}")
    gen = generate_file(args.law, search=args.search, tree_rows=args.tree_rows)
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
            f"{gen.table_bytes} table bytes (search {gen.search}); "
            f"worst case {o.depth_max} nodes + {o.rows_worst} half-planes ({o.flops_worst} arithmetic ops)"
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
