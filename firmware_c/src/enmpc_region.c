/**
 * @file enmpc_region.c
 * @brief Layer 2: critical region inside a partition (sequential search) and its affine law.
 *
 * Half-planes are stored once; a region refers to each of its rows by
 * (index << 1) | negate, so a face shared by two neighbouring regions with
 * opposite orientation is stored only once.
 */
#include "enmpc_internal.h"

/** Test one row reference at x. @return 1 if a.x <= b + tol for the (possibly negated) row. */
static int enmpc_row_holds(uint32_t ref, const double x[ENMPC_N_PARAMS])
{
    const uint32_t hp = ref >> 1u;
    int holds = 0;

    if (hp < ENMPC_N_HALFPLANES) {
        const enmpc_store_t *a_p = enmpc_hp_a[hp];
        const double dot = ((double)a_p[0] * x[0]) + ((double)a_p[1] * x[1]) + ((double)a_p[2] * x[2])
                           + ((double)a_p[3] * x[3]);
        const double b = (double)enmpc_hp_b[hp];
        if ((ref & 1u) != 0u) {
            holds = ((-dot) <= ((-b) + ENMPC_REGION_TOL)) ? 1 : 0;
        } else {
            holds = (dot <= (b + ENMPC_REGION_TOL)) ? 1 : 0;
        }
    } else {
        holds = 0;
    }
    return holds;
}

int32_t enmpc_region_find(int32_t partition, const double x[ENMPC_N_PARAMS], uint32_t *rows_p,
                          uint32_t *law_p)
{
    int32_t found = -1;

    if ((partition >= 0) && (partition < (int32_t)ENMPC_N_PARTITIONS)) {
        const uint32_t first = (uint32_t)enmpc_part_region_start[partition];
        const uint32_t last = (uint32_t)enmpc_part_region_start[partition + 1];
        uint32_t i;

        for (i = 0u; i < ENMPC_REGIONS_PER_PARTITION_MAX; i++) {
            const uint32_t r = first + i;
            uint32_t row_first;
            uint32_t row_last;
            uint32_t k;
            int inside = 1;

            if ((r >= last) || (r >= ENMPC_N_REGIONS)) {
                break;
            } else {
                row_first = (uint32_t)enmpc_region_row_start[r];
                row_last = (uint32_t)enmpc_region_row_start[r + 1u];
            }
            for (k = 0u; k < ENMPC_ROWS_PER_REGION_MAX; k++) {
                const uint32_t row = row_first + k;
                if ((row >= row_last) || (row >= ENMPC_N_ROW_REFS)) {
                    break;
                } else {
                    *rows_p += 1u;
                    if (enmpc_row_holds((uint32_t)enmpc_row_ref[row], x) == 0) {
                        inside = 0;
                        break;
                    } else {
                        /* row holds: next row */
                    }
                }
            }
            if ((inside != 0) && ((uint32_t)enmpc_region_law[r] < ENMPC_N_LAWS)) {
                *law_p = (uint32_t)enmpc_region_law[r];
                found = (int32_t)i;
                break;
            } else {
                /* not in this region: next region */
            }
        }
    } else {
        found = -1;
    }
    return found;
}

void enmpc_affine_eval(uint32_t law, const double x[ENMPC_N_PARAMS], double u[ENMPC_N_OUTPUTS])
{
    uint32_t i;

    for (i = 0u; i < ENMPC_N_OUTPUTS; i++) {
        const enmpc_store_t *f_p = enmpc_law_f[law][i];
        u[i] = ((double)f_p[0] * x[0]) + ((double)f_p[1] * x[1]) + ((double)f_p[2] * x[2])
               + ((double)f_p[3] * x[3]) + (double)enmpc_law_g[law][i];
    }
}
