"""The brake ECU's wheel-slip limitation: a locked braked wheel gets its pressure released, and
the limiter never raises a request."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ecu.nodeconfig import DEFAULT_PATH, NodeConfig
from ecu.slip import SlipLimiter
from hil import series
from hil.r13h import swd_profile
from hil.settings import load
from hil.testconfig import DEFAULT_PATH as TEST_PATH
from hil.testconfig import TestSettings
from plant import node as plant_node
from plant.params import DEFAULT_PATH as PLANT_PATH
from plant.params import PlantParams

NODE = load(NodeConfig, DEFAULT_PATH)
CFG = NODE.wheel_slip
DT = NODE.period_s
V = 20.0


def _limiter() -> SlipLimiter:
    return SlipLimiter(
        CFG, track_m=NODE.estimator.track_m, p_max_bar=NODE.supervision.p_max_bar, period_s=DT
    )


def _step(lim, req, wheels, p_act, v=V):
    return lim.limit(req, v_mps=v, yaw_rate_radps=0.0, wheel_speed_mps=wheels, p_act_bar=p_act)


def test_a_locked_braked_wheel_is_released_and_reapplied_when_it_rolls_again():
    lim = _limiter()
    rolling = (V, V, V, V)
    locked_rl = (V, V, 0.3 * V, V)
    assert _step(lim, (0.0, 0.0, 150.0, 0.0), rolling, (0.0, 0.0, 150.0, 0.0)) == (0.0, 0.0, 150.0, 0.0)
    out = _step(lim, (0.0, 0.0, 180.0, 0.0), locked_rl, (0.0, 0.0, 150.0, 0.0))
    assert out[2] == pytest.approx(CFG.release_factor * 150.0) and lim.limited_ticks == 1
    # still slipping at the lower pressure: released further
    out = _step(lim, (0.0, 0.0, 180.0, 0.0), locked_rl, (0.0, 0.0, 75.0, 0.0))
    assert out[2] == pytest.approx(CFG.release_factor * 75.0)
    # rolling again: the ceiling rises at the reapply rate, up to the request
    before = out[2]
    out = _step(lim, (0.0, 0.0, 180.0, 0.0), rolling, (0.0, 0.0, before, 0.0))
    assert out[2] == pytest.approx(before + CFG.reapply_bar_per_s * DT)
    for _ in range(int(180.0 / (CFG.reapply_bar_per_s * DT)) + 1):
        out = _step(lim, (0.0, 0.0, 180.0, 0.0), rolling, out)
    assert out == (0.0, 0.0, 180.0, 0.0)


def test_an_unbraked_slow_wheel_and_a_slow_car_are_left_alone():
    lim = _limiter()
    # a lifted wheel standing still without pressure: nothing to release
    out = _step(lim, (0.0, 0.0, 0.0, 120.0), (V, V, 0.0, V), (0.0, 0.0, 0.0, 100.0))
    assert out == (0.0, 0.0, 0.0, 120.0)
    slow = CFG.min_speed_mps * 0.9
    out = _step(lim, (100.0,) * 4, (0.0,) * 4, (100.0,) * 4, v=slow)
    assert out == (100.0,) * 4
    off = SlipLimiter(dataclasses.replace(CFG, enabled=False), track_m=1.6, p_max_bar=180.0, period_s=DT)
    assert _step(off, (100.0,) * 4, (0.0,) * 4, (100.0,) * 4) == (100.0,) * 4


def test_the_limiter_never_raises_a_request():
    rng = np.random.default_rng(7)
    lim = _limiter()
    for _ in range(5000):
        req = tuple(float(x) for x in rng.uniform(0.0, 180.0, 4))
        wheels = tuple(float(x) for x in rng.uniform(0.0, 1.2 * V, 4))
        p_act = tuple(float(x) for x in rng.uniform(0.0, 180.0, 4))
        out = _step(lim, req, wheels, p_act, v=float(rng.uniform(0.0, 30.0)))
        assert all(0.0 <= o <= r for o, r in zip(out, req, strict=True))


def test_reapply_slip_must_be_below_release_slip():
    with pytest.raises(ValueError, match="reapply_slip"):
        dataclasses.replace(CFG, reapply_slip=CFG.release_slip)


@pytest.mark.parametrize("controller", ["explicit"])
def test_no_braked_wheel_stays_locked_in_a_sine_with_dwell(controller):
    # 8A: the controller asks for full pressure on an unloading inner wheel; without the limiter a
    # braked wheel stays locked for over a second (1.15 s measured) and the car slides; with it a
    # lock lasts one release cycle of the 20 ms tick (detect, release, spin up: ~0.15 s)
    test, pp = load(TestSettings, TEST_PATH), load(PlantParams, PLANT_PATH)
    loop = series.make_loop(controller, bus="none", mode="lockstep", plant_params=pp, test=test)
    captured = {}
    run_lockstep = loop.plant.run_lockstep

    def keep(*a, **k):
        report, rows = run_lockstep(*a, **k)
        captured["rows"] = rows
        return report, rows

    loop.plant.run_lockstep = keep
    profile = swd_profile(test.swd, test.criteria, 8.0 * 24.6, "left")
    loop.run(profile, v0_mps=test.swd.speed_kph / 3.6)
    tr = plant_node.trace_arrays(captured["rows"])
    braked_locked = (tr["kappa"] < -0.5) & (tr["p_act_bar"] > 20.0) & (tr["vx_mps"][:, None] > 5.0)
    step = float(np.median(np.diff(tr["t_s"])))
    longest = 0
    for w in range(4):
        run = 0
        for x in braked_locked[:, w]:
            run = run + 1 if x else 0
            longest = max(longest, run)
    assert longest * step <= 0.3, f"a braked wheel locked for {longest * step:.2f} s"
    assert loop.ecu.slip.limited_ticks > 0
