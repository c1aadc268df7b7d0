/* supervisor.h - the safety state machine: IDLE -> ARMED -> RUNNING, FAULT latched with a reason.
 * Rules and order of checks: docs/protocol.md, "Supervisor". */
#ifndef SUPERVISOR_H
#define SUPERVISOR_H

#include <stdint.h>

#include "params.h"
#include "protocol_codes.h"

/* The states in which the board drives the cart or stands ready to (ARMED, RUNNING, HOMING, EXCITE,
 * FALL; docs/protocol.md "Supervisor"): the one list of them. In these every motion fault is checked
 * (sup_step), ZERO_CART, the zero button, SAVE_PARAMS, RESTORE_DEFAULTS and non-LIVE parameters are
 * refused, and a lamp other than READY and FAULT is lit (RUNNING's, else ARMED's). */
static inline uint8_t sup_motion_state(uint8_t state) {
    return state == STATE_ARMED || state == STATE_RUNNING || state == STATE_HOMING || state == STATE_EXCITE ||
           state == STATE_FALL;
}

/* What the supervisor looks at, refreshed every tick. */
typedef struct {
    uint8_t sensor_ok;   /* Gray code inside its window */
    uint8_t limit_neg, limit_pos;
    uint8_t stop_held;   /* panel stop button */
    uint8_t overrun;     /* a tick was missed */
    uint8_t host_silent; /* heartbeat required and expired */
    uint8_t quad_illegal; /* the cart encoder reported an illegal transition since the previous tick */
    uint8_t referenced;   /* x is referenced since boot (ZERO_CART, HOME) */
    uint8_t limit_neg_sought; /* HOMING: the -x switch is what the current phase drives to (or off) */
    float x, theta;      /* measured */
} sup_inputs_t;

typedef struct {
    uint8_t state;        /* STATE_* */
    uint8_t fault;        /* first latched FAULT_* */
    uint16_t fault_mask;  /* bit (code - 1) for every fault since the last clear */
    uint16_t capture_count;
} sup_t;

void sup_init(sup_t *s);
void sup_latch(sup_t *s, uint8_t fault);

/* Commands: ERR_* (ERR_OK when done). */
uint8_t sup_arm(sup_t *s, const sup_inputs_t *in, const params_t *p);
uint8_t sup_disarm(sup_t *s); /* ARMED, RUNNING, HOMING, EXCITE, FALL (and IDLE) -> IDLE; WRONG_STATE in FAULT */
uint8_t sup_home(sup_t *s, const sup_inputs_t *in, const params_t *p); /* IDLE -> HOMING */
void sup_home_done(sup_t *s); /* HOMING -> IDLE */
/* IDLE -> EXCITE (fall = 0) or FALL (fall = 1): an identification experiment; the same checks as ARM. */
uint8_t sup_excite(sup_t *s, const sup_inputs_t *in, const params_t *p, uint8_t fall);
void sup_excite_done(sup_t *s); /* EXCITE, FALL -> IDLE */
void sup_stop(sup_t *s); /* latches at once; the drive is zeroed by the next tick's output */
uint8_t sup_clear(sup_t *s, const sup_inputs_t *in);

/* One tick: stop, faults, capture. Returns 1 on the tick the state became RUNNING. */
uint8_t sup_step(sup_t *s, const sup_inputs_t *in, const params_t *p);

#endif
