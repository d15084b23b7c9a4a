# Explicit NMPC synthesis (seed Section 4.1): parameter box, tolerances, splitting limits.
# Parameters x_p = [e_psidot (rad/s), alpha_R (rad), v (m/s), delta (rad, road wheel)], SI.

# The envelope of the implicit NMPC's closed loop over the whole R13-H series (42 runs, both
# directions, A = 24.5 deg; brakehil series --controller implicit): |e| <= 0.486 rad/s,
# |alpha_R| <= 0.116 rad, |delta| <= 0.283 rad, v >= 14.6 m/s while the ESC is active
# (13.7 m/s at the end of the 270 deg runs). The box covers it with a little margin; outside
# it the law is evaluated at the nearest point of the box (clamped and flagged).
box:
  # Yaw-rate error: the reference (19) saturates at ay_max / v (0.37 rad/s at 80 km/h) and
  # the sine with dwell reverses it within 0.7 s, so the error reaches about 1.3 times that.
  e_max_radps: 0.5
  # Rear slip angle: the bound is 4.5 deg; the controlled SUV stays inside 6.7 deg with the
  # optical sideslip sensor and reaches 7.2 deg with the production sensor set (on-board
  # estimator) at 270 deg; 8.6 deg leaves room for the estimator's error.
  alpha_r_max_rad: 0.15
  # Speed: 80 +- 2 km/h at the start (upper edge 82.8 km/h); with the production sensor set
  # and the wheel-slip limitation the controlled SUV brakes down to 46 km/h (12.8 m/s) while
  # the ESC still acts at 270 deg; v_min = 37.8 km/h leaves room for a stronger intervention.
  v_min_mps: 10.5
  v_max_mps: 23.0
  # Road-wheel angle: 270.9 deg of steering-wheel angle (final run) / steering ratio 16.
  delta_max_rad: 0.3

# Point symmetry (Section 4.2): explore e_psidot >= 0 only; the other half is mirrored.
symmetry_axis: 0

tolerances:
  # Definitions in ecu/explicit/local.py. eps: relative cost error (sub-optimality); rho:
  # fraction of the wheel's full braking force (0.1 = 18 bar at 180 bar); gamma: additional
  # soft-bound violation in units of the slack scaling (6 deg/s, 4.5 deg) or tyre-capacity
  # violation in units of the largest brake force. They bound the error at the test points,
  # which include the box vertices where the local QP extrapolates furthest; inside the boxes
  # the errors are several times smaller (brakehil validate reports them). The values are
  # set by the accuracy of the deployed law against the NLP within the flash the firmware
  # tables may take (1 MiB for one road's law, TABLE_BUDGET_BYTES in ecu/explicit/packed.py)
  # and the worst-case operation count (250 k-d nodes + half-planes); the seed's complexity
  # (4,886 regions) is exceeded for accuracy. In the box alpha_R <= 0.12 rad, v >= 14 m/s:
  #   eps/rho/gamma 0.6/0.3/0.3: 4,872 regions, 334 kB; validate: solution error p99 0.13,
  #     cost error p99 0.14; R13-H in-process vs implicit: |dJ| <= 0.0005 pp, RMS of the
  #     pressure-request difference 1.8 bar (worst run 2.4);
  #   0.8/0.4/0.4: 3,624 regions, 244 kB; solution error p99 0.25, cost error p99 0.49;
  #     |dJ| <= 0.0005 pp, RMS 3.1 bar (worst run 5.6), every run passes, no fallback;
  #   0.9/0.45/0.45: 3,035 regions, 205 kB; |dJ| <= 0.012 pp, RMS 3.2 bar (worst 5.6), and
  #     16 ticks where layer 3 refused a law value (+200 N: a driving force) and fell back.
  # In this box (alpha_R <= 0.15 rad, v >= 10.5 m/s), with layer 0 and merge_tol 0.08;
  # validate on the C tables, 10^4 points of the box, seed 1:
  #   0.8/0.4/0.4: 5,515 regions, 411 kB, worst case 8 + 217; solution error p99 0.23
  #     (max 0.42), cost error p99 0.28, 12 missed interventions, 10 nuisance points (8.6 bar);
  #   0.8/0.2/0.2 (these): 11,584 regions, 764 kB, worst case 10 + 175; solution error p99
  #     0.098 (max 0.26), cost error p99 0.12, no missed intervention, 11 nuisance points
  #     (4.5 bar); the nominal set is answered by layer 0 (0 bar) in both. R13-H in-process
  #     (A = 24.6 deg, both directions) vs implicit: every run passes, |dJ| <= 0.0007 pp;
  #     1 Hz lane change 40 deg: up to 8.5 bar above the implicit's request at a tick (0.8/0.4/0.4:
  #     23.2 bar), the same brake time, 0.04 km/h less speed lost (0.8/0.4/0.4: 0.23 km/h more).
  eps: 0.8
  rho: 0.2
  gamma: 0.2

# eps is relative to max(V*, cost_floor): V of a moderate intervention is ~0.1-0.4.
cost_floor: 0.05
# Smallest box width per parameter (a box is not split below twice this).
min_width: [0.03, 0.015, 1.5, 0.075]
max_depth: 24
# Pseudo-random interior test points per box, besides the vertices, centre and face centres.
random_points: 6
# Merge adjacent regions whose union is convex when one law reproduces the other to this
# fraction of the full braking force (ecu/explicit/merge.py); 0 switches merging off.
merge_tol: 0.08
# A box whose explicit solution has more regions than this is split (while it can be).
# Splitting for complexity multiplies the regions (at 0.6/0.3/0.3: 40 gives 9,644 regions,
# 150 gives 4,872, 400 gives 4,406): the mp-QP's regions meet along the soft bounds, and both
# halves of a split box keep them.
max_box_regions: 400
# Hessian of the local QP: "lagrangian" (exact first-order sensitivity) or "cost" (V only).
hessian: lagrangian

mpqp:
  r_min: 1.0e-6
  step: 1.0e-5
  max_regions: 2000
