"""ecu/controller.yaml loads, and bad values are errors that name the key."""

from __future__ import annotations

import copy
import math

import pytest
import yaml

from ecu.config import DEFAULT_PATH, ControllerConfig
from hil.settings import ConfigError, from_mapping, load

RAW = yaml.safe_load(DEFAULT_PATH.read_text())


def test_default_file_loads_with_table_1_and_table_2_values():
    cfg = load(ControllerConfig, DEFAULT_PATH)
    v = cfg.vehicle
    assert (v.mass_kg, v.yaw_inertia_kgm2, v.lf_m, v.lr_m, v.track_m) == (1962.0, 3382.0, 1.10, 1.57, 1.62)
    assert (v.roll_stiffness_front_nmprad, v.roll_stiffness_rear_nmprad) == (60000.0, 50000.0)
    o = cfg.ocp
    assert (o.ts_s, o.np_steps, o.nc_steps) == (0.02, 3, 1)
    assert o.e_max_radps == pytest.approx(math.radians(6.0))
    assert o.alpha_r_max_rad == pytest.approx(math.radians(4.5))
    # Force bounds follow from p_max: F = -p * gain / r.
    assert cfg.brakes.f_min_front_n == pytest.approx(-180.0 * 14.6 / 0.365)


def _with(path: tuple[str, ...], value: object) -> dict:
    data = copy.deepcopy(RAW)
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


def test_unknown_key_names_the_key():
    data = copy.deepcopy(RAW)
    data["weights"]["q_alpha"] = 1.0
    with pytest.raises(ConfigError, match="q_alpha"):
        from_mapping(ControllerConfig, data, "controller.yaml")


def test_missing_key_names_the_key():
    data = copy.deepcopy(RAW)
    del data["brakes"]["p_max_bar"]
    with pytest.raises(ConfigError, match="p_max_bar"):
        from_mapping(ControllerConfig, data, "controller.yaml")


@pytest.mark.parametrize(
    ("path", "value", "key"),
    [
        (("vehicle", "mass_kg"), -1.0, "vehicle.mass_kg"),
        (("references", "b_ref"), 1.5, "references.b_ref"),
        (("ocp", "e_max_dps"), 0.0, "ocp.e_max_dps"),
        (("ocp", "ipopt", "tol"), 0.5, "ocp.ipopt.tol"),
        (("weights", "q_alpha_r"), -3.0, "weights.q_alpha_r"),
        (("brakes", "p_max_bar"), 1000.0, "brakes.p_max_bar"),
    ],
)
def test_out_of_range_value_names_the_key(path, value, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")) as info:
        from_mapping(ControllerConfig, _with(path, value), "controller.yaml")
    assert "controller.yaml" in str(info.value)


def test_wrong_type_is_rejected():
    with pytest.raises(ConfigError, match="np_steps"):
        from_mapping(ControllerConfig, _with(("ocp", "np_steps"), 2.5), "controller.yaml")


def test_control_horizon_longer_than_prediction_horizon_is_rejected():
    with pytest.raises(ConfigError, match="nc_steps"):
        from_mapping(ControllerConfig, _with(("ocp", "nc_steps"), 5), "controller.yaml")
