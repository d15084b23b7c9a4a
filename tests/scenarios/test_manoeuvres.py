"""The manoeuvre library: every file loads, a bad one names file and key, the runs give their metrics."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from hil import scenarios, settings
from hil.scenarios import COMMON_METRICS, RunSpec, load_manoeuvre, run_scenario
from hil.settings import ConfigError
from plant.params import DEFAULT_PATH as PLANT_PATH
from plant.params import PlantParams
from tests.scenarios.conftest import TINY, write_manoeuvre

NAMES = {
    "swd",
    "swd_right",
    "sis",
    "steady_0.3g",
    "steady_0.5g",
    "step_steer",
    "lane_change_1hz",
    "double_lane_change",
    "slalom",
    "brake_in_turn",
    "split_mu_braking",
    "straight_noise",
}
NO_INTERVENTION = {"straight_noise", "steady_0.3g", "lane_change_1hz"}


def test_library_has_every_manoeuvre_and_each_loads() -> None:
    lib = scenarios.library()
    assert set(lib) == NAMES
    for name, m in lib.items():
        assert m.name == name
        assert m.header.key_metric in (*COMMON_METRICS, *scenarios.KNOWN_METRICS[m.header.kind])
        assert m.relative == (name in NO_INTERVENTION), name
    split = lib["split_mu_braking"].header.road.plant_road()
    assert (split.friction_left, split.friction_right) == (1.0, 0.2)


def test_swd_series_both_directions_with_the_test_settings_a() -> None:
    """R13-H drives each direction: swd (counter-clockwise first) and swd_right differ only there,
    and both steer with the A of hil/r13h.yaml unless the file gives its own."""
    lib = scenarios.library()
    left, right = lib["swd"], lib["swd_right"]
    assert (left.params.direction, right.params.direction) == ("left", "right")
    assert replace(right.params, direction="left") == left.params
    assert replace(right.header, name="swd", description=left.header.description) == left.header
    test = scenarios._defaults()[1]
    assert left.params.a_deg is None and left.params.a_of(test) == test.campaign.a_deg
    assert replace(left.params, a_deg=30.0).a_of(test) == 30.0


@pytest.mark.parametrize(
    ("change", "key"),
    [
        (("speed_kph: 60.0", "speed_kph: -3"), "speed_kph"),
        (("seed: 3", "seed: 3, sed: 1"), "params.sed"),
        (("duration_s: 2.0", "duration_s: fast"), "params.duration_s"),
        (("metric: max_beta_deg", "metric: max_bta_deg"), "criteria[0].metric"),
        (("le: 3.0", "le: 3.0, ge: 1.0"), "criteria[0]"),
        (("kind: straight_noise", "kind: hairpin"), "kind"),
        (("unit: degrms", "unit: furlongs"), "amplitude.unit"),
    ],
)
def test_bad_file_names_file_and_key(tmp_path: Path, change: tuple[str, str], key: str) -> None:
    text = TINY.format(name="bad").replace(*change)
    assert text != TINY.format(name="bad")
    path = write_manoeuvre(tmp_path, "bad", text)
    with pytest.raises(ConfigError) as info:
        load_manoeuvre(path)
    assert info.value.path == str(path)
    assert info.value.key == key, str(info.value)


def test_file_name_must_match(tmp_path: Path) -> None:
    path = write_manoeuvre(tmp_path, "other", TINY.format(name="tiny"))
    with pytest.raises(ConfigError, match="name"):
        load_manoeuvre(path)


def test_malformed_yaml(tmp_path: Path) -> None:
    path = write_manoeuvre(tmp_path, "broken", "name: [broken\n")
    with pytest.raises(ConfigError, match="malformed YAML"):
        load_manoeuvre(path)


def test_cli_bad_options_exit_2(tmp_path: Path) -> None:
    for argv, text in (
        (["--scenarios", "hairpin"], "unknown manoeuvre"),
        (["--amplitudes", "40"], "amplitude '40'"),
        (["--controller", "fuzzy"], "unknown"),
        (["--mu", "3.0"], "mu 3.0"),
        (["--bus", "udp", "--channel", "239.74.163.2:41999", "--workers", "2"], "share one channel"),
        (["--bus", "udp", "--channel", "10.0.0.1:4000"], "multicast"),
    ):
        proc = subprocess.run(
            [sys.executable, "-c", "import sys; from hil.cli import main; sys.exit(main())", "campaign",
             *argv, "--out", str(tmp_path / "out")],
            capture_output=True,
            text=True,
            check=False,
        )
        assert proc.returncode == 2, proc.stderr
        assert text in proc.stderr
        assert "Traceback" not in proc.stderr


def test_steady_state_reaches_its_target() -> None:
    m = scenarios.library()["steady_0.3g"]
    r = run_scenario(m, RunSpec(m.name, 1.0, "passive", 80.0, 0.3, "g"))
    assert r.metrics["ay_target_g"] == 0.3
    assert r.metrics["ay_error_pct"] is not None and r.metrics["ay_error_pct"] < 2.0
    assert r.metrics["brake_time_s"] == 0.0
    assert abs(r.metrics["speed_loss_kph"] or 0.0) < 0.5  # the driver holds the speed
    # on a low-friction road the target is capped at 0.85 mu g
    low = run_scenario(m, RunSpec(m.name, 0.3, "passive", 80.0, 0.3, "g"))
    assert low.metrics["ay_target_g"] == pytest.approx(0.85 * 0.3)
    assert all(k in r.metrics for k in COMMON_METRICS)


def test_split_mu_braking_has_its_metrics() -> None:
    m = scenarios.library()["split_mu_braking"]
    r = run_scenario(m, RunSpec(m.name, 1.0, "passive", 60.0, 60.0, "bar"))
    for k in ("stopping_distance_m", "max_heading_deg", "max_lateral_deviation_m", "swa_rms_deg"):
        assert r.metrics[k] is not None, k
    assert r.metrics["swa_rms_deg"] > 1.0  # the driver counter-steers the yaw moment of the split brakes


def test_iso3888_2_path_keeps_the_body_inside_and_is_drivable() -> None:
    """The path itself: a car on it (heading along it) touches no cone, and its peak curvature
    asks for less than 1 g at 60 km/h (the least possible peak is about 0.8 g for this track)."""
    m = scenarios.library()["double_lane_change"]
    params = settings.load(PlantParams, PLANT_PATH)
    path, cones, _ = scenarios._iso3888_2(m.params, params)
    on_path = SimpleNamespace(x_m=path.x, y_m=path.y, psi_rad=path.heading)
    assert scenarios.cones_hit(on_path, cones, m.params, params) == 0  # type: ignore[arg-type]
    assert np.max(np.abs(path.curvature)) * (60.0 / 3.6) ** 2 < 9.81
    shifted = SimpleNamespace(x_m=path.x, y_m=path.y + 0.4, psi_rad=path.heading)  # 0.4 m off: cones hit
    assert scenarios.cones_hit(shifted, cones, m.params, params) > 0  # type: ignore[arg-type]


def test_double_lane_change_passive_clears_at_60_and_reports_its_highest_clean_speed() -> None:
    """ISO 3888-2 on dry road, passive car, the driver in the loop: no cone at 60 km/h; the search
    (here 3 bisection steps over 52..68 km/h) reports a speed driven clean and the lowest driven
    with a hit, 2 km/h apart."""
    lib = scenarios.library()["double_lane_change"]
    m = replace(lib, params=replace(lib.params, search_steps=3, search_lo_kph=52.0, search_hi_kph=68.0))
    r = run_scenario(m, RunSpec(m.name, 1.0, "passive", 60.0, None, None))
    assert r.metrics["cones_hit"] == 0.0 and r.passed, r.why
    assert (r.metrics["max_lateral_error_m"] or 1.0) < 0.15
    clean, hit = r.metrics["max_clean_entry_kph"], r.metrics["min_hit_entry_kph"]
    assert clean is not None and hit is not None
    assert clean >= 60.0 and hit - clean == 2.0


def test_brake_in_turn_circle_is_held_without_oscillation_and_the_passive_car_follows_iso_7975() -> None:
    """ISO 7975 on dry road, passive car, 50 bar (~0.35 g): the preview driver holds the 0.5 g circle
    at 80 km/h without oscillating (steering-rate RMS and the angle's content above 1 Hz, over the
    circle's second half), the wheel is held from brake onset, and 1 s after it the car has slowed
    by about the brake level and stays stable: little sideslip and a yaw rate between the one of
    its speed on the same circle and 1.5 times the initial one (braking shifts load to the front
    axle: the car turns in). The same manoeuvre driven by the path follower oscillates, and the
    metrics and the verdict show it."""
    m = scenarios.library()["brake_in_turn"]
    spec = RunSpec(m.name, 1.0, "passive", 80.0, 50.0, "bar")
    r = run_scenario(m, spec)
    got = r.metrics
    assert r.passed, r.why
    assert got["ay_before_g"] == pytest.approx(0.5, abs=0.015)
    assert (got["swa_rate_rms_dps"] or 99.0) < 10.0  # the path follower's: 609 deg/s
    assert (got["swa_osc_rms_deg"] or 99.0) < 0.5  # the path follower's: 38 deg
    assert got["swa_held_deg"] == pytest.approx(0.0, abs=1e-9)
    assert 0.25 < (got["decel_1s_g"] or 0.0) < 0.45
    assert abs(got["beta_1s_deg"] or 99.0) < 3.0
    v1_over_v0 = 1.0 - (got["decel_1s_g"] or 0.0) * 9.81 / (80.0 / 3.6)
    assert v1_over_v0 < (got["yaw_rate_ratio_1s"] or 0.0) < 1.5
    follower = replace(m, header=replace(m.header, driver=replace(m.header.driver, preview_times_s=())))
    old = run_scenario(follower, spec)  # (a circle entered along the clothoid, too)
    assert (old.metrics["swa_rate_rms_dps"] or 0.0) > 100.0
    assert (old.metrics["swa_osc_rms_deg"] or 0.0) > 5.0
    assert not old.passed and any("swa_rate_rms_dps" in w for w in old.why)


def test_split_mu_driver_counter_steers_without_oscillating() -> None:
    """Split-mu braking (no ABS), passive car: the preview driver counter-steers the yaw moment and
    holds the lane without a steering oscillation while the car brakes above 5 m/s."""
    m = scenarios.library()["split_mu_braking"]
    r = run_scenario(m, RunSpec(m.name, 1.0, "passive", 80.0, 60.0, "bar"))
    assert r.passed, r.why
    assert (r.metrics["swa_osc_rms_deg"] or 99.0) < 3.0  # the path follower's: 38 deg
    assert (r.metrics["swa_rate_rms_dps"] or 99.0) < 50.0  # the path follower's: 517 deg/s
    assert (r.metrics["max_lateral_deviation_m"] or 99.0) < 0.3
