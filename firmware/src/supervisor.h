/* supervisor.h - the safety state machine: IDLE -> ARMED -> RUNNING, FAULT latched with a reason.
 * Rules and order of checks: docs/protocol.md, "Supervisor". */
#ifndef SUPERVISOR_H
#define SUPERVISOR_H

#include <stdint.h>

#include "params.h"

/* |xdot| at or below this is at rest for the braking stop and the predictive limit's direction (2 counts per tick
 * at the default 5e-5 m per count) [m/s] */
#define SUP_REST_SPEED 0.01f
#include "protocol_codes.h"

/* The states in which the board drives the cart or stands ready to (ARMED, RUNNING, HOMING, EXCITE,
 * FALL, and BRAKING, a controlled stop; docs/protocol.md "Supervisor"): the one list of them. In these
 * motion faults are checked (sup_step; BRAKING checks only what escalates it), ZERO_CART, the zero button, SAVE_PARAMS, RESTORE_DEFAULTS and non-LIVE parameters are
 * refused, and a lamp other than READY and FAULT is lit (RUNNING's, else ARMED's). */
static inline uint8_t sup_motion_state(uint8_t state) {
    return state == STATE_ARMED || state == STATE_RUNNING || state == STATE_HOMING || state == STATE_EXCITE ||
           state == STATE_FALL || state == STATE_BRAKING;
}

/* What the supervisor looks at, refreshed every tick. */
typedef struct {
    uint8_t sensor_ok; /* Gray code inside its window */
    uint8_t limit_neg, limit_pos;
    uint8_t stop_held;        /* panel stop button */
    uint8_t overrun;          /* a tick was missed */
    uint8_t host_silent;      /* heartbeat required and expired */
    uint8_t quad_illegal;     /* the cart encoder reported an illegal transition since the previous tick */
    uint8_t referenced;       /* x is referenced since boot (ZERO_CART, HOME) */
    uint8_t limit_neg_sought; /* HOMING: the -x switch is what the current phase drives to (or off) */
    float x, theta;           /* measured */
    float theta_capture;      /* what ARMED's capture tests: theta, or with held_start the held mean (core.cpp) */
    float xdot;               /* measured: the count's change over the last tick */
    float x_stop; /* where a braking stop begun now would end (x + xdot |xdot| / (2 brake_decel) + xdot T) */
} sup_inputs_t;

typedef struct {
    uint8_t state;       /* STATE_* */
    uint8_t fault;       /* first latched FAULT_* */
    uint16_t fault_mask; /* bit (code - 1) for every fault since the last clear */
    uint16_t capture_count;
    uint8_t brake_then; /* BRAKING: the state at rest (FAULT, or IDLE for a DISARM or an experiment's or jog's end) */
} sup_t;

void sup_init(sup_t *s);
void sup_latch(sup_t *s, uint8_t fault);

/* Commands: ERR_* (ERR_OK when done). */
uint8_t sup_arm(sup_t *s, const sup_inputs_t *in, const params_t *p);
uint8_t sup_disarm(
    sup_t *s); /* ARMED, RUNNING, HOMING, EXCITE, FALL (and IDLE) -> IDLE; WRONG_STATE in FAULT, BRAKING */
uint8_t sup_home(sup_t *s, const sup_inputs_t *in, const params_t *p); /* IDLE -> HOMING */
void sup_home_done(sup_t *s);                                          /* HOMING -> IDLE */
/* IDLE -> EXCITE (fall = 0) or FALL (fall = 1): an identification experiment; the same checks as ARM. */
uint8_t sup_excite(sup_t *s, const sup_inputs_t *in, const params_t *p, uint8_t fall);
void sup_excite_done(sup_t *s); /* EXCITE, FALL -> IDLE */
void sup_stop(sup_t *s); /* latches at once; the next tick brakes a moving cart (BRAKING) or keeps the drive off */
/* A motion (or a jog) ended with the cart moving: FAULT or IDLE -> BRAKING, to return there at rest. */
void sup_begin_braking(sup_t *s);
void sup_braking_done(sup_t *s); /* BRAKING -> brake_then */
/* The predictive soft limit: the cart is past cart_soft_limit, or would stop past it (HOMING: see docs). */
uint8_t sup_soft_limit_passed(const sup_t *s, const sup_inputs_t *in, const params_t *p);
uint8_t sup_clear(sup_t *s, const sup_inputs_t *in);

/* One tick: stop, faults, capture. Returns 1 on the tick the state became RUNNING. */
uint8_t sup_step(sup_t *s, const sup_inputs_t *in, const params_t *p);

#endif
