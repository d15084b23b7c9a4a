/**
 * @file enmpc_region.c
 * @brief Layer 2: critical region inside a partition and its affine law.
 *
 * Per partition the generator chose either a sequential search of the regions
 * in stored order, or (where its worst case is smaller) a binary search tree
 * over the partition's half-planes (Tondel, Johansen and Bemporad 2003) whose
 * leaf lists the few candidate regions that may hold x; the candidates are then
 * checked row by row in stored order. Both return the first region in stored
 * order that holds x, as the Python reference evaluator does.
 *
 * Half-planes are stored once; a region refers to each of its rows by
 * (index << 1) | negate, so a face shared by two neighbouring regions with
 * opposite orientation is stored only once.
 */
#include <math.h>

#include "enmpc_internal.h"

/** Test one row reference at x. @return 1 if a.x <= b + tol for the (possibly negated) row. */
static int enmpc_row_holds(uint32_t ref, const double x[ENMPC_N_PARAMS])
{
    const uint32_t hp = ref >> 1u;
    int holds = 0;

    if (hp < ENMPC_N_HALFPLANES) {
        const enmpc_store_t *a_p = enmpc_hp[hp];
        const double dot = ((double)a_p[0] * x[0]) + ((double)a_p[1] * x[1]) + ((double)a_p[2] * x[2])
                           + ((double)a_p[3] * x[3]);
        const double b = (double)a_p[ENMPC_N_PARAMS];
        if ((ref & 1u) != 0u) {
            if ((-dot) <= ((-b) + ENMPC_REGION_TOL)) {
                holds = 1;
            } else {
                holds = 0;
            }
        } else if (dot <= (b + ENMPC_REGION_TOL)) {
            holds = 1;
        } else {
            holds = 0;
        }
    } else {
        holds = 0;
    }
    return holds;
}

/** @return 1 if every row of global region @p r holds at x (rows counted in @p rows_p). */
static int enmpc_region_holds(uint32_t r, const double x[ENMPC_N_PARAMS], uint32_t *rows_p)
{
    const uint32_t row_first = (uint32_t)enmpc_region_row_start[r];
    const uint32_t row_last = (uint32_t)enmpc_region_row_start[r + 1u];
    int inside = 1;
    uint32_t k = 0u;

    while ((inside != 0) && (k < ENMPC_ROWS_PER_REGION_MAX) && ((row_first + k) < row_last)
           && ((row_first + k) < ENMPC_N_ROW_REFS)) {
        *rows_p += 1u;
        inside = enmpc_row_holds((uint32_t)enmpc_row_ref[row_first + k], x);
        k++;
    }
    return inside;
}

/** Sequential search of regions [first, last). @return the global region, or -1. */
static int32_t enmpc_search_sequential(uint32_t first, uint32_t last, const double x[ENMPC_N_PARAMS],
                                       uint32_t *rows_p)
{
    int32_t found = -1;
    uint32_t i = 0u;

    while ((found < 0) && (i < ENMPC_REGIONS_PER_PARTITION_MAX) && ((first + i) < last)
           && ((first + i) < ENMPC_N_REGIONS)) {
        const uint32_t r = first + i;
        if (enmpc_region_holds(r, x, rows_p) != 0) {
            found = (int32_t)r;
        } else {
            /* not in this region: next region */
        }
        i++;
    }
    return found;
}

/** Descend the search tree from @p root. @return the leaf reached, or -1 for a malformed table. */
static int32_t enmpc_tree_leaf_of(uint32_t root, const double x[ENMPC_N_PARAMS], uint32_t *rows_p)
{
    int32_t leaf = -1;
    uint32_t node = root;
    uint32_t step = 0u;
    int done = 0;

    /* At most ENMPC_BST_DEPTH_MAX tests; children have larger indices than their
     * parent, so a malformed table ends the loop. */
    while ((done == 0) && (step < ENMPC_BST_DEPTH_MAX)) {
        int32_t next;
        *rows_p += 1u;
        step++;
        if (enmpc_row_holds((uint32_t)enmpc_bst_hp[node] & ~1u, x) != 0) {
            next = (int32_t)enmpc_bst_left[node];
        } else {
            next = (int32_t)enmpc_bst_right[node];
        }
        if (next < 0) {
            leaf = -next - 1;
            done = 1;
        } else if ((next <= (int32_t)node) || (next >= (int32_t)ENMPC_N_BST_NODES)) {
            done = 1;
        } else {
            node = (uint32_t)next;
        }
    }
    return leaf;
}

/** Search tree from @p root; candidates must lie in [first, last). @return the global region, or -1. */
static int32_t enmpc_search_tree(uint32_t root, uint32_t first, uint32_t last, const double x[ENMPC_N_PARAMS],
                                 uint32_t *rows_p)
{
    int32_t found = -1;
    const int32_t leaf = enmpc_tree_leaf_of(root, x, rows_p);

    if ((leaf >= 0) && (leaf < (int32_t)ENMPC_N_BST_LEAVES)) {
        const uint32_t c_first = (uint32_t)enmpc_bst_leaf_start[leaf];
        const uint32_t c_last = (uint32_t)enmpc_bst_leaf_start[leaf + 1];
        uint32_t i = 0u;
        while ((found < 0) && (i < ENMPC_BST_CANDS_MAX) && ((c_first + i) < c_last)
               && ((c_first + i) < ENMPC_N_BST_CANDS)) {
            const uint32_t r = (uint32_t)enmpc_bst_cand[c_first + i];
            if ((r >= first) && (r < last) && (enmpc_region_holds(r, x, rows_p) != 0)) {
                found = (int32_t)r;
            } else {
                /* not this candidate */
            }
            i++;
        }
    } else {
        found = -1;
    }
    return found;
}

int32_t enmpc_region_find(int32_t partition, const double x[ENMPC_N_PARAMS], uint32_t *rows_p,
                          uint32_t *law_p)
{
    int32_t found = -1;

    if ((partition >= 0) && (partition < (int32_t)ENMPC_N_PARTITIONS)) {
        const uint32_t first = (uint32_t)enmpc_part_region_start[partition];
        const uint32_t last = (uint32_t)enmpc_part_region_start[partition + 1];
        const int32_t root = (int32_t)enmpc_part_bst_root[partition];
        int32_t r;

        if ((root >= 0) && (root < (int32_t)ENMPC_N_BST_NODES)) {
            r = enmpc_search_tree((uint32_t)root, first, last, x, rows_p);
        } else {
            r = enmpc_search_sequential(first, last, x, rows_p);
        }
        if ((r >= 0) && ((uint32_t)enmpc_region_law[r] < ENMPC_N_LAWS)) {
            *law_p = (uint32_t)enmpc_region_law[r];
            found = r - (int32_t)first;
        } else {
            found = -1;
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
        const uint32_t k = (uint32_t)enmpc_law_rows[law][i];
        if (k < ENMPC_N_UROWS) {
            const enmpc_store_t *f_p = enmpc_urow[k];
            u[i] = ((double)f_p[0] * x[0]) + ((double)f_p[1] * x[1]) + ((double)f_p[2] * x[2])
                   + ((double)f_p[3] * x[3]) + (double)f_p[ENMPC_N_PARAMS];
        } else {
            u[i] = NAN; /* malformed table: layer 3 rejects a non-finite control */
        }
    }
}
