# The fault campaign's catalogue (`brakehil faults`, hil/faults/catalogue.py): every case, the
# window it is active in and the reaction it must cause (ecu/SAFETY.md). Each case starts at
# hil/r13h.yaml campaign.onset_s (in the dwell, where the ESC brakes hardest) unless it gives
# its own onset_s, and runs campaign.run_s unless it gives its own run_s.
#
# reaction: discard (invalid frames rejected and counted, control continues), degraded (signal
# timeout or implausible value -> ramp to 0 -> recovery), failsafe (the hydraulic unit releases
# on its request timeout), none_defined (no reaction is specified for it).
# The optical sideslip sensor's frame is supervised only where the ECU requires it (ecu/node.yaml
# sideslip_source: sensor, the test vehicle); reaction_if_sideslip_estimated is the reaction
# when the ECU uses its own estimate instead (the production default).

frame_faults:
  # mode lockstep: only the frame sequence matters (deterministic; in-process or udp).
  # mode realtime: the wall clock matters (always over udp, nodes under SCHED_FIFO).
  - {name: drop_random, kind: drop, mode: lockstep, reaction: discard, window_s: 0.5,
     message: VEH_Inertial, share: 0.4, seed: 11}
  - {name: drop_burst, kind: drop, mode: lockstep, reaction: degraded, window_s: 0.1}   # every sensor message
  - {name: delay, kind: delay, mode: realtime, reaction: degraded, window_s: 0.5,
     message: VEH_Steering, delay_s: 0.1}
  - {name: duplicate, kind: duplicate, mode: lockstep, reaction: discard, window_s: 0.3,
     message: VEH_WheelSpeeds}
  - {name: reorder, kind: reorder, mode: lockstep, reaction: degraded, window_s: 0.5, message: VEH_Inertial}
  - {name: crc, kind: crc, mode: lockstep, reaction: degraded, window_s: 0.5, message: VEH_Steering}
  - {name: counter_freeze, kind: counter_freeze, mode: lockstep, reaction: degraded, window_s: 0.5,
     message: VEH_Inertial}
  - {name: counter_jump, kind: counter_jump, mode: lockstep, reaction: discard, window_s: 0.3,
     message: VEH_WheelSpeeds}
  - {name: length, kind: length, mode: lockstep, reaction: degraded, window_s: 0.5,
     message: VEH_BrakePressure, length: 6}
  - {name: unknown_id, kind: unknown_id, mode: lockstep, reaction: discard, window_s: 0.3,
     message: VEH_Steering, seed: 5}
  - {name: flood, kind: flood, mode: realtime, reaction: discard, window_s: 0.5, load: 0.98}  # share of 500 kbit/s
  - {name: stale, kind: drop, mode: lockstep, reaction: degraded, window_s: 0.5, message: VEH_WheelSpeeds}
  - {name: stuck, kind: stuck, mode: lockstep, reaction: degraded, window_s: 0.4,
     message: VEH_Inertial, signal: VEH_YawRate}
  - {name: out_of_range, kind: raw_value, mode: lockstep, reaction: degraded,
     reaction_if_sideslip_estimated: discard, window_s: 0.5,
     message: VEH_Sideslip, signal: VEH_Beta, raw_value: 25000}              # 250 deg, DBC range +-180
  - {name: invalid_value, kind: raw_value, mode: lockstep, reaction: degraded,
     reaction_if_sideslip_estimated: none_defined, window_s: 0.5,
     message: VEH_Sideslip, signal: VEH_Sideslip_Status, raw_value: 2}       # INVALID
  - {name: request_stop, kind: drop, mode: lockstep, reaction: failsafe, window_s: 0.2,
     message: ESC_BrakeRequest}
  - {name: request_out_of_range, kind: raw_value, mode: lockstep, reaction: failsafe, window_s: 0.2,
     message: ESC_BrakeRequest, signal: ESC_P_Req_FL, raw_value: 4000}       # 400 bar
  - {name: kill_ecu, kind: kill_ecu, mode: realtime, reaction: failsafe, window_s: 0.1,
     run_s: 6.0}                                                             # the restart and recovery need longer
  - {name: kill_plant, kind: kill_plant, mode: realtime, reaction: degraded, window_s: 0.1}

sensor_faults:
  # In the plant's sensor model (plant.sensors.SensorFault): the frames carry them with intact E2E
  # and SecOC, the ECU's plausibility monitors must find them (ecu/SAFETY.md); in-process only.
  # Each window lasts until the detection has had its chance: the offsets, the gain error and the
  # dropout are caught once the car has settled after the manoeuvre, the drift once it has grown
  # past the bands. A case runs at least settle_s (default campaign.settle_s) beyond its window,
  # for the recovery: longer where the ECU has learnt part of the yaw-rate offset, which it
  # unlearns after the fault has cleared. value: deg/s or deg, drift deg/s per s, gain a factor.
  - {name: sensor_yaw_stuck, kind: stuck, signal: yaw_rate, window_s: 0.4}
  - {name: sensor_yaw_offset_5dps, kind: offset, signal: yaw_rate, window_s: 2.5, value: 5.0, settle_s: 5.5}
  - {name: sensor_yaw_drift_1dps_per_s, kind: drift, signal: yaw_rate, window_s: 6.0, value: 1.0,
     settle_s: 3.0}
  # from the steer's reversal, so that the yaw travel the gain scales is large (once the car runs
  # straight a gain error changes nothing)
  - {name: sensor_yaw_gain_1.5, kind: gain, signal: yaw_rate, window_s: 3.0, value: 1.5, onset_s: 1.0}
  - {name: sensor_yaw_noise_burst_5dps, kind: noise, signal: yaw_rate, window_s: 0.5, value: 5.0, seed: 7}
  - {name: sensor_swa_offset_15deg, kind: offset, signal: swa, window_s: 2.0, value: 15.0}
  - {name: sensor_wheel_dropout_RL, kind: dropout, signal: wheel_speed, window_s: 2.0, wheel: RL}

# `brakehil faults --quick`: one case of each defined reaction on the frame path, lockstep only
quick: [drop_burst, crc, counter_freeze, unknown_id, stale, request_stop]
