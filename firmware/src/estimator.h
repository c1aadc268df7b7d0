/* estimator.h - state estimate (x, xdot, theta, thetadot) and the control law u = -K x_hat.
 * The observer also estimates a constant angle-zero error d (measured theta = theta + d): the
 * augmented state (x, xdot, theta, thetadot, d) with d' = d. Forms are documented in
 * docs/protocol.md ("Estimators"). */
#ifndef ESTIMATOR_H
#define ESTIMATOR_H

#include <stdint.h>

#include "params.h"

typedef struct {
    float xbar[4];          /* observer prediction for this tick */
    float dbar;             /* the angle-zero error d: prediction for this tick (d' = d) */
    float dhat;             /* ... and its corrected estimate [rad] */
    uint8_t observing;      /* the observer has been started (ARMED or RUNNING since) */
    uint8_t catching;       /* the catch law runs (from RUNNING entry to the hand-over) */
    uint16_t catch_ticks;   /* ticks since the catch began */
    uint8_t catch_wide;     /* the wide catch (kw gains, hand-over as the cart turns back) */
    uint8_t catch_ran_out;  /* the cart has run towards the lean at catch_exit_xdot or faster */
    float catch_side;       /* +1 or -1: the side the pendulum leaned to when the catch began */
    float x_ref;            /* cart target of the LQR: where the catch left the cart, decaying to 0 */
    float prev_x, prev_theta;
    uint8_t primed;         /* a previous sample exists for the finite difference */
} est_t;

void est_init(est_t *e);
/* Observer restarts from (x, 0, theta - d, 0) with the angle-zero error d = 0; the finite
 * difference keeps its history. */
void est_restart_observer(est_t *e, float x, float theta);
/* Finite difference of consecutive samples; also advances its history. */
void est_finite_difference(est_t *e, float x, float theta, float xhat[4]);
/* Only the history of the finite difference (when the observer's estimate is the one used). */
void est_fd_advance(est_t *e, float x, float theta);
/* Observer correction x_hat = x_bar + L (y - C x_bar - [0, d_bar]); with learn_bias also
 * d_hat = d_bar + L_d (same innovation), else d_hat = d_bar (held: e.g. while a hand holds the
 * pendulum, which the model cannot tell from a zero error). */
void est_observer_correct(est_t *e, const params_t *p, float x, float theta, float xhat[4], uint8_t learn_bias);
/* Observer prediction x_bar = A x_hat + B u_applied, d_bar = d_hat. */
void est_observer_predict(est_t *e, const params_t *p, const float xhat[4], float u_applied);

/* The control law (docs/protocol.md, "Catch"): from RUNNING entry with |theta_hat| >= catch_theta_min a
 * catch u = -(kc_xdot xdot + kc_theta theta + kc_thetadot thetadot) that lets the cart run (no x term)
 * until the pendulum stands still over it (or catch_max_ticks), then the LQR u = -K (x_hat - r) with
 * r = (x_ref, -return_rate x_ref, 0, 0) and x_ref, set where the catch ended, decaying at return_rate. */
float ctl_law(est_t *e, const params_t *p, const float xhat[4], uint8_t entered_running);

#endif
