/**
 * @file enmpc_tree.c
 * @brief Layer 1: orthogonal partition by descent of the k-d tree.
 */
#include "enmpc_internal.h"

int32_t enmpc_tree_find(const double x[ENMPC_N_PARAMS], uint32_t *nodes_p)
{
    int32_t partition = -1;
    uint32_t node = 0u;
    uint32_t step = 0u;
    int done = 0;

    /* A root-to-leaf path visits at most ENMPC_DEPTH_MAX nodes (computed by the
     * generator); children always have larger indices than their parent, so a
     * malformed table ends the loop instead of cycling. */
    while ((done == 0) && (step < ENMPC_DEPTH_MAX)) {
        const int32_t axis = (int32_t)enmpc_tree_axis[node];
        *nodes_p += 1u;
        step++;
        if (axis < 0) {
            const int32_t leaf = (int32_t)enmpc_tree_leaf[node];
            if ((leaf >= 0) && (leaf < (int32_t)ENMPC_N_PARTITIONS)) {
                partition = leaf;
            } else {
                partition = -1;
            }
            done = 1;
        } else if (axis < (int32_t)ENMPC_N_PARAMS) {
            int32_t next;
            if (x[axis] <= (double)enmpc_tree_split[node]) {
                next = (int32_t)enmpc_tree_left[node];
            } else {
                next = (int32_t)enmpc_tree_right[node];
            }
            if ((next <= (int32_t)node) || (next >= (int32_t)ENMPC_N_NODES)) {
                done = 1;
            } else {
                node = (uint32_t)next;
            }
        } else {
            done = 1;
        }
    }
    return partition;
}
