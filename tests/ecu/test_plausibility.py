"""Sensor plausibility monitors: a yaw rate frozen behind intact E2E is caught, a normal manoeuvre is not.

The plant runs in-process; the ECU node's own monitor is watched (plausibility_kit.Watched):
it sees the decoded frames, as the ECU receives them. No false alarm matters as much as
detection: an alarm disables ESC in the manoeuvre it exists for, so the sine with dwell is
checked over the whole series amplitude range, both directions, passive and controlled.
"""

from __future__ import annotations

import math
from dataclasses import replace

import can
import plausibility_kit as kit
import pytest

from dbc.codec import Codec
from ecu.estimator import OffsetLearner, Offsets
from ecu.interface import BrakeRequest
from ecu.node import MODE_ACTIVE, MODE_DEGRADED, EcuNode
from hil.controllers import ControllerUnavailable, make_controller
from hil.r13h import SisProfile

CFG = kit.NODE.plausibility
M = kit.NODE.supervision.recovery_cycles
SERIES = [1.5 + 0.5 * i for i in range(11)]  # 1.5A .. 6.5A
# The implicit NMPC's runs cost ~10x the passive car's: the default suite takes every other step of
# its series (the ends and the dwell-braking amplitudes); the slow suite every step.
SERIES_SAMPLED = SERIES[::2]


def _controller_or_skip(name: str) -> None:
    try:
        make_controller(name)
    except ControllerUnavailable as exc:
        pytest.skip(str(exc))


@pytest.mark.parametrize("direction", ["left", "right"])
@pytest.mark.parametrize(
    ("controller", "series"),
    [
        pytest.param("passive", SERIES, id="passive"),
        pytest.param("implicit", SERIES_SAMPLED, id="implicit-sampled"),
        pytest.param("implicit", SERIES[1::2], marks=pytest.mark.slow, id="implicit-rest"),
    ],
)
def test_no_false_alarm_over_the_swd_series(controller, series, direction):
    for a in series:
        ticks, _ = kit.swd_run(controller, a, direction)
        m = kit.margins(ticks)
        assert kit.alarms(ticks) == 0, (controller, direction, a, m)
        # margins, not just "no alarm": with the sensor errors on the nearest valid reference stays
        # within 0.48 of the band (explicit 3A left; implicit 0.37, passive 0.36; the alarm needs
        # 3 ticks beyond 1, a 5 deg/s offset is at 1.1), frozen runs a third of K
        assert m["model_band_ratio"] < 0.6, (a, m)
        assert m["rate_ratio"] < 0.8 and m["steering_band_ratio"] < 0.8, (a, m)
        assert m["longest_frozen_yaw_rate_dps"] * 3 <= CFG.frozen_yaw_rate_frames, (a, m)
        assert m["longest_frozen_ay_mps2"] * 2 <= CFG.frozen_ay_frames, (a, m)


@pytest.mark.slow
@pytest.mark.parametrize("direction", ["left", "right"])
@pytest.mark.parametrize("controller", ["passive", "implicit"])
def test_no_false_alarm_up_to_the_end_of_the_regulation_series(controller, direction):
    # A = 24.5 deg: the series runs on to 11.5A (281.8 deg >= 270 deg); the passive car spins.
    # Nearest reference at most 0.61 of the band (implicit 11.5A left; passive 0.57)
    for a in [7.0 + 0.5 * i for i in range(10)]:
        ticks, _ = kit.swd_run(controller, a, direction)
        m = kit.margins(ticks)
        assert kit.alarms(ticks) == 0, (controller, direction, a, m)
        assert m["model_band_ratio"] < 0.9, (a, m)


@pytest.mark.slow
@pytest.mark.parametrize("direction", ["left", "right"])
def test_no_false_alarm_over_the_swd_series_explicit(direction):
    _controller_or_skip("explicit")
    for a in SERIES:
        ticks, _ = kit.swd_run("explicit", a, direction)
        m = kit.margins(ticks)
        assert kit.alarms(ticks) == 0, (direction, a, m)
        assert m["model_band_ratio"] < 0.6, (a, m)
        assert m["longest_frozen_yaw_rate_dps"] * 3 <= CFG.frozen_yaw_rate_frames, (a, m)


def test_no_false_alarm_driving_straight_and_in_a_slow_steer():
    loop, watched = kit.watched_loop("implicit")
    straight = SisProfile(direction="left", rate_radps=0.0, max_rad=0.0, t_start_s=0.5)
    loop.run(_Span(straight, 4.0), v0_mps=kit.TEST.swd.speed_kph / 3.6)
    assert len(watched.ticks) > 150 and kit.alarms(watched.ticks) == 0
    sis = SisProfile(direction="right", rate_radps=0.2356, max_rad=2.0, t_start_s=0.5)  # 13.5 deg/s
    loop.run(_Span(sis, 6.0), v0_mps=kit.TEST.swd.speed_kph / 3.6)
    assert kit.alarms(watched.ticks) == 0, kit.margins(watched.ticks)


class _Span:
    """A profile cut to a fixed span."""

    def __init__(self, profile: SisProfile, duration_s: float) -> None:
        self.profile, self.direction, self.duration_s = profile, profile.direction, duration_s

    def swa_rad(self, t_s):
        return self.profile.swa_rad(t_s)


@pytest.mark.parametrize("controller", ["passive", "implicit"])
@pytest.mark.parametrize("a", [1.5, 5.0, 6.5])
def test_stuck_yaw_rate_detected_within_bounded_time(controller, a):
    # frozen in the dwell (as the fault campaign injects it), counter and CRC still valid
    ticks, _ = kit.swd_run(controller, a, "left", freeze_yaw_at_s=1.6)
    first = next(t for t in ticks if t.flags.fault)
    assert 0.0 < first.t_s - 1.6 <= 0.2, first  # within 10 ticks
    assert all(t.flags.fault for t in ticks if 1.8 <= t.t_s <= 3.5)  # held while it lasts


def test_stuck_yaw_rate_detected_with_the_explicit_law():
    _controller_or_skip("explicit")
    ticks, _ = kit.swd_run("explicit", 5.0, "right", freeze_yaw_at_s=1.6)
    first = next(t for t in ticks if t.flags.fault)
    assert 0.0 < first.t_s - 1.6 <= 0.2, first


def test_yaw_rate_frozen_before_the_manoeuvre_caught_once_the_car_turns():
    ticks, _ = kit.swd_run("implicit", 5.0, "right", freeze_yaw_at_s=1.0)
    assert not any(t.flags.fault for t in ticks if t.t_s < 1.5)  # straight: a constant value is legitimate
    first = next(t for t in ticks if t.flags.fault)
    assert first.t_s - 1.5 <= 0.1  # the steer starts at 1.5 s


def _step(mon, *, r, ay=0.0, swa=0.0, v=22.0, wheels=None, beta=0.0, p_act=(0.0,) * 4, beta_est=None, ax=0.0):
    """One tick; ``beta`` the optical sensor's sideslip (deg), or with ``beta_est`` (rad) none: the
    production set, the estimator's sideslip instead."""
    w = wheels if wheels is not None else (60.0, 60.0, 60.0, 60.0)
    return mon.step(
        yaw_rate_dps=r,
        ay_mps2=ay,
        ax_mps2=ax,
        swa_deg=swa,
        wheel_speed_radps=w,
        p_act_bar=p_act,
        beta_deg=beta,
        v_mps=v,
        inertial_fresh=True,
        steering_fresh=True,
        wheels_fresh=True,
        sideslip_fresh=beta_est is None,
        beta_est_rad=beta_est,
    )


def _consistent(r_dps: float, v: float = 22.0) -> dict:
    """Signals of a steady corner at yaw rate r: wheels and ay agree with it."""
    rw, t = kit.NODE.estimator.wheel_radius_m, kit.NODE.estimator.track_m
    d = r_dps * kit.DEG * t / 2.0 / rw
    base = v / rw
    return {"r": r_dps, "ay": v * r_dps * kit.DEG, "wheels": (base - d, base + d, base - d, base + d)}


def _without_rate_limits():
    """The monitor with rate-of-change limits far out of reach (for tests of the other checks)."""
    cfg = replace(
        CFG, max_yaw_accel_radps2=100.0, max_ay_jerk_mps3=5000.0, max_ax_jerk_mps3=5000.0,
        max_swa_rate_radps=100.0, max_wheel_accel_radps2=1.0e5,
    )
    return kit.monitor(replace(kit.NODE, plausibility=cfg))


def test_model_check_debounces_and_recovers_after_m_plausible_cycles():
    mon = _without_rate_limits()
    for _ in range(5):
        assert not _step(mon, **_consistent(10.0)).fault
    bad = _consistent(10.0) | {"r": 30.0}  # 20 deg/s off both references
    for i in range(CFG.debounce_cycles - 1):
        assert not _step(mon, **(bad | {"r": 30.0 + 0.1 * i})).fault  # not yet: debounce
    f = _step(mon, **(bad | {"r": 31.0}))
    assert f.fault and f.yaw_rate_model and mon.events == 1
    for i in range(M - 1):
        f = _step(mon, **_consistent(10.0 + 0.01 * i))
        assert f.plausible and f.fault  # latched until M plausible cycles
    assert not _step(mon, **_consistent(10.5)).fault


def test_one_reference_suffices_a_braked_axle_or_a_lifted_wheel_is_no_alarm():
    mon = kit.monitor()
    sig = _consistent(20.0)
    w = list(sig["wheels"])
    w[2] += 5.0  # inner rear wheel keeps its spin (lifted): rear reference wrong
    for i in range(20):
        assert not _step(mon, r=20.0 + 0.01 * i, ay=sig["ay"], wheels=tuple(w)).fault


def test_no_wheel_reference_beyond_lift_ay_on_either_axle():
    """A car sliding out at 0.93 g (the passive SUV in the dwell at 5A): the saturated front tyres
    slip under the wheels' drag and their speed difference reads 15 deg/s less than the car yaws.
    Beyond lift_ay neither axle is a reference; below it the same wheels are."""
    sig = _consistent(24.0)
    assert sig["ay"] > CFG.lift_ay_mps2
    w = list(sig["wheels"])
    d = 7.5 * kit.DEG * kit.NODE.estimator.track_m / 2.0 / kit.NODE.estimator.wheel_radius_m
    w[0], w[1] = w[0] + d, w[1] - d  # front axle: 15 deg/s short of the yaw rate
    mon = kit.monitor()
    flags = [_step(mon, r=24.0 + 0.01 * i, ay=sig["ay"], wheels=tuple(w), beta_est=0.0) for i in range(20)]
    assert not any(f.fault for f in flags)
    assert all(math.isnan(f.residual_wheels_radps) for f in flags)
    low = _consistent(12.0)  # the same front-axle error at 0.47 g: an alarm
    w = list(low["wheels"])
    w[0], w[1] = w[0] + d, w[1] - d
    w[2], w[3] = w[0], w[1]
    mon = kit.monitor()
    flags = [_step(mon, r=12.0 + 0.01 * i, ay=low["ay"], wheels=tuple(w), beta_est=0.0) for i in range(20)]
    assert any(f.fault for f in flags)


def _yaw_pulse(mon, *, gain: float, beta_deg: float = 0.0, straight_s: float = 0.0) -> list:
    """A yaw pulse (30 deg/s peak over 1.5 s at 22 m/s, all four wheels braked: no instantaneous
    reference holds) between quasi-steady straight driving, without a sideslip sensor (the
    estimator's sideslip ``beta_deg`` in the pulse); the sensor reports ``gain`` x r."""
    dt, v = kit.NODE.period_s, 22.0
    braked = (40.0, 40.0, 40.0, 40.0)
    flags = [_step(mon, r=0.0, v=v, beta_est=0.0) for _ in range(CFG.quiet_cycles + 2)]  # an anchor
    for i in range(round(straight_s / dt)):  # ``straight_s`` of weaving (never quasi-steady) first
        r = 1.0 if i % 2 else -1.0
        flags.append(_step(mon, r=r, ay=v * r * kit.DEG, v=v, p_act=braked, beta_est=0.0))
    n = round(1.5 / dt)
    for i in range(n):
        r = 30.0 * math.sin(math.pi * (i + 1) / n)
        beta = beta_deg * kit.DEG * math.sin(math.pi * (i + 1) / n)
        flags.append(_step(mon, r=gain * r, ay=v * r * kit.DEG, v=v, p_act=braked, beta_est=beta))
    return flags + [_step(mon, r=0.0, v=v, beta_est=0.0) for _ in range(CFG.quiet_cycles + 2)]  # next anchor


def test_heading_consistency_catches_a_yaw_rate_gain_error_no_instantaneous_check_can():
    healthy = _yaw_pulse(_without_rate_limits(), gain=1.0)
    assert not any(f.fault for f in healthy)
    judged = [f.heading_ratio for f in healthy if not math.isnan(f.heading_ratio)]
    assert max(judged) < 0.05  # the kinematics agree with the yaw rate's integral
    faulty = _yaw_pulse(_without_rate_limits(), gain=1.5)
    assert not any(f.fault for f in faulty[: -CFG.quiet_cycles - 2])  # nothing sees it during the pulse
    hits = [i for i, f in enumerate(faulty) if f.heading]
    assert len(hits) == 1 and faulty[hits[0]].fault and faulty[hits[0]].heading_ratio > 2.0
    assert not any(f.yaw_rate_model or f.ay_model or f.steering for f in faulty)
    # the quasi-steady instant that ends the window judges it: within quiet_cycles of the pulse's end
    assert len(faulty) - hits[0] <= 3


def test_heading_consistency_skips_a_window_with_sliding_or_too_long_to_judge():
    slid = _yaw_pulse(_without_rate_limits(), gain=1.5, beta_deg=12.0)  # beyond model_max_sideslip_rad
    assert not any(f.heading for f in slid)
    long = _yaw_pulse(_without_rate_limits(), gain=1.5, straight_s=CFG.heading_max_window_s)
    assert not any(f.heading for f in long)
    short = _yaw_pulse(_without_rate_limits(), gain=1.5, straight_s=CFG.heading_max_window_s - 2.0)
    assert any(f.heading for f in short)


def test_the_kinematic_reference_holds_under_hard_braking_with_sideslip():
    """With the optical sensor the kinematic yaw rate is exact at any slip: ay cos beta - ax sin beta
    = v (r + beta rate); under hard braking at 9.5 deg of sideslip ay / (v cos beta) alone would be
    off by more than the band."""
    mon = _without_rate_limits()
    v, ax, beta, r = 10.0, -9.0, 9.5 * kit.DEG, 0.3
    ay = (v * r + ax * math.sin(beta)) / math.cos(beta)
    assert abs(r - ay / (v * math.cos(beta))) > CFG.yaw_tolerance_radps + CFG.yaw_tolerance_rel * r
    w = v / kit.NODE.estimator.wheel_radius_m
    tick = {"r": r / kit.DEG, "ay": ay, "ax": ax, "v": v, "beta": beta / kit.DEG, "wheels": (w,) * 4,
            "p_act": (80.0,) * 4}
    _step(mon, **tick)  # the first sideslip value: no rate yet
    for _ in range(3 * CFG.debounce_cycles):
        f = _step(mon, **tick)
        assert not f.fault and abs(f.residual_kinematic_radps) < 0.01 and f.model_ratio < 0.1


def test_frozen_needs_dynamics_elsewhere_and_speed():
    mon = kit.monitor()
    for _ in range(3 * CFG.frozen_yaw_rate_frames):  # constant everything: steady state, no alarm
        assert not _step(mon, **_consistent(10.0)).fault
    mon.reset()
    for i in range(3 * CFG.frozen_yaw_rate_frames):  # parked car, ay wandering: too slow to judge
        assert not _step(mon, r=0.0, ay=0.1 * i, v=1.0).fault
    mon.reset()
    flags = [_step(mon, r=5.0, ay=1.0 + 0.1 * i, swa=20.0, v=22.0, beta=0.0) for i in range(12)]
    hit = next(i for i, f in enumerate(flags) if f.frozen_yaw_rate)
    assert hit == CFG.frozen_yaw_rate_frames - 1  # the K-th identical frame


def test_a_jump_in_range_is_limited_and_repeated_jumps_are_a_fault():
    """An extreme in-range yaw rate with valid E2E: the controller gets at most one tick's physical
    change per tick, and the monitor faults within rate_fault_count ticks."""
    mon = kit.monitor()
    for _ in range(5):
        _step(mon, **_consistent(0.0))
    step_dps = CFG.max_yaw_accel_radps2 * kit.NODE.period_s / kit.DEG
    flags = [_step(mon, **(_consistent(0.0) | {"r": 150.0})) for _ in range(CFG.rate_fault_count)]
    for i, f in enumerate(flags):
        assert f.accepted.yaw_rate_dps == pytest.approx((i + 1) * step_dps)
    assert flags[-1].fault and flags[-1].rate and not flags[-2].fault
    mon.reset()
    for _ in range(5):
        _step(mon, **_consistent(0.0))
    one = _step(mon, **(_consistent(0.0) | {"r": 150.0}))  # a single spike: limited, no fault
    assert one.accepted.yaw_rate_dps == pytest.approx(step_dps) and not one.fault
    for _ in range(3):
        assert not _step(mon, **_consistent(0.0)).fault


def test_every_signal_is_rate_limited():
    mon = kit.monitor()
    base = _consistent(0.0)
    _step(mon, **base)
    f = _step(mon, r=0.0, ay=20.0, swa=500.0, wheels=(60.0, 60.0, 300.0, 60.0))
    dt = kit.NODE.period_s
    assert f.accepted.ay_mps2 == pytest.approx(CFG.max_ay_jerk_mps3 * dt)
    assert f.accepted.swa_deg == pytest.approx(CFG.max_swa_rate_radps * dt / kit.DEG)
    w_step = CFG.max_wheel_accel_radps2 * dt
    assert f.accepted.wheel_speed_radps[2] == pytest.approx(base["wheels"][2] + w_step)


def _straight(mon, n, **kw):
    """Straight driving with a sensor's noise (no frozen value)."""
    noise = [{"r": 0.02 * (i % 3), "ay": 0.001 * (i % 2)} for i in range(n)]
    return [_step(mon, **(_consistent(0.0) | x | kw)) for x in noise]


def test_steering_cross_check_catches_an_offset_in_straight_driving():
    mon = _without_rate_limits()
    _straight(mon, CFG.quiet_cycles + 2)
    # the car goes straight on: the step breaks the quasi-steady state, then the check runs
    flags = _straight(mon, CFG.quiet_cycles + CFG.steering_debounce_cycles, swa=15.0)
    assert flags[-1].steering and flags[-1].fault and not flags[-2].fault
    mon.reset()  # a steady corner with the steering it needs: no alarm
    sig = _consistent(5.0, v=22.0)
    l_eff = (kit.NODE.estimator.lf_m + kit.NODE.estimator.lr_m) * (1.0 + mon.understeer * 22.0**2)
    swa = kit.NODE.estimator.steering_ratio * 5.0 * l_eff / 22.0
    for _ in range(3 * CFG.quiet_cycles):
        f = _step(mon, **sig, swa=swa)
        assert not f.fault and (math.isnan(f.steering_ratio) or f.steering_ratio < 0.1)


def test_wheel_speed_dropout_of_an_unbraked_wheel():
    mon = _without_rate_limits()
    w = list(_consistent(0.0)["wheels"])
    w[2] = 0.0
    flags = [_step(mon, r=0.0, wheels=tuple(w)) for _ in range(CFG.dropout_debounce_cycles)]
    assert flags[-1].wheel_dropout and not flags[-2].fault
    mon.reset()  # a braked wheel may lock
    for _ in range(3 * CFG.dropout_debounce_cycles):
        kw = _kw({"r": 0.0, "ay": 0.0, "wheels": tuple(w)}) | {"p_act_bar": (0.0, 0.0, 80.0, 0.0)}
        f = mon.step(**kw)
        assert not f.wheel_dropout


def test_a_wheel_locked_by_the_brake_is_given_time_to_spin_up_after_release():
    # a locked inner wheel that lifted stands still after its brake is released (until it touches
    # down): the recovery window, not the dropout debounce; a sensor dead for that long is a fault
    mon = _without_rate_limits()
    w = list(_consistent(0.0)["wheels"])
    w[3] = 0.0
    locked = _kw({"r": 0.0, "ay": 0.0, "wheels": tuple(w)}) | {"p_act_bar": (0.0, 0.0, 0.0, 120.0)}
    released = _kw({"r": 0.0, "ay": 0.0, "wheels": tuple(w)})
    assert not any(mon.step(**locked).wheel_dropout for _ in range(5))
    flags = [mon.step(**released) for _ in range(CFG.dropout_recovery_cycles)]
    assert CFG.dropout_recovery_cycles > 2 * CFG.dropout_debounce_cycles
    assert not any(f.wheel_dropout for f in flags[:-1]) and flags[-1].wheel_dropout
    mon.reset()  # a wheel that spun up again and then drops out: the short debounce again
    rolling = _kw({"r": 0.0, "ay": 0.0, "wheels": _consistent(0.0)["wheels"]})
    assert not any(mon.step(**locked).wheel_dropout for _ in range(5))
    assert not any(mon.step(**rolling).wheel_dropout for _ in range(3))
    flags = [mon.step(**released) for _ in range(CFG.dropout_debounce_cycles)]
    assert flags[-1].wheel_dropout and not flags[-2].wheel_dropout


def test_an_offset_beyond_the_sensor_specification_is_a_fault():
    mon = kit.monitor()
    lim = kit.NODE.offset_learning.max_yaw_rate_offset_radps
    ok = Offsets(lim, 0.0, lim, 0.0, True)
    bad = Offsets(lim, 0.0, 1.5 * lim, 0.0, True)
    sig = _consistent(0.0) | {"r": lim / kit.DEG}
    assert not mon.step(**_kw(sig), offsets=ok).fault
    assert mon.step(**_kw(sig), offsets=bad).offset


def _kw(sig):
    return dict(
        yaw_rate_dps=sig["r"], ay_mps2=sig["ay"], swa_deg=0.0, wheel_speed_radps=sig["wheels"],
        p_act_bar=(0.0, 0.0, 0.0, 0.0), beta_deg=0.0, v_mps=22.0, inertial_fresh=True,
        steering_fresh=True, wheels_fresh=True, sideslip_fresh=True,
    )


def _learner():
    e = kit.NODE.estimator
    return OffsetLearner(
        kit.NODE.offset_learning, track_m=e.track_m, wheel_radius_m=e.wheel_radius_m,
        period_s=kit.NODE.period_s,
    )


def test_offsets_learnt_in_straight_driving_and_at_standstill_not_in_a_corner():
    cfg = kit.NODE.offset_learning
    lrn = _learner()
    w = _consistent(0.0)["wheels"]
    n = round(cfg.initial_s / kit.NODE.period_s)
    for _ in range(n):  # straight at 80 km/h: yaw offset 1 deg/s, ay offset 0.1 m/s^2
        o = lrn.step(yaw_rate_radps=1.0 * kit.DEG, ay_mps2=0.1, swa_rad=0.01, v_mps=22.0,
                     wheel_speed_radps=w, p_act_bar=(0.0,) * 4)
    assert o.learning
    assert o.yaw_rate_applied_radps == pytest.approx(1.0 * kit.DEG, rel=0.1)
    assert o.ay_applied_mps2 == pytest.approx(0.1, rel=0.1)
    corner = _consistent(10.0)
    o2 = lrn.step(yaw_rate_radps=11.0 * kit.DEG, ay_mps2=corner["ay"], swa_rad=0.4, v_mps=22.0,
                  wheel_speed_radps=corner["wheels"], p_act_bar=(0.0,) * 4)
    assert not o2.learning and o2.yaw_rate_estimate_radps == o.yaw_rate_estimate_radps
    lrn.reset()
    for _ in range(200):  # parked: the whole reading is offset
        o = lrn.step(yaw_rate_radps=-0.8 * kit.DEG, ay_mps2=0.0, swa_rad=0.5, v_mps=0.0,
                     wheel_speed_radps=(0.0,) * 4, p_act_bar=(20.0,) * 4)
    assert o.yaw_rate_applied_radps == pytest.approx(-0.8 * kit.DEG, rel=0.02)
    lrn.reset()
    for _ in range(200):  # a 5 deg/s offset is beyond the sensor's specification: clipped, reported
        o = lrn.step(yaw_rate_radps=5.0 * kit.DEG, ay_mps2=0.0, swa_rad=0.0, v_mps=0.0,
                     wheel_speed_radps=(0.0,) * 4, p_act_bar=(0.0,) * 4)
    assert o.yaw_rate_applied_radps == cfg.max_yaw_rate_offset_radps
    assert o.yaw_rate_estimate_radps > cfg.max_yaw_rate_offset_radps
    lrn.reset()
    for _ in range(200):  # four wheels locked by the brake while the car slides and spins: not at rest
        o = lrn.step(yaw_rate_radps=45.0 * kit.DEG, ay_mps2=2.4, ax_mps2=-3.5, swa_rad=0.0, v_mps=0.0,
                     wheel_speed_radps=(0.0,) * 4, p_act_bar=(60.0,) * 4)
        assert not o.learning
    assert o.yaw_rate_estimate_radps == 0.0


# -- the ECU node's reaction ------------------------------------------------------------------
class _Capture(can.BusABC):
    def __init__(self) -> None:
        self.frames: list[can.Message] = []
        super().__init__(channel="capture")
        self._is_shutdown = True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.frames.append(msg)

    def _recv_internal(self, timeout):
        return None, False


class _Braking:
    period_s = 0.02

    def reset(self) -> None:
        pass

    def step(self, sensors) -> BrakeRequest:
        return BrakeRequest(p_bar=(100.0, 0.0, 0.0, 0.0), active=True)


def test_node_stuck_yaw_rate_sets_the_status_bit_ramps_down_and_recovers_after_m():
    codec, bus = Codec(), _Capture()
    node = EcuNode(_Braking(), kit.NODE, bus)
    sup = kit.NODE.supervision
    status = []

    def tick(k: int, r_dps: float, r_true: float) -> None:
        sig = _consistent(r_true)
        wheels = zip(kit.WHEELS, sig["wheels"], strict=True)
        frames = {
            "VEH_Steering": {"VEH_SWA": 30.0, "VEH_SWA_Rate": 0.0},
            "VEH_Inertial": {"VEH_YawRate": r_dps, "VEH_Ay": sig["ay"], "VEH_Ax": 0.0},
            "VEH_WheelSpeeds": {f"VEH_WheelSpeed_{w}": x for w, x in wheels},
            "VEH_BrakePressure": {f"VEH_P_{w}": 0.0 for w in kit.WHEELS},
            "VEH_Sideslip": {"VEH_Beta": 0.0, "VEH_Vx": 22.0, "VEH_Sideslip_Status": 1},
        }
        for name, values in frames.items():
            node.rx.on_message_received(codec.encode(name, values))
        node.tick(k, 0.0)
        st = codec.decode(next(f for f in reversed(bus.frames) if f.arbitration_id == 0x201)).signals
        status.append((st["ESC_Fault_Plausibility"], st["ESC_Mode"], node.records[-1].p_req_bar[0]))

    # a steer building up at 22 m/s: ay 1.9 m/s^2 at the start, 5.8 at the recovery (below lift_ay,
    # where the wheels are a reference: above it a returning sensor has nothing to agree with)
    def r_of(k: int) -> float:
        return 5.0 + 0.3 * k

    k = 0
    for k in range(10):  # every value plausible, the ECU braking
        tick(k, r_of(k), r_of(k))
    assert status[-1] == (0, MODE_ACTIVE, 100.0)
    frozen_at = k + 1
    r_frozen = r_of(frozen_at)
    for k in range(frozen_at, frozen_at + 20):  # yaw rate frozen, the rest of the car moving on
        tick(k, r_frozen, r_of(k))
    first = next(i for i, s in enumerate(status) if s[0])
    # the K-th identical frame counts from the first frozen one (its value equals the onset's)
    assert first - frozen_at <= CFG.frozen_yaw_rate_frames - 1
    assert status[first][1] == MODE_DEGRADED
    step = sup.ramp_down_bar_per_s * kit.NODE.period_s
    assert status[first][2] == pytest.approx(100.0 - step)  # the bounded ramp, as for a timeout
    assert all(s[0] and s[1] == MODE_DEGRADED for s in status[first:])
    resume = len(status)
    for k in range(resume, resume + sup.recovery_cycles + 2):  # the sensor is back
        tick(k, r_of(k), r_of(k))
    back = next(i for i in range(resume, len(status)) if status[i][1] != MODE_DEGRADED)
    # the returning sensor's step (from the frozen value to the true one) is faster than the yaw-rate
    # limit: that first tick is limited, so not plausible; the M-th plausible tick is normal
    limit_dps = CFG.max_yaw_accel_radps2 * kit.NODE.period_s / kit.DEG
    jump_limited = abs(r_of(resume) - r_frozen) > limit_dps
    assert back - resume + 1 == sup.recovery_cycles + jump_limited
    assert status[back][0] == 0 and status[back - 1][0] == 1
    assert node.report(None).fault_ticks["ESC_Fault_Plausibility"] == back - first


# -- sensor faults where they arise (kit.sensor_fault_run): the ECU node's own detection -------------
# bounds: about twice the detection time measured with the explicit law (sensor errors on); an
# offset of 5 deg/s is just beyond the 4 deg/s model band (caught by the model check or, 0.3 s
# later, the steering cross-check); the drift once it has grown past the bands (1 deg/s per s: ~4 s)
DETECTION_BOUND_S = {
    "offset_5dps": 0.4,
    "drift_1dps_per_s": 6.0,
    "gain_1.5": 1.2,
    "noise_burst_5dps": 0.4,
    "steering_offset_15deg": 0.6,
    "wheel_dropout_RL": 0.4,
}


@pytest.mark.parametrize("fault", sorted(DETECTION_BOUND_S))
def test_sensor_fault_detected_with_its_detection_time(fault):
    _controller_or_skip("explicit")
    run = kit.sensor_fault_run(fault, onset_s=1.0, amplitude_A=3.0, controller="explicit")
    assert run.false_before == 0
    assert 0.0 < run.detected_s - run.onset_s <= DETECTION_BOUND_S[fault], run


def test_no_plausibility_fault_without_a_fault_and_stuck_yaw_rate_in_the_manoeuvre():
    _controller_or_skip("explicit")
    healthy = kit.sensor_fault_run(None, onset_s=0.0, amplitude_A=6.5, controller="explicit")
    assert math.isnan(healthy.detected_s)
    stuck = kit.sensor_fault_run(None, onset_s=1.6, amplitude_A=5.0, controller="explicit", stuck_yaw=True)
    assert 0.0 < stuck.detected_s - 1.6 <= 0.2, stuck


SPOOFS = {
    "yaw+150": (lambda m: replace(m, yaw_rate_radps=150.0 * kit.DEG), 0.0),
    "yaw-150": (lambda m: replace(m, yaw_rate_radps=-150.0 * kit.DEG), 0.0),
    "swa500": (lambda m: replace(m, swa_rad=500.0 * kit.DEG), 0.0),
    "ay15": (lambda m: replace(m, ay_mps2=15.0), 30.0),  # ay alone: the yaw rate and wheels still agree
}


@pytest.mark.parametrize("spoof", sorted(SPOOFS))
@pytest.mark.parametrize("onset_s", [1.0, 2.0])
def test_extreme_in_range_values_build_no_pressure_and_are_rejected_within_a_few_ticks(spoof, onset_s):
    """Valid E2E, values inside the DBC range: a fault within 6 ticks; until then no request above
    the one of the tick before the onset (a suspect value builds no pressure), for ay within 30 bar."""
    _controller_or_skip("explicit")
    fn, slack = SPOOFS[spoof]
    run = kit.sensor_fault_run(
        lambda dt, m, g: fn(m), onset_s=onset_s, amplitude_A=3.0, controller="explicit"
    )
    assert 0.0 < run.detected_s - onset_s <= 6 * kit.NODE.period_s + 1e-9, run
    assert run.p_max_bar <= run.p_at_onset_bar + slack + 1e-6, run
