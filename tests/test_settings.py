"""The settings loader rejects every malformed file with file, key and reason."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import pytest

from dbc.fieldmeta import meta
from hil.settings import ConfigError, config_hash, load


@dataclass(frozen=True)
class Brake:
    gain_nm_per_bar: float = field(metadata=meta("Nm/bar", gt=0.0, le=100.0))
    limits: tuple[float, float] = (0.0, 180.0)


@dataclass(frozen=True)
class Example:
    mass_kg: float = field(metadata=meta("kg", gt=0.0))
    samples: int = field(metadata={"ge": 1})
    brake: Brake
    mode: Literal["lockstep", "realtime"] = "lockstep"
    label: str | None = None


GOOD = """\
mass_kg: 1962          # an int is accepted as a float
samples: 3
brake:
  gain_nm_per_bar: 14.6
  limits: [0, 160]
mode: realtime
"""


def write(tmp_path, text: str):
    p = tmp_path / "example.yaml"
    p.write_text(text)
    return p


def test_good_file_loads_into_frozen_dataclass(tmp_path):
    cfg = load(Example, write(tmp_path, GOOD))
    assert cfg.mass_kg == 1962.0 and isinstance(cfg.mass_kg, float)
    assert cfg.brake.limits == (0.0, 160.0)
    assert cfg.mode == "realtime" and cfg.label is None
    with pytest.raises(AttributeError):
        cfg.mass_kg = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("text", "key", "reason"),
    [
        (GOOD + "colour: red\n", "colour", "unknown key"),
        (GOOD.replace("  limits", "  limitz"), "brake.limitz", "unknown key"),
        (GOOD.replace("samples: 3\n", ""), "samples", "missing key"),
        (GOOD.replace("  gain_nm_per_bar: 14.6\n", ""), "brake.gain_nm_per_bar", "missing key"),
        (GOOD.replace("1962", "heavy"), "mass_kg", "expected a number"),
        (GOOD.replace("1962", "true"), "mass_kg", "expected a number"),
        (GOOD.replace("samples: 3", "samples: 2.5"), "samples", "expected an integer"),
        (GOOD.replace("1962", "-5"), "mass_kg", "must be > 0.0 kg"),
        (GOOD.replace("14.6", "500"), "brake.gain_nm_per_bar", "must be <= 100.0 Nm/bar"),
        (GOOD.replace("samples: 3", "samples: 0"), "samples", "must be >= 1"),
        (GOOD.replace("1962", ".nan"), "mass_kg", "must be finite"),
        (GOOD.replace("[0, 160]", "[0, 160, 200]"), "brake.limits", "expected 2 items"),
        (GOOD.replace("[0, 160]", "[0, fast]"), "brake.limits[1]", "expected a number"),
        (GOOD.replace("mode: realtime", "mode: turbo"), "mode", "one of 'lockstep', 'realtime'"),
        (
            GOOD.replace("brake:\n  gain_nm_per_bar: 14.6\n  limits: [0, 160]", "brake: 7"),
            "brake",
            "expected a mapping",
        ),
    ],
)
def test_bad_values_name_file_key_and_reason(tmp_path, text, key, reason):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load(Example, path)
    message = str(info.value)
    assert message.startswith(f"{path}: {key}: "), message
    assert reason in message
    assert info.value.key == key


def test_malformed_yaml_names_line(tmp_path):
    path = write(tmp_path, "mass_kg: [1, 2\nsamples: 3\n")
    with pytest.raises(ConfigError, match=r"malformed YAML: line \d+"):
        load(Example, path)


def test_top_level_must_be_a_mapping(tmp_path):
    with pytest.raises(ConfigError, match="top level must be a mapping"):
        load(Example, write(tmp_path, "- 1\n- 2\n"))


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load(Example, tmp_path / "nope.yaml")


def test_config_hash_is_stable_and_sensitive(tmp_path):
    a = load(Example, write(tmp_path, GOOD))
    b = load(Example, write(tmp_path, GOOD + "\n# a comment changes nothing\n"))
    c = load(Example, write(tmp_path, GOOD.replace("14.6", "14.7")))
    assert config_hash(a) == config_hash(b) != config_hash(c)


def test_field_metadata_keeps_the_bounds_given_and_refuses_a_misspelt_one():
    assert meta("s", gt=0.0, le=1.0) == {"unit": "s", "gt": 0.0, "le": 1.0}
    assert meta("-", ge=0) == {"unit": "-", "ge": 0}
    assert meta("deg") == {"unit": "deg"}
    with pytest.raises(TypeError, match="lte"):
        meta("s", lte=1.0)  # type: ignore[call-arg]
