"""Campaigns: the product, resume, the same results whatever the workers, Dask, the relative criterion."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import Any

import pytest

from ecu.interface import BrakeRequest, SensorData
from hil import campaign, campaign_report, scenarios
from hil.campaign import CampaignError, PlannedRun, parse_amplitude_items, plan, run_campaign
from hil.scenarios import Manoeuvre, RunSpec, judge_relative, run_scenario

VOLATILE = {"wall_s", "cpu_s"}


def _stable(entries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in e.items() if k not in VOLATILE} for e in entries]


def test_product_and_amplitude_items() -> None:
    lib = scenarios.library()
    mans = [lib["swd"], lib["straight_noise"], lib["slalom"]]
    amps = parse_amplitude_items(["4.0A", "6.5A", "5degrms"])
    runs = plan(mans, mu=[1.0, 0.5], controllers=["passive", "explicit"], amplitudes=amps)
    ids = [r.spec.run_id for r in runs]
    assert len(ids) == len(set(ids))
    # swd: 2 amplitudes x 2 mu x 2 controllers; slalom (no amplitude): 2 mu x 2 controllers;
    # straight_noise: 1 amplitude x 2 mu x (2 controllers + the implicit reference)
    assert sum(r.spec.scenario == "swd" for r in runs) == 8
    assert sum(r.spec.scenario == "slalom" for r in runs) == 4
    noise = [r for r in runs if r.spec.scenario == "straight_noise"]
    assert len(noise) == 6
    assert {r.spec.amplitude for r in noise} == {5.0}
    assert [r.spec.controller for r in noise if r.reference_only] == ["implicit", "implicit"]
    # with implicit among the controllers, no extra run
    runs2 = plan([lib["straight_noise"]], mu=[1.0], controllers=["implicit", "passive"])
    assert [(r.spec.controller, r.reference_only) for r in runs2] == [("implicit", False), ("passive", False)]
    assert plan([lib["swd"]], mu=[1.0], controllers=["passive"], speeds_kph=[60.0])[0].spec.speed_kph == 60.0


@pytest.mark.parametrize("bad", ["4.0", "x1A", "0deg", "-2g"])
def test_bad_amplitude_item(bad: str) -> None:
    with pytest.raises(CampaignError, match="amplitude"):
        parse_amplitude_items([bad])


def _tiny_runs(
    tiny: Manoeuvre, mus: list[float], controllers: tuple[str, ...] = ("passive",), rms_deg: float = 2.0
) -> list[PlannedRun]:
    specs = [RunSpec("tiny", m, c, 60.0, rms_deg, "degrms") for m in mus for c in controllers]
    return [PlannedRun(spec, tiny) for spec in specs]


def test_resume_runs_only_what_is_missing(tmp_path: Path, tiny: Manoeuvre) -> None:
    runs = _tiny_runs(tiny, [1.0, 0.5])
    out = tmp_path / "c"
    first = run_campaign(runs, out, workers=1, stream=io.StringIO(), report=False)
    assert (first.ran, first.skipped) == (2, 0)
    victim = out / "runs" / f"{runs[1].spec.run_id}.json"
    victim.unlink()
    log = io.StringIO()
    second = run_campaign(runs, out, workers=1, stream=log, report=False)
    assert (second.ran, second.skipped) == (1, 1)
    lines = [ln for ln in log.getvalue().splitlines() if ln.startswith("[")]
    assert len(lines) == 1 and runs[1].spec.run_id in lines[0]
    assert _stable(first.entries) == _stable(second.entries)
    summary = json.loads((out / "summary.json").read_text())
    assert [e["id"] for e in summary["runs"]] == [r.spec.run_id for r in runs]
    assert summary["pass_rates"]["tiny"]["runs"] == 2


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_same_results_at_one_and_two_workers(
    tmp_path: Path, tiny: Manoeuvre, method: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The same entries and records in one process (the explicit block reused from run to run,
    each run after one that braked) as on two worker processes (other runs before each), forked
    from this process (this process's modules, its reused blocks) or spawned."""
    if method == "fork" and campaign._start_method() != "fork":
        pytest.skip("fork is not safe here (threads in this process, or not a POSIX system)")
    monkeypatch.setattr(campaign, "_start_method", lambda: method)
    runs = _tiny_runs(tiny, [1.0, 0.6, 0.3], ("passive", "explicit"), 20.0)
    one = run_campaign(runs, tmp_path / "one", workers=1, stream=io.StringIO(), report=False)
    two = run_campaign(runs, tmp_path / "two", workers=2, stream=io.StringIO(), report=True)
    assert _stable(one.entries) == _stable(two.entries)
    assert all(e["brake_time_s"] > 0.0 for e in one.entries if e["controller"] == "explicit")
    pids = {json.loads((tmp_path / "two" / "runs" / f"{r.spec.run_id}.json").read_text())["worker_pid"]
            for r in runs}
    assert len(pids) == 2 and os.getpid() not in pids
    for r in runs:
        name = f"{r.spec.run_id}.csv"
        assert _signals(tmp_path / "one" / "runs" / name) == _signals(tmp_path / "two" / "runs" / name)
    _check_report(tmp_path / "two", runs)


def _check_report(out: Path, runs: list[PlannedRun]) -> None:
    """report.html: both heat maps, the per-scenario pass rates, the ESC-on vs passive table (one
    row per ESC run with a passive run in its cell, differences ESC minus passive) and every run's
    figure."""
    page = (out / "report.html").read_text()
    for name in ("heatmap.png", "difference.png"):
        assert f"<img src='{name}'>" in page and (out / name).stat().st_size > 1000
    assert "<h2>Pass rates</h2>" in page
    for r in runs:
        assert f"<img src='plots/{r.spec.run_id}.png'" in page
        assert (out / "plots" / f"{r.spec.run_id}.png").stat().st_size > 1000
    summary = json.loads((out / "summary.json").read_text())
    rows = campaign_report.difference_rows(summary)
    assert len(rows) == sum(r.spec.controller != "passive" for r in runs)
    by = {(e["mu"], e["controller"]): e for e in summary["runs"]}
    for row in rows:
        esc, passive = by[(row["mu"], row["controller"])], by[(row["mu"], "passive")]
        mine, theirs, diff = row["values"]["brake_time_s"]
        assert (mine, theirs) == (esc["brake_time_s"], passive["brake_time_s"]) and diff == mine - theirs
    assert rows and page.count("<tr><td>tiny 60 km/h 20degrms</td>") == len(rows)


def test_longest_runs_start_first() -> None:
    """The double lane change (a bisection: five drives) first, the implicit NMPC's runs before the
    explicit's and the passive's of the same manoeuvre; ties in plan order."""
    lib = scenarios.library()
    runs = plan([lib["step_steer"], lib["double_lane_change"], lib["straight_noise"]], mu=[1.0, 0.5],
                controllers=["passive", "explicit", "implicit"])
    order = campaign.longest_first(runs)
    assert sorted(r.spec.run_id for r in order) == sorted(r.spec.run_id for r in runs)
    assert [r.spec.scenario for r in order[:6]] == ["double_lane_change"] * 6
    assert [r.spec.controller for r in order[:3]] == ["implicit", "implicit", "explicit"]
    costs = [campaign.expected_cost(r) for r in order]
    assert costs == sorted(costs, reverse=True)
    step = [r for r in order if r.spec.scenario == "step_steer" and r.spec.controller == "passive"]
    assert [r.spec.mu for r in step] == [1.0, 0.5]


def _signals(path: Path) -> list[list[str]]:
    """The CSV's rows without the compute-time column (CPU time, not a result)."""
    rows = [line.split(",") for line in path.read_text().splitlines()]
    drop = rows[0].index("solve_ms")
    return [r[:drop] + r[drop + 1 :] for r in rows]


def test_dask_local_cluster(tmp_path: Path, tiny: Manoeuvre) -> None:
    runs = _tiny_runs(tiny, [1.0, 0.4])
    ref = run_campaign(runs, tmp_path / "ref", workers=1, stream=io.StringIO(), report=False)
    log = io.StringIO()
    dask = run_campaign(runs, tmp_path / "dask", scheduler="local:2", stream=log, report=False)
    assert dask.executor.startswith("dask LocalCluster")
    assert _stable(ref.entries) == _stable(dask.entries)
    assert log.getvalue().count("\n[") + log.getvalue().startswith("[") == 2


class _ConstantBrake:
    """A controller that brakes 20 bar on the front wheels at every tick."""

    period_s = 0.02

    def reset(self) -> None:
        pass

    def step(self, sensors: SensorData) -> BrakeRequest:
        return BrakeRequest(p_bar=(20.0, 20.0, 0.0, 0.0), active=True)


def test_no_intervention_criterion_fails_a_braking_controller(
    tiny: Manoeuvre, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = scenarios.controllers.make_controller
    monkeypatch.setattr(
        scenarios.controllers,
        "make_controller",
        lambda name, **kw: _ConstantBrake() if name == "braking" else real(name, **kw),
    )
    passive = run_scenario(tiny, RunSpec("tiny", 1.0, "passive", 60.0, 2.0, "degrms"))
    braking = run_scenario(tiny, RunSpec("tiny", 1.0, "braking", 60.0, 2.0, "degrms"))
    assert braking.metrics["brake_time_s"] == pytest.approx(2.0, abs=0.03)
    assert braking.metrics["max_request_bar"] == pytest.approx(20.0, abs=0.1)
    assert braking.passed  # the absolute criteria alone do not see it ...
    [check] = judge_relative(tiny, braking.metrics, passive.metrics)  # ... the relative one does
    assert not check.ok and check.metric == "brake_time_s"
    [same] = judge_relative(tiny, passive.metrics, passive.metrics)
    assert same.ok
    [missing] = judge_relative(tiny, passive.metrics, None)
    assert not missing.ok
    # through the campaign's judgement, with the braking run as the implicit reference of its cell
    entries = {"p": passive.entry(), "b": braking.entry()}
    entries["p"]["id"], entries["b"]["id"] = "p", "b"
    runs = [
        PlannedRun(passive.spec, tiny),
        PlannedRun(RunSpec("tiny", 1.0, "implicit", 60.0, 2.0, "degrms"), tiny),
    ]
    campaign.judge({runs[0].spec.run_id: entries["p"], runs[1].spec.run_id: entries["b"]}, runs)
    assert entries["p"]["pass"]  # passive brakes less than the (braking) reference: passes
    campaign.judge({runs[0].spec.run_id: entries["b"], runs[1].spec.run_id: entries["p"]}, runs)
    assert not entries["b"]["pass"] and any("implicit +" in w for w in entries["b"]["why"])
