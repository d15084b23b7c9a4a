# UN/ECE R13-H Annex 9 sine-with-dwell test (same procedure as FMVSS 126 S7 / GTR 8),
# loaded into hil.testconfig.TestSettings. Units as the regulation writes them.

filters:
  # "12-pole phaseless Butterworth": a 6th-order filter run forward and backward
  # (scipy sosfiltfilt) has 12 poles in effect and zero phase.
  order: 6
  swa_cutoff_hz: 10.0        # steering-wheel angle
  yaw_rate_cutoff_hz: 6.0
  ay_cutoff_hz: 6.0

sis:
  # Slowly increasing steer: 80 +- 2 km/h, 13.5 deg/s ramp until ~0.5 g.
  speed_kph: 80.0
  swa_rate_dps: 13.5
  lead_s: 1.5                # straight coasting before the ramp; zeroing uses the last 1 s of it
  ay_stop_g: 0.55            # end the ramp once |ay| passes this (a little past 0.5 g, so the fit window is complete)
  max_swa_deg: 360.0         # ramp never goes beyond this (a car that cannot reach 0.5 g still ends)
  # Three runs per direction, as the regulation asks. The plant is deterministic, so the
  # three runs of one direction are identical; they are run (not copied) and their spread
  # is reported, which makes the repeatability visible instead of assumed.
  runs_per_direction: 3
  target_ay_g: 0.3           # A = SWA at 0.3 g
  # Linear regression of SWA on |ay| over 0.1 g .. 0.375 g (the window NHTSA's FMVSS 126
  # test procedure uses around 0.3 g: wide enough to average out noise, below the
  # non-linear range of the tyres), evaluated at 0.3 g, averaged over all runs.
  fit_ay_min_g: 0.1
  fit_ay_max_g: 0.375
  rounding_deg: 0.1          # A rounded to 0.1 deg

swd:
  speed_kph: 80.0            # coasting, 80 +- 2 km/h at the start of steer
  frequency_hz: 0.7
  dwell_s: 0.5               # dwell starts at the second peak (3/4 period)
  # Amplitude series: 1.5A, +0.5A per run, up to the first step that reaches
  # max(6.5A, 270 deg). If a step up to 6.5A exceeds 300 deg, the final run is 300 deg.
  # (With A = 25.8 deg: 19 runs, 38.7 .. 270.9 deg, run 6 = 4.0A = 103.2 deg, as the seed.)
  first_amplitude_A: 1.5
  step_A: 0.5
  final_min_A: 6.5
  final_min_deg: 270.0
  cap_deg: 300.0
  lead_s: 1.5                # straight coasting before the steer (the zeroing window needs >= 1 s)
  tail_s: 2.5                # recorded after T0 + 1.75 s (the issue asks for >= 2 s)

criteria:
  # Zeroing: mean of each filtered signal over the 1 s before the steering rate first
  # exceeds 75 deg/s and stays above it for at least 200 ms.
  zeroing_rate_dps: 75.0
  zeroing_hold_s: 0.2
  zeroing_window_s: 1.0
  bos_deg: 5.0               # beginning of steer: filtered, zeroed |SWA| reaches 5 deg (interpolated)
  # The first yaw-rate peak after the steering sign change: the first local maximum in the
  # second lobe's direction that stands out by this much (so filter ringing or noise of a
  # few hundredths of a deg/s is not taken for the peak; real peaks are 10-50 deg/s).
  peak_prominence_dps: 0.5
  j1_delay_s: 1.0            # J1 = yaw rate at T0 + 1.0 s / first peak after the sign change (26)
  j2_delay_s: 1.75           # J2 at T0 + 1.75 s (27)
  j1_max_pct: 35.0
  j2_max_pct: 20.0
  displacement_delay_s: 1.07 # lateral displacement of the CG at BOS + 1.07 s
  displacement_min_m: 1.83   # vehicles <= 3500 kg
  responsiveness_min_A: 5.0  # required for runs with amplitude >= 5A

closed_loop:
  # The steering profile and the ECU's held requests are applied to the plant
  # in steps of input_step_s (the plant integrates internally at its own <= 1 ms step),
  # so the steering input is sampled at 1 kHz as it would be by the plant process.
  input_step_s: 0.001
  record_period_s: 0.01      # 100 Hz recording (CSV and metrics)

campaign:
  # The fault campaign (brakehil faults): every case is one sine with dwell at the swd
  # section's speed, frequency and dwell, with the faults injected in the dwell.
  a_deg: 24.5                # steering amplitude A of the plant's SUV (its slowly increasing steer)
  amplitude_A: 5.0           # 5A: the ESC brakes hard in the dwell, where the faults hit
  t_start_s: 0.5             # steer from 0.5 s: the dwell is then 1.57-2.07 s
  # The fault catalogue's common timings (hil/faults/catalogue.yaml, where a frame case may give
  # its own onset_s and run_s, a sensor case its own onset_s and settle_s).
  onset_s: 1.6               # onset of every frame and sensor fault: in the dwell, where the ESC brakes hardest at 5A
  run_s: 3.2                 # a case's run span (lockstep and realtime)
  settle_s: 0.6              # a sensor case runs at least this long beyond its window's end, for the recovery
