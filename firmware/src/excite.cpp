#include "excite.h"

#include <math.h>
#include <string.h>

#include "bytes.h"
#include "protocol_codes.h"

#define TWO_PI 6.2831853f

uint8_t excite_parse(const uint8_t *payload, uint8_t len, float u_max, float tick_s, excite_t *e, uint8_t *field) {
    *field = 0;
    if (len != EXCITE_PAYLOAD_LEN) return ERR_BAD_LENGTH;
    payload_EXCITE_t q;
    unpack_EXCITE(payload, &q);
    const uint8_t signal = q.signal;
    const float v[4] = {q.amplitude, q.duration_s, q.f_start, q.f_end};
    for (uint8_t i = 0; i < 4; i++) {
        if (!isfinite(v[i])) {
            *field = (uint8_t)(EXCITE_FIELD_AMPLITUDE + i);
            return ERR_NOT_A_NUMBER;
        }
    }
    const float amplitude = v[0], duration = v[1], f_start = v[2], f_end = v[3];
    *field = EXCITE_FIELD_SIGNAL;
    if (signal > EXCITE_FALL) return ERR_OUT_OF_RANGE;
    *field = EXCITE_FIELD_DURATION;
    if (!(duration > 0.0f) || duration > EXCITE_MAX_S) return ERR_OUT_OF_RANGE;
    *field = EXCITE_FIELD_AMPLITUDE;
    if (signal == EXCITE_FALL) {
        if (amplitude != 0.0f) return ERR_OUT_OF_RANGE; /* a fall test drives nothing */
    } else if (!(fabsf(amplitude) > 0.0f) || fabsf(amplitude) > u_max) {
        return ERR_OUT_OF_RANGE;
    }
    if (signal == EXCITE_CHIRP) {
        *field = EXCITE_FIELD_F_START;
        if (!(f_start > 0.0f) || f_start > EXCITE_CHIRP_MAX_HZ) return ERR_OUT_OF_RANGE;
        *field = EXCITE_FIELD_F_END;
        if (f_end < f_start || f_end > EXCITE_CHIRP_MAX_HZ) return ERR_OUT_OF_RANGE;
    } else if (signal == EXCITE_PRBS) {
        *field = EXCITE_FIELD_F_START;
        /* at least one bit within the experiment: also keeps the bit period inside its uint16_t */
        if (!(f_start > 0.0f) || f_start > EXCITE_PRBS_MAX_HZ || f_start * duration < 1.0f) return ERR_OUT_OF_RANGE;
    }
    *field = 0;
    memset(e, 0, sizeof *e);
    e->signal = signal;
    e->amplitude = signal == EXCITE_STEP ? amplitude : fabsf(amplitude);
    const float ticks = ceilf(duration / tick_s - 1e-3f);
    e->ticks = (uint16_t)(ticks < 1.0f ? 1.0f : ticks);
    e->f_start = f_start;
    e->f_end = f_end;
    e->inv_ticks = 1.0f / (float)e->ticks; /* here, once: a float division is ~500 AVR cycles */
    e->lfsr = 0xACE1u;
    if (signal == EXCITE_PRBS) {
        const float bt = roundf(1.0f / (f_start * tick_s));
        e->bit_ticks = (uint16_t)(bt < 1.0f ? 1.0f : bt);
    }
    e->level = 1.0f;
    return ERR_OK;
}

/* x^16 + x^14 + x^13 + x^11 + 1, maximal length (65535 bits). */
static uint8_t lfsr_bit(uint16_t *s) {
    const uint16_t bit = (uint16_t)(((*s >> 0) ^ (*s >> 2) ^ (*s >> 3) ^ (*s >> 5)) & 1u);
    *s = (uint16_t)((*s >> 1) | (bit << 15));
    return (uint8_t)bit;
}

float excite_next(excite_t *e, float tick_s) {
    if (excite_done(e)) return 0.0f;
    float u = 0.0f;
    switch (e->signal) {
    case EXCITE_STEP: u = e->amplitude; break;
    case EXCITE_CHIRP: {
        /* cos, so the command starts at +amplitude and the speed it gives a force actuator has no drift at
         * a fixed frequency; the frequency sweeps linearly from f_start to f_end over the duration */
        u = e->amplitude * cosf(e->phase);
        const float f = e->f_start + (e->f_end - e->f_start) * ((float)e->k * e->inv_ticks);
        e->phase += TWO_PI * f * tick_s;
        if (e->phase >= TWO_PI) e->phase -= TWO_PI;
        break;
    }
    case EXCITE_PRBS:
        if (e->k % e->bit_ticks == 0) e->level = lfsr_bit(&e->lfsr) ? 1.0f : -1.0f;
        u = e->amplitude * e->level;
        break;
    default: u = 0.0f; break; /* EXCITE_FALL: the drive stays off */
    }
    e->k++;
    return u;
}

uint8_t excite_done(const excite_t *e) { return e->k >= e->ticks; }
