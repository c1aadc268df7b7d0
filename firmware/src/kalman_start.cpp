#include "kalman_start.h"

#include <stddef.h>
#include <string.h>

#include "estimator.h"

uint8_t kfs_enabled(const params_t *p) {
    return p->estimator == ESTIMATOR_OBSERVER && p->held_start && p->kf_start_ticks > 0u;
}

void kfs_armed(kfs_t *k, uint16_t held_ticks) {
    if (k->phase != KFS_ARMED) {
        k->phase = KFS_ARMED;
        k->ready = 0;
    }
    k->used = 0;
    k->held_ticks = held_ticks;
}

const float *kfs_gain_slow(kfs_t *k, const params_t *p) {
    if (k->phase == KFS_ARMED) k->phase = KFS_RUNNING; /* RUNNING's first tick: L(0) */
    if (k->phase != KFS_RUNNING || !kfs_enabled(p) || k->ready == 0u || k->used >= p->kf_start_ticks) return 0;
    if (k->ready <= k->used && k->late != 0xFFFFu) k->late++; /* L(used) not there yet: the latest, L(ready - 1) */
    k->used++;
    return k->gain[(k->ready - 1u) & 1u];
}

/* The sensors' noise variances: each encoder's quantisation q^2 / 12, and theta's own noise on it. */
static float cart_variance(const params_t *p) { return p->x_m_per_count * p->x_m_per_count * (1.0f / 12.0f); }
static float angle_variance(const params_t *p) {
    return p->kf_theta_noise_std * p->kf_theta_noise_std +
           p->theta_rad_per_count * p->theta_rad_per_count * (1.0f / 12.0f);
}

/* P(0) after a held start: the cart somewhere in its count (q^2 / 12), the rates still, theta the mean of
 * held_ticks samples of the angle's noise. */
static void start_covariance(kfs_t *k, const params_t *p) {
    memset(k->P, 0, sizeof k->P);
    const uint16_t n = k->held_ticks ? k->held_ticks : 1u;
    k->P[0][0] = cart_variance(p);
    k->P[1][1] = KFS_STILL_VARIANCE;
    k->P[2][2] = angle_variance(p) / (float)n;
    k->P[3][3] = KFS_STILL_VARIANCE;
}

/* L = P C' (C P C' + R)^-1 with C selecting x and theta: a 2 x 2 inverse. */
static void gain_from_covariance(const kfs_t *k, const params_t *p, float *L) {
    const float s00 = k->P[0][0] + cart_variance(p), s01 = k->P[0][2], s11 = k->P[2][2] + angle_variance(p);
    const float inv_det = 1.0f / (s00 * s11 - s01 * s01);
    const float i00 = s11 * inv_det, i01 = -s01 * inv_det, i11 = s00 * inv_det;
    for (uint8_t i = 0; i < 4; i++) {
        const float a = k->P[i][0], b = k->P[i][2];
        L[2 * i] = a * i00 + b * i01;
        L[2 * i + 1] = a * i01 + b * i11;
    }
}

/* P(k + 1) = A (P - L C P) A' + kf_force_std^2 B B' (symmetric: the upper triangle, mirrored). */
static void riccati_step(kfs_t *k, const params_t *p, const float *L) {
    float A[4][4], B[4], M[4][4], AM[4][4];
    /* 16 and 4 consecutive floats of params_t (estimator.cpp's static_asserts) */
    memcpy(A, (const uint8_t *)p + offsetof(params_t, obs_a00), sizeof A);
    memcpy(B, (const uint8_t *)p + offsetof(params_t, obs_b0), sizeof B);
    for (uint8_t i = 0; i < 4; i++) {
        for (uint8_t j = i; j < 4; j++) {
            M[i][j] = M[j][i] = k->P[i][j] - L[2 * i] * k->P[0][j] - L[2 * i + 1] * k->P[2][j];
        }
    }
    for (uint8_t i = 0; i < 4; i++) {
        for (uint8_t j = 0; j < 4; j++) {
            float s = 0.0f;
            for (uint8_t m = 0; m < 4; m++) {
                if (A[i][m] != 0.0f) s += A[i][m] * M[m][j]; /* A's x column is 0 below the diagonal */
            }
            AM[i][j] = s;
        }
    }
    const float f2 = p->kf_force_std * p->kf_force_std;
    for (uint8_t i = 0; i < 4; i++) {
        for (uint8_t j = i; j < 4; j++) {
            float s = f2 * B[i] * B[j];
            for (uint8_t m = 0; m < 4; m++) {
                if (A[j][m] != 0.0f) s += AM[i][m] * A[j][m];
            }
            k->P[i][j] = k->P[j][i] = s;
        }
    }
}

/* noinline: with link-time optimisation the recursion would be inlined into the sketch's loop, whose register
 * allocation it then shares with the inlined step (120-190 cycles slower on the AVR that way, tools/avr/step_breakdown.py). */
__attribute__((noinline)) void kfs_background(kfs_t *k, const params_t *p) {
    if (!kfs_enabled(p)) return;
    if (k->phase == KFS_ARMED) {
        if (k->ready == 0u || k->p0_ticks != k->held_ticks) {
            k->p0_ticks = k->held_ticks;
            start_covariance(k, p);
            gain_from_covariance(k, p, k->gain[0]);
            k->ready = 1;
        }
    } else if (k->phase == KFS_RUNNING && k->ready < p->kf_start_ticks && k->ready <= k->used) {
        riccati_step(k, p, k->gain[(k->ready - 1u) & 1u]);
        gain_from_covariance(k, p, k->gain[k->ready & 1u]);
        k->ready++;
    }
}
