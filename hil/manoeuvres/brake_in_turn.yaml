# ISO 7975 braking in a turn: a steady circle at 0.5 g and 80 km/h (R ~ 100 m), entered from the start
# along a 40 m clothoid (params.entry_m), driven by the optimal-preview driver (hil.driver.PreviewSteer:
# reaction 0.1 s, the path 0.1/0.2/0.3 s after it) holding the speed, then the accelerator released and a driver brake step (amplitude, bar, on every
# caliper: ~0.35 g on dry road) with the wheel held at its angle of brake onset. Evaluated as ISO 7975
# does, at 1 s after brake onset: yaw-rate ratio, sideslip, path deviation, mean deceleration.
# The steering metrics over the circle's second half (swa_rate_rms_dps, swa_osc_rms_deg: the content
# above 1 Hz) show that the circle was held steadily; a run in which the circle was not steady (a driver
# that oscillates, or an ESC that brakes in the steady circle and makes the driver correct) fails that
# precondition.
name: brake_in_turn
kind: brake_in_turn
description: ISO 7975 brake in a turn from 0.5 g, 80 km/h
speed_kph: 80.0
amplitude: {default: 50.0, unit: bar}
params:
  ay_g: 0.5
  settle_s: 8.0
  ramp_s: 0.15
  after_s: 5.0
  ay_limit_mu_share: 0.85
driver:
  reaction_s: 0.1
  preview_times_s: [0.1, 0.2, 0.3]
key_metric: beta_1s_deg
criteria:
  - {metric: max_beta_deg, le: 10.0}
  - {metric: yaw_rate_ratio_1s, le: 1.5}
  - {metric: swa_rate_rms_dps, le: 20.0}   # the steady circle before the brake (ISO 7975's precondition)
