#include "dac_spi.h"

#include <math.h>

uint16_t dac_word(uint16_t code) {
    if (code > DAC_MAX_CODE) code = DAC_MAX_CODE;
    return (uint16_t)(DAC_CMD_BITS | code);
}

dac_cmd_t dac_from_u(const dac_cfg_t *cfg, float u) {
    dac_cmd_t cmd = {0.0f, 0, 0, 0};
    if (!isfinite(u)) return cmd;
    if (u > cfg->u_max) {
        u = cfg->u_max;
        cmd.saturated = 1;
    } else if (u < -cfg->u_max) {
        u = -cfg->u_max;
        cmd.saturated = 1;
    }
    cmd.u_sat = u;
    const float magnitude = fabsf(u);
    float applied = 0.0f;
    if (magnitude >= cfg->deadband && magnitude > 0.0f) {
        /* Round to nearest: code = round(|u| / full_scale * 4095). */
        float scaled = magnitude / cfg->u_full_scale * (float)DAC_MAX_CODE + 0.5f;
        if (scaled > (float)DAC_MAX_CODE) scaled = (float)DAC_MAX_CODE;
        cmd.code = (uint16_t)scaled;
        /* What the DAC code delivers, so the observer is told the force actually applied. */
        applied = (float)cmd.code * cfg->u_full_scale * (1.0f / (float)DAC_MAX_CODE); /* no division: ~500 AVR cycles */
        /* Rounding up must not pass u_max: the code is at most u_max's, floor(u_max / full_scale * 4095 + 0.01)
         * (docs/protocol.md "Actuator output"; the hundredth of a step keeps a u_max that is an exact code
         * despite float rounding). Tested as code * full_scale / 4095 > u_max + 0.01 steps, without a division;
         * round() is at most half a step above |u| <= u_max, so one step down is enough. */
        if (applied > cfg->u_max + cfg->u_full_scale * (0.01f / (float)DAC_MAX_CODE)) {
            cmd.code--;
            applied = (float)cmd.code * cfg->u_full_scale * (1.0f / (float)DAC_MAX_CODE);
        }
    }
    if (cmd.code == 0) {
        cmd.u_sat = 0.0f; /* dead band, below half a DAC step, or a u_max below one step: nothing is applied */
        return cmd;
    }
    cmd.u_sat = u > 0.0f ? applied : -applied;
    cmd.direction = (uint8_t)((u > 0.0f ? 1u : 0u) ^ (cfg->dir_invert ? 1u : 0u));
    return cmd;
}
