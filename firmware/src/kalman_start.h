/* kalman_start.h - the observer's time-varying start (issue 23, docs/protocol.md "Estimators").
 *
 * After a held start (held_start 1) the observer knows the cart to within its count and the pendulum to within
 * the held mean's spread, far better than the steady Kalman gain assumes. For the first kf_start_ticks ticks of
 * RUNNING the observer takes the Kalman filter's own gains L(k), from that start covariance P(0) through the
 * Riccati recursion of its model (obs_a, obs_b) with a force noise kf_force_std on u and the sensors' noise
 * (each encoder's quantisation, q^2 / 12, and kf_theta_noise_std^2 on theta); then the steady gain obs_l.
 *
 * The recursion is about 150 float multiply-adds (some 40 000 AVR cycles, more than twice the step's budget), so
 * the step does not run it: kfs_background(), called once after each core_tick (core_background: the main loop,
 * the simulated board), computes the gain of the next tick, and the step only picks it up. A gain not computed in
 * time (a platform that never calls core_background) leaves the step on the latest one, or on obs_l if none.
 */
#ifndef KALMAN_START_H
#define KALMAN_START_H

#include <stdint.h>

#include "params.h"

/* The start covariance of the rates: a pendulum and cart held still have none; kept positive for the recursion. */
#define KFS_STILL_VARIANCE 1e-12f

enum { KFS_OFF = 0, KFS_ARMED = 1, KFS_RUNNING = 2 };

typedef struct {
    float P[4][4];       /* the prediction's error covariance for gain `ready` (P(ready)) */
    float gain[2][8];    /* L(k) in slot k & 1, row-major 4 x 2: rows x, xdot, theta, thetadot; columns x, theta */
    uint16_t ready;      /* gains computed: L(0) .. L(ready - 1) */
    uint16_t used;       /* RUNNING ticks that took a gain from here */
    uint16_t held_ticks; /* ARMED: the held mean's sample count the step reports */
    uint16_t p0_ticks;   /* ... and the count P(0) and L(0) were made for */
    uint16_t late;       /* steps that found their gain not yet computed (saturating) */
    uint8_t phase;       /* KFS_OFF, KFS_ARMED, KFS_RUNNING */
} kfs_t;

/* Whether the parameters ask for the time-varying start: the observer, held_start and kf_start_ticks > 0. */
uint8_t kfs_enabled(const params_t *p);
/* The step, each tick: ARMED (held, held_ticks samples in the mean) or neither ARMED nor RUNNING (off). */
void kfs_armed(kfs_t *k, uint16_t held_ticks);
static inline void kfs_off(kfs_t *k) { k->phase = KFS_OFF; } /* inline: every tick of every state runs it */
/* The step, each RUNNING tick: the observer's gain for this tick (8 floats as above), or 0 for obs_l (the start
 * is over, was never prepared, or is not asked for). Off (the shipped design) costs the step one compare. */
const float *kfs_gain_slow(kfs_t *k, const params_t *p);
static inline const float *kfs_gain_for_step(kfs_t *k, const params_t *p) {
    return k->phase == KFS_OFF ? 0 : kfs_gain_slow(k, p);
}
/* Between ticks: at most one recursion step (P(0) and L(0) while ARMED; the next L while RUNNING). */
void kfs_background(kfs_t *k, const params_t *p);

#endif
