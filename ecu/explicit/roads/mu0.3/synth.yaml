# Explicit NMPC synthesis for the road of friction mu = 0.3 (controller settings: controller.yaml
# next to this file). Everything but the box and rho/gamma is the dry law's (ecu/explicit/synth.yaml);
# rho and gamma are 0.4 here (the dry law: 0.2).
# Parameters x_p = [e_psidot (rad/s), alpha_R (rad), v (m/s), delta (rad, road wheel)], SI.

# The envelope of the friction-scheduled implicit NMPC (brakehil --controller implicit_adaptive)
# in-process, SWD 3A-6.5A (A = 24.6 deg) both directions at mu 0.3, 0.5 and 0.7, over the ticks at
# which this road's level was selected and the ESC acted: |e| <= 0.444 rad/s, |alpha_R| <= 0.235
# rad, v >= 10.4 m/s, |delta| <= 0.176 rad. The box covers it with a margin; outside it the law is
# evaluated at the nearest point of the box (clamped and flagged).
box:
  e_max_radps: 0.5
  alpha_r_max_rad: 0.25
  v_min_mps: 10.0
  v_max_mps: 23.0
  # Road-wheel angle: as the dry law (270 deg of steering-wheel angle / steering ratio 16).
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
  # set by the flash the firmware tables may take (1 MiB for one road's law,
  # TABLE_BUDGET_BYTES in ecu/explicit/packed.py) and by the seed's complexity (4,886 regions):
  #   eps/rho/gamma 0.6/0.3/0.3: 4,872 regions, 334 kB; validate: solution error p99 0.13,
  #     cost error p99 0.14; R13-H in-process vs implicit: |dJ| <= 0.0005 pp, RMS of the
  #     pressure-request difference 1.8 bar (worst run 2.4);
  #   0.8/0.4/0.4 (these): 3,624 regions, 244 kB; solution error p99 0.25, cost error p99 0.49;
  #     |dJ| <= 0.0005 pp, RMS 3.1 bar (worst run 5.6), every run passes, no fallback;
  #   0.9/0.45/0.45: 3,035 regions, 205 kB; |dJ| <= 0.012 pp, RMS 3.2 bar (worst 5.6), and
  #     16 ticks where layer 3 refused a law value (+200 N: a driving force) and fell back.
  # Tighter values exceed the seed's complexity (rho 0.25: about 5,700 regions).
  eps: 0.8
  rho: 0.4
  gamma: 0.4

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
