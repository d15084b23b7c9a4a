/**
 * @file enmpc_references.c
 * @brief References (17)-(19) of the seed paper and the parameter vector x_p.
 *
 * Mirrors ecu/references.py (tested against it): the same formulas, in the
 * same order of operations.
 */
#include <errno.h>
#include <math.h>
#include <stddef.h>

#include "enmpc_internal.h"

#define ENMPC_PI (3.14159265358979323846)

int enmpc_references(const enmpc_input_t *in_p, enmpc_refs_t *refs_p)
{
    int rc = 0;

    if ((in_p == NULL) || (refs_p == NULL)) {
        rc = -EINVAL;
    } else {
        const double v = in_p->v_mps;
        const double delta = in_p->swa_rad / ENMPC_CTRL_STEERING_RATIO;

        refs_p->delta_rad = delta;
        if ((isfinite(v) == 0) || (v <= 0.0)) {
            refs_p->yaw_rate_lin_radps = NAN;
            refs_p->yaw_rate_max_radps = NAN;
            refs_p->yaw_rate_ref_radps = NAN;
            refs_p->e_radps = NAN;
            refs_p->alpha_r_rad = NAN;
        } else {
            /* (17) linear understeer characteristic */
            const double lin = (v / ((ENMPC_CTRL_LF_M + ENMPC_CTRL_LR_M)
                                     + ((ENMPC_CTRL_KUS * v * v) / ENMPC_CTRL_G_MPS2))) * delta;
            /* (18) steady-state limit at the maximum lateral acceleration */
            const double ymax = ENMPC_CTRL_AY_MAX_MPS2 / v;
            /* (19) sigmoid blend of the two */
            const double ref = ENMPC_CTRL_CM * ymax * (2.0 / ENMPC_PI)
                               * atan(((ENMPC_CTRL_CK * lin) / ymax) * (ENMPC_PI / 2.0));
            refs_p->yaw_rate_lin_radps = lin;
            refs_p->yaw_rate_max_radps = ymax;
            refs_p->yaw_rate_ref_radps = ref;
            refs_p->e_radps = ref - in_p->yaw_rate_radps;
            refs_p->alpha_r_rad = (-in_p->beta_rad) + ((in_p->yaw_rate_radps * ENMPC_CTRL_LR_M) / v);
        }
    }
    return rc;
}
