/* frame.h - the link layer: [type u8][seq u8][payload 0..64][crc16 LE over type..payload],
 * COBS-encoded, terminated by one 0x00. Fixed static buffers; talks to the serial
 * line only through the caller (bytes in, bytes out). A frame is delivered whole
 * and CRC-checked or not at all. */
#ifndef FRAME_H
#define FRAME_H

#include <stdint.h>

#include "cobs.h"

#define FRAME_MAX_PAYLOAD 64u
#define FRAME_HEADER      2u
#define FRAME_CRC         2u
#define FRAME_MAX_RAW     (FRAME_HEADER + FRAME_MAX_PAYLOAD + FRAME_CRC)
#define FRAME_MAX_ENCODED (COBS_MAX_ENCODED(FRAME_MAX_RAW) + 1u) /* + delimiter */

typedef void (*frame_handler_t)(void *ctx, uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len);

typedef struct {
    uint8_t buf[FRAME_MAX_ENCODED];
    uint16_t len;
    uint8_t discarding; /* overflowed: drop bytes until the next delimiter */
    frame_handler_t handler;
    void *ctx;
    /* diagnostic counters (saturating) */
    uint16_t ok, crc_errors, cobs_errors, overflows, too_short;
} frame_rx_t;

void frame_rx_init(frame_rx_t *rx, frame_handler_t handler, void *ctx);
void frame_rx_byte(frame_rx_t *rx, uint8_t byte);

/* Writes the encoded frame including the trailing 0x00 to out (FRAME_MAX_ENCODED bytes).
 * Returns its length, or 0 when len > FRAME_MAX_PAYLOAD. */
uint16_t frame_encode(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len, uint8_t *out);

#endif
