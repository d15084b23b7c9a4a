"""``brakehil synth``, ``law info`` and ``validate`` end to end on the reduced box."""

from __future__ import annotations

import io
import json

import pytest
import yaml
from synthetic_law import synthetic_law

from hil import settings
from hil.cli import main
from hil.cli.synth import Progress


@pytest.fixture(scope="module")
def small_run(tmp_path_factory, small_scfg):
    d = tmp_path_factory.mktemp("synth")
    cfg = d / "synth.yaml"
    cfg.write_text(yaml.safe_dump(settings.to_mapping(small_scfg)))
    law = d / "law.json"
    rc = main(
        [
            "synth",
            "--workers",
            "1",
            "--config",
            str(cfg),
            "--out",
            str(law),
            "--checkpoint",
            str(d / "ck.jsonl"),
            "--no-progress",
            "--report",
            str(d / "report.json"),
        ]
    )
    assert rc == 0
    return d, cfg, law


def test_progress_in_a_pipe_is_lines_and_on_close_the_last_state():
    stream = io.StringIO()
    progress = Progress("job", "items", stream=stream, interval_s=3600.0)
    for k in range(1, 6):
        progress(k, 5, f"note {k}")
    assert stream.getvalue() == "job: 1/5 items (note 1)\n"  # the first at once, then at most hourly
    progress.close()
    assert stream.getvalue().splitlines()[-1] == "job: 5/5 items (note 5)"
    eager = Progress("job", "items", stream=io.StringIO(), interval_s=0.0)
    eager(1, 2)
    eager(2, 2)
    eager.close()  # nothing new: no repeated line
    assert eager.stream.getvalue() == "job: 1/2 items\njob: 2/2 items\n"


def test_law_info_prints_the_figures_of_the_tables(tmp_path, capsys):
    path = tmp_path / "law.json"
    law = synthetic_law(with_gap=True)
    law.save(path)
    out = tmp_path / "info.json"
    assert main(["law", "info", "--law", str(path), "--tables", "--samples", "3000", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    info = json.loads(out.read_text())
    pk = info["packing"]
    assert info["law_hash"] == law.law_hash and info["u_feas_n"] == law.u_feas_n
    assert pk["tables"]["regions"] == law.n_regions == 5
    # the gap: points without output, the same ones in the artifact and in the tables
    holes = pk["no_output"]
    assert holes["samples"] == 3000 and holes["artifact"] > 0
    assert holes["artifact"] == holes["tables"] == holes["both"]
    d = pk["descent"]
    assert 1 <= d["from_grid_mean"] <= d["from_grid_max"] <= pk["tables"]["ops"]["depth_max"]
    assert d["from_root_max"] == law.tree.depth_max() + 1
    assert f"no output at 3000 random points (seed 1): artifact {holes['artifact']}" in text
    assert "output rows at the lowest exponent" in text


def test_law_info_reports_the_summary(small_run, capsys):
    d, _, law = small_run
    assert main(["law", "info", "--law", str(law), "--json", str(d / "info.json")]) == 0
    info = json.loads((d / "info.json").read_text())
    assert set(info) >= {"partitions", "regions", "depth_max", "box", "tolerances", "config_hash"}
    rep = json.loads((d / "report.json").read_text())
    assert info["partitions"] == rep["partitions"] and info["regions"] == rep["regions"]


def test_validate_reports_the_fields(small_run, capsys):
    d, cfg, law = small_run
    out = d / "val.json"
    assert (
        main(
            [
                "validate",
                "--samples",
                "25",
                "--seed",
                "4",
                "--law",
                str(law),
                "--config",
                str(cfg),
                "--evaluator",
                "artifact",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    res = json.loads(out.read_text())
    for key in (
        "samples",
        "within_tolerance_fraction",
        "cost_error_max",
        "cost_error_p99",
        "solution_error_max",
        "constraint_violation_max",
        "tolerances",
    ):
        assert key in res
    assert res["samples"] == 25
    # not a terminal: progress as flushed lines, the last one complete
    assert capsys.readouterr().err.splitlines()[-2].startswith("validate: 25/25 samples")


def test_validate_of_the_c_tables_reports_interventions_and_jumps(tmp_path, capsys):
    """The committed law through the compiled library, on both sets (a small fixed sample)."""
    out = tmp_path / "val.json"
    args = ["validate", "--samples", "12", "--seed", "5", "--set", "both", "--no-progress"]
    assert main([*args, "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["evaluator"] == "c" and res["set"] == "both" and res["samples"] == 24
    assert set(res["sets"]) == {"box", "nominal"}
    nominal = res["sets"]["nominal"]
    assert nominal["zero_move_points"] == nominal["nlp_zero_points"] == 12 and nominal["nuisance_points"] == 0
    assert res["missed_interventions"] == 0 and res["nuisance_max_bar"] >= 0.0
    for key in ("solution_error_p99", "solution_error_max", "cost_error_p99", "cost_error_max"):
        assert res[key] >= 0.0
    for kind in ("solution_error", "cost_error"):  # a cost error may be -1e-8: IPOPT's tolerance
        assert res[f"{kind}_p50"] <= res[f"{kind}_p99"] <= res[f"{kind}_max"]
    assert res["solution_error_p50"] >= 0.0
    assert set(res["jumps"]) == {"e0", "partition_faces", "zero_layer"}
    assert res["jump_max"] == max(j["max"] for j in res["jumps"].values())
    assert res["jump_where"]["kind"] in res["jumps"] and len(res["jump_where"]["x_minus"]) == 4
    assert "nuisance points" in capsys.readouterr().err


def test_validate_of_the_c_tables_needs_the_laws_library(small_run, capsys):
    _d, cfg, law = small_run
    with pytest.raises(SystemExit) as info:
        main(["validate", "--samples", "5", "--law", str(law), "--config", str(cfg)])
    assert info.value.code == 2
    assert "--evaluator c" in capsys.readouterr().err


def test_validate_refuses_a_stale_law(small_run, capsys):
    _d, _, law = small_run
    with pytest.raises(SystemExit) as info:
        main(["validate", "--samples", "5", "--law", str(law)])  # default synth.yaml: another config
    assert info.value.code == 2
    assert "run brakehil synth" in capsys.readouterr().err


def test_bad_values_are_usage_errors(capsys, tmp_path):
    with pytest.raises(SystemExit) as info:
        main(["synth", "--workers", "0"])
    assert info.value.code == 2 and "--workers" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["law", "info", "--law", str(tmp_path / "missing.json")])
    assert info.value.code == 2 and "run brakehil synth" in capsys.readouterr().err
