"""Wheel-slip limitation of the brake ECU (the ABS function under the stability controller).

The stability controller asks for caliper pressures from a model in which a brake
force is what the tyre delivers; a real tyre locks when the brake torque exceeds
what its load and the road carry (an unloaded inner wheel in a sine with dwell, any
wheel on ice), and a locked wheel gives no lateral force at all. A production brake
ECU therefore runs every pressure request through its slip control. This block is a
threshold controller of that kind, once per ECU tick and per wheel:

- slip ``s = (v_w - omega r) / v_w`` with ``v_w`` the wheel's ground speed along the
  car from the ECU's reference speed and yaw rate (``v -+ r track / 2``);
- a braked wheel (actual pressure above ``brake_free_bar``) whose slip exceeds
  ``release_slip``: the wheel's pressure ceiling drops to ``release_factor`` times its
  actual pressure (pressure release);
- slip below ``reapply_slip``: the ceiling rises again by ``reapply_bar_per_s``
  (pressure build-up), up to ``p_max_bar``; in between it holds;
- the request sent is the controller's request limited by the ceiling.

Below ``min_speed_mps`` no slip is computed and the ceilings return to ``p_max_bar``
(the car is stopping; a locked wheel at walking pace is harmless). The limiter only
ever lowers a request, so it cannot make a request unsafe; the degraded ramp and the
"suspect value builds no pressure" rule of :mod:`ecu.node` act on its output.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ecu.nodeconfig import WheelSlipConfig

Quad = tuple[float, float, float, float]
LEFT = (True, False, True, False)  # FL, FR, RL, RR


@dataclass
class SlipLimiter:
    """``limit(...)`` once per tick; ``ceilings`` are the wheels' pressure ceilings (bar)."""

    config: WheelSlipConfig
    track_m: float
    p_max_bar: float
    period_s: float  # the ECU tick
    ceilings: list[float] = field(init=False)
    limited_ticks: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.ceilings = [self.p_max_bar] * 4
        self.limited_ticks = 0

    def limit(
        self,
        p_req_bar: Quad,
        *,
        v_mps: float,
        yaw_rate_radps: float,
        wheel_speed_mps: Quad,
        p_act_bar: Quad,
    ) -> Quad:
        """The requests limited by the ceilings after this tick's slip measurement."""
        c = self.config
        if not c.enabled:
            return p_req_bar
        if not v_mps >= c.min_speed_mps:  # also NaN: no slip is measured
            self.ceilings = [self.p_max_bar] * 4
            return p_req_bar
        half = 0.5 * self.track_m * yaw_rate_radps
        for i in range(4):
            ground = v_mps - half if LEFT[i] else v_mps + half
            slip = (ground - wheel_speed_mps[i]) / max(ground, c.min_speed_mps)
            if slip > c.release_slip and p_act_bar[i] > c.brake_free_bar:
                self.ceilings[i] = min(self.ceilings[i], c.release_factor * p_act_bar[i])
            elif slip < c.reapply_slip:
                self.ceilings[i] = min(self.ceilings[i] + c.reapply_bar_per_s * self.period_s, self.p_max_bar)
        out = tuple(min(p, cap) for p, cap in zip(p_req_bar, self.ceilings, strict=True))
        self.limited_ticks += any(o < p for o, p in zip(out, p_req_bar, strict=True))
        return out  # type: ignore[return-value]
