/**
 * @file enmpc.h
 * @brief Explicit NMPC vehicle stability controller: public interface.
 *
 * The law is evaluated in three layers (seed paper, Section 4.2), preceded by layer 0
 * (ecu/explicit/zero.py): where the NLP's optimum is proven within ENMPC_ZM_BOUND_N of
 * the zero move on every wheel the output is 0 (no search); elsewhere its bounds limit
 * the braking of layer 2's law.
 *  1. descent of the k-d tree to the orthogonal partition that holds x_p (entered
 *     through a grid over the tree's first levels);
 *  2. the polyhedral critical region of that partition that holds x_p (a
 *     sequential search, or a binary search tree over the partition's faces)
 *     and evaluation of the region's affine law u = F x_p + g;
 *  3. feasibility check of u; on failure the previous control is returned.
 *
 * enmpc_step() wraps the law in the whole controller tick: physical signals
 * -> references (17)-(19) -> x_p = [e, alpha_R, v, delta] -> law -> tyre
 * forces -> caliper pressure requests in bar.
 *
 * All functions are reentrant (no global mutable state), use no dynamic
 * memory, no recursion and loops with fixed bounds. Wheel order of every per-wheel array:
 * ENMPC_WHEEL_FL, _FR, _RL, _RR (enmpc_consts.h).
 */
#ifndef ENMPC_H
#define ENMPC_H

#include <stdint.h>

#include "enmpc_abi.h"
#include "enmpc_consts.h"
#include "enmpc_law_data.h"

/* Every constant of the evaluator is generated from its one Python definition (brakehil codegen):
 * - enmpc_abi.h (ecu/firmware_abi.py): the ABI version, the flag bits, ENMPC_FALLBACK_HOLD_MAX;
 * - enmpc_consts.h (ecu/firmware_abi.py, ecu/controller.yaml): the wheel order and
 *   ENMPC_P_DEADBAND_BAR, the request deadband;
 * - enmpc_law_data.h (the law artifact, ecu/explicit/packed.py): the tables' dimensions,
 *   ENMPC_FACE_TOL_Q, the slack on a region's face test (x is inside when
 *   sum A_i X_i + B ENMPC_FACE_B_Q <= ENMPC_FACE_TOL_Q, X the point quantised by ENMPC_XI_SCALE),
 *   so that the C and its Python model pick the same region at shared faces, and ENMPC_U_TOL_N,
 *   the layer 3 feasibility slack on the control (N, Law.u_feas_n in ecu/explicit/artifact.py):
 *   u must lie within [u_lo - tol, u_hi + tol], otherwise the evaluation is infeasible and the
 *   previous control is returned; inside the band u is saturated to [u_lo, u_hi]. */

/* The law's outputs are one tyre force per wheel, in the wheel order of enmpc_consts.h. */
#if ENMPC_N_OUTPUTS != ENMPC_N_WHEELS
#error "enmpc_law_data.h: ENMPC_N_OUTPUTS is not ENMPC_N_WHEELS (enmpc_consts.h): regenerate with brakehil codegen"
#endif

#ifdef __cplusplus
extern "C" {
#endif

/** Marks the functions the shared library exports; everything else is built with
 *  -fvisibility=hidden (direct calls, no interposition, a small ABI surface). */
#if defined(ENMPC_SHARED) && defined(__GNUC__)
#define ENMPC_API __attribute__((visibility("default")))
#else
#define ENMPC_API
#endif

/* ENMPC_ABI_VERSION, the ENMPC_FLAG_* bits reported in enmpc_eval_t::flags and
 * enmpc_output_t::flags, and ENMPC_FALLBACK_HOLD_MAX (enmpc_abi.h), the wheel order
 * (enmpc_consts.h) and the law's dimensions ENMPC_N_PARAMS, ENMPC_N_OUTPUTS
 * (enmpc_law_data.h) are generated from ecu/firmware_abi.py, the one definition the Python
 * binding, evaluators and OCP use too. */

/** Result of one evaluation of the explicit law (layers 1-3). */
typedef struct {
    double u[ENMPC_N_OUTPUTS];   /**< control (tyre forces, N, <= 0), saturated to [u_lo, u_hi] */
    int32_t partition;           /**< partition index, or -1 when none was found */
    int32_t region;              /**< region index inside the partition, or -1 */
    uint32_t flags;              /**< ENMPC_FLAG_* bits */
    uint32_t nodes_visited;      /**< k-d tree nodes visited (operation count) */
    uint32_t rows_scanned;       /**< half-planes evaluated (operation count) */
} enmpc_eval_t;

/** Physical signals at one controller tick (SI units). */
typedef struct {
    double yaw_rate_radps;       /**< yaw rate, positive to the left */
    double beta_rad;             /**< vehicle sideslip angle at the CG */
    double v_mps;                /**< vehicle speed */
    double swa_rad;              /**< steering-WHEEL angle (the steering ratio is applied here) */
} enmpc_input_t;

/** Reference signals (17)-(19) and the parameter vector built from them. */
typedef struct {
    double delta_rad;            /**< road-wheel angle = swa / steering ratio */
    double yaw_rate_lin_radps;   /**< (17) linear understeer yaw rate */
    double yaw_rate_max_radps;   /**< (18) maximum achievable yaw rate */
    double yaw_rate_ref_radps;   /**< (19) reference yaw rate */
    double e_radps;              /**< yaw rate error e = ref - actual */
    double alpha_r_rad;          /**< rear-axle slip angle */
} enmpc_refs_t;

/** Controller state carried from tick to tick. Initialise with enmpc_init(). */
typedef struct {
    double u_prev[ENMPC_N_OUTPUTS]; /**< control applied at the previous tick (N) */
    uint32_t flags;              /**< flags of the previous tick */
    uint32_t steps;              /**< ticks since enmpc_init() */
    uint32_t fallback_count;     /**< ticks that returned the previous control */
    uint32_t fallback_run;       /**< consecutive fallback ticks (reset by a good tick) */
    uint32_t clamp_count;        /**< ticks with x_p clamped to the box */
    uint32_t nan_count;          /**< ticks with a NaN/Inf input */
    uint32_t inactive_count;     /**< ticks below v_min */
} enmpc_state_t;

/** Outputs of one controller tick. */
typedef struct {
    double p_bar[ENMPC_N_OUTPUTS];  /**< caliper pressure requests (bar), within [0, p_max] */
    double fx_n[ENMPC_N_OUTPUTS];   /**< longitudinal tyre forces the law asked for (N, <= 0) */
    double x_p[ENMPC_N_PARAMS];     /**< parameter vector [e, alpha_R, v, delta] before clamping */
    enmpc_refs_t refs;              /**< references (17)-(19) */
    int32_t partition;              /**< partition index, or -1 */
    int32_t region;                 /**< region index inside the partition, or -1 */
    uint32_t flags;                 /**< ENMPC_FLAG_* bits */
    uint32_t nodes_visited;         /**< operation count of the law evaluation */
    uint32_t rows_scanned;          /**< operation count of the law evaluation */
} enmpc_output_t;

/** Static description of the compiled law (sizes, worst-case operation counts). */
typedef struct {
    uint32_t abi_version;        /**< ENMPC_ABI_VERSION */
    uint32_t n_nodes;            /**< k-d tree nodes */
    uint32_t n_partitions;       /**< orthogonal partitions (tree leaves) */
    uint32_t n_regions;          /**< critical regions */
    uint32_t n_halfplanes;       /**< distinct faces (half-planes) stored */
    uint32_t n_laws;             /**< distinct affine laws stored */
    uint32_t depth_max;          /**< worst-case tree nodes visited */
    uint32_t rows_worst;         /**< worst-case half-planes scanned in one partition */
    uint32_t table_bytes;        /**< bytes of the constant tables as compiled */
    uint32_t storage_bytes;      /**< bytes of one stored coefficient (2: int16 tables) */
    uint32_t sizeof_eval;        /**< sizeof(enmpc_eval_t), for binding checks */
    uint32_t sizeof_state;       /**< sizeof(enmpc_state_t) */
    uint32_t sizeof_output;      /**< sizeof(enmpc_output_t) */
    uint32_t sizeof_input;       /**< sizeof(enmpc_input_t) */
} enmpc_info_t;

/** Hash of the law artifact the tables were generated from (ENMPC_LAW_HASH). */
ENMPC_API const char *enmpc_law_hash(void);

/** Fill @p info_p with the static description of the compiled law.
 *  @param info_p destination
 *  @return 0, or -EINVAL if @p info_p is NULL. */
ENMPC_API int enmpc_info(enmpc_info_t *info_p);

/** Evaluate the explicit law at x_p (layers 1-3, symmetry mapping and clamping).
 *  @param x_p     parameter vector [e, alpha_R, v, delta] (SI)
 *  @param u_prev  previous control, returned when the law cannot be used
 *  @param res_p   result
 *  @return 0, or -EINVAL if a pointer is NULL. Never reads outside the tables. */
ENMPC_API int enmpc_law_evaluate(const double x_p[ENMPC_N_PARAMS], const double u_prev[ENMPC_N_OUTPUTS],
                       enmpc_eval_t *res_p);

/** Evaluate the law at @p n points (for tests and benchmarks; no state between points).
 *  @param n        number of points
 *  @param x_p      n x ENMPC_N_PARAMS parameter vectors, row-major
 *  @param u_prev   n x ENMPC_N_OUTPUTS previous controls, row-major
 *  @param res_p    n results
 *  @return 0, or -EINVAL if a pointer is NULL. */
ENMPC_API int enmpc_law_evaluate_batch(uint32_t n, const double *x_p, const double *u_prev, enmpc_eval_t *res_p);

/** References (17)-(19), the yaw rate error and the rear-axle slip angle.
 *  @param in_p    physical signals
 *  @param refs_p  result (NaN fields when the inputs are not finite or v <= 0)
 *  @return 0, or -EINVAL if a pointer is NULL. */
ENMPC_API int enmpc_references(const enmpc_input_t *in_p, enmpc_refs_t *refs_p);

/** Reset the controller state (zero previous control, zero counters).
 *  @param state_p state
 *  @return 0, or -EINVAL if @p state_p is NULL. */
ENMPC_API int enmpc_init(enmpc_state_t *state_p);

/** One controller tick: signals -> references -> x_p -> law -> forces -> pressures.
 *  @param state_p  controller state (updated)
 *  @param in_p     physical signals
 *  @param out_p    outputs
 *  @return 0, or -EINVAL if a pointer is NULL. */
ENMPC_API int enmpc_step(enmpc_state_t *state_p, const enmpc_input_t *in_p, enmpc_output_t *out_p);

#ifdef __cplusplus
}
#endif

#endif /* ENMPC_H */
