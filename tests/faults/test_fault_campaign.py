"""The fault campaign over udp: plant and ECU processes, the gateway between them, both segments recorded.

The reduced campaign (a few fault classes in lockstep, kill -9 of the ECU in
realtime) runs in ``make test``; the full one is marked slow. The ECU runs the
implicit NMPC, so the faults hit an ECU that is braking (up to p_max in the dwell).
"""

from __future__ import annotations

import json

import pytest
from faultkit import run_cli

from ecu.nodeconfig import DEFAULT_PATH as ECU_CONFIG
from ecu.nodeconfig import NodeConfig
from hil import settings
from hil.faults.campaign import CASES, QUICK, run_campaign

SUP = settings.load(NodeConfig, ECU_CONFIG).supervision
N_MS = SUP.timeout_cycles * 20.0
CONTROLLER = "implicit"


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    return run_campaign(
        controller=CONTROLLER, work_dir=tmp_path_factory.mktemp("faults"), only=(*QUICK, "stuck", "kill_ecu")
    )


def test_quick_campaign_every_fault_detected_nothing_unsafe_nothing_lost(quick):
    assert {r.fault for r in quick.cases} == {*QUICK, "stuck", "kill_ecu"}
    for r in quick.cases:
        assert r.injected and r.frames_affected >= 0, r.to_json()
        assert r.detected, r.to_json()
        assert r.unsafe_requests == 0 and r.ramp_violations == 0, r.to_json()
        assert r.lost_frames == 0 and r.unaccounted_frames == 0, r.to_json()
        assert r.recovered, r.to_json()
        assert r.max_request_bar <= SUP.p_max_bar
    for b in quick.baselines:  # the same loops without a fault: no alarm, nothing lost
        assert b.lost_frames == 0 and b.unsafe_requests == 0 and not b.detected
    assert quick.baselines[0].false_alarms == 0  # lockstep: exact


def test_lockstep_detection_within_n_cycles_and_degraded_ramp_reaches_zero(quick):
    by = {r.fault: r for r in quick.cases}
    for name in QUICK:
        r = by[name]
        assert r.mode == "lockstep" and r.false_alarms == 0, r.to_json()
        assert 0.0 <= r.detection_ms <= N_MS + 1e-6, r.to_json()
    for name in ("crc", "counter_freeze", "stale"):
        r = by[name]
        assert r.reaction == "degraded" and r.extra["degraded_ticks"] > 0
        # degraded within N cycles of the onset, then the ramp from the last request to 0 at the
        # configured rate (rounded up to whole ticks)
        assert r.extra["degraded_at_ms"] <= N_MS + 1e-6
        p0 = r.extra["p_req_max_before_degraded_bar"]
        bound = r.extra["degraded_at_ms"] + p0 / SUP.ramp_down_bar_per_s * 1e3 + 20.0
        assert r.safe_state_ms is not None and r.safe_state_ms <= bound + 1e-6, r.to_json()
        assert r.recovery_ms <= SUP.recovery_cycles * 20.0 + 1e-6
    assert by["stale"].detection_ms == pytest.approx(N_MS)
    assert by["unknown_id"].extra["ecu_rejected"]["unknown_id"] == by["unknown_id"].frames_affected
    assert by["unknown_id"].extra["degraded_ticks"] == 0  # discarded and counted, control continues
    # fully absorbed: the requests equal the fault-free run's, tick by tick (lockstep is deterministic)
    assert by["unknown_id"].extra["max_request_deviation_bar"] == 0.0
    assert by["crc"].extra["max_request_deviation_bar"] > 0.0  # degraded mode did change them


def test_stuck_yaw_rate_behind_intact_e2e_is_caught_by_the_plausibility_bit(quick):
    r = next(r for r in quick.cases if r.fault == "stuck")
    assert r.detected_by == "ESC_Status ESC_Fault_Plausibility", r.to_json()
    assert r.extra["ecu_rejected"] == {k: 0 for k in r.extra["ecu_rejected"]}  # every frame was valid
    # frozen-value check: K identical frames while ay moves (in the dwell the steering is still)
    assert 0.0 < r.detection_ms <= 200.0, r.to_json()
    assert r.extra["degraded_ticks"] > 0 and r.recovered
    assert r.extra["max_request_deviation_bar"] > 0.0  # what the frozen value did before detection


def test_requests_stopping_release_the_hydraulics(quick):
    by = {r.fault: r for r in quick.cases}
    r = by["request_stop"]
    assert r.detected_by.startswith("plant") and r.extra["plant_failsafe_steps"] > 0
    assert r.extra["failsafe_violations"] == 0  # no request applied while released
    assert r.extra["p_act_max_at_failsafe_bar"] > 10.0  # it was braking when the requests stopped
    k = by["kill_ecu"]
    assert k.mode == "realtime" and k.detected and k.extra["failsafe_violations"] == 0
    # released while the ECU was down (it restarts within a few tenths of a second)
    assert k.extra["p_act_max_at_fault_end_bar"] < 0.1 * k.extra["p_act_max_at_failsafe_bar"] + 0.5
    assert k.extra["requests_resume_s"] is not None  # the restarted ECU took over again


def test_campaign_json_has_the_issue_fields(quick, tmp_path):
    d = json.loads(quick.to_json())
    for case in d["cases"]:
        for key in (
            "fault",
            "injected",
            "detected",
            "detection_ms",
            "safe_state_ms",
            "recovered",
            "unsafe_requests",
            "lost_frames",
        ):
            assert key in case
    assert d["summary"]["detected"] == len(d["cases"])


def test_cli_rejects_unknown_cases_and_a_bad_amplitude(tmp_path):
    r = run_cli("faults", "--json", str(tmp_path / "f.json"), "--only", "melt")
    assert r.returncode == 2 and "unknown case(s) melt" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("faults", "--json", str(tmp_path / "f.json"), "--a-deg", "-3")
    assert r.returncode == 2 and "--a-deg" in r.stderr


@pytest.mark.slow
def test_full_campaign(tmp_path):
    r = run_cli(
        "faults", "--json", str(tmp_path / "faults.json"), "--work-dir", str(tmp_path / "w"), timeout=900
    )
    d = json.loads((tmp_path / "faults.json").read_text())
    s = d["summary"]
    assert s["classes"] == len(CASES) >= 12
    defined = [c for c in d["cases"] if c["reaction"] != "none_defined"]
    assert len(defined) >= 12 and all(c["detected"] for c in defined)
    assert s["unsafe_requests"] == 0 and s["lost_frames"] == 0 and s["ramp_violations"] == 0
    assert not s["not_recovered"]
    lock = [c for c in defined if c["mode"] == "lockstep" and c["kind"] != "sensor"]
    assert all(c["detection_ms"] <= 80.0 for c in lock if c["fault"] != "stuck")
    assert next(c for c in lock if c["fault"] == "stuck")["detection_ms"] <= 200.0
    sensor = [c for c in d["cases"] if c["kind"] == "sensor"]  # in-process: the sensor model's faults
    assert len(sensor) == 7 and all(c["bus"] == "none" and c["detected"] for c in sensor)
    flood = next(c for c in d["cases"] if c["fault"] == "flood")
    assert flood["extra"]["bus_load"] >= 0.9
    assert r.returncode in (0, 1) and "Traceback" not in r.stderr
