# ECU process settings (ecu/nodeconfig.py documents every key).
period_s: 0.020                 # controller tick, as ESC_BrakeRequest's GenMsgCycleTime
realtime_phase_s: 0.0005        # realtime: tick 0.5 ms after the 10 ms sensor frames (shared monotonic epoch)
sideslip_source: estimator      # the production sensor set: on-board estimate; "sensor" = the optical sideslip
                                #   sensor of a test vehicle (VEH_Sideslip then required)

supervision:
  timeout_cycles: 3             # N: 3 ticks (60 ms) without a valid frame of a required message -> degraded
  recovery_cycles: 5            # M: 5 consecutive ticks with every required message fresh -> normal again
  ramp_down_bar_per_s: 500.0    # degraded: requests fall to 0 at most this fast (full 180 bar in 0.36 s)
  p_max_bar: 180.0              # the EHB maximum (plant/vehicle.yaml brakes.p_max_bar)

estimator:
  wheel_radius_m: 0.37          # rolling radius calibrated in the ECU (255/55 R18)
  spin_tolerance_rel: 0.5       # speed: the mean of the two fastest wheels (at the CG); the fastest is
  spin_tolerance_mps: 1.0       #   left out when 50 % + 1 m/s above the next (a driven wheel spinning up;
                                #   in an SWD at the limit the fastest runs up to 1 m/s + 33 % above the next)
  track_m: 1.62                 # seed Table 1
  lf_m: 1.10
  lr_m: 1.57
  mass_kg: 1962.0
  steering_ratio: 16.0
  # Per axle, from the vehicle's design data: the tyres' cornering stiffness at the static axle
  # loads (2 x K_y: 275 and 189 kN/rad), the front axle's in series with its compliance steer
  # (2.5e-6 rad/N: 163 kN/rad seen from the steering wheel). Understeer gradient 0.0275 rad/g, the
  # car's measured 0.025-0.027 (ecu/controller.yaml references). With 180/150 kN/rad (0.010 rad/g)
  # the linear model asked ~35 % more ay than the car gives at 80 km/h, beyond limit_ratio: the car
  # was taken to be at its limit in ordinary cornering and the sideslip estimate drifted (-0.45 deg/s
  # in a steady 0.5 g circle, until the NMPC saw alpha_R > 4.5 deg and braked the outer wheels).
  cornering_stiffness_front_npr: 163000.0
  cornering_stiffness_rear_npr: 189000.0
  mu: 1.0
  blend_tau_linear_s: 0.05      # linear range: follow the single-track model closely
  blend_tau_limit_s: 10.0       # near the limit: trust the kinematic integration (vy' = ay - r vx; the
                                #   offsets are learnt, so it drifts by ~0.2 deg/s at most)
  min_speed_mps: 3.0
  mu_min: 0.2                   # the friction estimate's floor (ice is ~0.1-0.2)
  mu_recovery_s: 2.0            # away from the limit the estimate returns to mu in ~2 s
  limit_lag_s: 0.15             # the car's ay follows the steering with ~0.1-0.2 s at 80 km/h
  limit_ratio: 0.3              # the linear car would give 30 % more ay than measured: at the limit
  limit_min_ay_mps2: 1.0        # below 0.1 g the car is never taken to be at its limit

offset_learning:                # yaw-rate and ay offsets, at standstill and in straight driving
  enabled: true
  initial_tau_s: 0.3            # power-up learning: the first 1 s of learning ticks (the lead-in of a run)
  initial_s: 1.0
  tau_s: 5.0                    # afterwards slow: a drift of 0.01 deg/s per s lags by 0.05 deg/s
  standstill_speed_mps: 0.05    # every wheel slower: at rest, if hypot(ax, ay) is below 1.5 m/s^2 too (a
  standstill_max_accel_mps2: 1.5  #  slope up to 15 %; a car sliding on locked wheels decelerates at mu g)
  min_speed_mps: 5.0            # straight driving: at least 18 km/h,
  max_swa_rad: 0.087            #   |SWA| <= 5 deg,
  max_ay_mps2: 0.5              #   |ay - its offset| <= 0.5 m/s^2,
  max_yaw_rate_radps: 0.035     #   |rear-axle yaw rate| <= 2 deg/s,
  brake_free_bar: 1.0           #   rear axle unbraked
  max_yaw_rate_offset_radps: 0.052  # 3 deg/s: the gyro's lifetime offset spec (+-1..2 deg/s) with margin
  max_ay_offset_mps2: 0.5       # 0.05 g: offset and mounting tilt, plus a 2 deg bank (0.34 m/s^2)

plausibility:                   # ecu/plausibility.py; a fault here -> degraded mode, as a timeout
  min_speed_mps: 5.0            # 18 km/h: below, ay / v and the wheel-speed difference are too coarse
  frozen_yaw_rate_frames: 9     # K: 9 ticks (180 ms) bit-identical yaw rate while ay or SWA moves: 3x the
                                #   longest identical run of a healthy car over the SWD series (3 ticks: a
                                #   passive car spinning at a steady yaw rate)
  frozen_ay_frames: 10          # K: 10 ticks bit-identical ay while the yaw rate or SWA moves
  frozen_swa_frames: 500        # K: 10 s; a held steering wheel is legitimate (dwell, steady cornering, the
                                #   4.2 s tail of an SWD: the longest hold with yaw and ay moving)
  activity_ay_mps2: 0.2         # span of ay over the frozen window that counts as dynamics
  activity_yaw_rate_radps: 0.035  # 2 deg/s span of the yaw rate, ditto
  activity_swa_rad: 0.087       # 5 deg span of the steering-wheel angle, ditto
  yaw_tolerance_radps: 0.07     # 4 deg/s band around each reference
  yaw_tolerance_rel: 0.1        # plus 10 % of |r|
  debounce_cycles: 3            # N: 3 ticks (60 ms) disagreeing with every reference -> fault
  model_max_sideslip_rad: 0.175 # 10 deg: beyond, the car slides and the references lose their meaning
  brake_free_bar: 1.0           # a wheel with more actual pressure is braked: its axle gives no reference
  axle_speed_tolerance_rel: 0.1 # an axle whose mean wheel speed is 10 % off the speed estimate gives none
                                #   (a lifted inner wheel slowing down; steered wheels differ by ~2-3 %)
  quiet_yaw_accel_radps2: 0.6   # quasi-steady: |yaw acceleration| <= 34 deg/s^2 over a tick (noise: ~7)
  quiet_ay_jerk_mps3: 10.0      #   and |ay jerk| <= 10 m/s^3 (noise: ~1.4)
  quiet_swa_rate_radps: 0.35    #   and |steering rate| <= 20 deg/s
  quiet_beta_rate_radps: 0.1    #   and |the estimator's sideslip rate| <= 5.7 deg/s (ay / v is off by it)
  quiet_cycles: 10              #   for 10 ticks (200 ms): then ay / v and the single-track yaw rate hold
  linear_ay_mps2: 1.5           # the steering's linear range (also at mu 0.3)
  lift_ay_mps2: 6.0             # above, an inner wheel may lift and keep its spin, and a sliding car's
                                #   saturated tyres slip: no wheel-speed reference on either axle
  max_yaw_accel_radps2: 8.0     # rate limits per tick: 460 deg/s^2 (the yaw moment of every tyre at
  max_ay_jerk_mps3: 300.0       #   full grip over Iz), ay/ax 300 m/s^3, steering 1500 deg/s (a steering
  max_ax_jerk_mps3: 300.0       #   robot's limit), a wheel 3000 rad/s^2 (a locking wheel: brake torque
  max_swa_rate_radps: 26.2      #   over the wheel inertia); see tests/ecu/test_plausibility.py for the
  max_wheel_accel_radps2: 3000.0  # margins over the SWD series
  rate_window_cycles: 25        # 3 limited ticks within 0.5 s -> fault (a noise burst or a jump)
  rate_fault_count: 3
  max_abs_ay_mps2: 13.0         # 1.3 g: above the tyres' peak friction (MF pDy1 1.05-1.17) on any road
  ay_tolerance_mps2: 2.0        # ay against v r (yaw rate confirmed by the wheels, quasi-steady) ...
  ay_tolerance_rel: 0.15        #   plus 15 % (a lifted wheel in the speed estimate: up to ~10 %)
  steering_tolerance_rad: 0.087 # 5 deg SWA against the angle the yaw rate needs (linear car) ...
  steering_tolerance_rel: 0.3   #   plus 30 % of it (the understeer gradient varies with load and tyres)
  steering_debounce_cycles: 5   # 100 ms
  dropout_ratio: 0.5            # an unbraked wheel at less than half the speed estimate ...
  dropout_debounce_cycles: 10   #   for 10 ticks (200 ms): a wheel that lifted and stopped spins up again
  dropout_recovery_cycles: 25   # 0.5 s for a wheel that slowed while braked or unloaded: a locked inner wheel
                                #   that lifted stands still until it touches down again (the slip limiter
                                #   releases a locked wheel within ~0.15 s)
  heading_tolerance_rad: 0.026  # heading consistency between two quasi-steady instants: the yaw rate's
  heading_tolerance_rel: 0.06   #   integral against the lateral kinematics' within 1.5 deg + 6 % of the
  heading_max_window_s: 10.0    #   yaw travel (the speed estimate's error under braking scales ay / v);
                                #   a manoeuvre longer than 10 s without a quiet instant is not judged


friction:                       # road-friction estimator (ecu/friction.py); mu: 1.0 = dry (ecu/controller.yaml)
  nominal_mu: 1.0                 # start value and fallback: dry (a low assumed mu brakes in ordinary driving)
  min_mu: 0.1                     # ice
  min_speed_mps: 3.0              # below: the slip and single-track relations are meaningless
  accel_filter_s: 0.1             # low-pass of hypot(ax, ay) (accelerometer noise must not raise the bound)
  # Linear single-track model (the car's behaviour in the linear range): effective axle cornering
  # stiffnesses that reproduce the passive SUV's steady-state yaw-rate gain at 80 km/h
  # (Kus 0.027 rad/g, ecu/controller.yaml references.understeer_gradient_rad):
  # lr/Cf - lf/Cr = Kus / (m g / L) with the rear axle's 96 kN/rad (Bs Cs mu Fz of the controller's
  # tyre data) gives Cf = 103 kN/rad (compliance and roll steer lower the front's effective value).
  cornering_stiffness_front_npr: 103000.0
  cornering_stiffness_rear_npr: 96000.0
  min_ay_linear_mps2: 1.5         # the model must ask for this much before a shortfall means anything
  # The car is saturated when it delivers less than 70 % of the linear model's lateral acceleration
  # (or the model's yaw rate is below 70 % of the measured one): on the Magic Formula curve
  # (C = 1.35) a ratio of 0.7 is reached at 0.81 of the peak force, so transients and the moderate
  # nonlinearity below 0.6 g on a dry road (ratios 0.8-0.9) do not count as saturation.
  saturation_ratio: 0.7
  # ... while it delivers at least 80 % of its highest |ay| of the last 0.5 s (a plateau): when the
  # steer unwinds, the car's |ay| follows the falling demand with a lag and falls short of the
  # model's without any tyre at its limit
  plateau_share: 0.8
  plateau_window_s: 0.5
  debounce_ticks: 3               # 60 ms of shortfall in a row
  peak_share: 0.95                # a saturated car's highest utilised friction is 95 % of the road's peak
  tau_saturated_s: 0.1            # the estimate follows a saturation within a few ticks
  min_pressure_bar: 3.0           # a braked wheel
  slip_threshold: 0.08            # longitudinal slip at or past the peak of most roads (dry 0.1-0.15, ice 0.05)
  straight_ay_mps2: 1.0           # the slipping-wheel estimate needs straight braking (|ay| below this)
  straight_hold_s: 0.2            #   held this long: a steering reversal passes through ay = 0 with the
                                  #   tyres' lateral forces at their peak (front against rear), and the ESC's
                                  #   braked wheel slipping there read a dry road on a 0.5 one
  cg_height_m: 0.72               # the ECU's calibration (load transfer)
  yaw_inertia_kgm2: 3382.0        # seed Table 1
  brake_gain_front_nm_per_bar: 14.6   # the ECU's brake calibration (ecu/controller.yaml brakes)
  brake_gain_rear_nm_per_bar: 9.9
  wheel_inertia_kgm2: 1.2         # wheel + tyre + disc (0.5-1.7 kg m^2)
  hold_s: 5.0                     # the last excited estimate is kept this long ...
  relax_tau_s: 10.0               # ... then relaxes to nominal_mu

wheel_slip:                       # the brake ECU's ABS function under the controller (ecu/slip.py)
  enabled: true
  release_slip: 0.15              # a braked wheel slipping more than 15 % (past the tyre's force peak at
                                  #   ~10-12 %): its pressure ceiling drops to ...
  release_factor: 0.5             #   half its actual pressure (one release step per 20 ms tick)
  reapply_slip: 0.08              # below 8 % the ceiling rises again ...
  reapply_bar_per_s: 600.0        #   at 600 bar/s (0 -> 180 bar in 0.3 s)
  brake_free_bar: 1.0             # an unbraked wheel is never released
  min_speed_mps: 3.0              # below 11 km/h no slip control (the car is stopping)
