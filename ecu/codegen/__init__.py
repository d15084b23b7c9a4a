"""C export of the explicit law: ``firmware_c/generated/`` from a law artifact (``brakehil codegen``).

Three steps, one module each: :mod:`ecu.codegen.pack` turns the validated artifact into the
tables the C evaluator reads (:mod:`ecu.explicit.packed`) described as C arrays;
:mod:`ecu.codegen.stats` counts them and bounds the work of one evaluation;
:mod:`ecu.codegen.emit` writes the C text from the templates in ``ecu/codegen/templates``.

The files written:

- ``enmpc_law_data.h`` / ``enmpc_law_data.c``: the law's sizes, constants and tables; a pure
  function of the artifact and the layer 2 layout (``search``, ``tree_rows``);
- ``enmpc_abi.h``: the constants the C shares with Python (:mod:`ecu.firmware_abi`: the ABI
  version, the flag bits, the fallback hold), the same for every law.

Beside them, one file for the evaluator whatever the law, written by :func:`write_consts`:
``firmware_c/include/enmpc_consts.h``, the wheel order (:mod:`ecu.firmware_abi`) and the hydraulic
unit's request deadband (ecu/controller.yaml ``brakes.p_deadband_bar``, passed in: every road
shares it); it lives with the hand-written header so that every build (each road's tables, a
test's temporary ones) compiles against the same one.

They hold no dates and no absolute paths, so they are committed and a test checks that they are
up to date. The artifact is validated by :mod:`ecu.explicit.artifact` (the only validator of the
format) before anything is emitted, and the evaluator in ``firmware_c/src`` only ever indexes
these tables within the bounds written here: a malformed artifact is refused with a message
naming the key, never turned into C that could read out of bounds.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ecu.codegen import emit
from ecu.codegen.pack import c_tables
from ecu.codegen.stats import TableStats, table_stats
from ecu.explicit import artifact, packed
from ecu.explicit.roads import DRY_MU, REPO_ROOT, by_mu

DEFAULT_OUT = by_mu(DRY_MU).generated_dir  # the dry law's tables
CONSTS_HEADER = REPO_ROOT / "firmware_c" / "include" / "enmpc_consts.h"
REGENERATE = emit.REGENERATE
SEARCH_MODES = packed.SEARCH_MODES
DEFAULT_SEARCH = packed.DEFAULT_SEARCH
TREE_ROWS = packed.TREE_ROWS
HEADER, SOURCE, ABI_HEADER = "enmpc_law_data.h", "enmpc_law_data.c", "enmpc_abi.h"


@dataclass(frozen=True)
class GeneratedLaw:
    """The generated files and what they contain."""

    law_hash: str
    header: str
    source: str
    abi_header: str
    stats: TableStats
    search: str

    @property
    def ops(self) -> packed.OperationCount:
        return self.stats.ops

    @property
    def files(self) -> tuple[tuple[str, str], ...]:
        """(file name, text) of every generated file."""
        return ((HEADER, self.header), (SOURCE, self.source), (ABI_HEADER, self.abi_header))

    def to_json(self) -> dict[str, object]:
        st = self.stats
        return {
            "law_hash": self.law_hash,
            "search": self.search,
            "nodes": st.nodes,
            "partitions": st.partitions,
            "regions": st.regions,
            "halfplanes": st.faces,
            "row_refs": st.row_refs,
            "laws": st.laws,
            "table_bytes": st.table_bytes,
            "ops": st.ops.to_json(),
        }

    def write(self, out_dir: Path) -> list[Path]:
        """Write the files (only those whose content changed, so make does not rebuild needlessly)."""
        out_dir.mkdir(parents=True, exist_ok=True)
        written = []
        for name, text in self.files:
            path = out_dir / name
            if not path.exists() or path.read_text() != text:
                path.write_text(text)
                written.append(path)
        return written

    def stale(self, out_dir: Path) -> list[str]:
        """Names of the files in ``out_dir`` that differ from what this law generates."""
        return [n for n, t in self.files if not (out_dir / n).exists() or (out_dir / n).read_text() != t]

    def is_current(self, out_dir: Path) -> bool:
        """True when the files in ``out_dir`` equal what this law generates."""
        return not self.stale(out_dir)


def generate(
    law: artifact.Law | dict[str, Any],
    *,
    source: str = "law.json",
    search: str = DEFAULT_SEARCH,
    tree_rows: int = TREE_ROWS,
) -> GeneratedLaw:
    """The C files for ``law``: a loaded :class:`artifact.Law`, or a parsed artifact mapping.

    A mapping is validated by :func:`artifact.from_mapping` (``source`` names it in the
    messages): raises :class:`artifact.LawError` naming the key. A bad ``search`` or
    ``tree_rows`` raises ValueError.
    """
    if not isinstance(law, artifact.Law):
        law = artifact.from_mapping(law, source)
    if search not in SEARCH_MODES:
        raise ValueError(f"search must be one of {list(SEARCH_MODES)}, got {search!r}")
    if isinstance(tree_rows, bool) or not isinstance(tree_rows, int) or tree_rows < 0:
        raise ValueError(f"tree_rows must be an integer >= 0, got {tree_rows!r}")
    ct = c_tables(law, search=search, tree_rows=tree_rows)
    st = table_stats(ct.packed)
    return GeneratedLaw(
        law_hash=law.law_hash,
        header=emit.law_header(ct, st),
        source=emit.law_source(ct, st),
        abi_header=emit.abi_header(),
        stats=st,
        search=search,
    )


def generate_file(
    law_path: Path, *, search: str = DEFAULT_SEARCH, tree_rows: int = TREE_ROWS
) -> GeneratedLaw:
    """Load (and validate) the artifact at ``law_path`` and export it; raises artifact.LawError."""
    return generate(artifact.load(law_path), search=search, tree_rows=tree_rows)


def consts_stale(p_deadband_bar: float, path: Path = CONSTS_HEADER) -> bool:
    """True when the constants header at ``path`` differs from what :mod:`ecu.firmware_abi` and the
    request deadband ``p_deadband_bar`` (ecu/controller.yaml ``brakes``) generate."""
    return not path.exists() or path.read_text() != emit.consts_header(p_deadband_bar)


def write_consts(p_deadband_bar: float, path: Path = CONSTS_HEADER) -> bool:
    """Write the constants header (only when its content changed); True if it was written."""
    if not consts_stale(p_deadband_bar, path):
        return False
    path.write_text(emit.consts_header(p_deadband_bar))
    return True


def display(path: Path) -> str:
    """``path`` relative to the repository when it is inside it (for messages)."""
    try:
        return str(Path(path).resolve().relative_to(REPO_ROOT))
    except ValueError:
        return str(path)
