"""R13-H procedure and metrics on synthetic signals with known answers."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from hil import settings
from hil.r13h import (
    MetricsError,
    SwdProfile,
    amplitude_series,
    evaluate_sis,
    evaluate_swd,
    lateral_displacement,
    parse_amplitude,
    phaseless_lowpass,
    steering_amplitude,
    swd_profile,
)
from hil.testconfig import DEFAULT_PATH, G_MPS2, TestSettings

CFG = settings.load(TestSettings, DEFAULT_PATH)
FS = 100.0


def _time(duration_s: float = 8.0) -> np.ndarray:
    return np.arange(0.0, duration_s, 1.0 / FS)


def _alpha(t: np.ndarray, t_start: float, t_peak: float) -> np.ndarray:
    """x * exp(1 - x): zero at t_start, a smooth peak of 1 at t_peak, decay with scale (t_peak - t_start)."""
    x = np.clip((t - t_start) / (t_peak - t_start), 0.0, None)
    return x * np.exp(1.0 - x)


# --- amplitude table ----------------------------------------------------------------------------


def test_amplitude_series_of_the_seed_a():
    steps = amplitude_series(CFG.swd, 25.8)
    assert len(steps) == 19
    assert steps[0].amplitude_deg == pytest.approx(38.7)
    assert steps[5].label == "4.0A" and steps[5].amplitude_deg == pytest.approx(103.2)
    assert steps[-1].label == "10.5A" and steps[-1].amplitude_deg == pytest.approx(270.9)
    assert [s.amplitude_A for s in steps] == pytest.approx([1.5 + 0.5 * k for k in range(19)])


def test_amplitude_series_ends_at_6_5a_when_that_exceeds_270():
    steps = amplitude_series(CFG.swd, 44.0)  # 6.5A = 286 deg > 270, < 300
    assert steps[-1].label == "6.5A" and steps[-1].amplitude_deg == pytest.approx(286.0)
    assert all(s.amplitude_deg <= 300.0 for s in steps)


def test_amplitude_series_caps_at_300():
    steps = amplitude_series(CFG.swd, 50.0)  # 6.0A = 300, 6.5A = 325 -> final 300
    assert steps[-1].amplitude_deg == 300.0
    assert steps[-2].amplitude_deg == pytest.approx(300.0)  # 6.0A lands exactly on the cap
    assert max(s.amplitude_deg for s in steps) == 300.0
    steps = amplitude_series(CFG.swd, 47.0)  # 6.0A = 282, 6.5A = 305.5 -> final 300
    assert [s.amplitude_deg for s in steps[-2:]] == pytest.approx([282.0, 300.0])


def test_parse_amplitude():
    assert parse_amplitude("4.0A", 25.8).amplitude_deg == pytest.approx(103.2)
    amp = parse_amplitude("103.2deg", 25.8)
    assert amp.amplitude_A == pytest.approx(4.0) and amp.amplitude_deg == 103.2
    for bad in ("4.0", "A", "fourA", "-3A", "0deg", "nanA"):
        with pytest.raises(ValueError, match="amplitude"):
            parse_amplitude(bad, 25.8)


# --- steering profile ---------------------------------------------------------------------------


def test_swd_profile_timing_and_shape():
    p = swd_profile(CFG.swd, CFG.criteria, 100.0, "left")
    ts = p.t_start_s
    deg = lambda t: float(np.degrees(p.swa_rad(t)))  # noqa: E731
    assert deg(ts - 0.1) == 0.0
    assert deg(ts + 1.0 / 2.8) == pytest.approx(100.0)  # first peak at T/4
    assert deg(ts + 1.071) == pytest.approx(-100.0, abs=0.01)  # second peak at 3T/4
    assert deg(ts + 1.3) == -100.0 and deg(ts + 1.57) == -100.0  # dwell
    assert p.completion_s - ts == pytest.approx(1.0 / 0.7 + 0.5)  # 1.929 s
    assert deg(p.completion_s + 0.01) == 0.0
    assert p.duration_s >= p.completion_s + 1.75 + 2.0
    right = swd_profile(CFG.swd, CFG.criteria, 100.0, "right")
    t = _time()
    np.testing.assert_array_equal(right.swa_rad(t), -p.swa_rad(t))


# --- SWD metrics --------------------------------------------------------------------------------


def _synthetic_run(direction: str = "left", amplitude_deg: float = 100.0, tau_scale: float = 0.5):
    """An SWD steer and a yaw rate with a known shape: the second-lobe yaw rate is an
    alpha function peaking 0.3 s before T0 and decaying with time scale ``tau_scale``."""
    p = swd_profile(CFG.swd, CFG.criteria, amplitude_deg, direction)
    t = _time(p.duration_s)
    swa = p.swa_rad(t)
    s = 1.0 if direction == "left" else -1.0
    t_peak = p.completion_s - 0.3
    yaw_peak = math.radians(30.0)
    yaw = -s * yaw_peak * _alpha(t, t_peak - tau_scale, t_peak)
    return p, t, swa, yaw, t_peak, tau_scale


@pytest.mark.parametrize("direction", ["left", "right"])
def test_j1_j2_of_a_known_decay(direction):
    p, t, swa, yaw, t_peak, tau = _synthetic_run(direction)
    ay = np.zeros_like(t)
    m = evaluate_swd(t, swa, yaw, ay, amplitude_A=4.0, filters=CFG.filters, criteria=CFG.criteria)
    # T0 from the filtered SWA lies within 20 ms of the commanded completion
    assert m.t0_s == pytest.approx(p.completion_s, abs=0.02)
    x1 = (m.t0_s + 1.0 - (t_peak - tau)) / tau
    x2 = (m.t0_s + 1.75 - (t_peak - tau)) / tau
    assert m.yaw_rate_peak_dps == pytest.approx(30.0, rel=2e-3)
    assert m.yaw_rate_peak_s == pytest.approx(t_peak, abs=0.01)
    assert m.yaw_rate_peak_is_local
    assert m.J1_pct == pytest.approx(100.0 * x1 * math.exp(1.0 - x1), abs=0.3)
    assert m.J2_pct == pytest.approx(100.0 * x2 * math.exp(1.0 - x2), abs=0.3)
    assert m.direction_sign == (1.0 if direction == "left" else -1.0)
    assert m.J1_pass and m.J2_pass  # fast decay: 5.5 % and 0.4 %
    assert not m.responsiveness_required and m.displacement_pass


def test_slow_decay_fails_j1_and_j2():
    _, t, swa, yaw, _, _ = _synthetic_run(tau_scale=2.0)
    m = evaluate_swd(
        t, swa, yaw, np.zeros_like(t), amplitude_A=4.0, filters=CFG.filters, criteria=CFG.criteria
    )
    assert m.J1_pct > 35.0 and m.J2_pct > 20.0
    assert not m.J1_pass and not m.J2_pass and not m.passed


def test_spin_without_local_peak_is_flagged_and_fails():
    p, t, swa, _, _, _ = _synthetic_run()
    yaw = -np.radians(40.0) * np.clip((t - (p.t_start_s + 0.8)) / 4.0, 0.0, None)  # grows to the end
    m = evaluate_swd(
        t, swa, yaw, np.zeros_like(t), amplitude_A=6.0, filters=CFG.filters, criteria=CFG.criteria
    )
    assert not m.yaw_rate_peak_is_local
    assert m.J1_pct > 35.0 and not m.passed


def test_constant_lateral_acceleration_gives_known_displacement():
    p, t, swa, yaw, _, _ = _synthetic_run(amplitude_deg=140.0)
    a = 4.0
    # ay steps to a constant 0.2 s after the steer starts (after BOS and the zeroing window).
    # A zero-phase filter has a symmetric kernel, which keeps both the area and the first
    # moment of the step: the filtered double integral equals that of the sharp step.
    t_on = p.t_start_s + 0.2
    ay = np.where(t >= t_on, a, 0.0)
    m = evaluate_swd(t, swa, yaw, ay, amplitude_A=5.0, filters=CFG.filters, criteria=CFG.criteria)
    assert m.responsiveness_required
    # sampled, the step is a ramp over one sample: its equivalent sharp step lies half a sample earlier
    t_eff = float(t[np.argmax(t >= t_on)]) - 0.5 / FS
    expected = 0.5 * a * (m.bos_s + 1.07 - t_eff) ** 2  # about 1.55 m
    assert m.lateral_displacement_m == pytest.approx(expected, rel=2e-3)
    assert not m.displacement_pass and not m.passed
    m_high = evaluate_swd(t, swa, yaw, 1.5 * ay, amplitude_A=5.0, filters=CFG.filters, criteria=CFG.criteria)
    assert m_high.lateral_displacement_m == pytest.approx(1.5 * expected, rel=2e-3)  # about 2.3 m
    assert m_high.displacement_pass
    # below 5A the displacement is reported but not required
    m_low_amp = evaluate_swd(t, swa, yaw, ay, amplitude_A=4.5, filters=CFG.filters, criteria=CFG.criteria)
    assert not m_low_amp.responsiveness_required and m_low_amp.displacement_pass
    # sign follows the first steer: the same motion mirrored in a right run gives the same value
    _, _, swa_r, yaw_r, _, _ = _synthetic_run("right", amplitude_deg=140.0)
    m_r = evaluate_swd(t, swa_r, yaw_r, -ay, amplitude_A=5.0, filters=CFG.filters, criteria=CFG.criteria)
    assert m_r.lateral_displacement_m == pytest.approx(m.lateral_displacement_m)


def test_double_integration_is_exact_for_a_linear_ay():
    t = _time(3.0)
    ay = 2.0 * t
    # y(t1) - y(t0) with v(t0) = 0: integral of (t^2 - t0^2) = (T^3)/3 + t0*T^2 for T = t1 - t0
    t0, span = 0.4321, 1.07
    assert lateral_displacement(t, ay, t0, span) == pytest.approx(span**3 / 3 + t0 * span**2, rel=1e-4)
    assert math.isnan(lateral_displacement(t, ay, 2.5, 1.07))  # beyond the record


def test_bos_is_interpolated_between_samples():
    # a steering ramp at 200 deg/s, starting between samples. The BOS level is raised to
    # 20 deg (reached 100 ms after the ramp's corner) so that the filter's smoothing of
    # the corner does not touch the crossing: what is tested is the interpolation.
    t = _time(6.0)
    t_start = 1.5037
    swa_deg = np.clip(200.0 * (t - t_start), 0.0, 60.0)
    swa_deg = np.where(t > t_start + 1.0, np.clip(60.0 - 200.0 * (t - t_start - 1.0), -60.0, 60.0), swa_deg)
    swa_deg = np.where(t > t_start + 2.0, np.clip(-60.0 + 200.0 * (t - t_start - 2.0), -60.0, 0.0), swa_deg)
    yaw = np.zeros_like(t)
    criteria = replace(CFG.criteria, bos_deg=20.0)
    m = evaluate_swd(
        t, np.radians(swa_deg), yaw, yaw, amplitude_A=2.0, filters=CFG.filters, criteria=criteria
    )
    assert m.bos_s == pytest.approx(t_start + 0.1, abs=2e-4)
    assert m.sign_change_s == pytest.approx(t_start + 1.3, abs=2e-3)
    assert m.t0_s == pytest.approx(t_start + 2.3, abs=0.02)
    assert m.zeroing_window_s[1] == pytest.approx(t_start, abs=0.03)
    assert math.isnan(m.J1_pct) and not m.passed  # no yaw response: no peak, a fail, never a pass


def test_zeroing_removes_sensor_offsets():
    _, t, swa, yaw, _, _ = _synthetic_run()
    ay = np.zeros_like(t)
    ref = evaluate_swd(t, swa, yaw, ay, amplitude_A=4.0, filters=CFG.filters, criteria=CFG.criteria)
    off = evaluate_swd(
        t,
        swa + math.radians(1.5),
        yaw + math.radians(2.0),
        ay + 0.3,
        amplitude_A=4.0,
        filters=CFG.filters,
        criteria=CFG.criteria,
    )
    assert off.J1_pct == pytest.approx(ref.J1_pct, abs=1e-6)
    assert off.bos_s == pytest.approx(ref.bos_s, abs=1e-9)
    assert off.lateral_displacement_m == pytest.approx(ref.lateral_displacement_m, abs=1e-6)


def test_filter_is_phaseless_and_12_pole():
    t = _time(20.0)
    x = np.sin(2 * np.pi * 1.0 * t)
    y = phaseless_lowpass(x, 6.0, FS, 6)
    mid = slice(200, -200)
    np.testing.assert_allclose(y[mid], x[mid], atol=1e-3)  # no lag, no attenuation in the pass band
    hi = np.sin(2 * np.pi * 12.0 * t)
    assert np.max(np.abs(phaseless_lowpass(hi, 6.0, FS, 6)[mid])) < 0.02  # 2x order roll-off: |H|^2
    at_cut = np.sin(2 * np.pi * 6.0 * t)
    assert np.max(np.abs(phaseless_lowpass(at_cut, 6.0, FS, 6)[mid])) == pytest.approx(0.5, abs=0.01)


def test_metrics_reject_bad_records():
    p, t, swa, yaw, _, _ = _synthetic_run()
    ay = np.zeros_like(t)
    with pytest.raises(MetricsError, match="uniformly"):
        evaluate_swd(t[::-1], swa, yaw, ay, amplitude_A=4.0, filters=CFG.filters, criteria=CFG.criteria)
    bad = yaw.copy()
    bad[300] = math.nan
    with pytest.raises(MetricsError, match="NaN"):
        evaluate_swd(t, swa, bad, ay, amplitude_A=4.0, filters=CFG.filters, criteria=CFG.criteria)
    late = replace(p, t_start_s=0.5)
    with pytest.raises(MetricsError, match="zeroing"):
        evaluate_swd(t, late.swa_rad(t), yaw, ay, amplitude_A=4.0, filters=CFG.filters, criteria=CFG.criteria)
    with pytest.raises(MetricsError, match="75"):
        evaluate_swd(
            t, np.zeros_like(t), yaw, ay, amplitude_A=4.0, filters=CFG.filters, criteria=CFG.criteria
        )


def test_metrics_to_json_has_null_for_undefined_values():
    t = _time(6.0)
    profile = SwdProfile("left", math.radians(50.0), 0.7, 0.5, 1.5, 6.0)
    m = evaluate_swd(
        t,
        profile.swa_rad(t),
        np.zeros_like(t),
        np.zeros_like(t),
        amplitude_A=2.0,
        filters=CFG.filters,
        criteria=CFG.criteria,
    )
    data = json.loads(m.to_json())
    assert data["J1_pct"] is None and data["passed"] is False


# --- SIS ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("direction", ["left", "right"])
def test_sis_regression_recovers_a_known_gain(direction):
    s = 1.0 if direction == "left" else -1.0
    t = _time(12.0)
    t_steer = CFG.sis.lead_s
    swa_deg = s * np.clip(13.5 * (t - t_steer), 0.0, None)
    # understeer: ay/g = |SWA| / 85 deg, plus a small cubic roll-off above the fit window
    ay_g = np.abs(swa_deg) / 85.0
    ay_g = ay_g - 0.3 * np.clip(ay_g - 0.4, 0.0, None) ** 2
    fit = evaluate_sis(
        t,
        np.radians(swa_deg),
        s * ay_g * G_MPS2,
        direction=direction,
        t_steer_s=t_steer,
        filters=CFG.filters,
        sis=CFG.sis,
    )
    assert fit.A_deg == pytest.approx(0.3 * 85.0, abs=0.05)  # 25.5 deg
    assert fit.slope_deg_per_g == pytest.approx(85.0, rel=2e-3)
    assert fit.r_squared > 0.999 and fit.points > 100


def test_sis_needs_enough_lateral_acceleration():
    t = _time(6.0)
    swa = np.radians(np.clip(13.5 * (t - 1.5), 0.0, None))
    with pytest.raises(MetricsError, match="reached only"):
        evaluate_sis(
            t,
            swa,
            0.1 * G_MPS2 * np.ones_like(t) * (t > 1.5),
            direction="left",
            t_steer_s=1.5,
            filters=CFG.filters,
            sis=CFG.sis,
        )


def test_steering_amplitude_averages_and_rounds():
    from hil.r13h import SisFit

    fits = [SisFit("left", a, 85.0, 0.0, 1.0, 100, 0.55) for a in (25.76, 25.79, 25.84)]
    assert steering_amplitude(fits, 0.1) == 25.8
    with pytest.raises(ValueError):
        steering_amplitude([], 0.1)
