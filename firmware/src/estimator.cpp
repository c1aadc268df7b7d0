#include "estimator.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "core.h"

void est_init(est_t *e) {
    for (uint8_t i = 0; i < 4; i++) e->xbar[i] = 0.0f;
    e->dbar = e->dhat = 0.0f;
    e->u_prev = 0.0f;
    e->pending = 0;
    e->observing = 0;
    e->held_theta = 0.0f;
    e->held_ticks = 0;
    e->prev_x = e->prev_theta = 0.0f;
    e->primed = 0;
}

void est_restart_observer(est_t *e, float x, float theta) {
    e->xbar[0] = x;
    e->xbar[1] = 0.0f;
    e->xbar[2] = theta;
    e->xbar[3] = 0.0f;
    e->dbar = e->dhat = 0.0f;
    e->u_prev = 0.0f; /* the drive was off */
    e->pending = 0;
    e->held_theta = theta;
    e->held_ticks = 0;
    e->observing = 1;
}

void est_hold(est_t *e, float x, float theta, uint16_t window) {
    if (e->held_ticks < window) e->held_ticks++;
    e->held_theta += (theta - e->held_theta) / (float)e->held_ticks;
    e->xbar[0] = x;
    e->xbar[1] = 0.0f;
    e->xbar[2] = e->held_theta;
    e->xbar[3] = 0.0f;
}

void est_finite_difference(est_t *e, float x, float theta, float xhat[4]) {
    xhat[0] = x;
    xhat[2] = theta;
    if (e->primed) {
        xhat[1] = (x - e->prev_x) * (1.0f / CORE_TICK_S);
        xhat[3] = (theta - e->prev_theta) * (1.0f / CORE_TICK_S);
    } else {
        xhat[1] = xhat[3] = 0.0f;
    }
    e->prev_x = x;
    e->prev_theta = theta;
    e->primed = 1;
}

void est_fd_advance(est_t *e, float x, float theta) {
    e->prev_x = x;
    e->prev_theta = theta;
    e->primed = 1;
}

/* The observer matrices are consecutive float fields of params_t, row-major (table order). */
#define OBS_SPAN(first, last) (offsetof(params_t, last) - offsetof(params_t, first) + sizeof(float))
static_assert(OBS_SPAN(obs_a00, obs_a33) == 16 * sizeof(float), "A is 16 consecutive floats");
static_assert(OBS_SPAN(obs_b0, obs_b3) == 4 * sizeof(float), "B is 4 consecutive floats");
static_assert(OBS_SPAN(obs_l00, obs_l41) == 10 * sizeof(float), "L (with the bias row) is 10 consecutive floats");

/* The observer's entries are read in place (no copy to the stack) and a product with an entry that is
 * exactly zero is skipped: A's x column below the diagonal is 0 for every cart-pendulum model (the
 * dynamics do not depend on x), and L's last row is 0 when d is not estimated. On the AVR a float
 * multiply-add is about 250 cycles; the test of the entry's bits about 10. */
static inline float obs_entry(const params_t *p, size_t offset, uint8_t k) {
    float v;
    memcpy(&v, (const uint8_t *)p + offset + k * sizeof(float), sizeof v);
    return v;
}

static inline float gain_entry(const uint8_t *gain, uint8_t k) {
    float v;
    memcpy(&v, gain + k * sizeof(float), sizeof v);
    return v;
}

static inline float mac(float acc, float a, float b) {
    uint32_t bits;
    memcpy(&bits, &a, sizeof bits);
    return (bits & 0x7FFFFFFFu) ? acc + a * b : acc;
}

void est_observer_correct(est_t *e, const params_t *p, const float *gain, float x, float theta, float xhat[4],
                          uint8_t learn_bias) {
    const float innovation_x = x - e->xbar[0];
    const float innovation_theta = theta - e->xbar[2] - e->dbar;
    const uint8_t *l = gain ? (const uint8_t *)gain : (const uint8_t *)p + offsetof(params_t, obs_l00);
    for (uint8_t i = 0; i < 4; i++) {
        xhat[i] = mac(mac(e->xbar[i], gain_entry(l, 2 * i), innovation_x), gain_entry(l, 2 * i + 1), innovation_theta);
    }
    e->dhat = learn_bias ? mac(mac(e->dbar, p->obs_l40, innovation_x), p->obs_l41, innovation_theta) : e->dbar;
}

void est_observer_predict(est_t *e, const params_t *p, const float xhat[4], float u_applied, float delay_fraction) {
    const size_t a = offsetof(params_t, obs_a00), b = offsetof(params_t, obs_b0);
    const float u_eff = delay_fraction > 0.0f ? u_applied + delay_fraction * (e->u_prev - u_applied) : u_applied;
    e->u_prev = u_applied;
    for (uint8_t i = 0; i < 4; i++) {
        float sum = mac(0.0f, obs_entry(p, b, i), u_eff);
        for (uint8_t j = 0; j < 4; j++) sum = mac(sum, obs_entry(p, a, (uint8_t)(4 * i + j)), xhat[j]);
        e->xbar[i] = sum;
    }
    e->dbar = e->dhat;
}

void est_observer_defer(est_t *e, const float xhat[4], float u_applied) {
    memcpy(e->xhat_pending, xhat, sizeof e->xhat_pending);
    e->u_pending = u_applied;
    e->pending = 1;
}

void est_observer_catch_up(est_t *e, const params_t *p, float delay_fraction) {
    if (!e->pending) return;
    e->pending = 0;
    est_observer_predict(e, p, e->xhat_pending, e->u_pending, delay_fraction);
}
