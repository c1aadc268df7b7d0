/* excite.h - the identification experiments the firmware runs (EXCITE message, docs/protocol.md):
 * a step, a chirp or a PRBS on the drive, or a fall test (drive off). The signal is generated here, tick
 * by tick, so its timing is the board's; the supervisor keeps every limit active meanwhile. */
#ifndef EXCITE_H
#define EXCITE_H

#include <stdint.h>

#include "protocol_layout.h"

enum { EXCITE_STEP = 0, EXCITE_CHIRP = 1, EXCITE_PRBS = 2, EXCITE_FALL = 3 };

#define EXCITE_PAYLOAD_LEN  PAYLOAD_EXCITE /* its LAYOUT in protocol_defs.def */
#define EXCITE_MAX_S        30.0f          /* longest experiment [s] */
#define EXCITE_CHIRP_MAX_HZ 10.0f          /* highest chirp frequency [Hz] (the tick is 100 Hz) */
#define EXCITE_PRBS_MAX_HZ  50.0f          /* highest PRBS bit rate [bit/s]: one bit per tick */

/* Fields of the payload, as NACK details: 1 signal, 2 amplitude, 3 duration, 4 f_start, 5 f_end (the order of
 * its FIELD lines). */
enum {
    EXCITE_FIELD_SIGNAL = 1,
    EXCITE_FIELD_AMPLITUDE = 2,
    EXCITE_FIELD_DURATION = 3,
    EXCITE_FIELD_F_START = 4,
    EXCITE_FIELD_F_END = 5
};

typedef struct {
    uint8_t signal;
    float amplitude; /* u's unit; a step keeps its sign, a chirp and a PRBS swing +-|amplitude| */
    uint16_t ticks;  /* duration in ticks */
    uint16_t k;      /* ticks generated so far */
    float f_start, f_end;
    float inv_ticks;    /* 1 / ticks: the chirp's sweep k / ticks without a division per tick */
    float phase;        /* chirp phase [rad], kept in [0, 2 pi) */
    uint16_t lfsr;      /* PRBS state */
    uint16_t bit_ticks; /* PRBS ticks per bit */
    float level;        /* PRBS current level (+-1) */
} excite_t;

/* Decodes and checks an EXCITE payload against u_max. Returns ERR_OK and fills *e (ready to run), or the
 * error code (ERR_BAD_LENGTH, ERR_OUT_OF_RANGE, ERR_NOT_A_NUMBER) with *field = the offending field. */
uint8_t excite_parse(const uint8_t *payload, uint8_t len, float u_max, float tick_s, excite_t *e, uint8_t *field);

/* This tick's command (0 for a fall test), and one tick on. */
float excite_next(excite_t *e, float tick_s);

/* The duration has elapsed. */
uint8_t excite_done(const excite_t *e);

#endif
