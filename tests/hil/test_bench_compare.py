"""``brakehil bench --compare``: another law built in a temporary directory and timed side by side.

The times depend on the machine's load: only their consistency is asserted here (they are brakehil
bench's figures); the sizes and operation counts are load-independent and checked exactly.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from synthetic_law import synthetic_law

from ecu import codegen
from ecu.explicit import artifact
from hil.benchmarks import explicit
from hil.cli import main

GENERATED = explicit.FIRMWARE_DIR / "generated"


def _snapshot() -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(GENERATED.glob("enmpc_*"))}


def test_compare_build_times_the_other_law_and_leaves_the_committed_tables(tmp_path, monkeypatch):
    monkeypatch.setattr(explicit, "NATIVE_PASSES", 2)
    monkeypatch.setattr(explicit, "NATIVE_GAP_MS", 0)
    law = synthetic_law()
    gen = codegen.generate(law)
    lo, hi = np.array(law.box_lo), np.array(law.box_hi)
    rng = np.random.default_rng(3)
    same = lo + (hi - lo) * rng.random((300, 4))
    box = lo - 0.1 * (hi - lo) + 1.2 * (hi - lo) * rng.random((500, 4))
    before = _snapshot()

    f = explicit.compare_build(law, tmp_path, same, box, python_points=50)

    assert _snapshot() == before  # the committed tables are not regenerated
    assert (tmp_path / "compare-build" / "enmpc_bench").exists()
    assert f["explicit_compare_law_hash"] == law.law_hash
    assert f["explicit_compare_regions"] == law.n_regions == 6
    assert f["explicit_compare_partitions"] == 3
    assert f["explicit_compare_table_bytes"] == gen.stats.table_bytes
    assert f["explicit_compare_ops_worst_nodes"] == gen.ops.depth_max
    assert f["explicit_compare_ops_worst_halfplanes"] == gen.ops.rows_worst
    assert f["explicit_compare_ops_worst"] == gen.ops.depth_max + gen.ops.rows_worst
    assert 1 <= f["explicit_compare_ops_max_seen"] <= f["explicit_compare_ops_worst"]
    assert f["explicit_compare_zero_move"] is (law.zero_move is not None)
    assert 0.0 <= f["explicit_compare_eval_ns_p50"] <= f["explicit_compare_eval_ns_p99"]
    assert f["explicit_compare_eval_ns_p99"] <= f["explicit_compare_eval_ns_max"]
    assert f["explicit_compare_eval_ns_worst_bound"] >= f["explicit_compare_box_eval_ns_p99"]
    assert f["explicit_compare_artifact_eval_us_p50"] > 0.0


def test_ratio_only_when_a_law_was_compared():
    assert explicit._ratio(150.0, {}) == {}
    assert explicit._ratio(150.0, {"explicit_compare_eval_ns_p50": 100.0}) == {
        "explicit_eval_p50_ratio_vs_compare": 1.5
    }


def test_cli_passes_the_compared_law_to_the_explicit_topic(tmp_path, monkeypatch, capsys):
    law = synthetic_law()
    path = tmp_path / "old.json"
    law.save(path)
    seen = []

    def fake_measure(law_path, quick, compare=None):
        seen.append((quick, compare))
        return {"explicit_compare_law_hash": compare.law_hash}

    monkeypatch.setattr(explicit, "measure", fake_measure)
    out = tmp_path / "bench.json"
    assert main(["bench", "--only", "explicit", "--quick", "--compare", str(path), "--json", str(out)]) == 0
    (quick, compare), = seen
    assert quick and isinstance(compare, artifact.Law) and compare.law_hash == law.law_hash
    assert json.loads(out.read_text())["explicit_compare_law_hash"] == law.law_hash


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--only", "explicit", "--compare", "NOWHERE.json"], "--compare: NOWHERE.json: cannot read"),
        (["--only", "plant", "--compare", "NOWHERE.json"], "--compare needs the explicit topic"),
    ],
)
def test_cli_refuses_a_bad_compare(tmp_path, capsys, argv, fragment):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--json", str(tmp_path / "b.json"), *argv])
    assert exc.value.code == 2
    assert fragment in capsys.readouterr().err


def test_cli_refuses_a_malformed_compare_law(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "brakehil-explicit-law"}))
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--only", "explicit", "--compare", str(bad)])
    assert exc.value.code == 2
    assert f"--compare: {bad}" in capsys.readouterr().err
