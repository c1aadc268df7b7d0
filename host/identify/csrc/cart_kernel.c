/* The actuator fit's inner loop (host/identify/fit.py's _simulate_cart_generic), compiled: the least squares
 * predicts every excitation's x twice per evaluation, and in Python (numpy over the windows) that was a third
 * of a commissioning run's time. One window at a time here, where the reference steps all windows side by
 * side as arrays: the windows are independent lanes, so the per-lane operations, in the same order, in double,
 * with no fused multiply-adds (-ffp-contract=off), give the reference's series to the last bit;
 * tests/test_identify.py checks it for both laws.
 *
 * law 0 (force): xdd = a dz(n) - (beta xdot + gamma sign(xdot)), dz the dead zone of half-width delta
 *   p = {a, beta, gamma, delta}   (fit._drive_force, fit._cart_friction)
 * law 1 (VFD):   xdd = clip((V n - xdot) / tau, +-amax), no clip when amax <= 0
 *   p = {V, tau, amax, unused}    (fit._vfd_cart_accel) */
#include <math.h>
#include <stddef.h>

static double sign(double v) { return v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : (v == 0.0 ? 0.0 : v)); }

static double accel(int law, const double *p, double n, double xdot) {
    if (law == 0) {
        const double dz = p[3] <= 0.0 ? n : (fabs(n) <= p[3] ? 0.0 : n - copysign(p[3], n));
        return p[0] * dz - (p[1] * xdot + p[2] * sign(xdot));
    }
    const double a = (p[0] * n - xdot) / p[1];
    if (p[2] > 0.0) { /* numpy's clip: NaN passes through */
        if (a < -p[2]) return -p[2];
        if (a > p[2]) return p[2];
    }
    return a;
}

void simulate_cart(int law, const double *p, const double *x, const double *v, const double *n, size_t count,
                   size_t window, double tick_s, int substeps, double *out) {
    const double h = tick_s / substeps;
    const double hh = 0.5 * h, h6 = h / 6.0;
    for (size_t start = 0; start < count; start += window) {
        double pos = x[start], vel = v[start];
        for (size_t idx = start; idx < start + window && idx < count; ++idx) {
            out[idx] = pos;
            const double u = n[idx];
            for (int s = 0; s < substeps; ++s) {
                const double k1p = vel, k1v = accel(law, p, u, vel);
                const double k2p = vel + hh * k1v, k2v = accel(law, p, u, vel + hh * k1v);
                const double k3p = vel + hh * k2v, k3v = accel(law, p, u, vel + hh * k2v);
                const double k4p = vel + h * k3v, k4v = accel(law, p, u, vel + h * k3v);
                pos = pos + h6 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p);
                vel = vel + h6 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            }
            if (!(fabs(pos) < 100.0 && fabs(vel) < 100.0)) { /* diverged (a bad trial parameter): hold it */
                pos = copysign(100.0, pos);
                vel = 0.0;
            }
        }
    }
}
