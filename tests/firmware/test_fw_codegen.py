"""The C code generator: golden output, determinism, table layout, operation count, bad artifacts."""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys

import numpy as np
import pytest
from fwlaws import GOLDEN_DIR, REPO, build, random_law
from synthetic_law import synthetic_law

from dbc.contract import WHEELS
from ecu import codegen
from ecu import firmware_abi as abi
from ecu.codegen import emit
from ecu.explicit import artifact, packed
from ecu.firmware import FLAG_NAMES, Firmware
from hil.cli import main as brakehil

GOLDEN_LAW = GOLDEN_DIR / "law_small.json"
REGEN_GOLDEN = "brakehil codegen --law tests/firmware/golden/law_small.json --out tests/firmware/golden"


def test_golden_output_unchanged():
    """The generator's output for the committed small law is byte-for-byte the committed golden files."""
    gen = codegen.generate_file(GOLDEN_LAW)
    assert [name for name, _ in gen.files] == ["enmpc_law_data.h", "enmpc_law_data.c", "enmpc_abi.h"]
    for name, text in gen.files:
        assert (GOLDEN_DIR / name).read_text() == text, f"golden {name} differs; if intended: {REGEN_GOLDEN}"


def test_the_abi_header_is_the_python_definition():
    """Every flag bit, the ABI version and the fallback hold reach the C from ecu/firmware_abi.py."""
    text = codegen.generate_file(GOLDEN_LAW).abi_header
    defined = dict(re.findall(r"#define (ENMPC_\w+) +\((\w+)\)", text))
    expected = {f"ENMPC_FLAG_{name.upper()}": f"0x{bit:04X}u" for name, bit, _ in abi.FLAGS}
    expected["ENMPC_ABI_VERSION"] = f"{abi.ABI_VERSION}u"
    expected["ENMPC_FALLBACK_HOLD_MAX"] = f"{abi.FALLBACK_HOLD_MAX}u"
    assert defined == expected
    bits = [bit for _, bit, _ in abi.FLAGS]
    assert bits == [1 << k for k in range(len(bits))]  # distinct single bits, in bit order
    assert FLAG_NAMES == {name: bit for name, bit, _ in abi.FLAGS}
    # the hand-written headers define none of them any more
    hand = (REPO / "firmware_c" / "include" / "enmpc.h").read_text()
    assert not re.search(r"#define ENMPC_(FLAG_|ABI_VERSION|FALLBACK_HOLD_MAX)", hand)


def test_the_committed_constants_header_is_what_the_python_definition_generates(controller_cfg):
    """firmware_c/include/enmpc_consts.h is emit.consts_header(): the wheel order of
    ecu/firmware_abi.py (dbc/contract.py) and the request deadband of ecu/controller.yaml,
    whatever the law; a drift fails here."""
    deadband = controller_cfg.brakes.p_deadband_bar
    committed = codegen.CONSTS_HEADER.read_text()
    assert committed == emit.consts_header(deadband), "enmpc_consts.h out of date: run brakehil codegen"
    assert not codegen.consts_stale(deadband)
    defined = dict(re.findall(r"#define (ENMPC_\w+) +\(([\w.]+)\)", committed))
    expected = {f"ENMPC_WHEEL_{w}": f"{i}u" for i, w in enumerate(WHEELS)}
    expected["ENMPC_N_WHEELS"] = f"{len(WHEELS)}u"
    expected["ENMPC_N_FRONT_WHEELS"] = f"{len(abi.FRONT_WHEELS)}u"
    expected["ENMPC_P_DEADBAND_BAR"] = emit.lit(deadband)
    assert defined == expected
    assert WHEELS[: len(abi.FRONT_WHEELS)] == abi.FRONT_WHEELS  # the front axle's wheels first
    assert abi.NU == len(WHEELS) and artifact.OUTPUTS == tuple(f"fx_{w.lower()}_n" for w in WHEELS)
    # the law's dimensions reach its tables from the same definition; the hand-written headers
    # define none of these
    header = codegen.generate_file(GOLDEN_LAW).header
    assert f"#define ENMPC_N_PARAMS ({abi.NP}u)" in header
    assert f"#define ENMPC_N_OUTPUTS ({abi.NU}u)" in header
    include = REPO / "firmware_c" / "include"
    hand = (include / "enmpc.h").read_text()
    assert not re.search(r"#define ENMPC_(N_WHEELS|WHEEL_|N_FRONT|N_PARAMS|N_OUTPUTS|P_DEADBAND)", hand)
    assert sorted(p.name for p in include.glob("*.h")) == ["enmpc.h", "enmpc_consts.h"]


def test_a_stale_constants_header_is_found_and_rewritten(tmp_path, monkeypatch, capsys, controller_cfg):
    deadband = controller_cfg.brakes.p_deadband_bar
    consts = tmp_path / "enmpc_consts.h"
    consts.write_text(emit.consts_header(deadband).replace("ENMPC_WHEEL_FL (0u)", "ENMPC_WHEEL_FL (1u)"))
    monkeypatch.setattr(codegen, "CONSTS_HEADER", consts)
    out = tmp_path / "gen"
    assert brakehil(["codegen", "--law", str(GOLDEN_LAW), "--out", str(out)]) == 0
    assert consts.read_text() == emit.consts_header(deadband)
    assert brakehil(["codegen", "--law", str(GOLDEN_LAW), "--out", str(out), "--check"]) == 0
    consts.write_text("/* stale */\n")
    assert brakehil(["codegen", "--law", str(GOLDEN_LAW), "--out", str(out), "--check"]) == 1
    assert "enmpc_consts.h" in capsys.readouterr().err


def test_the_layer3_tolerance_is_derived_from_the_control_limits():
    law = synthetic_law()
    widest = max(hi - lo for lo, hi in zip(law.u_lo, law.u_hi, strict=True))
    assert law.u_feas_n == artifact.U_FEAS_FRACTION * widest > 0.0
    header = codegen.generate(law).header
    assert f"#define ENMPC_U_TOL_N ({emit.lit(law.u_feas_n)})" in header
    m = _mapping()
    m["tolerances"]["u_feas_n"] = 1.0  # not a key of the format: the slack is not stored
    with pytest.raises(artifact.LawError, match=re.escape("tolerances.u_feas_n: unknown key")):
        codegen.generate(m, source="bad.json")


def test_golden_law_is_the_synthetic_law():
    assert artifact.load(GOLDEN_LAW).law_hash == synthetic_law().law_hash


def test_output_is_deterministic_and_location_free(tmp_path):
    law = random_law(seed=11, depth=3)
    a = codegen.generate(law)
    law.save(tmp_path / "copy.json")
    b = codegen.generate_file(tmp_path / "copy.json")
    assert (a.header, a.source) == (b.header, b.source)
    text = a.header + a.source
    assert str(REPO) not in text and str(tmp_path) not in text
    assert not re.search(r"20\d\d-\d\d-\d\d|\d\d:\d\d:\d\d", text), "no dates or times in generated code"
    assert f'#define ENMPC_LAW_HASH "{law.law_hash}"' in a.header
    assert "Regenerate: brakehil codegen" in a.header and law.law_hash in a.source.splitlines()[1]


def test_indices_are_integer_arrays_in_the_smallest_type():
    gen = codegen.generate_file(GOLDEN_LAW)
    for name in ("tree_axis", "tree_left", "tree_right"):
        assert re.search(rf"extern const int8_t enmpc_{name}\[", gen.header), name
    # the entry grid holds every split of this tree: only leaves are stored, no -1 in tree_leaf
    for name in ("grid_stride", "grid_node", "tree_leaf", "part_region_start", "region_row_start", "row_ref"):
        assert re.search(rf"extern const uint8_t enmpc_{name}\[", gen.header), name
    # an output-row reference carries the row's exponent above its 5-bit index: 16 bits here
    assert re.search(r"extern const uint16_t enmpc_region_urow\[", gen.header)
    for name in ("face", "urow"):
        assert re.search(rf"extern const int16_t enmpc_{name}\[", gen.header), name
    assert "extern const double enmpc_tree_split[" in gen.header
    assert "extern const float enmpc_part_s[" in gen.header
    assert packed._smallest([-1, 127]).dtype == np.int8
    assert packed._smallest([-1, 128]).dtype == np.int16
    assert packed._smallest([0, 255]).dtype == np.uint8
    assert packed._smallest([0, 70000]).dtype == np.uint32


def test_deduplication_and_operation_count():
    law = random_law(seed=5, depth=4, cuts=3)
    gen = codegen.generate(law, search="sequential")
    rows = [len(r.b) for p in law.partitions for r in p.regions]
    # every cut is shared by the regions on both sides, with opposite orientation: stored once
    assert gen.stats.row_refs == sum(rows)
    assert gen.stats.faces <= 3 * len(law.partitions) < sum(rows)
    assert gen.stats.laws < law.n_regions  # the zero law appears in many regions
    # the entry grid holds every split of this small tree: x's cell is a leaf, one node visited
    assert gen.ops.depth_max == 1 < law.tree.depth_max() + 1
    assert gen.ops.rows_worst == max(sum(len(r.b) for r in p.regions) for p in law.partitions)
    assert gen.ops.regions_per_partition_max == max(len(p.regions) for p in law.partitions)
    assert f"#define ENMPC_ROWS_WORST ({gen.ops.rows_worst}u)" in gen.header
    assert "search tree in 0 partitions" in gen.header


def test_search_trees_cut_the_worst_case():
    """Regions that are the cells of 3 hyperplanes: the tree needs 3 tests + one region's 3 rows."""
    law = random_law(seed=5, depth=4, cuts=3)
    seq, tree = codegen.generate(law, search="sequential"), codegen.generate(law, search="tree", tree_rows=0)
    assert tree.ops.rows_worst == 6 < seq.ops.rows_worst
    assert "search tree in 16 partitions" in tree.header
    assert tree.stats.table_bytes > seq.stats.table_bytes  # the trees cost some memory


@pytest.mark.parametrize("tree_rows", [8, 12, 16])
def test_search_trees_stop_at_the_row_budget(tree_rows):
    """A partition gets a tree only when its sequential search is longer than the budget, and the
    tree is split until each leaf's tests plus candidate rows fit it."""
    law = random_law(seed=5, depth=4, cuts=3)
    seq = packed.pack(law, search="sequential")
    pk = packed.pack(law, search="tree", tree_rows=tree_rows)
    full = packed.pack(law, search="tree", tree_rows=0)
    for p in range(len(law.partitions)):
        r0, r1 = int(pk.part_region_start[p]), int(pk.part_region_start[p + 1])
        seq_rows = int(pk.region_row_start[r1]) - int(pk.region_row_start[r0])
        if pk.part_tree_root[p] >= 0:
            assert seq_rows > tree_rows, f"partition {p}: a tree where {seq_rows} rows fit the budget"
    assert pk.ops.rows_worst <= max(tree_rows, full.ops.rows_worst) < seq.ops.rows_worst
    assert len(pk.tree_face) <= len(full.tree_face) and len(pk.leaf_step) <= len(full.leaf_step)


def test_bad_tree_rows_is_refused():
    with pytest.raises(ValueError, match="tree_rows must be an integer >= 0"):
        codegen.generate(random_law(seed=5, depth=3), tree_rows=-1)


@pytest.mark.parametrize("search", ["sequential", "tree"])
def test_table_bytes_match_the_compiled_tables(tmp_path, search):
    law = random_law(seed=5, depth=3)
    gen = codegen.generate(law, search=search, tree_rows=0)
    lib = build(law, tmp_path, search=search, tree_rows=0) / "libenmpc.so"
    fw = Firmware(lib, expected_law_hash=law.law_hash)
    pk = packed.pack(law, search=search, tree_rows=0)
    assert fw.info["table_bytes"] == gen.stats.table_bytes == pk.table_bytes
    assert fw.info["storage_bytes"] == 2  # int16 faces and laws
    assert fw.info["n_regions"] == law.n_regions and fw.info["rows_worst"] == gen.ops.rows_worst


def _mapping() -> dict:
    return json.loads(synthetic_law().dumps())


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda m: m["tree"]["left"].__setitem__(0, 0), "tree.left[0]"),
        (lambda m: m["tree"]["right"].__setitem__(2, 9), "tree.right[2]"),
        (lambda m: m["tree"]["axis"].__setitem__(2, 7), "tree.axis[2]"),
        (lambda m: m["tree"]["leaf"].__setitem__(4, 1), "tree.leaf[4]"),
        (lambda m: m["symmetry"].__setitem__("swap", [0, 0, 3, 2]), "symmetry.swap"),
        (lambda m: m["box_lo"].__setitem__(1, -0.3), "box_lo[1]"),
        (lambda m: m["controller"].pop("kus"), "controller.kus: missing key"),
        (
            lambda m: m["partitions"][1]["regions"][0]["A"][0].__setitem__(2, float("nan")),
            "partitions[1].regions[0].A[0][2]",
        ),
        (lambda m: m["partitions"][2]["regions"][0]["F"].pop(), "partitions[2].regions[0].F"),
        (lambda m: m["partitions"][0].__setitem__("regions", []), "partitions[0].regions"),
    ],
)
def test_malformed_artifacts_are_refused_with_the_key(mutate, message):
    m = copy.deepcopy(_mapping())
    mutate(m)
    with pytest.raises(artifact.LawError, match=re.escape(f"bad.json: {message}")):
        codegen.generate(m, source="bad.json")


def test_bad_file_gives_a_clear_error(tmp_path):
    bad = tmp_path / "law.json"
    bad.write_text(json.dumps({**_mapping(), "law_hash": "0000000000000000"}))
    with pytest.raises(artifact.LawError, match="law_hash"):
        codegen.generate_file(bad)
    with pytest.raises(artifact.LawError, match="run brakehil synth"):
        codegen.generate_file(tmp_path / "missing.json")


def test_cli_writes_then_checks(tmp_path, capsys):
    out = tmp_path / "gen"
    assert brakehil(["codegen", "--law", str(GOLDEN_LAW), "--out", str(out)]) == 0
    assert "worst case" in capsys.readouterr().out
    assert brakehil(["codegen", "--law", str(GOLDEN_LAW), "--out", str(out), "--check"]) == 0
    (out / "enmpc_law_data.c").write_text("/* stale */\n")
    assert brakehil(["codegen", "--law", str(GOLDEN_LAW), "--out", str(out), "--check"]) == 1
    assert "run brakehil codegen" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        brakehil(["codegen", "--law", str(tmp_path / "nope.json")])
    assert exc.value.code == 2


def test_cli_json_writes_the_summary_to_a_file(tmp_path, capsys):
    summary_path = tmp_path / "sub" / "codegen.json"
    rc = brakehil(["codegen", "--law", str(GOLDEN_LAW), "--out", str(tmp_path), "--json", str(summary_path)])
    assert rc == 0 and "worst case" in capsys.readouterr().out
    summary = json.loads(summary_path.read_text())
    assert summary["law_hash"] == synthetic_law().law_hash and summary["ops"]["depth_max"] == 1
    assert (tmp_path / "enmpc_abi.h").read_text() == (GOLDEN_DIR / "enmpc_abi.h").read_text()


def test_there_is_one_entry_point():
    """ecu.codegen is a library: the command is brakehil codegen."""
    proc = subprocess.run(
        [sys.executable, "-m", "ecu.codegen", "--help"], capture_output=True, text=True, cwd=REPO
    )
    assert proc.returncode != 0 and "cannot be directly executed" in proc.stderr


def test_a_road_with_its_own_request_deadband_is_refused(tmp_path):
    """One constants header serves every road's library: a road whose controller settings give
    another deadband than ecu/controller.yaml is an error naming the file and the key."""
    import dataclasses

    import yaml

    from ecu.explicit import roads
    from hil.cli import UsageError
    from hil.cli.codegen import request_deadband

    road = roads.by_name("mu0.5")
    data = yaml.safe_load(road.controller_path.read_text())
    data["brakes"]["p_deadband_bar"] = 0.2
    path = tmp_path / "controller.yaml"
    path.write_text(yaml.safe_dump(data))
    assert request_deadband(road) == 0.1
    with pytest.raises(UsageError, match=r"controller.yaml: brakes.p_deadband_bar is 0.2 bar"):
        request_deadband(dataclasses.replace(road, controller_path=path))
