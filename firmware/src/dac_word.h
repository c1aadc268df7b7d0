/* dac_word.h - u [N] to the MCP4921 12-bit DAC word and the VFD direction level (the word only: the SPI transfer
 * that sends it is the HAL's, hal_avr.cpp).
 * MCP4921 (DS21897) write command, 16 bits MSB first:
 *   bit 15 A/B = 0 (DAC A; the 4921 has one channel)
 *   bit 14 BUF = 0 (VREF unbuffered: VREF is the 5 V rail)
 *   bit 13 GA  = 1 (gain 1x: Vout = VREF * code / 4096)
 *   bit 12 SHDN= 1 (output active)
 *   bits 11..0 data */
#ifndef DAC_WORD_H
#define DAC_WORD_H

#include <stdint.h>

#define DAC_MAX_CODE 4095u
#define DAC_CMD_BITS 0x3000u

uint16_t dac_word(uint16_t code); /* code is clamped to 4095 */

typedef struct {
    float u_max;        /* saturation of |u| [N] */
    float u_full_scale; /* |u| giving code 4095 [N] */
    float deadband;     /* |u| below this gives code 0 [N] */
    float comp;         /* u_comp: added to |u| by dac_from_u_compensated [N] */
    uint8_t dir_invert;
} dac_cfg_t;

typedef struct {
    float u_sat;       /* the force the code delivers, signed: sign(u) * code * u_full_scale / 4095
                          after saturation, dead band and DAC rounding (0 when code is 0) --
                          what the observer is told was applied */
    uint16_t code;     /* round(|u_saturated| / u_full_scale * 4095), at most 4095 and at most u_max's code
                          floor(u_max / u_full_scale * 4095 + 0.01), so the force it delivers is not above
                          u_max; 0 inside the dead band */
    uint8_t direction; /* code > 0: 1 for u > 0 (towards +x), 0 for u < 0, both swapped by dir_invert;
                          code = 0: 0 (direction input released) */
    uint8_t saturated; /* |u| was clipped to u_max */
} dac_cmd_t;

/* dac_cfg_t with what dac_from_u needs derived from u_max and u_full_scale, computed once (dac_prepare) where
 * the parameters change instead of every tick: a float division is ~500 AVR cycles. */
typedef struct {
    dac_cfg_t cfg;
    float code_per_u;        /* 4095 / u_full_scale [1/N] */
    float u_per_code;        /* u_full_scale / 4095 [N]: the force of one step */
    uint16_t code_max;       /* min(floor(u_max / u_full_scale * 4095 + 0.01), 4095): u_max's code */
    uint16_t comp_code;      /* round(comp / u_full_scale * 4095), at most code_max: the compensation's code */
    uint16_t comp_ramp_code; /* comp_code / 8: below this net code the compensation is 8 x the net code */
} dac_scale_t;

/* Fills *s from *cfg. Whoever keeps a dac_scale_t must call it again after any change of *cfg's fields. */
void dac_prepare(const dac_cfg_t *cfg, dac_scale_t *s);

/* Non-finite u gives zero output. dac_from_u is dac_prepare then dac_from_u_prepared. */
dac_cmd_t dac_from_u_prepared(const dac_scale_t *s, float u);

/* The same with the friction compensation (cfg.comp, the RUNNING law's): comp_code more than u's own code, at most
 * u_max's code, ramped in as 8 x the net code below comp_ramp_code so that a u crossing zero does not kick by
 * twice the compensation in one step. In integer codes (a float operation is ~100 AVR cycles and the step's
 * budget is spent). u_sat is the net force, what the code delivers less the compensation: what the observer's
 * model (which has no friction) is told. */
dac_cmd_t dac_from_u_compensated(const dac_scale_t *s, float u);
dac_cmd_t dac_from_u(const dac_cfg_t *cfg, float u);

#endif
