"""The fault campaign's fast path: the gateway between the plant node and the ECU node in one process.

The in-process loop (:class:`hil.faults.campaign.InProcessFaultLoop`) and the udp lockstep
loop (:class:`hil.faults.campaign.FaultLoop`, plant and ECU processes) run the same nodes,
frames and gateway: for deterministic lockstep classes they must give the ECU's request
stream bit for bit and every figure of the case alike. Which loop a case runs in is
decided by :func:`hil.faults.campaign.case_bus`: never in-process for a class that needs
the wall clock or OS processes.
"""

from __future__ import annotations

import json

import pytest
from faultkit import run_cli

from hil.faults.campaign import (
    CASES,
    NEEDS_PROCESSES,
    NOT_RUN_OVER_UDP,
    SENSOR_CASES,
    FaultLoop,
    InProcessFaultLoop,
    case_bus,
    run_campaign,
)
from hil.faults.injector import OTHER_KINDS

CONTROLLER = "implicit"
SAME = ("crc", "drop_burst", "stuck")  # a corrupt frame, a timeout, a plausibility fault
BY_NAME = {c.name: c for c in CASES}


def _runs(loop: FaultLoop | InProcessFaultLoop) -> list[tuple[str, dict, list[bytes]]]:
    """The fault-free run, then each of SAME: (name, the case's figures, the request payloads)."""
    out = []
    with loop:
        for name in (None, *SAME):
            fault = None if name is None else BY_NAME[name]
            r = json.loads(loop.run(fault, 3.2).to_json())
            out.append((name or "none", r, loop.last_request_frames))
    return out


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    work = tmp_path_factory.mktemp("same")
    fast = _runs(InProcessFaultLoop(CONTROLLER, work / "none"))
    udp = _runs(FaultLoop(CONTROLLER, "lockstep", work / "udp"))
    return fast, udp


def test_in_process_and_udp_lockstep_give_the_same_request_stream_bit_for_bit(both):
    fast, udp = both
    for (name, _, a), (_, _, b) in zip(fast, udp, strict=True):
        assert len(a) == 160, name  # one request per tick of the 3.2 s run
        assert a == b, name  # payloads, E2E counters and CRCs alike
    assert fast[1][2] != fast[0][2]  # crc: degraded mode did change the requests


def test_in_process_and_udp_lockstep_give_the_same_figures(both):
    fast, udp = both
    for (name, a, _), (_, b, _) in zip(fast, udp, strict=True):
        assert (a.pop("bus"), b.pop("bus")) == ("none", "udp")
        # what only the udp loop can measure: the gateway's latency between two processes
        a["extra"].pop("gateway_latency_ms", None)
        b["extra"].pop("gateway_latency_ms", None)
        assert a == b, name
        if name != "none":
            assert a["detected"] and a["unsafe_requests"] == 0 and a["lost_frames"] == 0, a
            assert a["unaccounted_frames"] == 0 and a["ramp_violations"] == 0, a


def test_wall_clock_classes_never_run_in_process_and_sensor_faults_only_in_process():
    for c in CASES:
        if c.mode == "realtime" or c.kind in OTHER_KINDS:
            assert case_bus(c, "none") == "udp" and case_bus(c, "udp") == "udp", c.name
        elif c in SENSOR_CASES:
            assert case_bus(c, "none") == "none" and case_bus(c, "udp") is None, c.name
        else:
            assert case_bus(c, "none") == "none" and case_bus(c, "udp") == "udp", c.name
    wall_clock = {c.name for c in CASES if case_bus(c, "none") == "udp"}
    assert wall_clock >= {"delay", "flood", "kill_ecu", "kill_plant"}
    assert "wall clock" in NEEDS_PROCESSES


def test_sensor_faults_over_udp_are_listed_as_not_run_never_as_passed(tmp_path):
    names = tuple(c.name for c in SENSOR_CASES[:2])
    r = run_campaign(controller=CONTROLLER, work_dir=tmp_path, only=names, bus="udp")
    assert r.cases == [] and r.baselines == []
    assert r.not_run == [{"fault": n, "reason": NOT_RUN_OVER_UDP} for n in names]
    s = r.summary()
    assert s["not_run"] == r.not_run and s["detected"] == 0 and s["classes"] == 0


def test_cli_bus_and_key_file_are_checked(tmp_path):
    r = run_cli("faults", "--json", str(tmp_path / "f.json"), "--bus", "vcan9")
    assert r.returncode == 2 and "--bus" in r.stderr and "Traceback" not in r.stderr
    bad = tmp_path / "bad.key"
    bad.write_text("not a key\n")
    r = run_cli("faults", "--json", str(tmp_path / "f.json"), "--key-file", str(bad), "--only", "crc")
    assert r.returncode == 2 and "--key-file" in r.stderr and str(bad) in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
