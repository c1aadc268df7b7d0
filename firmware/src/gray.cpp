#include "gray.h"

uint8_t gray_to_binary(uint8_t gray) {
    /* Each binary bit is the XOR of the Gray bits at and above it. */
    uint8_t binary = gray;
    binary ^= binary >> 4;
    binary ^= binary >> 2;
    binary ^= binary >> 1;
    return binary;
}

uint8_t gray_from_binary(uint8_t binary) { return binary ^ (binary >> 1); }

uint8_t gray_angle(const gray_cal_t *cal, uint8_t raw_port, uint8_t *code_out, float *theta_out) {
    const uint8_t code = gray_to_binary(raw_port);
    if (code_out) *code_out = code;
    if (code < cal->min_code || code > cal->max_code) return 0;
    float theta = ((float)code - cal->zero_code) * cal->rad_per_count;
    if (cal->invert) theta = -theta;
    *theta_out = theta;
    return 1;
}
