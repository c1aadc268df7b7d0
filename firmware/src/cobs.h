/* cobs.h - Consistent Overhead Byte Stuffing (Cheshire & Baker), no delimiter handling. */
#ifndef COBS_H
#define COBS_H

#include <stddef.h>
#include <stdint.h>

#define COBS_MAX_ENCODED(n) ((n) + (n) / 254u + 1u)

/* Encodes n bytes; out must hold COBS_MAX_ENCODED(n). Returns the encoded length. */
size_t cobs_encode(const uint8_t *in, size_t n, uint8_t *out);
/* Decodes n bytes (no 0x00 inside). Returns the decoded length, or -1 when the
 * input is malformed (a zero byte, or a code pointing past the end) or does not fit out_max. */
int cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t out_max);

#endif
