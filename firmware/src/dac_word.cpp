#include "dac_word.h"

#include <math.h>

uint16_t dac_word(uint16_t code) {
    if (code > DAC_MAX_CODE) code = DAC_MAX_CODE;
    return (uint16_t)(DAC_CMD_BITS | code);
}

void dac_prepare(const dac_cfg_t *cfg, dac_scale_t *s) {
    s->cfg = *cfg;
    s->code_per_u = (float)DAC_MAX_CODE / cfg->u_full_scale;
    s->u_per_code = cfg->u_full_scale * (1.0f / (float)DAC_MAX_CODE);
    /* u_max's code (docs/protocol.md "Actuator output"): the hundredth of a step keeps a u_max that is an
     * exact code despite float rounding (20 N of 30 N -> 2730). u_max >= 0 (its range), so no sign to handle;
     * the comparison in float first, so a u_max far above full scale cannot overflow the integer. */
    const float scaled_max = cfg->u_max / cfg->u_full_scale * (float)DAC_MAX_CODE + 0.01f;
    s->code_max = scaled_max >= (float)DAC_MAX_CODE ? (uint16_t)DAC_MAX_CODE
                  : scaled_max > 0.0f               ? (uint16_t)scaled_max
                                                    : (uint16_t)0;
    const float comp = cfg->comp > 0.0f ? cfg->comp * s->code_per_u + 0.5f : 0.0f;
    s->comp_code = comp >= (float)s->code_max ? s->code_max : (uint16_t)comp;
    s->comp_ramp_code = (uint16_t)(s->comp_code >> 3);
}

/* inlined into both callers with compensate a constant: the step's budget has no cycles for the branch */
static inline __attribute__((always_inline)) dac_cmd_t from_u(const dac_scale_t *s, float u, uint8_t compensate) {
    const dac_cfg_t *cfg = &s->cfg;
    dac_cmd_t cmd = {0.0f, 0, 0, 0};
    if (!isfinite(u)) return cmd;
    if (u > cfg->u_max) {
        u = cfg->u_max;
        cmd.saturated = 1;
    } else if (u < -cfg->u_max) {
        u = -cfg->u_max;
        cmd.saturated = 1;
    }
    const float magnitude = fabsf(u);
    if (magnitude >= cfg->deadband && magnitude > 0.0f) {
        /* Round to nearest, code = round(|u| / full_scale * 4095), with the cached 4095 / full_scale (no
         * division per tick); at most u_max's code (so the force a code delivers is not above u_max) and 4095. */
        const float scaled = magnitude * s->code_per_u + 0.5f;
        cmd.code = scaled >= (float)s->code_max ? s->code_max : (uint16_t)scaled;
    }
    if (cmd.code == 0) return cmd; /* dead band, below half a DAC step, or a u_max below one step: nothing is applied */
    uint16_t net = cmd.code;
    if (compensate && s->comp_code) {
        const uint16_t part = cmd.code >= s->comp_ramp_code ? s->comp_code : (uint16_t)(cmd.code << 3);
        const uint16_t total = (uint16_t)(cmd.code + part);
        cmd.code = total > s->code_max ? s->code_max : total;
        net = (uint16_t)(cmd.code - part); /* clipped at u_max's code: the net force is what is left */
    }
    /* What the DAC code delivers (net of the compensation), so the observer is told the force actually applied. */
    const float applied = (float)net * s->u_per_code;
    cmd.u_sat = u > 0.0f ? applied : -applied;
    cmd.direction = (uint8_t)((u > 0.0f ? 1u : 0u) ^ (cfg->dir_invert ? 1u : 0u));
    return cmd;
}

dac_cmd_t dac_from_u_prepared(const dac_scale_t *s, float u) { return from_u(s, u, 0); }

dac_cmd_t dac_from_u_compensated(const dac_scale_t *s, float u) { return from_u(s, u, 1); }

dac_cmd_t dac_from_u(const dac_cfg_t *cfg, float u) {
    dac_scale_t s;
    dac_prepare(cfg, &s);
    return dac_from_u_prepared(&s, u);
}
