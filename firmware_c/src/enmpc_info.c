/**
 * @file enmpc_info.c
 * @brief Identity and size of the compiled law (for the binding's checks and the benchmark).
 */
#include <errno.h>
#include <stddef.h>

#include "enmpc_internal.h"

const char *enmpc_law_hash(void)
{
    return ENMPC_LAW_HASH;
}

/* Entry point for Python (ctypes, ecu/firmware.py); no C caller by design. */
/* cppcheck-suppress unusedFunction */
int enmpc_info(enmpc_info_t *info_p)
{
    int rc = 0;

    if (info_p == NULL) {
        rc = -EINVAL;
    } else {
        info_p->abi_version = ENMPC_ABI_VERSION;
        info_p->n_nodes = ENMPC_N_NODES;
        info_p->n_partitions = ENMPC_N_PARTITIONS;
        info_p->n_regions = ENMPC_N_REGIONS;
        info_p->n_halfplanes = ENMPC_N_FACES;
        info_p->n_laws = ENMPC_N_LAWS;
        info_p->depth_max = ENMPC_DEPTH_MAX;
        info_p->rows_worst = ENMPC_ROWS_WORST;
        info_p->table_bytes = enmpc_table_bytes;
        info_p->storage_bytes = (uint32_t)sizeof(enmpc_face[0][0]);
        info_p->sizeof_eval = (uint32_t)sizeof(enmpc_eval_t);
        info_p->sizeof_state = (uint32_t)sizeof(enmpc_state_t);
        info_p->sizeof_output = (uint32_t)sizeof(enmpc_output_t);
        info_p->sizeof_input = (uint32_t)sizeof(enmpc_input_t);
    }
    return rc;
}
