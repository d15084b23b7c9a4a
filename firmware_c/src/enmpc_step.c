/**
 * @file enmpc_step.c
 * @brief The whole controller tick: signals -> references -> x_p -> law -> forces -> pressures.
 */
#include <errno.h>
#include <math.h>
#include <stddef.h>

#include "enmpc_internal.h"

/** Brake gain (Nm/bar) of the axle of wheel @p i (enmpc_consts.h: the front wheels first). */
static double enmpc_brake_gain(uint32_t i)
{
    return (i < ENMPC_N_FRONT_WHEELS) ? ENMPC_CTRL_BRAKE_GAIN_FRONT_NM_PER_BAR : ENMPC_CTRL_BRAKE_GAIN_REAR_NM_PER_BAR;
}

/** Caliper pressure requests from tyre forces: p = -F r / gain, saturated to [0, p_max], NaN -> 0,
 *  below the deadband -> 0 (as ecu/brakes.py).
 *  @return 1 if a request was saturated. */
static int enmpc_pressures(const double fx[ENMPC_N_OUTPUTS], double p_bar[ENMPC_N_OUTPUTS])
{
    int saturated = 0;
    uint32_t i;

    for (i = 0u; i < ENMPC_N_OUTPUTS; i++) {
        const double p = (-fx[i] * ENMPC_CTRL_WHEEL_RADIUS_M) / enmpc_brake_gain(i);
        if (isnan(p) != 0) {
            p_bar[i] = 0.0;
            saturated = 1;
        } else if (p < 0.0) {
            p_bar[i] = 0.0;
            saturated = 1;
        } else if (p > ENMPC_CTRL_P_MAX_BAR) {
            p_bar[i] = ENMPC_CTRL_P_MAX_BAR;
            saturated = 1;
        } else if (p < ENMPC_P_DEADBAND_BAR) {
            p_bar[i] = 0.0;
        } else {
            p_bar[i] = p;
        }
    }
    return saturated;
}

int enmpc_init(enmpc_state_t *state_p)
{
    int rc = 0;

    if (state_p == NULL) {
        rc = -EINVAL;
    } else {
        uint32_t i;
        for (i = 0u; i < ENMPC_N_OUTPUTS; i++) {
            state_p->u_prev[i] = 0.0;
        }
        state_p->flags = 0u;
        state_p->steps = 0u;
        state_p->fallback_count = 0u;
        state_p->fallback_run = 0u;
        state_p->clamp_count = 0u;
        state_p->nan_count = 0u;
        state_p->inactive_count = 0u;
    }
    return rc;
}

/** Count an event without wrapping around. */
static uint32_t enmpc_count(uint32_t counter)
{
    uint32_t next = counter;

    if (counter < UINT32_MAX) {
        next = counter + 1u;
    } else {
        /* saturated */
    }
    return next;
}

/** The tick on valid pointers. */
static void enmpc_tick(enmpc_state_t *state_p, const enmpc_input_t *in_p, enmpc_output_t *out_p)
{
    enmpc_eval_t res;
    uint32_t i;

    (void)enmpc_references(in_p, &out_p->refs);
    out_p->x_p[0] = out_p->refs.e_radps;
    out_p->x_p[1] = out_p->refs.alpha_r_rad;
    out_p->x_p[2] = in_p->v_mps;
    out_p->x_p[3] = out_p->refs.delta_rad;

    if ((isfinite(in_p->v_mps) != 0) && (in_p->v_mps < ENMPC_CTRL_V_MIN_MPS)) {
        /* Passive below v_min: the references (18) are not meaningful near standstill. */
        for (i = 0u; i < ENMPC_N_OUTPUTS; i++) {
            res.u[i] = 0.0;
        }
        res.partition = -1;
        res.region = -1;
        res.flags = ENMPC_FLAG_INACTIVE;
        res.nodes_visited = 0u;
        res.rows_scanned = 0u;
    } else {
        double x[ENMPC_N_PARAMS];
        const double inputs[ENMPC_N_PARAMS] = {in_p->yaw_rate_radps, in_p->beta_rad, in_p->v_mps,
                                               in_p->swa_rad};
        for (i = 0u; i < ENMPC_N_PARAMS; i++) {
            x[i] = out_p->x_p[i];
        }
        if (enmpc_all_finite(inputs, ENMPC_N_PARAMS) == 0) {
            /* A bad signal can make the references finite by accident (e.g. a huge
             * steering angle through atan); judge the raw inputs as well. */
            x[0] = NAN;
        } else {
            /* inputs finite */
        }
        (void)enmpc_law_evaluate(x, state_p->u_prev, &res);
    }

    if ((res.flags & ENMPC_FLAG_FALLBACK) != 0u) {
        state_p->fallback_run = enmpc_count(state_p->fallback_run);
        state_p->fallback_count = enmpc_count(state_p->fallback_count);
        if (state_p->fallback_run > ENMPC_FALLBACK_HOLD_MAX) {
            for (i = 0u; i < ENMPC_N_OUTPUTS; i++) {
                res.u[i] = 0.0;
            }
            res.flags |= ENMPC_FLAG_HOLD_EXPIRED;
        } else {
            /* hold the previous control */
        }
    } else {
        state_p->fallback_run = 0u;
    }
    if ((res.flags & ENMPC_FLAG_CLAMPED) != 0u) {
        state_p->clamp_count = enmpc_count(state_p->clamp_count);
    } else {
        /* inside the box */
    }
    if ((res.flags & ENMPC_FLAG_NAN_INPUT) != 0u) {
        state_p->nan_count = enmpc_count(state_p->nan_count);
    } else {
        /* finite inputs */
    }
    if ((res.flags & ENMPC_FLAG_INACTIVE) != 0u) {
        state_p->inactive_count = enmpc_count(state_p->inactive_count);
    } else {
        /* active */
    }

    if (enmpc_pressures(res.u, out_p->p_bar) != 0) {
        res.flags |= ENMPC_FLAG_SATURATED;
    } else {
        /* requests within [0, p_max] */
    }
    for (i = 0u; i < ENMPC_N_OUTPUTS; i++) {
        out_p->fx_n[i] = res.u[i];
        state_p->u_prev[i] = res.u[i];
    }
    out_p->partition = res.partition;
    out_p->region = res.region;
    out_p->flags = res.flags;
    out_p->nodes_visited = res.nodes_visited;
    out_p->rows_scanned = res.rows_scanned;
    state_p->flags = res.flags;
    state_p->steps = enmpc_count(state_p->steps);
}

int enmpc_step(enmpc_state_t *state_p, const enmpc_input_t *in_p, enmpc_output_t *out_p)
{
    int rc = 0;

    if ((state_p == NULL) || (in_p == NULL) || (out_p == NULL)) {
        rc = -EINVAL;
    } else {
        enmpc_tick(state_p, in_p, out_p);
    }
    return rc;
}
