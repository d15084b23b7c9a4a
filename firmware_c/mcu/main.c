/**
 * @file main.c
 * @brief Minimal Cortex-M4F image: links the whole controller so that arm-none-eabi-size
 *        reports its flash and RAM. Not a product start-up (no vector table, no clocks).
 */
#include "enmpc.h"

/** Keeps the outputs alive so that the linker cannot discard the controller. */
volatile double enmpc_mcu_sink;

int main(void)
{
    static enmpc_state_t state;
    enmpc_input_t in = {0.3, -0.05, 22.0, 1.5};
    enmpc_output_t out;
    uint32_t k;

    (void)enmpc_init(&state);
    for (k = 0u; k < 1000u; k++) {
        in.swa_rad = -in.swa_rad;
        (void)enmpc_step(&state, &in, &out);
        enmpc_mcu_sink = out.p_bar[0] + out.p_bar[3];
    }
    return 0;
}
