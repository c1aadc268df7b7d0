/* encoder.h - cart quadrature encoder, x4 decoding by transition table.
 * enc_edge() runs in the pin-change ISR; everything else in main context. */
#ifndef ENCODER_H
#define ENCODER_H

#include <stdint.h>

/* Count change for one transition of the 2-bit state (A << 1) | B. Forward (+1, towards +x)
 * is 00 -> 01 -> 11 -> 10 -> 00, i.e. B leads A; wire the encoder (or set x_invert) so that
 * moving the cart towards +x counts up.
 * +1 / -1 for a valid x4 step, 0 for no change, ENC_ILLEGAL when both bits changed. */
#define ENC_ILLEGAL 2
int8_t enc_transition(uint8_t prev_ab, uint8_t new_ab);

#define ENC_UNKNOWN 0xFFu /* enc_init: pin levels not known yet; the first edge only records them */
void enc_init(uint8_t ab,
              int32_t count); /* current pin levels (or ENC_UNKNOWN) and starting count; clears the illegal counter */
void enc_edge(uint8_t ab);    /* ISR: new pin levels */
int32_t enc_count(void);      /* atomic 32-bit read */
uint16_t enc_illegal_count(void); /* transitions with both bits changed (count not moved) */
uint8_t enc_take_illegal(
    void); /* 1 when an illegal transition came since the previous call (atomic read and clear; not saturating) */
void enc_set_count(int32_t count); /* atomic write, e.g. zeroing */

#endif
