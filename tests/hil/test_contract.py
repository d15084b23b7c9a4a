"""The process edge: the SI <-> DBC mapping, the run-control protocol, the period checks, the overrun rule."""

from __future__ import annotations

import dataclasses
import io
import json
import math
import subprocess
import sys
import time

import pytest

from dbc import control, link
from dbc.codec import Codec
from dbc.contract import (
    FAULT_ORDER,
    OVERRUN_BIT,
    REQUEST,
    RUN_MARKER,
    RUN_MODE_LOCKSTEP,
    RUN_MODE_REALTIME,
    RUN_START,
    RUN_STOP,
    SENSOR_MESSAGES,
    PeriodMismatch,
    check_period,
    cycle_time_s,
    decode_sensors,
    request_pressures,
    request_signals,
    run_marker_signals,
    sensor_signals,
)
from ecu.interface import BrakeRequest, PassiveController
from ecu.node import EcuNode
from ecu.nodeconfig import DEFAULT_PATH as ECU_CONFIG
from ecu.nodeconfig import NodeConfig
from hil import settings
from hil.faults.campaign import campaign_profile
from hil.harness import check_periods
from hil.testconfig import DEFAULT_PATH as TEST_CONFIG
from hil.testconfig import TestSettings
from plant.interface import Measurement
from plant.node import DEFAULT_PATH as PLANT_NODE_CONFIG
from plant.node import PlantNodeConfig

CONFIG = settings.load(NodeConfig, ECU_CONFIG)
PLANT_NODE = settings.load(PlantNodeConfig, PLANT_NODE_CONFIG)


def _measurement(**kw) -> Measurement:
    base = {f.name: 0.0 for f in dataclasses.fields(Measurement)}
    base.update(wheel_speed_radps=(60.0, 61.01, 59.47, 60.23), p_act_bar=(10.0, 0.0, 5.5, 0.0))
    base.update(alpha_rad=(0.0,) * 4, kappa=(0.0,) * 4, fz_n=(5000.0,) * 4)
    base.update(kw)
    return Measurement(**base)


def test_sensor_signals_round_trip_through_the_dbc_within_half_a_quantum():
    m = _measurement(
        swa_rad=math.radians(33.33), yaw_rate_radps=math.radians(-7.777), ay_mps2=4.4444, ax_mps2=-1.2345
    )
    m = dataclasses.replace(m, beta_rad=math.radians(2.3456), vx_mps=22.0)
    codec = Codec()
    values = sensor_signals(m)
    assert set(values) == set(SENSOR_MESSAGES)
    latest = {n: codec.decode(codec.encode(n, values[n], saturate=True)).signals for n in SENSOR_MESSAGES}
    r = decode_sensors(latest)
    assert r is not None
    assert r.swa_rad == pytest.approx(m.swa_rad, abs=math.radians(0.05))
    assert r.yaw_rate_radps == pytest.approx(m.yaw_rate_radps, abs=math.radians(0.005))
    assert r.ay_mps2 == pytest.approx(m.ay_mps2, abs=5e-4) and r.ax_mps2 == pytest.approx(m.ax_mps2, abs=5e-4)
    assert r.beta_rad == pytest.approx(m.beta_rad, abs=math.radians(0.005))
    assert r.wheel_speed_radps == pytest.approx(m.wheel_speed_radps, abs=0.02 + 1e-9)
    assert r.p_act_bar == pytest.approx(m.p_act_bar, abs=0.05)
    # without a sideslip frame the reading says so; without the motion messages there is none
    del latest["VEH_Sideslip"], latest["VEH_BrakePressure"]
    r2 = decode_sensors(latest)
    assert r2 is not None and math.isnan(r2.beta_deg) and r2.p_act_bar == (0.0,) * 4
    del latest["VEH_WheelSpeeds"]
    assert decode_sensors(latest) is None


def test_request_mapping_is_wheel_ordered():
    p = (1.0, 2.0, 3.0, 4.0)
    assert request_signals(p) == {
        "ESC_P_Req_FL": 1.0,
        "ESC_P_Req_FR": 2.0,
        "ESC_P_Req_RL": 3.0,
        "ESC_P_Req_RR": 4.0,
    }
    assert request_pressures(request_signals(p)) == p


def test_run_marker_wraps_the_16_bit_run_index_and_names_state_and_mode():
    codec = Codec()
    start = run_marker_signals(65536 + 7, start=True, realtime=True)
    assert start == {"HIL_Run_Index": 7, "HIL_Run_State": RUN_START, "HIL_Run_Mode": RUN_MODE_REALTIME}
    stop = run_marker_signals(3, start=False, realtime=False)
    assert stop == {"HIL_Run_Index": 3, "HIL_Run_State": RUN_STOP, "HIL_Run_Mode": RUN_MODE_LOCKSTEP}
    for signals in (start, stop):  # what the DBC can carry
        assert codec.decode(codec.encode(RUN_MARKER, signals)).signals == signals


def test_the_passive_controller_runs_at_the_dbc_request_cycle():
    class Member(PassiveController):  # a subclass that does not call __init__ has it too
        def __init__(self) -> None:
            pass

    assert PassiveController().period_s == Member().period_s == cycle_time_s(REQUEST) > 0.0


def test_run_control_lines_round_trip_and_bad_lines_are_answered():
    cmd = control.RunCommand(run=3, t0=12.5, ticks=10, trace="/x/t.npz")
    assert control.parse_command(control.to_line(cmd)) == cmd
    assert json.loads(control.to_line(control.StopCommand(wait=False))) == {"wait": False, "cmd": "stop"}
    done = control.Done(report={"run": 3})
    assert control.parse_event(control.to_line(done)) == done
    for bad, why in (
        ("{", "not JSON"),
        ('{"cmd": "fly"}', "no known 'cmd'"),
        ('{"cmd": "run"}', "RunCommand"),
    ):
        with pytest.raises(control.ProtocolError, match=why):
            control.parse_command(bad)

    class Echo:
        def on_run(self, cmd):
            return control.Started(run=cmd.run)

        def on_stop(self, cmd):
            return control.Done(report={"wait": cmd.wait})

    lines = [
        '{"cmd": "run", "run": 7}',
        "",
        "nonsense",
        '{"cmd": "stop", "wait": false}',
        '{"cmd": "quit"}',
        "{",
    ]
    out = io.StringIO()
    control.serve(Echo(), io.StringIO("\n".join(lines) + "\n"), out)
    events = [control.parse_event(line) for line in out.getvalue().splitlines()]
    assert [type(e).__name__ for e in events] == ["Ready", "Started", "Error", "Done"]  # nothing after quit
    assert events[1].run == 7 and events[3].report == {"wait": False}


def test_sleep_until_an_absolute_time_and_stop():
    due = time.monotonic() + 0.01
    control.sleep_until(due)
    assert time.monotonic() >= due
    stop = control.threading.Event()
    stop.set()
    control.sleep_until(time.monotonic() + 60.0, stop)  # returns at once: nothing to wait for


def test_realtime_priority_range_and_no_op():
    assert control.set_realtime_priority(0) is None
    with pytest.raises(ValueError, match=r"1\.\.99"):
        control.set_realtime_priority(100)


def test_periods_are_checked_against_the_dbc_naming_both_files(tmp_path):
    check_period(0.02, "period_s", "ESC_BrakeRequest")
    with pytest.raises(
        PeriodMismatch, match=r"period_s = 25 ms, but brakehil.dbc .* ESC_BrakeRequest .* 20 ms"
    ):
        check_period(0.025, "period_s", "ESC_BrakeRequest")
    ecu_yaml = tmp_path / "node.yaml"
    ecu_yaml.write_text(ECU_CONFIG.read_text().replace("period_s: 0.020", "period_s: 0.025"))
    with pytest.raises(
        settings.ConfigError, match=r"node.yaml: NodeConfig: period_s = 25 ms, but brakehil.dbc"
    ):
        settings.load(NodeConfig, ecu_yaml)
    plant_yaml = tmp_path / "plant_node.yaml"
    plant_yaml.write_text(
        PLANT_NODE_CONFIG.read_text().replace("sensor_period_s: 0.010", "sensor_period_s: 0.020")
    )
    with pytest.raises(
        settings.ConfigError, match=r"plant_node.yaml: .*sensor_period_s = 20 ms, but brakehil.dbc gives VEH_"
    ):
        settings.load(PlantNodeConfig, plant_yaml)


def test_controller_period_checked_by_the_ecu_and_the_harness(tmp_path):
    ctrl = PassiveController()
    ctrl.period_s = 0.01
    with pytest.raises(
        PeriodMismatch, match=r"controller's period_s .* = 10 ms, but the ECU tick .* = 20 ms"
    ):
        EcuNode(ctrl, CONFIG, link.pair()[0])
    from ecu.config import DEFAULT_PATH as CONTROLLER_CONFIG

    yaml_path = tmp_path / "controller.yaml"
    yaml_path.write_text(CONTROLLER_CONFIG.read_text().replace("ts_s: 0.02", "ts_s: 0.025"))
    check_periods(PLANT_NODE, PLANT_NODE_CONFIG, CONFIG, ECU_CONFIG, "passive", yaml_path)  # not used
    with pytest.raises(
        settings.ConfigError, match=r"controller.yaml ocp.ts_s = 25 ms, but .*node.yaml period_s = 20 ms"
    ):
        check_periods(PLANT_NODE, PLANT_NODE_CONFIG, CONFIG, ECU_CONFIG, "implicit", yaml_path)


class Spinning:
    """Burns ``cpu_s`` of its thread's CPU time per step (a law too slow for its tick)."""

    period_s = 0.02

    def __init__(self, cpu_s: float) -> None:
        self.cpu_s = cpu_s

    def reset(self) -> None:
        pass

    def step(self, sensors) -> BrakeRequest:
        end = time.thread_time() + self.cpu_s
        while time.thread_time() < end:
            pass
        return BrakeRequest()


def _ticked(controller, lateness_s: float, *, realtime: bool):
    node = EcuNode(controller, CONFIG, link.pair()[0])
    codec = Codec()
    m = _measurement(vx_mps=22.0)
    for _ in range(2):
        for name, values in sensor_signals(m).items():
            node.rx.on_message_received(codec.encode(name, values, saturate=True))
    return node.tick(0, lateness_s, realtime=realtime)


def test_overrun_is_compute_time_beyond_the_period_and_in_realtime_lateness_too():
    bit = 1 << OVERRUN_BIT
    assert FAULT_ORDER[OVERRUN_BIT] == "ESC_Fault_Overrun"
    late = _ticked(PassiveController(), 0.5, realtime=False)  # lockstep: lateness is reported, not judged
    assert late.faults & bit == 0 and late.lateness_ms == pytest.approx(500.0)
    assert _ticked(PassiveController(), 0.5, realtime=True).faults & bit  # realtime: a deadline miss
    slow = _ticked(Spinning(0.025), 0.0, realtime=False)  # 25 ms of CPU in a 20 ms tick
    assert slow.faults & bit and slow.compute_ms >= 25.0
    assert _ticked(Spinning(0.002), 0.0, realtime=False).faults & bit == 0


def test_the_campaign_manoeuvre_comes_from_the_test_settings():
    test = settings.load(TestSettings, TEST_CONFIG)
    p = campaign_profile(3.0, test.campaign.a_deg, test)
    assert p.amplitude_rad == pytest.approx(math.radians(test.campaign.amplitude_A * test.campaign.a_deg))
    assert (p.frequency_hz, p.dwell_s, p.t_start_s) == (
        test.swd.frequency_hz,
        test.swd.dwell_s,
        test.campaign.t_start_s,
    )
    other = dataclasses.replace(test, campaign=dataclasses.replace(test.campaign, amplitude_A=2.0))
    assert campaign_profile(3.0, 20.0, other).amplitude_rad == pytest.approx(math.radians(40.0))


def test_harness_and_series_have_no_import_cycle():
    code = (
        "import sys, hil.harness; assert 'hil.series' not in sys.modules; "
        "from hil.series import LoopUnavailable; from hil.closedloop import LoopUnavailable as L; "
        "assert LoopUnavailable is L"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
