/**
 * @file enmpc_tree.c
 * @brief Layer 1: orthogonal partition by descent of the k-d tree, entered through a grid.
 *
 * The grid's lines on each axis are splits of the tree's first levels; x's cell is the
 * number of lines x lies beyond on each axis (x > line, the tree's own test, so a point
 * on a line goes where the tree sends it), counted without a branch, and the cell holds
 * the deepest node that contains it. The descent goes on from there: the top levels'
 * branches, which a stream of points mispredicts about every other time, are not taken.
 */
#include "enmpc_internal.h"

/** @return the node the descent of @p x starts from (x inside the explored half-box). */
static uint32_t enmpc_grid_start(const double x[ENMPC_N_PARAMS])
{
    uint32_t cell = 0u;
    uint32_t node = ENMPC_N_NODES; /* a malformed grid: no node */
    uint32_t a;
    uint32_t j;

    for (a = 0u; a < ENMPC_N_PARAMS; a++) {
        uint32_t beyond = 0u;
        for (j = 0u; j < ENMPC_GRID_LINES; j++) {
            beyond += (x[a] > enmpc_grid_line[a][j]) ? 1u : 0u;
        }
        cell += beyond * (uint32_t)enmpc_grid_stride[a];
    }
    if (cell < ENMPC_N_GRID_CELLS) {
        node = (uint32_t)enmpc_grid_node[cell];
    } else {
        /* outside the grid */
    }
    return node;
}

int32_t enmpc_tree_find(const double x[ENMPC_N_PARAMS], uint32_t *nodes_p)
{
    int32_t partition = -1;
    uint32_t node = enmpc_grid_start(x);
    uint32_t step = 0u;
    int done = 0;

    if (node >= ENMPC_N_NODES) {
        done = 1; /* a malformed grid: no partition */
    } else {
        /* descend from the cell's node */
    }

    /* A path from a cell's node visits at most ENMPC_DEPTH_MAX nodes (computed by the
     * generator); children always have larger indices than their parent, so a
     * malformed table ends the loop instead of cycling. */
    while ((done == 0) && (step < ENMPC_DEPTH_MAX)) {
        const int32_t axis = (int32_t)enmpc_tree_axis[node];
        *nodes_p += 1u;
        step++;
        if (axis < 0) {
            /* -1 (an inner node's entry, in a malformed table) converts out of range */
            const uint32_t leaf = (uint32_t)(int32_t)enmpc_tree_leaf[node];
            if (leaf < ENMPC_N_PARTITIONS) {
                partition = (int32_t)leaf;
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
