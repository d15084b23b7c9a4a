"""Bad input in every shipped configuration file: the error names the file, the key and the reason.

Each case takes the shipped YAML, breaks one thing (malformed YAML, unknown key,
missing key, wrong type, out-of-range or non-finite value, a cross-field rule) and
loads it with the settings class the product uses for that file. A few cases go
through the CLI as well: a configuration error is a clean message with exit
status 2, never a traceback.
"""

from __future__ import annotations

import copy
import importlib
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml
from faultkit import run_cli

from ecu.config import DEFAULT_PATH as CONTROLLER_YAML
from ecu.config import ControllerConfig
from ecu.nodeconfig import DEFAULT_PATH as ECU_NODE_YAML
from ecu.nodeconfig import NodeConfig
from hil import settings
from hil.faults import catalogue
from hil.settings import ConfigError
from hil.testconfig import DEFAULT_PATH as R13H_YAML
from hil.testconfig import TestSettings
from plant.node import DEFAULT_PATH as PLANT_NODE_YAML
from plant.node import PlantNodeConfig
from plant.params import DEFAULT_PATH as VEHICLE_YAML
from plant.params import PlantParams

DELETE = object()


@dataclass(frozen=True)
class Case:
    id: str
    source: Path
    cls: type
    key: str  # dotted key to change ("" for a whole-file defect)
    value: object  # new value, DELETE, or for key "" the whole file's text
    want_key: str
    want_reason: str


def _synth():
    """The synthesis settings (ecu/explicit/synth.py), when that module is part of the tree."""
    mod = importlib.import_module("ecu.explicit.synth")
    return mod.DEFAULT_PATH, mod.SynthConfig


CASES = [
    Case(
        "vehicle-unknown-key",
        VEHICLE_YAML,
        PlantParams,
        "body.mass_kgg",
        1962.0,
        "body.mass_kgg",
        "unknown key",
    ),
    Case(
        "vehicle-wrong-type",
        VEHICLE_YAML,
        PlantParams,
        "brakes.p_max_bar",
        "high",
        "brakes.p_max_bar",
        "wrong type: expected a number",
    ),
    Case(
        "vehicle-out-of-range",
        VEHICLE_YAML,
        PlantParams,
        "brakes.transport_delay_s",
        0.5,
        "brakes.transport_delay_s",
        "must be <= 0.2 s",
    ),
    Case(
        "vehicle-missing-key",
        VEHICLE_YAML,
        PlantParams,
        "wheels.radius_m",
        DELETE,
        "wheels.radius_m",
        "missing key",
    ),
    Case(
        "vehicle-malformed",
        VEHICLE_YAML,
        PlantParams,
        "",
        "body:\n  mass_kg: [1962\n",
        "",
        "malformed YAML: line",
    ),
    Case("vehicle-empty", VEHICLE_YAML, PlantParams, "", "", "", "top level must be a mapping"),
    Case(
        "controller-bool-for-number",
        CONTROLLER_YAML,
        ControllerConfig,
        "vehicle.mass_kg",
        True,
        "vehicle.mass_kg",
        "wrong type",
    ),
    Case(
        "controller-out-of-range",
        CONTROLLER_YAML,
        ControllerConfig,
        "tyre.mu_lateral",
        3.0,
        "tyre.mu_lateral",
        "must be <= 2.0",
    ),
    Case(
        "controller-unknown-section",
        CONTROLLER_YAML,
        ControllerConfig,
        "vehicel",
        {"mass_kg": 1.0},
        "vehicel",
        "unknown key",
    ),
    Case(
        "node-timeout-zero",
        ECU_NODE_YAML,
        NodeConfig,
        "supervision.timeout_cycles",
        0,
        "supervision.timeout_cycles",
        "must be >= 1 ECU cycles",
    ),
    Case(
        "node-timeout-float",
        ECU_NODE_YAML,
        NodeConfig,
        "supervision.timeout_cycles",
        2.5,
        "supervision.timeout_cycles",
        "expected an integer",
    ),
    Case(
        "node-p-max-nan",
        ECU_NODE_YAML,
        NodeConfig,
        "supervision.p_max_bar",
        float("nan"),
        "supervision.p_max_bar",
        "must be finite",
    ),
    Case(
        "node-p-max-beyond-dbc",
        ECU_NODE_YAML,
        NodeConfig,
        "supervision.p_max_bar",
        300.0,
        "supervision.p_max_bar",
        "must be <= 250.0 bar",
    ),
    Case(
        "node-sideslip-source",
        ECU_NODE_YAML,
        NodeConfig,
        "sideslip_source",
        "radar",
        "NodeConfig",
        "sideslip_source must be one of",
    ),
    Case(
        "node-supervision-not-mapping",
        ECU_NODE_YAML,
        NodeConfig,
        "supervision",
        [3, 5],
        "supervision",
        "expected a mapping",
    ),
    Case(
        "plant-node-negative-timeout",
        PLANT_NODE_YAML,
        PlantNodeConfig,
        "request_timeout_s",
        -0.1,
        "request_timeout_s",
        "must be >= 0.005 s",
    ),
    Case(
        "plant-node-bool",
        PLANT_NODE_YAML,
        PlantNodeConfig,
        "send_sideslip",
        "maybe",
        "send_sideslip",
        "expected true or false",
    ),
    Case("r13h-filter-order", R13H_YAML, TestSettings, "filters.order", 0, "filters.order", "must be >= 1"),
    Case(
        "r13h-frequency-text",
        R13H_YAML,
        TestSettings,
        "swd.frequency_hz",
        "0.7 Hz",
        "swd.frequency_hz",
        "wrong type",
    ),
    Case("r13h-top-level-list", R13H_YAML, TestSettings, "", "- 1\n- 2\n", "", "top level must be a mapping"),
    Case(
        "r13h-fault-onset-after-the-run",
        R13H_YAML,
        TestSettings,
        "campaign.onset_s",
        4.0,
        "campaign",
        "onset_s = 4.0 s is not within a run",
    ),
    Case(
        "r13h-fault-settle-negative",
        R13H_YAML,
        TestSettings,
        "campaign.settle_s",
        -1.0,
        "campaign.settle_s",
        "must be >= 0.0 s",
    ),
]
SYNTH_CASES = [
    ("synth-negative-box", "box.e_max_radps", -1.0, "box.e_max_radps", "must be > 0.0 rad/s"),
    ("synth-symmetry-axis", "symmetry_axis", 7, "symmetry_axis", "must be <= 3"),
    ("synth-min-width-length", "min_width", [0.1, 0.1], "min_width", "expected 4 items"),
]


def _set(data: dict, dotted: str, value: object) -> None:
    *parents, leaf = dotted.split(".")
    node = data
    for p in parents:
        node = node[p]
    if value is DELETE:
        del node[leaf]
    else:
        node[leaf] = value


def _broken(source: Path, key: str, value: object, tmp_path: Path) -> Path:
    out = tmp_path / source.name
    if key == "":
        out.write_text(str(value))
        return out
    data = copy.deepcopy(yaml.safe_load(source.read_text()))
    _set(data, key, value)
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def _assert_names(exc: ConfigError, path: Path, key: str, reason: str) -> None:
    assert exc.path == str(path)
    assert exc.key == key
    assert reason in exc.reason, exc.reason
    text = str(exc)
    assert str(path) in text and key in text and reason in text


def test_the_shipped_files_load():
    for c in CASES:
        settings.load(c.cls, c.source)


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.id)
def test_bad_value_names_file_key_and_reason(case: Case, tmp_path):
    path = _broken(case.source, case.key, case.value, tmp_path)
    with pytest.raises(ConfigError) as info:
        settings.load(case.cls, path)
    _assert_names(info.value, path, case.want_key, case.want_reason)


@pytest.mark.parametrize(
    ("cid", "key", "value", "want_key", "want_reason"), SYNTH_CASES, ids=[c[0] for c in SYNTH_CASES]
)
def test_bad_synthesis_settings(cid, key, value, want_key, want_reason, tmp_path):
    pytest.importorskip("ecu.explicit.synth", reason="the synthesis settings module is not in this tree")
    source, cls = _synth()
    settings.load(cls, source)  # the shipped file is fine
    path = _broken(source, key, value, tmp_path)
    with pytest.raises(ConfigError) as info:
        settings.load(cls, path)
    _assert_names(info.value, path, want_key, want_reason)


def _frame(i: int, **changes):
    def edit(data: dict) -> None:
        data["frame_faults"][i].update(changes)

    return edit


def _sensor(i: int, **changes):
    def edit(data: dict) -> None:
        data["sensor_faults"][i].update(changes)

    return edit


def _duplicate(data: dict) -> None:
    data["frame_faults"].append(dict(data["frame_faults"][0]))


def _quick(data: dict) -> None:
    data["quick"].append("no_such_case")


CATALOGUE_CASES = [
    ("unknown-key", _frame(2, dely_s=0.1), "frame_faults[2].dely_s", "unknown key"),
    ("window-negative", _frame(0, window_s=-0.5), "frame_faults[0].window_s", "must be > 0.0 s"),
    ("share-text", _frame(0, share="40 %"), "frame_faults[0].share", "wrong type"),
    ("bad-reaction", _frame(1, reaction="ignore"), "frame_faults[1].reaction", "wrong type"),
    (
        "unknown-message",
        _frame(3, message="VEH_Wheels"),
        "frame_faults[3].message",
        "not a message of the DBC",
    ),
    (
        "unknown-signal",
        _frame(12, signal="VEH_Yaw"),
        "frame_faults[12].signal",
        "not a signal of VEH_Inertial",
    ),
    ("unknown-kind", _frame(1, kind="garble"), "frame_faults[1]", "unknown kind 'garble'"),
    ("onset-after-run", _frame(1, onset_s=3.5), "frame_faults[1]", "not within the case's run of 3.2 s"),
    ("sensor-unknown-signal", _sensor(0, signal="yaw"), "sensor_faults[0]", "unknown signal 'yaw'"),
    ("sensor-settle-negative", _sensor(1, settle_s=-1.0), "sensor_faults[1].settle_s", "must be >= 0.0 s"),
    ("duplicate-name", _duplicate, "frame_faults[19].name", "'drop_random' is listed twice"),
    ("unknown-quick", _quick, "quick[6]", "'no_such_case' is not a case of the catalogue"),
]


@pytest.mark.parametrize(
    ("cid", "edit", "want_key", "want_reason"), CATALOGUE_CASES, ids=[c[0] for c in CATALOGUE_CASES]
)
def test_bad_fault_catalogue(cid, edit, want_key, want_reason, tmp_path):
    campaign = settings.load(TestSettings, R13H_YAML).campaign
    catalogue.load(campaign, sideslip_required=False)  # the shipped file is fine
    data = yaml.safe_load(catalogue.DEFAULT_PATH.read_text())
    edit(data)
    path = tmp_path / "catalogue.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ConfigError) as info:
        catalogue.load(campaign, sideslip_required=False, path=path)
    _assert_names(info.value, path, want_key, want_reason)


def test_missing_file_is_named(tmp_path):
    path = tmp_path / "nowhere.yaml"
    with pytest.raises(ConfigError) as info:
        settings.load(NodeConfig, path)
    _assert_names(info.value, path, "", "cannot read")


def _bad_node_yaml(tmp_path: Path) -> Path:
    return _broken(ECU_NODE_YAML, "supervision.recovery_cycles", -2, tmp_path)


def _clean_usage_error(result, *fragments: str) -> None:
    assert result.returncode == 2, (result.returncode, result.stderr)
    assert "Traceback" not in result.stderr and "Traceback" not in result.stdout
    for f in fragments:
        assert f in result.stderr, result.stderr


def test_cli_ecu_with_a_bad_config(tmp_path):
    path = _bad_node_yaml(tmp_path)
    r = run_cli("ecu", "--bus", "virtual", "--config", str(path))
    _clean_usage_error(r, "configuration error", str(path), "supervision.recovery_cycles", "must be >= 1")


def test_cli_check_with_a_bad_plant_config(tmp_path):
    path = _broken(VEHICLE_YAML, "brakes.p_max_bar", -5.0, tmp_path)
    log = tmp_path / "empty.log"
    log.write_text("")
    r = run_cli("check", str(log), "--plant-config", str(path))
    _clean_usage_error(r, "configuration error", str(path), "brakes.p_max_bar")


def test_cli_plant_with_a_bad_node_config(tmp_path):
    path = _broken(PLANT_NODE_YAML, "input_step_s", "fast", tmp_path)
    r = run_cli("plant", "--bus", "virtual", "--config", str(path))
    _clean_usage_error(r, "configuration error", str(path), "input_step_s", "wrong type")


def test_cli_sim_with_a_bad_test_config(tmp_path):
    path = _broken(R13H_YAML, "criteria.j1_max_pct", 1e9, tmp_path)
    path.write_text(path.read_text() + "extra_section: {}\n")
    r = run_cli(
        "sim",
        "--amplitude",
        "4.0A",
        "--a-deg",
        "24.5",
        "--out",
        str(tmp_path / "o"),
        "--test-config",
        str(path),
    )
    _clean_usage_error(r, "configuration error", str(path), "extra_section", "unknown key")


def test_cli_names_a_broken_shipped_file(monkeypatch, capsys):
    """A shipped file a subcommand's module loads on import is a clean message too (exit 2)."""
    import hil.cli as cli

    def broken() -> None:
        raise ConfigError(Path("hil/faults/catalogue.yaml"), "quick[0]", "'x' is not a case of the catalogue")

    monkeypatch.setattr(cli, "build_parser", broken)
    assert cli.main(["faults"]) == 2
    err = capsys.readouterr().err
    assert "configuration error: hil/faults/catalogue.yaml: quick[0]" in err and "Traceback" not in err
