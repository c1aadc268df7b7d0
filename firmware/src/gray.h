/* gray.h - absolute angle encoder: Gray code on one 8-bit port, calibrated to radians. */
#ifndef GRAY_H
#define GRAY_H

#include <stdint.h>

uint8_t gray_to_binary(uint8_t gray);
uint8_t gray_from_binary(uint8_t binary);

typedef struct {
    uint8_t min_code; /* lowest valid decoded code */
    uint8_t max_code; /* highest valid decoded code */
    uint8_t invert;   /* 1 flips the sign */
    float zero_code;  /* decoded code at theta = 0 */
    float rad_per_count;
} gray_cal_t;

/* Decodes one port snapshot. Returns 1 and writes theta [rad] when the code is
 * inside [min_code, max_code]; returns 0 (sensor fault, theta untouched) otherwise.
 * theta = +-(code - zero_code) * rad_per_count. */
uint8_t gray_angle(const gray_cal_t *cal, uint8_t raw_port, uint8_t *code_out, float *theta_out);

#endif
