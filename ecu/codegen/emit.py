"""C text of the generated files, from the templates in ``ecu/codegen/templates``.

The templates hold the fixed C text; this module formats what varies: numeric literals that
round-trip exactly, the ``#define`` lists and the arrays (2-D tables one row per line). Output
depends only on its inputs (no dates, no paths), so the generated files can be committed and
compared byte for byte.
"""

from __future__ import annotations

import dataclasses
from functools import cache
from importlib import resources
from string import Template

import numpy as np

from ecu import firmware_abi as abi
from ecu.codegen.pack import CArray, CTables
from ecu.codegen.stats import TableStats
from ecu.explicit import artifact, packed, zero

REGENERATE = "brakehil codegen"


@cache
def _template(name: str) -> Template:
    return Template(resources.files("ecu.codegen").joinpath("templates", name).read_text(encoding="utf-8"))


def render(name: str, **fields: object) -> str:
    """The template ``name`` with every ``${field}`` substituted (a missing one is an error)."""
    return _template(name).substitute({k: str(v) for k, v in fields.items()})


def lit(x: float) -> str:
    """C literal of a double that round-trips (Python's repr is the shortest exact form)."""
    text = repr(float(x))
    if "e" not in text and "." not in text:
        text += ".0"
    return text


def _item(v: float | np.number, ctype: str) -> str:
    if ctype in ("float", "double"):
        return lit(float(v)) + ("f" if ctype == "float" else "")
    return f"{int(v)}u" if ctype.startswith("u") else str(int(v))


def _rows(items: list[str], per_line: int, indent: str = "    ") -> str:
    lines = [", ".join(items[i : i + per_line]) for i in range(0, len(items), per_line)]
    return ",\n".join(indent + line for line in lines) if lines else indent + "0"


def array(a: CArray) -> str:
    """One ``const`` C array definition."""
    if a.values.ndim == 2:
        body = ",\n".join("    {" + ", ".join(_item(v, a.ctype) for v in row) + "}" for row in a.values)
    else:
        per_line = 4 if a.ctype in ("float", "double") else 12
        body = _rows([_item(v, a.ctype) for v in a.values], per_line)
    return f"const {a.ctype} enmpc_{a.name}{a.dims} = {{\n{body}\n}};\n\n"


def _defines(ct: CTables, st: TableStats) -> list[tuple[str, str]]:
    pk, ops = ct.packed, st.ops
    return [
        ("N_PARAMS", f"{artifact.NP}u"),
        ("N_OUTPUTS", f"{artifact.NU}u"),
        ("GRID_LINES", f"{pk.grid_line.shape[1]}u"),
        ("N_GRID_CELLS", f"{st.grid_cells}u"),
        ("N_NODES", f"{st.nodes}u"),
        ("N_PARTITIONS", f"{st.partitions}u"),
        ("N_REGIONS", f"{st.regions}u"),
        ("N_FACES", f"{st.faces}u"),
        ("N_ROW_REFS", f"{st.row_refs}u"),
        ("N_LAWS", f"{st.laws}u"),
        ("N_UROWS", f"{st.urows}u"),
        ("DEPTH_MAX", f"{ops.depth_max}u"),
        ("ROWS_WORST", f"{ops.rows_worst}u"),
        ("ROWS_PER_REGION_MAX", f"{ops.rows_per_region_max}u"),
        ("REGIONS_PER_PARTITION_MAX", f"{ops.regions_per_partition_max}u"),
        ("FLOPS_WORST", f"{ops.flops_worst}u"),
        ("SYM_AXIS", f"{ct.law.symmetry.axis}"),
        ("SYM_NEGATE_MASK", f"0x{ct.negate_mask:02X}u"),
        ("U_TOL_N", lit(ct.law.u_feas_n)),
        ("XI_SCALE", lit(packed.XI_SCALE)),
        ("XI_Q_LIMIT", lit(packed.XI_Q_LIMIT)),
        ("FACE_B_Q", f"{packed.FACE_B_Q}"),
        ("FACE_TOL_Q", f"{packed.FACE_TOL_Q}"),
        ("UROW_BITS", f"{pk.urow_bits}u"),
        ("UROW_INDEX_MASK", f"{(1 << pk.urow_bits) - 1}u"),
        ("UROW_EXP_MIN", f"{pk.urow_exp_min}"),
        ("N_UROW_EXPS", f"{len(pk.urow_pow2)}u"),
        ("N_TREE_NODES", f"{len(pk.tree_face)}u"),
        ("N_LEAVES", f"{st.leaves}u"),
        ("N_LEAF_CANDS", f"{len(pk.leaf_step)}u"),
        ("SEARCH_DEPTH_MAX", f"{max(pk.search_depth, 1)}u"),
        ("LEAF_CANDS_MAX", f"{max(ops.candidates_max, 1)}u"),
    ]


def banner(ct: CTables, st: TableStats) -> str:
    """The comment that opens both law files: the law's identity and the tables' figures."""
    fields: dict[str, object] = {f.name: getattr(st, f.name) for f in dataclasses.fields(st)}
    fields.update(dataclasses.asdict(st.ops))
    fields.update(
        grid_dims=" x ".join(str(d) for d in st.grid_dims),
        sequential_partitions=st.partitions - st.tree_partitions,
        law_hash=ct.law.law_hash,
        config_hash=ct.law.config_hash,
        regenerate=REGENERATE,
    )
    return render("law_banner.in", **fields)


def law_header(ct: CTables, st: TableStats) -> str:
    """``enmpc_law_data.h``: sizes, constants and the declarations of the tables."""
    ctrl = ct.law.controller
    return render(
        "enmpc_law_data.h.in",
        banner=banner(ct, st),
        law_hash=ct.law.law_hash,
        defines="".join(f"#define ENMPC_{name} ({value})\n" for name, value in _defines(ct, st)),
        controller="".join(
            f"#define ENMPC_CTRL_{k.upper()} ({lit(ctrl[k])})\n" for k in artifact.CONTROLLER_KEYS
        )
        + zero_move_defines(ct.law),
        externs="".join(
            f"extern const {a.ctype} enmpc_{a.name}{a.dims}; /**< {a.doc} */\n" for a in ct.arrays
        ),
    )


def zero_move_defines(law: artifact.Law) -> str:
    """Layer 0's constants (the artifact's ``zero_move`` block) as ``ENMPC_ZM_*``; '' without one."""
    zm = law.zero_move
    if zm is None:
        return ""
    lines = [
        "\n/* Layer 0 (the artifact's \"zero_move\" block, SI; ecu/explicit/zero.py): the NLP's optimum\n"
        " * is proven within ENMPC_ZM_BOUND_N of 0 on every wheel, the law outputs 0. */\n",
        "#define ENMPC_ZERO_MOVE (1)\n",
        f"#define ENMPC_ZM_FLOPS ({zero.flops(int(zm['np_steps']))}u)\n",
    ]
    for k in zero.KEYS:
        value = f"{int(zm[k])}u" if k == "np_steps" else lit(zm[k])
        lines.append(f"#define ENMPC_ZM_{k.upper()} ({value})\n")
    return "".join(lines)


def law_source(ct: CTables, st: TableStats) -> str:
    """``enmpc_law_data.c``: the tables' definitions and their total size."""
    return render(
        "enmpc_law_data.c.in",
        banner=banner(ct, st),
        arrays="".join(array(a) for a in ct.arrays),
        sizes=" +\n    ".join(f"sizeof(enmpc_{a.name})" for a in ct.arrays),
    )


def abi_header() -> str:
    """``enmpc_abi.h``: the constants of :mod:`ecu.firmware_abi`."""
    flags = "".join(
        f"#define {'ENMPC_FLAG_' + name.upper():<24} (0x{bit:04X}u) /**< {doc} */\n"
        for name, bit, doc in abi.FLAGS
    )
    return render(
        "enmpc_abi.h.in",
        regenerate=REGENERATE,
        abi_version=abi.ABI_VERSION,
        flags=flags,
        fallback_hold_max=abi.FALLBACK_HOLD_MAX,
    )


def consts_header(p_deadband_bar: float) -> str:
    """``enmpc_consts.h``: the wheel order of :mod:`ecu.firmware_abi` and the hydraulic unit's
    request deadband ``p_deadband_bar`` (ecu/controller.yaml ``brakes.p_deadband_bar``), the same
    for every law."""
    wheels = "".join(f"#define ENMPC_WHEEL_{w} ({i}u)\n" for i, w in enumerate(abi.WHEELS))
    return render(
        "enmpc_consts.h.in",
        regenerate=REGENERATE,
        n_wheels=len(abi.WHEELS),
        wheels=wheels,
        n_front=len(abi.FRONT_WHEELS),
        p_deadband_bar=lit(p_deadband_bar),
    )
