/* control.h - the control law on the state estimate: u = -K (x_hat - r), with the catch that takes a large
 * release first (docs/protocol.md, "Catch"). The estimate is estimator.h's; the gains and the catch's
 * thresholds are parameters (param_table.def). */
#ifndef CONTROL_H
#define CONTROL_H

#include <stdint.h>

#include "params.h"

typedef struct {
    uint8_t catching;      /* the catch law runs (from RUNNING entry to the hand-over) */
    uint16_t catch_ticks;  /* ticks since the catch began */
    uint8_t catch_wide;    /* the wide catch (kw gains, hand-over as the cart turns back) */
    uint8_t catch_ran_out; /* the cart has run towards the lean at catch_exit_xdot or faster */
    float catch_side;      /* +1 or -1: the side the pendulum leaned to when the catch began */
    float x_ref;           /* cart target of the LQR: where the catch left the cart, decaying to 0 */
} ctl_t;

void ctl_init(ctl_t *c);

/* The control law (docs/protocol.md, "Catch"): from RUNNING entry with |theta_hat| >= catch_theta_min a
 * catch u = -(kc_xdot xdot + kc_theta theta + kc_thetadot thetadot) that lets the cart run (no x term)
 * until the pendulum stands still over it (or catch_max_ticks), then the LQR u = -K (x_hat - r) with
 * r = (x_ref, -return_rate x_ref, 0, 0) and x_ref, set where the catch ended, decaying at return_rate. */
float ctl_law(ctl_t *e, const params_t *p, const float xhat[4], uint8_t entered_running);

#endif
