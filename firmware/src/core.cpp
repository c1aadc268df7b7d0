/* core.cpp - the 10 ms step and the core's C surface (core.h). */
#include "core.h"

#include <math.h>
#include <string.h>

#include "core_internal.h"
#include "dac_word.h"
#include "encoder.h"
#include "gray.h"
#include "hal.h"
#include "param_store.h"
#include "protocol_codes.h"

core_ctx_t core_ctx;

/* The count at the tick instant (core_sample_isr, interrupt context) for the next core_tick. */
static volatile int32_t sampled_count;
static volatile uint8_t sampled;

void core_sample_isr(void) {
    sampled_count = enc_count();
    sampled = 1;
}

/* The count the tick works with: the one sampled at the tick instant, else the count now. */
static int32_t tick_count(void) {
    const uint8_t saved = hal_irq_save();
    const uint8_t have = sampled;
    const int32_t at_tick = sampled_count;
    sampled = 0;
    hal_irq_restore(saved);
    return have ? at_tick : enc_count();
}

void core_safe_outputs(core_outputs_t *out) {
    out->dac_code = 0;
    out->dac_word = dac_word(0);
    out->direction = 0;
    out->drive_enable = 0;
    out->lamps = 0;
    out->reserved = 0;
}

/* The braking stop's force budget and loop (docs/protocol.md "Stopping"): the ramp asks for at most this
 * fraction of u_max's deceleration, the rest left for the pendulum's reaction and a drive weaker than its
 * model; the speed loop takes this fraction of the speed error out per tick (its pole at 0.5). */
#define BRAKE_FORCE_FRACTION CORE_BRAKE_FORCE_FRACTION
#define BRAKE_LOOP_FRACTION  0.5f
#define BRAKE_DECEL_FLOOR    0.01f

/* After every write to core_ctx.params (boot's defaults / EEPROM load / migration, SET_PARAM,
 * RESTORE_DEFAULTS): what the tick derives from them once rather than per tick. */
void core_params_changed(void) {
    core_ctx_t *c = &core_ctx;
    dac_cfg_t cfg;
    cfg.u_max = c->params.u_max;
    cfg.u_full_scale = c->params.u_full_scale;
    cfg.deadband = c->params.u_deadband;
    cfg.comp = c->params.drive_kind ? 0.0f : c->params.u_comp; /* a speed drive has no friction to make up */
    cfg.dir_invert = c->params.dir_invert;
    dac_prepare(&cfg, &c->dac);
    /* The braking deceleration: brake_decel, and for a force drive at most what BRAKE_FORCE_FRACTION of u_max
     * gives cart_mass, so that a lower u_max (LIVE) shortens neither the predicted stop nor the ramp's promise. */
    const params_t *p = &c->params;
    float decel = p->brake_decel;
    if (!p->drive_kind) {
        const float by_force = BRAKE_FORCE_FRACTION * p->u_max / p->cart_mass;
        if (by_force < decel) decel = by_force;
        if (decel < BRAKE_DECEL_FLOOR) decel = BRAKE_DECEL_FLOOR; /* u_max 0: a finite prediction, no division by 0 */
    }
    c->brake_half_inv_decel = 0.5f / decel;
    c->brake_dv = decel * CORE_TICK_S;
    c->brake_gain = BRAKE_LOOP_FRACTION * p->cart_mass * (float)CORE_TICK_HZ;
    c->v_per_count = (c->params.x_invert ? -c->params.x_m_per_count : c->params.x_m_per_count) * (float)CORE_TICK_HZ;
}

void core_init(uint8_t boot_flags) {
    core_ctx_t *c = &core_ctx;
    memset(c, 0, sizeof *c);
    sup_init(&c->sup);
    est_init(&c->est);
    ctl_init(&c->ctl);
    frame_rx_init(&c->rx, proto_on_frame, 0);
    (void)params_table_hash(); /* computed now, at boot, rather than on the first HELLO */
    enc_init(ENC_UNKNOWN, 0);
    sampled = 0;
    params_defaults(&c->params);
    if (!store_load(&c->params, &c->params_report)) {
        params_defaults(&c->params); /* store_load leaves p alone on failure; be explicit */
        c->boot_flags |= BOOT_FLAG_PARAMS_DEFAULTED;
        c->flags = TLM_FLAG_PARAMS_DEFAULTED; /* from boot: a STATUS before the first tick says so too */
        sup_latch(&c->sup, FAULT_PARAMS_INVALID);
    } else if (c->params_report.source == STORE_SOURCE_MIGRATED) {
        /* a valid set carried over from another table: reported, not a fault */
        c->boot_flags |= BOOT_FLAG_PARAMS_MIGRATED;
    }
    core_params_changed();
    if (boot_flags & CORE_BOOT_WATCHDOG_RESET) {
        c->boot_flags |= BOOT_FLAG_WATCHDOG_RESET;
        sup_latch(&c->sup, FAULT_WATCHDOG_RESET);
    }
}

static gray_cal_t angle_calibration(const params_t *p) {
    gray_cal_t cal;
    cal.min_code = p->gray_min_code;
    cal.max_code = p->gray_max_code;
    cal.invert = p->theta_invert;
    cal.zero_code = p->theta_zero_code;
    cal.rad_per_count = p->theta_rad_per_count;
    return cal;
}

static float position_at(const core_ctx_t *c, int32_t count) {
    const float x = (float)(count - c->quad_zero) * c->params.x_m_per_count;
    return c->params.x_invert ? -x : x;
}

static float cart_position(const core_ctx_t *c) { return position_at(c, c->quad_count); }

/* The panel acts on presses (released -> pressed), so a held button is one request. */
static void panel_buttons(core_ctx_t *c, uint8_t switches) {
    const uint8_t pressed = (uint8_t)(switches & ~c->switches_prev);
    c->switches_prev = switches;
    if (pressed & CORE_IN_BTN_ARM) {
        if (c->sup.state == STATE_IDLE) {
            (void)sup_arm(&c->sup, &c->last_inputs, &c->params);
        } else if (c->sup.state == STATE_FAULT) {
            (void)sup_clear(&c->sup, &c->last_inputs);
        }
    }
    if ((pressed & CORE_IN_BTN_ZERO) && !sup_motion_state(c->sup.state)) { /* as ZERO_CART: IDLE, FAULT */
        c->zero_request = 1;
    }
}

/* Jog (IDLE, a panel button held): the side it may drive this tick, 0 for none. Not towards a closed switch, nor
 * where the cart would stop past the soft limit (x_stop; the cart need not be referenced: the jog is how it is
 * brought to the centre). A rail switch that closes during the jog ends it; the far one latches LIMIT_SWITCH. */
static int8_t jog_side(core_ctx_t *c, uint8_t switches, const sup_inputs_t *si) {
    const uint8_t neg = (switches & CORE_IN_BTN_JOG_NEG) != 0;
    const uint8_t pos = (switches & CORE_IN_BTN_JOG_POS) != 0;
    if (c->sup.state != STATE_IDLE || neg == pos) return 0;
    const uint8_t rail = (uint8_t)(switches & (CORE_IN_LIMIT_NEG | CORE_IN_LIMIT_POS));
    if (c->jog_side == 0) c->jog_switches = rail; /* a jog off a closed switch is how the cart leaves it */
    const uint8_t closed_since = (uint8_t)(rail & ~c->jog_switches);
    const float limit = c->params.cart_soft_limit;
    const int8_t side = pos ? 1 : -1;
    const uint8_t ahead = pos ? CORE_IN_LIMIT_POS : CORE_IN_LIMIT_NEG;
    if (closed_since & ~ahead) { /* the switch behind the cart closed: it moves against the command */
        sup_latch(&c->sup, FAULT_LIMIT_SWITCH);
        return 0;
    }
    if (rail & ahead) return 0;
    if (pos ? (si->x >= limit || si->x_stop > limit) : (si->x <= -limit || si->x_stop < -limit)) return 0;
    return side;
}

/* The one re-zero (ZERO_CART, the zero button, homing past the switch): x := x_known at count. The zero
 * count follows, and the finite difference's last sample moves with it, so the next xdot is the cart's
 * motion, not the reference's jump; the cart is referenced, and the inputs commands see between ticks
 * (an ARM checks the soft limits) have the new x. */
static void set_reference(core_ctx_t *c, int32_t count, float x_known) {
    const float before = position_at(c, count);
    const float counts = x_known / c->params.x_m_per_count;
    const int32_t offset = (int32_t)(counts < 0.0f ? counts - 0.5f : counts + 0.5f);
    c->quad_zero = c->params.x_invert ? count + offset : count - offset;
    const float after = position_at(c, count);
    c->est.prev_x += after - before;
    c->referenced = 1;
    c->last_inputs.x = after;
    c->last_inputs.referenced = 1;
}

/* ZERO_CART: at once, at the count now (the operator says the cart stands at the centre). */
void core_zero_now(void) { set_reference(&core_ctx, enc_count(), 0.0f); }

/* u onto the outputs through the actuator's path (dac_from_u: u_max, dead band, DAC scaling,
 * direction), the one way RUNNING, HOMING and EXCITE drive the cart: the drive on, c->u the force the
 * code delivers (TELEMETRY u), flags.u_saturated when |u| was clipped to u_max. Returns that force
 * (what the observer is told was applied). */
static inline __attribute__((always_inline)) float drive_cmd(core_ctx_t *c, const dac_cmd_t cmd, core_outputs_t *out) {
    c->u = cmd.u_sat;
    out->dac_code = cmd.code;
    out->direction = cmd.direction;
    out->drive_enable = 1;
    if (cmd.saturated) c->flags |= TLM_FLAG_U_SATURATED;
    return cmd.u_sat;
}

static float drive_u(core_ctx_t *c, const dac_scale_t *dac, float u, core_outputs_t *out) {
    return drive_cmd(c, dac_from_u_prepared(dac, u), out);
}

/* Homing's fixed figures: the locate's speed against home_speed, the pull-off's position gain, the rest test. */
#define HOME_LOCATE_FRACTION 0.25f  /* slower off the switch: x is set within v T of where it opened */
#define HOME_CENTRE_GAIN     2.0f   /* v_ref = -2 x on the way to x = 0 [1/s] */
#define HOME_DONE_X          0.002f /* done within 2 mm of x = 0 ... */
#define HOME_DONE_TICKS      10u    /* ... at rest for 10 ticks */
#define HOME_PULLOFF_MAX_M   0.05f  /* the -x switch still closed this far off it: stuck (FAULT HOMING) */
/* seeking farther than the rail (2 rail_switch_x) plus this: no switch (FAULT HOMING) */
#define HOME_TRAVEL_MARGIN_M    0.05f
#define HOME_OVERSPEED_FRACTION 0.5f /* FAULT OVERSPEED above home_speed (1 + this) + HOME_OVERSPEED_M_S */
#define HOME_OVERSPEED_M_S      0.05f
#define HOME_STALL_TICKS        100u /* commanded without a count change this long: FAULT STALL */

/* A force drive is given home_gain (v_ref - xdot); a speed drive the speed itself. */
static float speed_command(const params_t *p, float v_ref, float xdot, float gain) {
    return p->drive_kind ? v_ref : gain * (v_ref - xdot);
}

/* One tick of HOMING (supervisor faults already checked): seek the -x switch at home_speed, locate (off it at
 * HOME_LOCATE_FRACTION of that, x := home_switch_x where it opens), pull off to x = 0 (v_ref = -2 x, clipped to
 * home_speed) until the cart rests within 2 mm; the plausibility faults of docs/protocol.md "Homing". */
static void homing_step(core_ctx_t *c, const sup_inputs_t *si, float xdot, const dac_scale_t *dac,
                        core_outputs_t *out) {
    const params_t *p = &c->params;
    const float travel = fabsf((float)(c->quad_count - c->home_phase_count) * p->x_m_per_count);
    if (++c->home_ticks > p->home_timeout_ticks ||
        (c->home_phase == HOME_SEEK && travel > 2.0f * p->rail_switch_x + HOME_TRAVEL_MARGIN_M) ||
        (c->home_phase == HOME_BACKOFF && travel > HOME_PULLOFF_MAX_M)) {
        sup_latch(&c->sup, FAULT_HOMING);
        return;
    }
    if (fabsf(xdot) > p->home_speed * (1.0f + HOME_OVERSPEED_FRACTION) + HOME_OVERSPEED_M_S) {
        sup_latch(&c->sup, FAULT_OVERSPEED);
        return;
    }
    float v_ref = 0.0f;
    switch (c->home_phase) {
    case HOME_SEEK:
        if (si->limit_neg) {
            c->home_phase = HOME_BACKOFF;
            c->home_phase_count = c->quad_count;
        } else {
            v_ref = -p->home_speed;
        }
        break;
    case HOME_BACKOFF:
        if (!si->limit_neg) {
            set_reference(c, c->quad_count, p->home_switch_x);
            c->home_phase = HOME_CENTRE;
            c->home_phase_count = c->quad_count;
            c->home_still = 0;
        } else {
            v_ref = HOME_LOCATE_FRACTION * p->home_speed;
        }
        break;
    default: {
        const float x = cart_position(c);
        v_ref = -HOME_CENTRE_GAIN * x;
        if (v_ref > p->home_speed) v_ref = p->home_speed;
        if (v_ref < -p->home_speed) v_ref = -p->home_speed;
        /* at rest: less than half a count per tick */
        const uint8_t still = fabsf(x) <= HOME_DONE_X && fabsf(xdot) < 0.5f * p->x_m_per_count * (float)CORE_TICK_HZ;
        c->home_still = still ? (uint16_t)(c->home_still + 1u) : 0u;
        if (c->home_still >= HOME_DONE_TICKS) {
            sup_home_done(&c->sup);
            return;
        }
        break;
    }
    }
    if (v_ref == 0.0f && c->home_phase != HOME_CENTRE) return; /* a phase change: zero output this tick */
    (void)drive_u(c, dac, speed_command(p, v_ref, xdot, p->home_gain), out);
    /* stall: commanded, and the count has not changed (the seek and locate always command a speed) */
    const uint8_t moved = c->quad_count != c->v_count_prev;
    c->home_unmoved = (out->dac_code != 0 && !moved) ? (uint16_t)(c->home_unmoved + 1u) : 0u;
    if (c->home_unmoved >= HOME_STALL_TICKS && c->home_phase != HOME_CENTRE) {
        core_safe_outputs(out);
        c->u = 0.0f; /* the drive is off this tick: TELEMETRY u is 0, not the force just withdrawn */
        sup_latch(&c->sup, FAULT_STALL);
    }
}

/* The braking stop's fixed figures. */
#define BRAKE_REST_TICKS      2u   /* at rest (|xdot| <= SUP_REST_SPEED with the ramp at 0) this long: done */
#define BRAKE_SPEED_TOLERANCE 0.1f /* |xdot| above the start's by this (plus two ramp steps): pushing the wrong way */

static void braking_start(core_ctx_t *c, float xdot) {
    sup_begin_braking(&c->sup);
    c->brake_v_ref = xdot;
    c->brake_v_bound = fabsf(xdot) + BRAKE_SPEED_TOLERANCE + 2.0f * c->brake_dv;
    c->brake_ticks = 0;
    c->brake_rest_ticks = 0;
}

/* One tick of BRAKING: a force drive follows a speed ramp from the start's xdot to 0 at the braking
 * deceleration (u = brake_gain (v_ref - xdot), brake_gain from cart_mass); a speed drive is commanded 0 (its own ramp) with the drive left enabled. At rest,
 * drive off and the state the stop ends in; a speed growing past brake_v_bound or no rest within brake_max_ticks
 * cuts the drive (FAULT BRAKING). */
static void braking_step(core_ctx_t *c, float xdot, const dac_scale_t *dac, core_outputs_t *out) {
    const params_t *p = &c->params;
    if (fabsf(xdot) > c->brake_v_bound || ++c->brake_ticks > p->brake_max_ticks) {
        sup_latch(&c->sup, FAULT_BRAKING); /* category 0: the state is FAULT and the drive stays off */
        return;
    }
    /* The ramp steps towards 0, and never above the cart's own speed nor across it: a cart that slows faster
     * than the ramp (friction, an obstacle) is not pushed back up to it. */
    float ramp = fabsf(c->brake_v_ref) - c->brake_dv;
    if (c->brake_v_ref * xdot <= 0.0f || ramp < 0.0f) ramp = 0.0f;
    if (ramp > fabsf(xdot)) ramp = fabsf(xdot);
    c->brake_v_ref = c->brake_v_ref < 0.0f ? -ramp : ramp;
    if (c->brake_v_ref == 0.0f && fabsf(xdot) <= SUP_REST_SPEED) {
        if (++c->brake_rest_ticks >= BRAKE_REST_TICKS) {
            sup_braking_done(&c->sup);
            return;
        }
    } else {
        c->brake_rest_ticks = 0;
    }
    (void)drive_u(c, dac, p->drive_kind ? 0.0f : c->brake_gain * (c->brake_v_ref - xdot), out);
}

/* FAULT DIRECTION: over ticks where the previous output pushed the cart one way (a force drive: the sign of
 * a u of at least DIR_MIN_FRACTION of u_max; a speed drive: the sign of the speed asked minus the speed), the
 * measured speed changed the other way by more than DIR_WRONG_DV in all. */
#define DIR_MIN_FRACTION 0.05f
#define DIR_WRONG_DV     0.05f
static void push_check(core_ctx_t *c, float xdot_prev) {
    if (c->push_prev == 0) {
        c->push_wrong_dv = 0.0f;
        return;
    }
    const float dv = (c->v_meas - xdot_prev) * (float)c->push_prev;
    c->push_wrong_dv += dv;
    if (c->push_wrong_dv > 0.0f) c->push_wrong_dv = 0.0f;
    if (c->push_wrong_dv < -DIR_WRONG_DV) sup_latch(&c->sup, FAULT_DIRECTION);
}

static int8_t push_of(const core_ctx_t *c, const core_outputs_t *out, float xdot) {
    if (!out->drive_enable || out->dac_code == 0) return 0;
    const float u = c->u;
    if (c->params.drive_kind) {
        const float ask = u - xdot;
        return ask > 0.02f ? 1 : (ask < -0.02f ? -1 : 0);
    }
    if (fabsf(u) < DIR_MIN_FRACTION * c->params.u_max) return 0;
    return u > 0.0f ? 1 : -1;
}

/* EXCITE: this tick's signal through the same output path as RUNNING (u_max, dead band, direction);
 * FALL: drive off, ended by the measured angle passing angle_limit. Either ends at its duration. */
static void excite_step(core_ctx_t *c, float theta, const dac_scale_t *dac, core_outputs_t *out) {
    if (excite_done(&c->excite) || (c->sup.state == STATE_FALL && fabsf(theta) > c->params.angle_limit)) {
        sup_excite_done(&c->sup);
        return;
    }
    const float u = excite_next(&c->excite, CORE_TICK_S);
    if (c->sup.state != STATE_EXCITE) return;
    (void)drive_u(c, dac, u, out);
}

/* The fraction of a tick the drive still held the previous output: the step's duration as the platform measured
 * it (the last one: consecutive steps take about as long), 0 where the output is immediate (the simulated board
 * unless it models the delay). The observer's prediction blends the two u by it (est_observer_predict). */
static float delay_fraction(const core_ctx_t *c) {
    const float f = (float)c->step_us * (1e-6f / CORE_TICK_S);
    return f < 1.0f ? f : 1.0f;
}

static uint8_t lamps_for(const core_ctx_t *c) {
    const uint8_t state = c->sup.state;
    if (state == STATE_RUNNING) return CORE_LAMP_RUNNING;
    if (state == STATE_BRAKING) return c->sup.brake_then == STATE_FAULT ? CORE_LAMP_FAULT : CORE_LAMP_ARMED;
    if (sup_motion_state(state)) return CORE_LAMP_ARMED; /* ARMED, or moving by itself (HOMING, EXCITE, FALL) */
    if (state == STATE_IDLE) return ((c->flags & TLM_FLAG_SENSOR_OK) && c->referenced) ? CORE_LAMP_READY : 0;
    return CORE_LAMP_FAULT;
}

void core_tick(const core_inputs_t *in, core_outputs_t *out) {
    core_ctx_t *c = &core_ctx;
    const params_t *p = &c->params;
    c->tick++;
    c->step_us = in->last_step_us;
    if (in->last_step_us > c->step_us_max) c->step_us_max = in->last_step_us;
    if (in->overrun) count_saturating(&c->overruns);

    /* 1. Sensors. */
    c->gray_raw = in->gray_port;
    const gray_cal_t cal = angle_calibration(p);
    float theta = c->theta_last_valid;
    const uint8_t sensor_ok = gray_angle(&cal, in->gray_port, &c->gray_code, &theta);
    if (sensor_ok) c->theta_last_valid = theta;
    c->quad_count = tick_count();
    const uint8_t edges_missed = enc_take_illegal();
    if (edges_missed) c->referenced = 0; /* an edge was lost: x is off by an unknown amount */
    if (c->zero_request) {               /* the panel's zero button, pressed in the previous tick */
        c->zero_request = 0;
        set_reference(c, c->quad_count, 0.0f); /* the operator says the cart stands at the centre */
    }
    const float x = cart_position(c);
    /* the measured speed: the count's change over the tick (set_reference moves the zero, not the count) */
    const float xdot_prev = c->v_meas;
    c->v_meas = (float)(c->quad_count - c->v_count_prev) * c->v_per_count;
    const float v = c->v_meas;

    sup_inputs_t *si = &c->last_inputs;
    si->sensor_ok = sensor_ok;
    si->limit_neg = (in->switches & CORE_IN_LIMIT_NEG) != 0;
    si->limit_pos = (in->switches & CORE_IN_LIMIT_POS) != 0;
    si->stop_held = (in->switches & CORE_IN_BTN_STOP) != 0;
    si->overrun = in->overrun != 0;
    si->host_silent = c->heartbeat_ticks != 0 && (uint32_t)(c->tick - c->last_frame_tick) > c->heartbeat_ticks;
    si->quad_illegal = edges_missed;
    si->referenced = c->referenced;
    si->limit_neg_sought = c->sup.state == STATE_HOMING && c->home_phase != HOME_CENTRE;
    si->x = x;
    si->theta = theta;
    /* held_start: the pendulum is held still, so the capture tests the held mean (through the last tick) rather
     * than one sample, which a noisy angle sensor would keep outside any window worth releasing from; the first
     * ARMED tick, before the mean exists, tests the sample */
    si->theta_capture = theta;
    if (c->sup.state == STATE_ARMED && p->held_start && c->est.observing) si->theta_capture = c->est.held_theta;
    si->xdot = v;
    si->x_stop = x + v * fabsf(v) * c->brake_half_inv_decel + v * CORE_TICK_S;

    /* 2.-4. Panel, stop, faults, capture; a drive that pushed one way and saw the cart go the other. */
    c->flags = sensor_ok ? TLM_FLAG_SENSOR_OK : 0;
    panel_buttons(c, in->switches);
    if (c->sup.state == STATE_HOMING || (c->sup.state == STATE_IDLE && c->jog_side != 0)) push_check(c, xdot_prev);
    const uint8_t entered_running = sup_step(&c->sup, si, p);

    /* 5. Estimate and output. The observer runs from the first ARMED tick (started from this
     * sample, rates zero), so RUNNING begins from a settled estimate, not from one sample; with
     * held_start it takes the pendulum as held while ARMED (est_hold) and starts from that mean. */
    float fd[4] = {x, 0.0f, theta, 0.0f};
    if (c->sup.state == STATE_RUNNING && p->estimator == ESTIMATOR_OBSERVER) {
        est_fd_advance(&c->est, x, theta); /* the rates are not used: about 700 cycles saved */
    } else {
        est_finite_difference(&c->est, x, theta, fd);
    }
    const uint8_t observe =
        p->estimator == ESTIMATOR_OBSERVER && (c->sup.state == STATE_ARMED || c->sup.state == STATE_RUNNING);
    if (!observe) {
        c->est.observing = 0;
    } else if (!c->est.observing) {
        est_restart_observer(&c->est, x, theta);
    }

    const dac_scale_t *dac = &c->dac; /* from the parameters, refreshed by core_params_changed */

    core_safe_outputs(out);
    c->u = 0.0f;
    const uint8_t was_braking = c->sup.state == STATE_BRAKING;
    if (was_braking) braking_step(c, v, dac, out);
    if (c->sup.state == STATE_RUNNING) {
        if (p->estimator == ESTIMATOR_OBSERVER) {
            if (c->est.pending) est_observer_catch_up(&c->est, p, delay_fraction(c)); /* nobody ran core_background */
            est_observer_correct(&c->est, p, kfs_gain_for_step(&c->kfs, p), x, theta, c->xhat, 1);
        } else {
            memcpy(c->xhat, fd, sizeof fd);
        }
        const float u = ctl_law(&c->ctl, p, c->xhat, entered_running);
        if (!isfinite(u)) {
            /* A diverged estimate (e.g. observer matrices that are not a stable design): the
             * reason is latched and the cart braked on its measured speed from this tick. */
            sup_latch(&c->sup, FAULT_ESTIMATOR);
        } else {
            /* u_comp's friction compensation is added in DAC codes; applied is the net force (dac_word.h) */
            const float applied = drive_cmd(c, dac_from_u_compensated(dac, u), out);
            /* the prediction for the next tick runs between ticks (core_background): 20 products off the step */
            if (p->estimator == ESTIMATOR_OBSERVER) est_observer_defer(&c->est, c->xhat, applied);
        }
    }
    if (c->sup.state == STATE_ARMED && observe && p->held_start) {
        /* held_start: the pendulum is held still (a hand, or resting): estimated as held, the model not run */
        est_hold(&c->est, x, theta, p->capture_ticks);
        kfs_armed(&c->kfs, c->est.held_ticks);
    } else if (c->sup.state == STATE_ARMED && observe) {
        /* Drive off (u = 0 applied); a hand may hold the pendulum, which the model cannot tell
         * from an angle-zero error, so d is held here and learnt only while RUNNING. */
        float xo[4];
        est_observer_correct(&c->est, p, 0, x, theta, xo, 0);
        est_observer_predict(&c->est, p, xo, 0.0f, 0.0f);
    }
    if (c->sup.state != STATE_RUNNING && !(c->sup.state == STATE_ARMED && observe && p->held_start)) {
        kfs_off(&c->kfs); /* the time-varying start begins anew at the next held ARMED */
    }
    if (c->sup.state == STATE_HOMING) homing_step(c, si, v, dac, out);
    if (c->sup.state == STATE_EXCITE || c->sup.state == STATE_FALL) excite_step(c, theta, dac, out);
    int8_t side = 0;
    if (c->sup.state != STATE_RUNNING) {
        memcpy(c->xhat, fd, sizeof fd);
        side = jog_side(c, in->switches, si);
        if (side != 0) {
            /* The jog's speed governor: no push in a tick after the cart moved jog_max_counts or more (either way:
             * before calibration the count's sign may be wrong). Counted, not in m/s: the calibration jogs to the
             * switches with x_m_per_count at its minimum; at the governed speed a switch's braking stop ends well
             * inside soft_limit_margin. */
            const int32_t moved = c->quad_count - c->v_count_prev;
            const uint32_t counts = (uint32_t)(moved < 0 ? -moved : moved);
            const uint16_t code =
                counts >= p->jog_max_counts ? 0u : (p->jog_dac_code < dac->code_max ? p->jog_dac_code : dac->code_max);
            (void)drive_u(c, dac, (float)side * (float)code * dac->u_per_code, out);
        }
    }
    /* A motion or a jog that ended this tick (a fault, DISARM, its own end) with the cart moving: a controlled
     * stop, unless a fault latched since the last tick is one braking cannot survive (stop category 0). A cart
     * already at rest (|xdot| <= SUP_REST_SPEED) has nothing to brake: the drive is off from this tick. */
    const uint8_t state = c->sup.state;
    if (!was_braking && c->moving_prev && (state == STATE_FAULT || state == STATE_IDLE) && side == 0 &&
        fabsf(v) > SUP_REST_SPEED) {
        const uint16_t new_faults = (uint16_t)(c->sup.fault_mask & ~c->fault_mask_prev);
        uint8_t cut = 0;
        for (uint8_t code = 1; code <= 16u; code++) {
            if ((new_faults & (1u << (code - 1u))) && fault_stop_category(code) == 0) cut = 1;
        }
        if (!cut) {
            braking_start(c, v);
            braking_step(c, v, dac, out);
        }
    }
    c->jog_side = side;
    c->push_prev = (state == STATE_HOMING || side != 0) ? push_of(c, out, v) : 0;
    c->moving_prev = (sup_motion_state(c->sup.state) && c->sup.state != STATE_BRAKING) || side != 0;
    c->fault_mask_prev = c->sup.fault_mask;
    c->v_count_prev = c->quad_count;
    out->dac_word = dac_word(out->dac_code);
    c->dac_code = out->dac_code;

    if (out->direction) c->flags |= TLM_FLAG_DIRECTION;
    if (out->drive_enable) c->flags |= TLM_FLAG_DRIVE_ENABLED;
    if (si->limit_neg) c->flags |= TLM_FLAG_LIMIT_NEG;
    if (si->limit_pos) c->flags |= TLM_FLAG_LIMIT_POS;
    if ((c->boot_flags & BOOT_FLAG_PARAMS_DEFAULTED) && !c->params_saved) c->flags |= TLM_FLAG_PARAMS_DEFAULTED;
    if (c->referenced) c->flags |= TLM_FLAG_REFERENCED;
    out->lamps = lamps_for(c);

    /* 6. Telemetry. */
    if (c->telemetry_decimation != 0 && c->tick % c->telemetry_decimation == 0) proto_send_telemetry();
}

void core_background(void) {
    core_ctx_t *c = &core_ctx;
    if (c->est.pending) est_observer_catch_up(&c->est, &c->params, delay_fraction(c));
    kfs_background(&c->kfs, &c->params);
}

void core_quad_edge(uint8_t ab) { enc_edge(ab); }

/* A delimiter completes a frame, which may need a reply: taken only when the reply fits. */
static uint8_t rx_may_take(const core_ctx_t *c, uint8_t byte) {
    return byte != 0 || (uint16_t)(CORE_TX_BUFFER - c->tx_count) >= CORE_TX_REPLY_RESERVE;
}

/* Feeds held bytes to the receiver while their replies fit. */
static void rx_resume(core_ctx_t *c) {
    while (c->rx_hold_count > 0) {
        const uint8_t b = c->rx_hold[c->rx_hold_head];
        if (!rx_may_take(c, b)) return;
        c->rx_hold_head = (uint16_t)((c->rx_hold_head + 1u) % CORE_RX_HOLD);
        c->rx_hold_count--;
        c->rx_hold_losing = 0; /* the host reads: a later loss is a new run */
        frame_rx_byte(&c->rx, b);
        if (b == 0) return; /* one frame per call: the sketch bounds the work between two ticks */
    }
}

/* The hold is full and byte b is lost: the frame it belongs to is lost with it. Its start, held after the
 * hold's last delimiter, is dropped from the hold (else it would run into the next frame and take it
 * down as a COBS or CRC error), and the rest of it on the line up to its delimiter is skipped (unless b
 * was that delimiter). The hold then ends on a frame boundary, where the receiver resynchronises. */
static void rx_hold_lose(core_ctx_t *c, uint8_t b) {
    if (!c->rx_hold_losing) {
        /* The host sends far ahead of reading the replies: counted once per run of lost bytes (a run ends
         * when the receiver next takes a byte, from the hold or the line). */
        c->rx_hold_losing = 1;
        count_saturating(&c->rx.overflows);
    }
    while (c->rx_hold_count > 0 &&
           c->rx_hold[(uint16_t)(c->rx_hold_head + c->rx_hold_count - 1u) % CORE_RX_HOLD] != 0) {
        c->rx_hold_count--;
    }
    c->rx_hold_skip = b != 0;
}

void core_rx(const uint8_t *bytes, uint16_t n) {
    core_ctx_t *c = &core_ctx;
    for (uint16_t i = 0; i < n; i++) {
        const uint8_t b = bytes[i];
        if (c->rx_hold_skip) {
            /* the rest of a frame cut by a loss, up to its delimiter: lost too, in the same run */
            if (b == 0) c->rx_hold_skip = 0;
        } else if (c->rx_hold_count == 0 && rx_may_take(c, b)) {
            frame_rx_byte(&c->rx, b);
            c->rx_hold_losing = 0;
        } else if (c->rx_hold_count < CORE_RX_HOLD) {
            c->rx_hold[(uint16_t)(c->rx_hold_head + c->rx_hold_count) % CORE_RX_HOLD] = b;
            c->rx_hold_count++;
        } else {
            rx_hold_lose(c, b);
        }
    }
}

uint16_t core_tx_pending(void) { return core_ctx.tx_count; }

uint16_t core_tx_read(uint8_t *buf, uint16_t max) {
    core_ctx_t *c = &core_ctx;
    uint16_t n = 0;
    while (n < max && c->tx_count > 0) {
        buf[n++] = c->tx[c->tx_head];
        c->tx_head = (uint16_t)((c->tx_head + 1u) % CORE_TX_BUFFER);
        c->tx_count--;
    }
    rx_resume(c);
    return n;
}

void core_get_snapshot(core_snapshot_t *s) {
    const core_ctx_t *c = &core_ctx;
    memset(s, 0, sizeof *s);
    s->tick = c->tick;
    s->x = c->xhat[0];
    s->xdot = c->xhat[1];
    s->theta = c->xhat[2];
    s->thetadot = c->xhat[3];
    s->u = c->u;
    s->quad_count = c->quad_count;
    s->gray_raw = c->gray_raw;
    s->gray_code = c->gray_code;
    s->state = c->sup.state;
    s->fault = c->sup.fault;
    s->fault_mask = c->sup.fault_mask;
    s->sensor_ok = (c->flags & TLM_FLAG_SENSOR_OK) != 0;
    s->params_defaulted = (c->boot_flags & BOOT_FLAG_PARAMS_DEFAULTED) != 0 && !c->params_saved;
    s->step_us = c->step_us;
    s->step_us_max = c->step_us_max;
    s->overruns = c->overruns;
    s->quad_illegal = enc_illegal_count();
    s->rx_ok = c->rx.ok;
    s->rx_crc_errors = c->rx.crc_errors;
    s->rx_cobs_errors = c->rx.cobs_errors;
    s->rx_overflows = c->rx.overflows;
    s->rx_too_short = c->rx.too_short;
    s->nacks_sent = c->nacks_sent;
    s->tx_dropped = c->tx_dropped;
}

uint16_t core_param_table_hash(void) { return params_table_hash(); }
