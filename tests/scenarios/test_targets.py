"""The sine-with-dwell targets: the swing-back metric, the per-friction table and its verdicts."""

from __future__ import annotations

import io
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from hil import scenarios
from hil.campaign import load_matrix, parse_amplitude_items, plan, resolve_manoeuvres, run_campaign
from hil.scenarios import KNOWN_METRICS, yaw_overshoot_dps
from hil.settings import ConfigError
from hil.targets import SwdTargets, markdown, swd_table

MATRIX = Path(scenarios.__file__).parent / "matrices" / "friction_swd.yaml"
KINDS = {"swd": "swd", "swd_right": "swd", "steady_0.3g": "steady_state"}


def _entry(controller: str, mu: float = 0.5, amplitude: float = 5.0, scenario: str = "swd", **m: Any) -> dict:
    values = {
        "J1_pct": 0.0, "J2_pct": 0.0, "max_beta_deg": 3.0, "yaw_overshoot_dps": 1.0,
        "lateral_displacement_m": 3.0, "r13h_pass": 1.0,
    }  # fmt: skip
    values.update(m)
    rid = f"{scenario}_mu{mu:g}_{amplitude:g}A_{controller}"
    return {"id": rid, "scenario": scenario, "mu": mu, "speed_kph": 80.0, "amplitude": amplitude,
            "controller": controller, **values}  # fmt: skip


def _passive(**m: Any) -> dict:
    base = {"max_beta_deg": 30.0, "lateral_displacement_m": 2.5, "J1_pct": 80.0, "r13h_pass": 0.0}
    return _entry("passive", **{**base, **m})


def _rows(entries: list[dict], targets: SwdTargets | None = None) -> dict[str, dict]:
    return {r["controller"]: r for r in swd_table(entries, KINDS, targets or SwdTargets())}


def test_overshoot_is_the_swing_past_straight_ahead_after_the_steer() -> None:
    t = np.arange(0.0, 4.0, 0.01)
    # left first: positive lobe, negative lobe ending at T0 = 2.0 s, then a swing back to +3 deg/s
    r = np.where(t < 1.0, 0.3, np.where(t < 2.0, -0.4, np.radians(3.0) * np.sin(np.pi * (t - 2.0) / 2.0)))
    ts = SimpleNamespace(t_s=t, yaw_rate_radps=r)
    assert yaw_overshoot_dps(ts, 2.0, +1.0) == pytest.approx(3.0, rel=1e-3)  # type: ignore[arg-type]
    # the same run seen clockwise first: the swing back is away from the first steer's side
    assert yaw_overshoot_dps(ts, 2.0, -1.0) == 0.0  # type: ignore[arg-type]
    # nothing after T0
    assert yaw_overshoot_dps(ts, 9.0, +1.0) == 0.0  # type: ignore[arg-type]
    assert "yaw_overshoot_dps" in KNOWN_METRICS["swd"]


def test_an_esc_row_meeting_every_target() -> None:
    rows = _rows([_passive(), _entry("implicit"), _entry("explicit", J1_pct=0.5)])
    assert rows["implicit"]["met"] is True and rows["implicit"]["misses"] == []
    assert rows["explicit"]["met"] is True
    assert rows["explicit"]["max_dJ_pp"] == pytest.approx(0.5)
    assert rows["implicit"]["below_passive"] == "1/1"
    assert rows["implicit"]["min_displacement_margin_m"] == pytest.approx(0.5)
    # the passive car's row gives the figures, no verdict
    assert rows["passive"]["met"] is None and rows["passive"]["r13h_fails"] == 1


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"J1_pct": 35.0}, "J1 35.0 %"),
        ({"J2_pct": 21.0}, "J2 21.0 %"),
        ({"max_beta_deg": 5.2}, "sideslip 5.2 deg (limit 5)"),
        ({"yaw_overshoot_dps": 5.5}, "overshoot 5.5 deg/s"),
        ({"lateral_displacement_m": 2.4}, "lateral displacement -0.10 m"),
        ({"J1_pct": None}, "J1 not measured"),
        ({"yaw_overshoot_dps": math.nan}, "overshoot not measured"),
    ],
)
def test_each_target_missed_is_named_with_its_run(change: dict, words: str) -> None:
    row = _rows([_passive(), _entry("implicit", **change)])["implicit"]
    assert row["met"] is False
    assert any(words in m and m.startswith("swd_mu0.5_5A_implicit") for m in row["misses"]), row["misses"]


def test_sideslip_no_larger_than_the_passive_cars_and_the_low_friction_limit() -> None:
    # the passive car understeers at 3 deg: an ESC at 3.5 deg meets the absolute limit but not this one
    esc = _entry("implicit", mu=0.3, max_beta_deg=3.5)
    row = _rows([_passive(mu=0.3, max_beta_deg=3.0), esc])["implicit"]
    assert row["below_passive"] == "0/1" and row["beta_limit_deg"] == 8.0
    assert any("sideslip 3.50 deg above the passive car's 3.00" in m for m in row["misses"])
    ok = _rows([_passive(mu=0.3, max_beta_deg=9.0), _entry("implicit", mu=0.3, max_beta_deg=7.9)])["implicit"]
    assert ok["met"] is True and ok["below_passive"] == "1/1"
    # an ESC with nothing to do equals the passive car: met, not counted as below
    same = _rows([_passive(max_beta_deg=1.0), _entry("implicit", max_beta_deg=1.02)])["implicit"]
    assert same["met"] is True and same["below_passive"] == "0/1"


def test_a_check_that_cannot_be_made_is_a_miss() -> None:
    row = _rows([_entry("explicit")])["explicit"]
    assert row["met"] is False
    assert any("no passive run" in m for m in row["misses"])
    assert any("no implicit run" in m for m in row["misses"])


def test_explicit_against_its_own_nmpc_run_by_run() -> None:
    entries = [
        _passive(), _passive(amplitude=6.5),
        _entry("implicit_adaptive", J2_pct=2.0), _entry("implicit_adaptive", amplitude=6.5),
        _entry("explicit_adaptive", J2_pct=0.0), _entry("explicit_adaptive", amplitude=6.5, J1_pct=0.4),
    ]  # fmt: skip
    row = _rows(entries)["explicit_adaptive"]
    assert row["partner"] == "implicit_adaptive"
    assert row["max_dJ_pp"] == pytest.approx(2.0) and row["runs_over_dJ"] == 1
    assert row["met"] is False


def test_rows_by_friction_high_to_low_and_only_swd_runs() -> None:
    entries = [_passive(mu=0.3), _entry("implicit", mu=0.3), _passive(mu=1.0), _entry("implicit", mu=1.0)]
    entries.append(_entry("implicit", scenario="steady_0.3g", max_beta_deg=99.0))
    entries.append(_entry("implicit", scenario="swd_right", mu=1.0))
    rows = swd_table(entries, KINDS, SwdTargets())
    assert [(r["mu"], r["controller"]) for r in rows] == [(1.0, "passive"), (1.0, "implicit"),
                                                          (0.3, "passive"), (0.3, "implicit")]  # fmt: skip
    # swd_right has no passive run of its own: its cell is not the swd run's
    assert rows[1]["runs"] == 2 and rows[1]["below_passive"] == "1/1" and rows[1]["met"] is False
    table = markdown(rows)
    assert table.count("\n") == 5 and "| 0.3 | implicit | 1 |" in table


def test_the_shipped_matrix_plans_the_friction_series() -> None:
    m = load_matrix(MATRIX)
    assert m.swd_targets == SwdTargets()
    runs = plan(
        resolve_manoeuvres(list(m.scenarios)),
        mu=list(m.mu),
        controllers=list(m.controllers),
        amplitudes=parse_amplitude_items(m.amplitudes),
        speeds_kph=None,
    )
    assert len(runs) == 2 * 4 * 3 * 11


def test_a_bad_target_names_the_file_and_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "m.yaml"
    bad.write_text(MATRIX.read_text().replace("overshoot_max_dps: 5.0", "overshoot_max_dps: -1.0"))
    with pytest.raises(ConfigError, match=r"m\.yaml: swd_targets\.overshoot_max_dps"):
        load_matrix(bad)
    bad.write_text(MATRIX.read_text().replace("dj_max_pp:", "dj_max:"))
    with pytest.raises(ConfigError, match=r"swd_targets.*dj_max"):
        load_matrix(bad)


def test_a_campaign_with_targets_judges_them(tmp_path: Path) -> None:
    """A 1.5A sine with dwell, passive and implicit: the table lands in summary.json with its verdict."""
    runs = plan(resolve_manoeuvres(["swd"]), mu=[1.0], controllers=["passive", "implicit"],
                amplitudes=parse_amplitude_items(["1.5A"]), speeds_kph=None)  # fmt: skip
    tight = SwdTargets(beta_max_deg=0.1)
    result = run_campaign(runs, tmp_path, report=True, swd_targets=tight, stream=io.StringIO())
    block = result.summary["swd_targets"]
    rows = {r["controller"]: r for r in block["rows"]}
    assert set(rows) == {"passive", "implicit"}
    # at 1.5A nothing is at its limit: the ESC does not brake and equals the passive car
    by_ctrl = {e["controller"]: e for e in result.summary["runs"]}
    imp, pas = by_ctrl["implicit"], by_ctrl["passive"]
    assert imp["max_beta_deg"] == pytest.approx(pas["max_beta_deg"], abs=0.05)
    assert rows["implicit"]["below_passive"] == "0/1"
    assert imp["yaw_overshoot_dps"] is not None
    # the only target missed is the tightened sideslip limit
    assert block["met"] is False
    assert [m.split(": ")[1] for m in rows["implicit"]["misses"]] == [
        f"sideslip {imp['max_beta_deg']:.1f} deg (limit 0.1)"
    ]
    assert (tmp_path / "report.html").read_text().count("Sine-with-dwell targets: NOT met") == 1
