# UN/ECE R13-H sine with dwell (0.7 Hz, 500 ms dwell, the profile and evaluation of hil/r13h.yaml),
# coasting from 80 km/h, counter-clockwise (left) first; swd_right is the clockwise series.
# Amplitude: a multiple of A; A is hil/r13h.yaml campaign.a_deg (the SUV's A from its slowly
# increasing steer) unless params.a_deg gives another.
name: swd
kind: swd
description: R13-H sine with dwell, one amplitude, counter-clockwise first
speed_kph: 80.0
amplitude: {default: 6.5, unit: A}
params:
  direction: left
key_metric: J2_pct
criteria:
  - {metric: r13h_pass, ge: 1}       # J1 <= 35 %, J2 <= 20 %, displacement >= 1.83 m from 5A
