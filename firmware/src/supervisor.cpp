#include "supervisor.h"

#include <math.h>

#include "protocol_codes.h"

void sup_init(sup_t *s) {
    s->state = STATE_IDLE;
    s->fault = FAULT_NONE;
    s->fault_mask = 0;
    s->capture_count = 0;
    s->brake_then = STATE_IDLE;
}

void sup_latch(sup_t *s, uint8_t fault) {
    if (fault == FAULT_NONE) return;
    s->fault_mask = (uint16_t)(s->fault_mask | (1u << (fault - 1u)));
    if (s->state == STATE_BRAKING) {
        /* A stop already under way: it ends in FAULT now; a fault that makes braking impossible cuts at once. */
        if (s->fault == FAULT_NONE) s->fault = fault;
        s->brake_then = STATE_FAULT;
        if (fault_stop_category(fault) == 0) s->state = STATE_FAULT;
        return;
    }
    if (s->state != STATE_FAULT) {
        s->state = STATE_FAULT;
        s->fault = fault; /* the first reason stays: later ones are usually consequences */
    }
    s->capture_count = 0;
}

static uint8_t cart_outside(const sup_inputs_t *in, const params_t *p) { return fabsf(in->x) > p->cart_soft_limit; }

uint8_t sup_soft_limit_passed(const sup_t *s, const sup_inputs_t *in, const params_t *p) {
    const float limit = p->cart_soft_limit;
    const uint8_t out_pos = in->xdot > SUP_REST_SPEED && in->x_stop > limit;
    const uint8_t out_neg = in->xdot < -SUP_REST_SPEED && in->x_stop < -limit;
    if (s->state == STATE_HOMING) {
        /* Homing starts anywhere and seeks the -x switch beyond -limit by design: nothing before x is referenced,
         * then +x always, and -x once the phase no longer drives to the switch (the pull-off to x = 0). */
        if (!in->referenced) return 0;
        return in->x > limit || out_pos || (!in->limit_neg_sought && out_neg);
    }
    return cart_outside(in, p) || out_pos || out_neg;
}

/* The checks before a motion that needs a referenced cart inside the rail (ARM, EXCITE, FALL): the first
 * that fails is the answer; into `to` when none does. */
static uint8_t start_referenced_motion(sup_t *s, const sup_inputs_t *in, const params_t *p, uint8_t to) {
    if (s->state != STATE_IDLE) return ERR_WRONG_STATE;
    if (!in->referenced) return ERR_NOT_REFERENCED; /* the soft limits mean nothing yet */
    if (!in->sensor_ok) return ERR_SENSOR_INVALID;
    if (in->limit_neg || in->limit_pos || in->stop_held || cart_outside(in, p)) return ERR_UNSAFE;
    uint8_t bad_id;
    if (params_check_set(p, &bad_id) != ERR_OK) return ERR_PARAMS_INVALID;
    /* the last check, ARM only (the experiments need no controller): the shipped gains are Table I's
     * (L 5.5 m), and the loop does not close on a rig nobody designed them for */
    if (to == STATE_ARMED && p->design_id == 0) return ERR_NOT_DESIGNED;
    s->state = to;
    s->capture_count = 0;
    return ERR_OK;
}

uint8_t sup_arm(sup_t *s, const sup_inputs_t *in, const params_t *p) {
    return start_referenced_motion(s, in, p, STATE_ARMED);
}

uint8_t sup_home(sup_t *s, const sup_inputs_t *in, const params_t *p) {
    if (s->state != STATE_IDLE) return ERR_WRONG_STATE;
    if (!in->sensor_ok) return ERR_SENSOR_INVALID;
    if (in->limit_pos || in->stop_held) return ERR_UNSAFE; /* the -x switch closed is fine: homing backs off it */
    uint8_t bad_id;
    if (params_check_set(p, &bad_id) != ERR_OK) return ERR_PARAMS_INVALID;
    s->state = STATE_HOMING;
    s->capture_count = 0;
    return ERR_OK;
}

uint8_t sup_excite(sup_t *s, const sup_inputs_t *in, const params_t *p, uint8_t fall) {
    return start_referenced_motion(s, in, p, fall ? STATE_FALL : STATE_EXCITE);
}

void sup_excite_done(sup_t *s) {
    if (s->state == STATE_EXCITE || s->state == STATE_FALL) s->state = STATE_IDLE;
}

void sup_home_done(sup_t *s) {
    if (s->state == STATE_HOMING) s->state = STATE_IDLE;
}

uint8_t sup_disarm(sup_t *s) {
    if (s->state == STATE_FAULT || s->state == STATE_BRAKING) return ERR_WRONG_STATE;
    s->state = STATE_IDLE;
    s->capture_count = 0;
    return ERR_OK;
}

void sup_stop(sup_t *s) { sup_latch(s, FAULT_STOP_REQUESTED); }

void sup_begin_braking(sup_t *s) {
    s->brake_then = s->state == STATE_FAULT ? STATE_FAULT : STATE_IDLE;
    s->state = STATE_BRAKING;
    s->capture_count = 0;
}

void sup_braking_done(sup_t *s) {
    if (s->state == STATE_BRAKING) s->state = s->brake_then;
}

uint8_t sup_clear(sup_t *s, const sup_inputs_t *in) {
    if (s->state != STATE_FAULT) return ERR_WRONG_STATE;
    if (in->limit_neg || in->limit_pos || in->stop_held) return ERR_UNSAFE;
    if (!in->sensor_ok) return ERR_SENSOR_INVALID;
    s->state = STATE_IDLE;
    s->fault = FAULT_NONE;
    s->fault_mask = 0;
    return ERR_OK;
}

static uint8_t first_motion_fault(const sup_t *s, const sup_inputs_t *in, const params_t *p) {
    const uint8_t homing = s->state == STATE_HOMING;
    if (in->overrun) return FAULT_OVERRUN;
    if (in->limit_pos || (in->limit_neg && !(homing && in->limit_neg_sought))) return FAULT_LIMIT_SWITCH;
    if (!in->sensor_ok) return FAULT_SENSOR;
    if (in->quad_illegal) return FAULT_ENCODER;
    if (sup_soft_limit_passed(s, in, p)) return FAULT_CART_LIMIT;
    if (s->state == STATE_RUNNING && fabsf(in->theta) > p->angle_limit) return FAULT_ANGLE_LIMIT;
    if (in->host_silent) return FAULT_HEARTBEAT;
    return FAULT_NONE;
}

uint8_t sup_step(sup_t *s, const sup_inputs_t *in, const params_t *p) {
    if (in->stop_held) sup_latch(s, FAULT_STOP_REQUESTED);
    if (s->state == STATE_BRAKING) {
        /* the conditions that started the stop persist; only what makes braking impossible escalates it */
        if (in->quad_illegal) sup_latch(s, FAULT_ENCODER);
        return 0;
    }
    if (sup_motion_state(s->state)) sup_latch(s, first_motion_fault(s, in, p));
    if (s->state == STATE_ARMED) {
        if (fabsf(in->theta_capture) <= p->capture_window) {
            if (s->capture_count < 0xFFFFu) s->capture_count++;
        } else {
            s->capture_count = 0;
        }
        if (s->capture_count >= p->capture_ticks) {
            s->state = STATE_RUNNING;
            s->capture_count = 0;
            return 1;
        }
    }
    return 0;
}
