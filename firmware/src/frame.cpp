#include "frame.h"

#include "crc16.h"

static void count_up(uint16_t *counter) {
    if (*counter != 0xFFFFu) (*counter)++;
}

void frame_rx_init(frame_rx_t *rx, frame_handler_t handler, void *ctx) {
    rx->len = 0;
    rx->discarding = 0;
    rx->handler = handler;
    rx->ctx = ctx;
    rx->ok = rx->crc_errors = rx->cobs_errors = rx->overflows = rx->too_short = 0;
}

/* Not inlined: its decode buffer and registers would make every byte's call set up a stack frame and save
 * 14 registers (~75 cycles a byte on the AVR) for the one byte in ~50 that ends a frame. */
static __attribute__((noinline)) void frame_rx_complete(frame_rx_t *rx) {
    uint8_t raw[FRAME_MAX_RAW];
    const int n = cobs_decode(rx->buf, rx->len, raw, sizeof raw);
    if (n < 0) {
        count_up(&rx->cobs_errors);
        return;
    }
    if (n < (int)(FRAME_HEADER + FRAME_CRC)) {
        count_up(&rx->too_short);
        return;
    }
    const uint16_t body = (uint16_t)(n - (int)FRAME_CRC);
    const uint16_t received = (uint16_t)(raw[body] | ((uint16_t)raw[body + 1] << 8));
    if (crc16(raw, body) != received) {
        count_up(&rx->crc_errors);
        return;
    }
    count_up(&rx->ok);
    if (rx->handler) {
        rx->handler(rx->ctx, raw[0], raw[1], raw + FRAME_HEADER, (uint8_t)(body - FRAME_HEADER));
    }
}

void frame_rx_byte(frame_rx_t *rx, uint8_t byte) {
    if (byte == 0x00) {
        if (rx->discarding) {
            rx->discarding = 0; /* the oversized frame ends here; resynchronised */
        } else if (rx->len > 0) {
            frame_rx_complete(rx);
        } /* empty frames between delimiters are idle line, not errors */
        rx->len = 0;
        return;
    }
    if (rx->discarding) return;
    if (rx->len >= FRAME_MAX_ENCODED - 1u) {
        count_up(&rx->overflows);
        rx->discarding = 1;
        rx->len = 0;
        return;
    }
    rx->buf[rx->len++] = byte;
}

uint16_t frame_encode(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len, uint8_t *out) {
    if (len > FRAME_MAX_PAYLOAD) return 0;
    uint8_t raw[FRAME_MAX_RAW];
    raw[0] = type;
    raw[1] = seq;
    for (uint8_t i = 0; i < len; i++) raw[FRAME_HEADER + i] = payload[i];
    const uint16_t body = (uint16_t)(FRAME_HEADER + len);
    const uint16_t crc = crc16(raw, body);
    raw[body] = (uint8_t)(crc & 0xFFu);
    raw[body + 1] = (uint8_t)(crc >> 8);
    const size_t encoded = cobs_encode(raw, body + FRAME_CRC, out);
    out[encoded] = 0x00;
    return (uint16_t)(encoded + 1u);
}
