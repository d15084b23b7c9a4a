# The sine-with-dwell series at four road frictions: the friction-adaptive ESC against the passive
# car, both directions, 1.5A-6.5A every 0.5A (A from the dry SIS, hil/r13h.yaml campaign.a_deg),
# the production sensor set (ecu/node.yaml). 264 runs:
#   brakehil campaign --matrix hil/matrices/friction_swd.yaml --out out/friction --workers 2
scenarios: [swd, swd_right]
mu: [1.0, 0.7, 0.5, 0.3]
controllers: [passive, implicit_adaptive, explicit_adaptive]
amplitudes: [1.5A, 2.0A, 2.5A, 3.0A, 3.5A, 4.0A, 4.5A, 5.0A, 5.5A, 6.0A, 6.5A]
swd_targets:
  j1_max_pct: 35.0            # R13-H
  j2_max_pct: 20.0
  beta_max_deg: 5.0           # the largest sideslip on roads of friction 0.5 and above ...
  beta_max_low_mu_deg: 8.0    # ... and below them
  low_mu_below: 0.5
  overshoot_max_dps: 5.0      # the yaw rate's swing back past straight ahead after the steer
  dj_max_pp: 1.0              # an explicit law against its online NMPC, J1 and J2, run by run
  beta_tolerance_deg: 0.05    # the sideslip no larger than the passive car's (an ESC that rightly does
                              #   nothing at a small amplitude equals it)
