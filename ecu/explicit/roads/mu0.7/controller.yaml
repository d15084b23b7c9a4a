# Controller settings on a road of friction mu = 0.7 (ecu.friction.config_for_friction of
# ecu/controller.yaml: the tyre peaks and ay_max scaled by mu; tests/firmware/test_fw_roads.py
# checks that this file is that, to rounding). Everything else is the dry road's.
# ECU stability controller: prediction model (seed Section 2), references and OCP (Section 3).
# The ECU's own copy of the vehicle data; the plant has its own file and is not read here.
# Units SI unless the key says otherwise (_deg, _dps: degrees; _bar: bar).

vehicle:
  # Seed Table 1 (binding).
  mass_kg: 1962.0
  yaw_inertia_kgm2: 3382.0
  lf_m: 1.10
  lr_m: 1.57
  track_m: 1.62
  roll_stiffness_front_nmprad: 60000.0
  roll_stiffness_rear_nmprad: 50000.0
  # Roll geometry of (3)-(4) from the vehicle's design data (not in the seed): MacPherson
  # front axle, roll centre near the ground; live rear axle with Panhard rod, roll centre high.
  roll_centre_height_front_m: 0.08
  roll_centre_height_rear_m: 0.40
  # h': CG height 0.72 m (SUV 0.65-0.75 m) minus the roll-axis height under the CG,
  # 0.08 + (0.40 - 0.08) * lF / (lF + lR) = 0.212 m  ->  0.51 m.
  cg_to_roll_axis_m: 0.51
  gravity_mps2: 9.81
  # Steering-wheel angle -> road-wheel angle; SUV rack about 16:1.
  steering_ratio: 16.0

tyre:
  # Simplified Magic Formula (9): Ds = mu_lateral * Fz, constant Bs, Cs per axle.
  # Nominal dry asphalt.
  mu_lateral: 0.7
  # mu_lp of (11): peak longitudinal friction, same road.
  mu_longitudinal: 0.7
  # Cs: MF lateral shape factor pCy1 ~ 1.35 (ADAMS-handbook parameter set).
  cs_front: 1.35
  cs_rear: 1.35
  # Bs: chosen so that Bs * Cs * mu * Fz,stat gives an SUV-tyre cornering stiffness
  # (255/55 R18: ~155 kN/rad at 7 kN, less per kN at lighter loads is not modelled by a
  # constant Bs): front 17 * 1.35 * 5659 N = 130 kN/rad, rear 18 * 1.35 * 3965 N = 96 kN/rad.
  bs_front: 17.0
  bs_rear: 18.0
  # Cls of (10), a tuning parameter: 0.5 is the least-squares straight line through the
  # friction ellipse sqrt(1 - (Fl/Dl)^2) over Fl/Dl in [0, 1].
  cls_front: 0.5
  cls_rear: 0.5
  # Guard (not in the seed): loads used in (9)-(11) never drop below this, so that
  # Dl = mu_lp * Fz stays away from zero at states far outside the model's validity.
  fz_min_n: 200.0

references:
  # (15): ax,ref = 0 in the sine with dwell (seed 3.1.2), so Fx,ref = 0.
  ax_ref_mps2: 0.0
  # Kus of (17), rad of road-wheel angle per g of lateral acceleration. The seed asks for a
  # reference "similar to the yaw rate of the passive vehicle in nominal conditions": the
  # passive SUV's steady-state yaw-rate gain at 80 km/h (plant, SWA 10-45 deg, 1.2-5.3 m/s^2)
  # gives Kus = 0.025-0.027 rad/g (1.5 deg/g); 0.027 is its linear-range value.
  understeer_gradient_rad: 0.027
  # (18): maximum lateral acceleration in nominal (dry) friction: the passive SUV reaches
  # 8.5 m/s^2 in steady state at SWA 90 deg and peaks near 0.92 g in transients.
  ay_max_mps2: 6.3
  # (19): Ck = 1 / Cm keeps the slope of the linear reference at the origin (Cm * Ck = 1).
  # The arctan approaches its limit slowly (at psidot_lin = psidot_max it gives only 0.64 of
  # it), so Cm = 1 would put the reference 30 % below the passive car's yaw rate at 0.85 g
  # and the controller would brake a car that is merely cornering hard. Cm = 1.6 keeps the
  # reference within 4 % of the passive steady state up to 0.5 g and within 16 % at 0.67 g.
  cm: 1.6
  ck: 0.625
  # Gains of Mz,ref (16). With Nsc = the bound, Mz,ref = K * Usc,Mz * (N/bound) * (x/bound):
  # a violation as large as the bound (|e| = 12 deg/s, or |alpha_R| = 9 deg) asks for
  # 2 * K * 3000 Nm. The seed gives priority to the rear-axle slip angle and a moderate
  # weight to the yaw-rate error, hence K_alpha = 3 K_e. Closed-loop sweep (plant, SWD runs
  # 2.5A, 4A, 6.5A, 10.5A, counter-clockwise first): every pair tried in K_e 0.3-1 and
  # K_alpha 1.5-3 passed with J1, J2 ~0 %; K_e = 1, K_alpha = 3 keeps the rear slip lowest
  # (max 6.7 deg vs 7.6 deg with 0.3 / 2.0) for about 2 km/h more speed loss. The full
  # series with these values (`brakehil series --controller implicit --bus none`, A = 24.6
  # deg, 40 runs): worst J1 and J2 ~0 %, minimum displacement 3.32 m, rear slip <= 6.6 deg.
  # A large K_alpha also makes up for the brake hydraulics (10 ms delay, 60 ms lag,
  # 800 bar/s build-up): the moment is asked for at full size as soon as the bound is
  # crossed, not built up over several ticks.
  k_e: 1.0
  k_alpha_r: 3.0
  # Braking ratio: front share of the longitudinal force on each side. The loaded outer
  # front wheel gives the most yaw moment per unit of lost lateral grip; braking the rear
  # costs rear lateral force through (10), which is what the controller protects.
  b_ref: 0.75

ocp:
  # Seed Table 2.
  ts_s: 0.02
  np_steps: 3
  nc_steps: 1
  e_max_dps: 6.0
  alpha_r_max_deg: 4.5
  ipopt:
    # Tight: the explicit synthesis compares its law against these solutions.
    tol: 1.0e-8
    acceptable_tol: 1.0e-6
    max_iter: 200
    # Cold start (explicit synthesis, first tick): IPOPT's usual barrier start.
    mu_init: 1.0e-2
    # Warm start from the previous tick's primal-dual solution: a small barrier parameter
    # and bound push keep the iterate near it; measured at 300 points one tick apart,
    # 8 iterations median instead of 21, with no failure.
    warm_start_mu_init: 1.0e-6
    warm_start_bound_push: 1.0e-9
    warm_start_mult_bound_push: 1.0e-9

weights:
  # Weights of (14). The yaw-moment term is the reference (1); the others are relative to
  # it, with the scaling factors below making each term O(1) at typical magnitudes.
  # r_fx: the driver coasts (Fx,ref = 0), so total braking is penalised, but an order of
  # magnitude below the moment, otherwise the controller would trade yaw moment for speed.
  r_fx: 0.1
  r_mz: 1.0
  # r_b: soft front/rear split per side around b_ref; the optimiser may still shift force
  # between axles when the tyre-capacity rows or the force bounds bind.
  r_b: 0.2
  # Slack weights: priority to the rear slip angle (seed). With Np * ts = 60 ms the brakes
  # move the predicted states little within the horizon, so these act as tie-breakers and
  # the moment is set mainly through Mz,ref: q_alpha_r 3 or 10 gave the same runs in the
  # sweep above (rear slip within 0.1 deg).
  q_e: 1.0
  q_alpha_r: 10.0

scaling:
  # Scaling factors of (14) and (16), in the unit of the term they scale.
  # Fx: the force of one front caliper at ~90 bar.
  u_fx_n: 5000.0
  # Mz: about half the moment of one front wheel at p_max (7200 N * d/2 = 5830 Nm).
  u_mz_nm: 3000.0
  # Braking-ratio residual: a 2 kN misallocation on one side counts as 1.
  u_b_n: 2000.0
  # Slacks scaled by their bounds: N / Nsc = 1 means a violation as large as the bound.
  n_e_radps: 0.10471975511965977  # 6 deg/s
  n_alpha_r_rad: 0.07853981633974483  # 4.5 deg

brakes:
  # Caliper torque per bar from the brake design data: front 2 x pad mu 0.35 x piston
  # 15 cm^2 x effective radius 0.139 m = 14.6 Nm/bar; rear 2 x 0.35 x 11.3 cm^2 x 0.125 m.
  gain_front_nm_per_bar: 14.6
  gain_rear_nm_per_bar: 9.9
  # Effective rolling radius of the 255/55 R18 tyre.
  wheel_radius_m: 0.365
  # Maximum caliper pressure the ECU requests (EHB unit 150-180 bar).
  p_max_bar: 180.0
  # Requests below this are sent as 0 bar (below the EHB's resolution; also removes
  # interior-point residuals of a solution that sits on Fl = 0).
  p_deadband_bar: 0.1

esc:
  # Below this speed the ESC is passive (the model divides by v; 18 km/h).
  v_min_mps: 5.0
