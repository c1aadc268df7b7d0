#include "estimator.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "core.h"

void est_init(est_t *e) {
    for (uint8_t i = 0; i < 4; i++) e->xbar[i] = 0.0f;
    e->dbar = e->dhat = 0.0f;
    e->observing = 0;
    e->catching = 0;
    e->catch_ticks = 0;
    e->x_ref = 0.0f;
    e->prev_x = e->prev_theta = 0.0f;
    e->primed = 0;
}

void est_restart_observer(est_t *e, float x, float theta) {
    e->xbar[0] = x;
    e->xbar[1] = 0.0f;
    e->xbar[2] = theta;
    e->xbar[3] = 0.0f;
    e->dbar = e->dhat = 0.0f;
    e->observing = 1;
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

static inline float mac(float acc, float a, float b) {
    uint32_t bits;
    memcpy(&bits, &a, sizeof bits);
    return (bits & 0x7FFFFFFFu) ? acc + a * b : acc;
}

void est_observer_correct(est_t *e, const params_t *p, float x, float theta, float xhat[4], uint8_t learn_bias) {
    const size_t l = offsetof(params_t, obs_l00);
    const float innovation_x = x - e->xbar[0];
    const float innovation_theta = theta - e->xbar[2] - e->dbar;
    for (uint8_t i = 0; i < 4; i++) {
        xhat[i] = mac(mac(e->xbar[i], obs_entry(p, l, 2 * i), innovation_x), obs_entry(p, l, 2 * i + 1), innovation_theta);
    }
    e->dhat = learn_bias ? mac(mac(e->dbar, p->obs_l40, innovation_x), p->obs_l41, innovation_theta) : e->dbar;
}

void est_observer_predict(est_t *e, const params_t *p, const float xhat[4], float u_applied) {
    const size_t a = offsetof(params_t, obs_a00), b = offsetof(params_t, obs_b0);
    for (uint8_t i = 0; i < 4; i++) {
        float sum = mac(0.0f, obs_entry(p, b, i), u_applied);
        for (uint8_t j = 0; j < 4; j++) sum = mac(sum, obs_entry(p, a, (uint8_t)(4 * i + j)), xhat[j]);
        e->xbar[i] = sum;
    }
    e->dbar = e->dhat;
}

float ctl_law(est_t *e, const params_t *p, const float xhat[4], uint8_t entered_running) {
    if (entered_running) {
        const float lean = fabsf(xhat[2]);
        e->catching = lean >= p->catch_theta_min || lean >= p->catch_wide_theta;
        e->catch_wide = lean >= p->catch_wide_theta;
        e->catch_ran_out = 0;
        e->catch_side = xhat[2] >= 0.0f ? 1.0f : -1.0f;
        e->catch_ticks = 0;
        e->x_ref = 0.0f;
    }
    if (e->catching) {
        uint8_t done = fabsf(xhat[2]) < p->catch_exit_theta && fabsf(xhat[3]) < p->catch_exit_thetadot &&
                       fabsf(xhat[1]) < p->catch_exit_xdot; /* the pendulum stands still over a cart at rest */
        if (e->catch_wide) {
            const float v_out = e->catch_side * xhat[1]; /* cart speed towards the lean */
            if (v_out >= p->catch_exit_xdot) e->catch_ran_out = 1;
            if (e->catch_ran_out && v_out <= 0.0f) done = 1; /* the cart has turned back: the rail's end is behind it */
        }
        if (!done && e->catch_ticks++ < p->catch_max_ticks) { /* ticks 0 .. catch_max_ticks - 1 of RUNNING */
            if (e->catch_wide)
                return -(p->kw_x * xhat[0] + p->kw_xdot * xhat[1] + p->kw_theta * xhat[2] + p->kw_thetadot * xhat[3]);
            return -(p->kc_xdot * xhat[1] + p->kc_theta * xhat[2] + p->kc_thetadot * xhat[3]);
        }
        e->catching = 0; /* hand-over: the LQR takes the cart from where it stands */
        e->x_ref = xhat[0];
    }
    float u = -(p->k_x * xhat[0] + p->k_xdot * xhat[1] + p->k_theta * xhat[2] + p->k_thetadot * xhat[3]);
    if (e->x_ref != 0.0f) {
        const float xref_dot = -p->return_rate * e->x_ref;
        u += p->k_x * e->x_ref + p->k_xdot * xref_dot;
        e->x_ref += CORE_TICK_S * xref_dot;
        if (fabsf(e->x_ref) < 1.0e-4f) e->x_ref = 0.0f; /* back at the centre (2 counts): done */
    }
    return u;
}
