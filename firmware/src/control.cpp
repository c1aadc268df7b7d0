#include "control.h"

#include <math.h>

#include "core.h"

void ctl_init(ctl_t *e) {
    e->catching = 0;
    e->catch_ticks = 0;
    e->catch_wide = 0;
    e->catch_ran_out = 0;
    e->catch_side = 1.0f;
    e->x_ref = 0.0f;
}

float ctl_law(ctl_t *e, const params_t *p, const float xhat[4], uint8_t entered_running) {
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
