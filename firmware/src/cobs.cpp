#include "cobs.h"

size_t cobs_encode(const uint8_t *in, size_t n, uint8_t *out) {
    size_t code_at = 0;
    size_t write = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = write++;
            code = 1;
        } else {
            out[write++] = in[i];
            code++;
            /* A full block; a new one starts only if more input follows (no trailing 0x01). */
            if (code == 0xFF && i + 1 < n) {
                out[code_at] = code;
                code_at = write++;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    return write;
}

int cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t out_max) {
    size_t read = 0;
    size_t write = 0;
    while (read < n) {
        const uint8_t code = in[read++];
        if (code == 0) return -1;
        for (uint8_t i = 1; i < code; i++) {
            if (read >= n || in[read] == 0 || write >= out_max) return -1;
            out[write++] = in[read++];
        }
        /* A block shorter than 0xFF implies a zero, except after the last block. */
        if (code != 0xFF && read < n) {
            if (write >= out_max) return -1;
            out[write++] = 0;
        }
    }
    return (int)write;
}
