"""Random driver and brake inputs never make the plant blow up or inject energy."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from plant.interface import PlantInput
from plant.params import PlantParams
from plant.vehicle import Plant

_segment = st.tuples(
    st.floats(-math.radians(540.0), math.radians(540.0)),  # steering-wheel angle
    st.tuples(*[st.floats(-20.0, 400.0)] * 4),  # requests, also out of range (saturated by the EHB)
    st.integers(1, 60),  # held for this many 10 ms steps
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(v0_kph=st.floats(0.0, 140.0), segments=st.lists(_segment, min_size=1, max_size=8))
@example(v0_kph=9.0, segments=[(-5.0, (0.0, 0.0, 0.0, 60.0), 11), (0.0, (0.0, 0.0, 0.0, 0.0), 3)])
def test_random_inputs_stay_finite_and_bounded(params: PlantParams, v0_kph: float, segments) -> None:
    plant = Plant(params)
    plant.reset(v0_mps=v0_kph / 3.6)
    # No drive torque: a wheel's ground speed is at most the body's speed (<= v0) plus the yaw
    # rate times the CG-to-wheel distance, and the wheel may overshoot it only by what the tyre's
    # deflection (the relaxation state) gives back, e.g. after a steering step; never run away.
    # (At 9 km/h a 290 deg steering-wheel step in one step makes the outer wheel turn 1.29 times
    # as fast as v0 alone would allow, and 0.83 of this bound.)
    b = params.body
    r_max = math.hypot(max(b.lf_m, b.lr_m), max(b.track_front_m, b.track_rear_m) / 2.0)
    for swa, p_req, n in segments:
        for _ in range(n):
            m = plant.step(PlantInput(swa, p_req), 0.01)
            fields = dataclasses.astuple(m)
            values = np.array([v for f in fields for v in (f if isinstance(f, tuple) else (f,))])
            assert np.all(np.isfinite(values))
            ground = v0_kph / 3.6 + abs(m.yaw_rate_radps) * r_max
            assert max(abs(w) for w in m.wheel_speed_radps) <= 1.25 * ground / params.wheels.radius_m + 1.0
            assert all(0.0 <= p <= params.brakes.p_max_bar for p in m.p_act_bar)
            assert all(f >= 0.0 for f in m.fz_n)
            assert math.hypot(m.vx_mps, m.vy_mps) <= v0_kph / 3.6 * 1.01 + 0.05
