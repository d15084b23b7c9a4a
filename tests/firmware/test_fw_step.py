"""The C controller step: references (17)-(19) against ecu.references, forces -> pressures against
ecu.brakes, the passive and fallback paths, and the FirmwareController block."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from fwlaws import random_points

from ecu import brakes, references
from ecu import firmware as fwmod
from ecu import firmware_abi as abi
from ecu.firmware import Firmware, FirmwareController, InputT, OutputT, StateT
from ecu.interface import Controller, SensorData

HOLD_MAX = abi.FALLBACK_HOLD_MAX


def _inputs(n: int, seed: int) -> np.ndarray:
    """yaw rate, beta, v, swa over and beyond the sine-with-dwell envelope."""
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [
            rng.uniform(-1.2, 1.2, n),
            rng.uniform(-0.3, 0.3, n),
            rng.uniform(0.5, 40.0, n),
            rng.uniform(-5.5, 5.5, n),
        ]
    )


def test_references_equal_python(rand_law_lib, controller_cfg):
    fw = Firmware(rand_law_lib)
    cfg = controller_cfg
    for yaw, beta, v, swa in _inputs(3000, seed=1):
        r = fw.references(yaw, beta, v, swa)
        delta = swa / cfg.vehicle.steering_ratio
        assert r.delta_rad == delta
        assert r.yaw_rate_lin_radps == pytest.approx(float(references.psidot_lin(v, delta, cfg)), rel=1e-14)
        assert r.yaw_rate_max_radps == pytest.approx(float(references.psidot_max(v, cfg)), rel=1e-14)
        ref = float(references.psidot_ref(v, delta, cfg))
        assert r.yaw_rate_ref_radps == pytest.approx(ref, rel=1e-12, abs=1e-15)
        xp = references.xp_from_state(beta, yaw, v, delta, cfg)
        assert r.e_radps == pytest.approx(xp[0], rel=1e-12, abs=1e-14)
        assert r.alpha_r_rad == pytest.approx(xp[1], rel=1e-12, abs=1e-15)


def test_references_of_bad_speed_are_nan(rand_law_lib):
    fw = Firmware(rand_law_lib)
    for v in (0.0, -3.0, math.nan, math.inf):
        r = fw.references(0.1, 0.0, v, 0.5)
        assert math.isnan(r.yaw_rate_ref_radps) and math.isnan(r.e_radps)


def _run(fw: Firmware, rows: np.ndarray) -> list[tuple[OutputT, StateT]]:
    st = StateT()
    fw.init(st)
    results = []
    for yaw, beta, v, swa in rows:
        out = OutputT()
        fw.step(st, InputT(yaw, beta, v, swa), out)
        snap = StateT()
        ctypes_copy(snap, st)
        results.append((out, snap))
    return results


def ctypes_copy(dst, src) -> None:
    import ctypes

    ctypes.memmove(ctypes.byref(dst), ctypes.byref(src), ctypes.sizeof(src))


def test_step_chains_references_law_and_pressures(rand_law, rand_law_lib, controller_cfg):
    fw = Firmware(rand_law_lib)
    cfg = controller_cfg
    rows = _inputs(3000, seed=2)
    active = 0
    for (out, _), (yaw, beta, v, swa) in zip(_run(fw, rows), rows, strict=True):
        delta = swa / cfg.vehicle.steering_ratio
        if v < cfg.esc.v_min_mps:
            assert out.flags & abi.FLAG_INACTIVE and list(out.p_bar) == [0.0] * 4
            continue
        xp = references.xp_from_state(beta, yaw, v, delta, cfg)
        np.testing.assert_allclose(list(out.x_p), xp, rtol=1e-12, atol=1e-14)
        ev = fw.evaluate(xp, u_prev=list(out.fx_n) if out.flags & abi.FLAG_FALLBACK else None)
        assert (ev.partition, ev.region) == (out.partition, out.region)
        if not out.flags & abi.FLAG_FALLBACK:
            assert list(ev.u) == list(out.fx_n)
            expected = brakes.pressure_from_force(list(out.fx_n), cfg)
            np.testing.assert_allclose(list(out.p_bar), expected, rtol=1e-12, atol=1e-12)
            active += any(p > 0.0 for p in out.p_bar)
        assert all(0.0 <= p <= cfg.brakes.p_max_bar for p in out.p_bar)
    assert active > 1000


def test_bad_input_holds_then_releases_the_previous_control(rand_law, rand_law_lib):
    fw = Firmware(rand_law_lib)
    good = (0.6, 0.0, 20.0, 2.5)  # a strong oversteer-free turn-in: the law brakes
    rows = np.array([good] * 3 + [(0.6, math.nan, 20.0, 2.5)] * (HOLD_MAX + 3) + [good])
    res = _run(fw, rows)
    held = list(res[2][0].fx_n)
    assert any(f < 0.0 for f in held), "the test point must make the law brake"
    for k in range(3, 3 + HOLD_MAX):
        out, st = res[k]
        assert out.flags & abi.FLAG_NAN_INPUT and out.flags & abi.FLAG_FALLBACK
        assert list(out.fx_n) == held and st.fallback_run == k - 2
    for k in range(3 + HOLD_MAX, 3 + HOLD_MAX + 3):
        out, _ = res[k]
        assert out.flags & abi.FLAG_HOLD_EXPIRED and list(out.p_bar) == [0.0] * 4
    out, st = res[-1]
    assert not out.flags & abi.FLAG_FALLBACK and list(out.fx_n) == held and st.fallback_run == 0
    assert st.nan_count == HOLD_MAX + 3 and st.fallback_count == HOLD_MAX + 3


def test_step_never_requests_unsafe_pressure(rand_law, rand_law_lib):
    fw = Firmware(rand_law_lib)
    specials = [math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -0.0, 5e-324]
    rng = np.random.default_rng(3)
    rows = [rng.choice(specials + [float(v) for v in rng.uniform(-50, 50, 4)], size=4) for _ in range(3000)]
    for out, _ in _run(fw, np.array(rows)):
        assert all(math.isfinite(p) and 0.0 <= p <= 180.0 for p in out.p_bar)
        assert all(math.isfinite(f) and f <= 0.0 for f in out.fx_n)


def test_null_pointers_are_refused(rand_law_lib):
    fw = Firmware(rand_law_lib)
    lib = fw._lib
    assert lib.enmpc_step(None, None, None) == -22  # -EINVAL
    assert lib.enmpc_init(None) == -22
    assert lib.enmpc_law_evaluate(None, None, None) == -22
    assert lib.enmpc_references(None, None) == -22


def test_firmware_controller_block(rand_law, rand_law_lib, tmp_path):
    law_path = tmp_path / "law.json"
    rand_law.save(law_path)
    ctl = FirmwareController(law_path=law_path, lib_path=rand_law_lib)
    block: Controller = ctl  # the protocol's members, checked statically and here
    assert callable(block.step) and callable(block.reset) and block.period_s == 0.02
    req = ctl.step(
        SensorData(
            t_s=0.0, swa_rad=2.5, yaw_rate_radps=0.6, ay_mps2=0.0, ax_mps2=0.0, v_mps=20.0, beta_rad=0.0
        )
    )
    assert req.active and not req.fallback and req.solve_ms >= 0.0
    assert req.diag["partition"] >= 0 and req.diag["region"] >= 0 and req.diag["fallback"] == 0.0
    assert math.isfinite(req.yaw_rate_ref_radps)
    req = ctl.step(
        SensorData(
            t_s=0.02, swa_rad=2.5, yaw_rate_radps=0.6, ay_mps2=0.0, ax_mps2=0.0, v_mps=20.0, beta_rad=None
        )
    )
    assert req.fallback and req.diag["nan_input"] == 1.0 and req.diag["nan_count"] == 1.0
    ctl.reset()
    req = ctl.step(SensorData(t_s=0.0, swa_rad=0.0, yaw_rate_radps=0.0, ay_mps2=0.0, ax_mps2=0.0, v_mps=2.0))
    assert not req.active and req.diag["inactive"] == 1.0 and req.diag["nan_count"] == 0.0


def test_firmware_controller_refuses_another_law(rand_law, gap_law, rand_law_lib, tmp_path):
    law_path = tmp_path / "law.json"
    gap_law.save(law_path)
    with pytest.raises(fwmod.FirmwareError, match=f"generated from law {rand_law.law_hash}"):
        FirmwareController(law_path=law_path, lib_path=rand_law_lib)


def test_points_helper_covers_the_box(rand_law):
    x = random_points(rand_law, 1000, seed=0, widen=0.0)
    assert np.all(x >= np.array(rand_law.box_lo)) and np.all(x <= np.array(rand_law.box_hi))


def test_controller_step_fits_the_tick_budget(rand_law, rand_law_lib, tmp_path):
    """Generous: the whole explicit block through ctypes costs far less than the 20 ms tick. Measured
    as the thread's CPU time over 2000 steps (mean < 1 ms), so a busy machine does not change it."""

    law_path = tmp_path / "law.json"
    rand_law.save(law_path)
    ctl = FirmwareController(law_path=law_path, lib_path=rand_law_lib)
    samples = [
        SensorData(
            t_s=0.02 * k, swa_rad=swa, yaw_rate_radps=yaw, ay_mps2=0.0, ax_mps2=0.0, v_mps=v, beta_rad=beta
        )
        for k, (yaw, beta, v, swa) in enumerate(_inputs(2000, seed=9))
    ]
    cpu0 = time.thread_time()
    for s in samples:
        ctl.step(s)
    cpu_per_step = (time.thread_time() - cpu0) / len(samples)
    assert cpu_per_step < 1e-3, f"{cpu_per_step * 1e6:.0f} us of CPU per step"
