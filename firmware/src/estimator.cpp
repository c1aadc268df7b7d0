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

/* The observer matrices are consecutive float fields of params_t, row-major (table order). */
#define OBS_SPAN(first, last) (offsetof(params_t, last) - offsetof(params_t, first) + sizeof(float))
static_assert(OBS_SPAN(obs_a00, obs_a33) == 16 * sizeof(float), "A is 16 consecutive floats");
static_assert(OBS_SPAN(obs_b0, obs_b3) == 4 * sizeof(float), "B is 4 consecutive floats");
static_assert(OBS_SPAN(obs_l00, obs_l41) == 10 * sizeof(float), "L (with the bias row) is 10 consecutive floats");

static void obs_copy(const params_t *p, size_t offset, float *out, size_t n) {
    memcpy(out, (const uint8_t *)p + offset, n * sizeof(float));
}

void est_observer_correct(est_t *e, const params_t *p, float x, float theta, float xhat[4], uint8_t learn_bias) {
    const float innovation_x = x - e->xbar[0];
    const float innovation_theta = theta - e->xbar[2] - e->dbar;
    float l[10];
    obs_copy(p, offsetof(params_t, obs_l00), l, 10);
    for (uint8_t i = 0; i < 4; i++) {
        xhat[i] = e->xbar[i] + l[2 * i] * innovation_x + l[2 * i + 1] * innovation_theta;
    }
    e->dhat = learn_bias ? e->dbar + l[8] * innovation_x + l[9] * innovation_theta : e->dbar;
}

void est_observer_predict(est_t *e, const params_t *p, const float xhat[4], float u_applied) {
    float a[16], b[4];
    obs_copy(p, offsetof(params_t, obs_a00), a, 16);
    obs_copy(p, offsetof(params_t, obs_b0), b, 4);
    for (uint8_t i = 0; i < 4; i++) {
        float sum = b[i] * u_applied;
        for (uint8_t j = 0; j < 4; j++) sum += a[4 * i + j] * xhat[j];
        e->xbar[i] = sum;
    }
    e->dbar = e->dhat;
}

float ctl_law(est_t *e, const params_t *p, const float xhat[4], uint8_t entered_running) {
    if (entered_running) {
        e->catching = fabsf(xhat[2]) >= p->catch_theta_min;
        e->catch_ticks = 0;
        e->x_ref = 0.0f;
    }
    if (e->catching) {
        const uint8_t still = fabsf(xhat[2]) < p->catch_exit_theta && fabsf(xhat[3]) < p->catch_exit_thetadot &&
                              fabsf(xhat[1]) < p->catch_exit_xdot;
        if (!still && ++e->catch_ticks < p->catch_max_ticks) {
            return -(p->kc_xdot * xhat[1] + p->kc_theta * xhat[2] + p->kc_thetadot * xhat[3]);
        }
        e->catching = 0; /* hand-over: the LQR takes the cart from where it stands */
        e->x_ref = xhat[0];
    }
    const float xref_dot = -p->return_rate * e->x_ref;
    const float u = -(p->k_x * (xhat[0] - e->x_ref) + p->k_xdot * (xhat[1] - xref_dot) + p->k_theta * xhat[2] +
                      p->k_thetadot * xhat[3]);
    e->x_ref += CORE_TICK_S * xref_dot;
    return u;
}
