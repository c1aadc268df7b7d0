#include "encoder.h"

#include "hal.h"

/* x4 decoding: index = (prev << 2) | new, states as (A << 1) | B.
 * Forward (+x) is the sequence 00 -> 01 -> 11 -> 10 -> 00 (B leads A). */
static const int8_t transition_table[16] = {
    /* prev 00 */ 0,           +1,          -1,          ENC_ILLEGAL,
    /* prev 01 */ -1,          0,           ENC_ILLEGAL, +1,
    /* prev 10 */ +1,          ENC_ILLEGAL, 0,           -1,
    /* prev 11 */ ENC_ILLEGAL, -1,          +1,          0,
};

static volatile int32_t count;
static volatile uint16_t illegal;
static volatile uint8_t prev_state;
static volatile uint8_t illegal_since_take;

int8_t enc_transition(uint8_t prev_ab, uint8_t new_ab) {
    return transition_table[((prev_ab & 3u) << 2) | (new_ab & 3u)];
}

void enc_init(uint8_t ab, int32_t start) {
    const uint8_t saved = hal_irq_save();
    prev_state = ab > 3u ? ENC_UNKNOWN : ab;
    count = start;
    illegal = 0;
    illegal_since_take = 0;
    hal_irq_restore(saved);
}

void enc_edge(uint8_t ab) {
    ab &= 3u;
    if (prev_state > 3u) { /* first edge after enc_init(ENC_UNKNOWN, ...): nothing to compare with */
        prev_state = ab;
        return;
    }
    const int8_t step = transition_table[(prev_state << 2) | ab];
    prev_state = ab;
    if (step == ENC_ILLEGAL) {
        /* A missed edge: direction unknown, so the count stays and the event is reported. */
        if (illegal != 0xFFFFu) illegal = illegal + 1u;
        illegal_since_take = 1;
    } else {
        count = count + step;
    }
}

int32_t enc_count(void) {
    const uint8_t saved = hal_irq_save();
    const int32_t c = count;
    hal_irq_restore(saved);
    return c;
}

uint16_t enc_illegal_count(void) {
    const uint8_t saved = hal_irq_save();
    const uint16_t n = illegal;
    hal_irq_restore(saved);
    return n;
}

uint8_t enc_take_illegal(void) {
    const uint8_t saved = hal_irq_save();
    const uint8_t n = illegal_since_take;
    illegal_since_take = 0;
    hal_irq_restore(saved);
    return n;
}

void enc_set_count(int32_t value) {
    const uint8_t saved = hal_irq_save();
    count = value;
    hal_irq_restore(saved);
}
