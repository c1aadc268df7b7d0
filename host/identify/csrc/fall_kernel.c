/* The fall fit's inner loop (host/identify/fit.py's _simulate_fall), compiled: the identification's least
 * squares simulates the fall a thousand times or more per fit, and in Python that loop was two thirds of a
 * commissioning run's time. The same operations in the same order as the Python reference, in double, with
 * the C library's sin and cos (what Python's math module calls) and no contraction into fused multiply-adds
 * (-ffp-contract=off), so the series is the Python one to the last bit; tests/test_identify.py checks it. */
#include <math.h>
#include <stddef.h>

void simulate_fall(double L, double zeta, double th0, double thd0, const double *xdd, size_t n, double g,
                   double tick_s, int substeps, double *out) {
    const double c_point = zeta * L * L;
    const double h = tick_s / substeps;
    const double hh = 0.5 * h, h6 = h / 6.0;
    const double mgl = 1.0 * g * L;
    const double ml = 1.0 * L;
    const double inertia = 0.0 + 1.0 * L * L;
    double th = th0, w = thd0;
    for (size_t k = 0; k < n; ++k) {
        out[k] = th;
        const double a = xdd[k];
        for (int s = 0; s < substeps; ++s) {
            const double b1 = (mgl * sin(th) - c_point * w - ml * cos(th) * a) / inertia;
            const double t1 = th + hh * w, w1 = w + hh * b1;
            const double b2 = (mgl * sin(t1) - c_point * w1 - ml * cos(t1) * a) / inertia;
            const double t2 = th + hh * w1, w2 = w + hh * b2;
            const double b3 = (mgl * sin(t2) - c_point * w2 - ml * cos(t2) * a) / inertia;
            const double t3 = th + h * w2, w3 = w + h * b3;
            const double b4 = (mgl * sin(t3) - c_point * w3 - ml * cos(t3) * a) / inertia;
            const double th_next = th + h6 * (w + 2.0 * w1 + 2.0 * w2 + w3);
            w = w + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4);
            th = th_next;
        }
        if (!(fabs(th) < 10.0)) { /* diverged (a bad trial parameter): hold it, the cost says the rest */
            th = copysign(10.0, th);
            w = 0.0;
        }
    }
}
