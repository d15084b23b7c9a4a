# Straight-line braking on split friction (1.0 left, 0.2 right, as shares of the run's mu) from 80 km/h,
# a driver brake step (amplitude, bar) on every caliper, the driver holding the lane (the optimal-
# preview driver, hil.driver.PreviewSteer: reaction 0.1 s, the path 0.1/0.2/0.3 s after it; its
# counter-steering effort in swa_rms_deg, swa_rate_rms_dps and swa_osc_rms_deg, above 5 m/s).
# Measured WITHOUT ABS on the driver's braking: the ECU limits the slip of its own requests only
# (ecu/slip.py), and the driver does not modulate the pedal, so the 60 bar step locks the wheels of
# the low-friction side (the high side's keep rolling at 60 bar). The metrics are those of a car without ABS, with the ESC's
# requests on top of the driver's pressure (each caliper gets the larger); they are not an ABS
# split-mu test (ISO 14512 is one), whose stopping distance and yaw would be lower.
name: split_mu_braking
kind: split_mu_braking
description: "split-mu braking, 1.0 / 0.2, 80 km/h, driver holds the lane; without ABS on the driver's braking (the low-friction wheels lock)"
speed_kph: 80.0
amplitude: {default: 60.0, unit: bar}
road:
  friction: split
  left: 1.0
  right: 0.2
params:
  lead_s: 1.0
  ramp_s: 0.2
  max_s: 12.0
driver:
  reaction_s: 0.1
  preview_times_s: [0.1, 0.2, 0.3]
key_metric: max_heading_deg
criteria:
  - {metric: max_heading_deg, le: 10.0}
  - {metric: max_lateral_deviation_m, le: 1.0}
