/* estimator.h - state estimate (x, xdot, theta, thetadot) and the control law u = -K x_hat.
 * Forms are documented in docs/protocol.md ("Estimators"). */
#ifndef ESTIMATOR_H
#define ESTIMATOR_H

#include <stdint.h>

#include "params.h"

typedef struct {
    float xbar[4];          /* observer prediction for this tick */
    float prev_x, prev_theta;
    uint8_t primed;         /* a previous sample exists for the finite difference */
} est_t;

void est_init(est_t *e);
/* Observer restarts from (x, 0, theta, 0); the finite difference keeps its history. */
void est_restart_observer(est_t *e, float x, float theta);
/* Finite difference of consecutive samples; also advances its history. */
void est_finite_difference(est_t *e, float x, float theta, float xhat[4]);
/* Observer correction x_hat = x_bar + L (y - C x_bar). */
void est_observer_correct(const est_t *e, const params_t *p, float x, float theta, float xhat[4]);
/* Observer prediction x_bar = A x_hat + B u_applied. */
void est_observer_predict(est_t *e, const params_t *p, const float xhat[4], float u_applied);

float ctl_law(const params_t *p, const float xhat[4]);

#endif
