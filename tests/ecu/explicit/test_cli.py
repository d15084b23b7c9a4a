"""``brakehil synth``, ``law info`` and ``validate`` end to end on the reduced box."""

from __future__ import annotations

import json

import pytest
import yaml

from hil import settings
from hil.cli import main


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


def test_law_info_reports_the_summary(small_run, capsys):
    d, _, law = small_run
    assert main(["law", "info", "--law", str(law), "--json", str(d / "info.json")]) == 0
    info = json.loads((d / "info.json").read_text())
    assert set(info) >= {"partitions", "regions", "depth_max", "box", "tolerances", "config_hash"}
    rep = json.loads((d / "report.json").read_text())
    assert info["partitions"] == rep["partitions"] and info["regions"] == rep["regions"]


def test_validate_reports_the_fields(small_run):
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
