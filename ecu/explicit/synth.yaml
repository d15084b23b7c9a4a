# Explicit NMPC synthesis (seed Section 4.1): parameter box, tolerances, splitting limits.
# Parameters x_p = [e_psidot (rad/s), alpha_R (rad), v (m/s), delta (rad, road wheel)], SI.

box:
  # Yaw-rate error: the reference (19) saturates at ay_max / v (0.38 rad/s at 80 km/h) and the
  # sine with dwell reverses it within 0.7 s, so the error reaches about twice that; beyond
  # a few times e_max the law is saturated braking and costs one region per partition.
  e_max_radps: 0.5
  # Rear slip angle: the bound is 4.5 deg; a stabilised vehicle stays well inside 11.5 deg.
  alpha_r_max_rad: 0.12
  # Speed: the test starts at 80 +- 2 km/h (upper edge 82.8 km/h) and the braking of the
  # controlled SUV over the 19 runs takes it down to about 60 km/h; v_min = 46.8 km/h leaves
  # margin. Below it the law is evaluated at v_min (clamped, flagged).
  v_min_mps: 14.0
  v_max_mps: 23.0
  # Road-wheel angle: 300 deg of steering-wheel angle / steering ratio 16 = 0.327 rad.
  delta_max_rad: 0.3

# Point symmetry (Section 4.2): explore e_psidot >= 0 only; the other half is mirrored.
symmetry_axis: 0

tolerances:
  # Definitions in ecu/explicit/local.py. eps: relative cost error (sub-optimality); rho:
  # fraction of the wheel's full braking force (0.05 = 9 bar at 180 bar); gamma: additional
  # soft-bound violation in units of the slack scaling (6 deg/s, 4.5 deg) or tyre-capacity
  # violation in units of the largest brake force.
  eps: 0.5
  rho: 0.25
  gamma: 0.25

# eps is relative to max(V*, cost_floor): V of a moderate intervention is ~0.1-0.4.
cost_floor: 0.05
# Smallest box width per parameter (a box is not split below twice this).
min_width: [0.02, 0.01, 1.0, 0.0375]
max_depth: 24
# Pseudo-random interior test points per box, besides the vertices, centre and face centres.
random_points: 6
# Merge adjacent regions whose union is convex when one law reproduces the other to this
# fraction of the full braking force (ecu/explicit/merge.py); 0 switches merging off.
merge_tol: 0.05
# A box whose explicit solution has more regions than this is split (while it can be).
max_box_regions: 60
# Hessian of the local QP: "lagrangian" (exact first-order sensitivity) or "cost" (V only).
hessian: lagrangian

mpqp:
  r_min: 1.0e-6
  step: 1.0e-5
  max_regions: 2000
