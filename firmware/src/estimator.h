/* estimator.h - state estimate (x, xdot, theta, thetadot); the control law on it is control.h's.
 * The observer also estimates a constant angle-zero error d (measured theta = theta + d): the
 * augmented state (x, xdot, theta, thetadot, d) with d' = d. Forms are documented in
 * docs/protocol.md ("Estimators"). */
#ifndef ESTIMATOR_H
#define ESTIMATOR_H

#include <stdint.h>

#include "params.h"

/* the values of the parameter `estimator` (param_table.def: "0 finite difference, 1 discrete observer") */
#define ESTIMATOR_FINITE_DIFFERENCE 0u
#define ESTIMATOR_OBSERVER          1u

typedef struct {
    float xbar[4]; /* observer prediction for this tick */
    float dbar;    /* the angle-zero error d: prediction for this tick (d' = d) */
    float dhat;    /* ... and its corrected estimate [rad] */
    float u_prev;  /* the u of the previous prediction: the drive still applied it for the step's delay */
    /* RUNNING's prediction, deferred to the work between ticks (est_observer_defer): its x_hat and u */
    float xhat_pending[4];
    float u_pending;
    uint8_t pending;
    uint8_t observing;   /* the observer has been started (ARMED or RUNNING since) */
    float held_theta;    /* held_start: the mean of theta while ARMED (the pendulum held still) */
    uint16_t held_ticks; /* ... over this many samples (at most capture_ticks; then an exponential average) */
    float prev_x, prev_theta;
    uint8_t primed; /* a previous sample exists for the finite difference */
} est_t;

void est_init(est_t *e);
/* Observer restarts from (x, 0, theta - d, 0) with the angle-zero error d = 0; the finite
 * difference keeps its history. */
void est_restart_observer(est_t *e, float x, float theta);
/* held_start: while ARMED the pendulum is held still, so its estimate is x_bar = (x, 0, mean theta, 0), the mean a
 * running one over the first `window` samples, then an exponential average of time constant `window` ticks (the
 * observer starts from this at RUNNING; its model, unstable and unforced, does not run). */
void est_hold(est_t *e, float x, float theta, uint16_t window);
/* Finite difference of consecutive samples; also advances its history. */
void est_finite_difference(est_t *e, float x, float theta, float xhat[4]);
/* Only the history of the finite difference (when the observer's estimate is the one used). */
void est_fd_advance(est_t *e, float x, float theta);
/* Observer correction x_hat = x_bar + L (y - C x_bar - [0, d_bar]); with learn_bias also
 * d_hat = d_bar + L_d (same innovation), else d_hat = d_bar (held: e.g. while a hand holds the
 * pendulum, which the model cannot tell from a zero error). L is `gain` (8 floats, obs_l00's order:
 * kalman_start.h's time-varying start) or, when 0, the parameters' obs_l00 .. obs_l31; L_d is always obs_l4x. */
void est_observer_correct(est_t *e, const params_t *p, const float *gain, float x, float theta, float xhat[4],
                          uint8_t learn_bias);
/* Observer prediction x_bar = A x_hat + B u_eff, d_bar = d_hat, with u_eff = u_applied + f (u_prev - u_applied):
 * the drive held the previous tick's u for the fraction f of this tick that the step took before its output
 * (the step's computation delay; 0 where the output is immediate, as on the simulated board); then u_prev =
 * u_applied. */
void est_observer_predict(est_t *e, const params_t *p, const float xhat[4], float u_applied, float delay_fraction);
/* RUNNING: the prediction left for between ticks (est_observer_catch_up runs it), which keeps its 20 products out
 * of the step. */
void est_observer_defer(est_t *e, const float xhat[4], float u_applied);
/* The deferred prediction, if one is left (between ticks, or at the next step when nobody ran it). */
void est_observer_catch_up(est_t *e, const params_t *p, float delay_fraction);

#endif
