/**
 * @file enmpc_tree.c
 * @brief Layer 1: orthogonal partition by descent of the k-d tree.
 */
#include "enmpc_internal.h"

int32_t enmpc_tree_find(const double x[ENMPC_N_PARAMS], uint32_t *nodes_p)
{
    int32_t partition = -1;
    uint32_t node = 0u;
    uint32_t step;

    /* A root-to-leaf path visits at most ENMPC_DEPTH_MAX nodes (computed by the
     * generator); children always have larger indices than their parent, so a
     * malformed table ends the loop instead of cycling. */
    for (step = 0u; step < ENMPC_DEPTH_MAX; step++) {
        const int32_t axis = (int32_t)enmpc_tree_axis[node];
        *nodes_p += 1u;
        if (axis < 0) {
            const int32_t leaf = (int32_t)enmpc_tree_leaf[node];
            if ((leaf >= 0) && (leaf < (int32_t)ENMPC_N_PARTITIONS)) {
                partition = leaf;
            } else {
                partition = -1;
            }
            break;
        } else if (axis < (int32_t)ENMPC_N_PARAMS) {
            const int32_t next = (x[axis] <= (double)enmpc_tree_split[node])
                                     ? (int32_t)enmpc_tree_left[node]
                                     : (int32_t)enmpc_tree_right[node];
            if ((next <= (int32_t)node) || (next >= (int32_t)ENMPC_N_NODES)) {
                break;
            } else {
                node = (uint32_t)next;
            }
        } else {
            break;
        }
    }
    return partition;
}
