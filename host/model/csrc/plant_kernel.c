/* The simulated board's hot loop (host/sim_plant.py's Plant.step for a force drive with the pendulum free):
 * `substeps` RK4 steps of the cart-pendulum and the end stops after each, per 10 ms tick. The same operations
 * in the same order as Plant._rk4_force and Plant._end_stops in Python, in double, with the C library's sin
 * and cos (what Python's math module calls) and no fused multiply-adds (-ffp-contract=off), so the state is
 * the Python one to the last bit; tests/test_sim_plant.py checks it against the generic RK4. */
#include <math.h>

/* p: M, m, l, I, g, c (pivot friction), b (viscous), coulomb; s: x, xdot, theta, thetadot (in and out);
 * impacts: |xdot| each time the cart ran into an end stop (at most `substeps`); returns how many. */
int plant_steps_force(const double *p, double *s, double h, int substeps, double force, double x_max,
                      double theta_max, double *impacts) {
    const double M = p[0], m = p[1], l = p[2], I = p[3], g = p[4], cv = p[5], b = p[6], coulomb = p[7];
    const double a11 = M + m;
    const double ml = m * l;
    const double a22 = I + ml * l;
    const double mg = m * g;
    const double hh = 0.5 * h, h6 = h / 6.0;
    int n_impacts = 0;
#define ACC(XD, TH, THD, XDD, THDD)                                                \
    do {                                                                           \
        const double fr = (XD) == 0.0 ? 0.0 : b * (XD) + ((XD) > 0.0 ? coulomb : -coulomb); \
        const double sn = sin(TH), co = cos(TH);                                   \
        const double a12 = ml * co;                                                \
        const double r1 = (force - fr) + ml * sn * (THD) * (THD);                  \
        const double r2 = mg * l * sn - cv * (THD);                                \
        const double det = a11 * a22 - a12 * a12;                                  \
        XDD = (r1 * a22 - a12 * r2) / det;                                         \
        THDD = (a11 * r2 - a12 * r1) / det;                                        \
    } while (0)
    for (int k = 0; k < substeps; ++k) {
        const double x0 = s[0], v0 = s[1], t0 = s[2], w0 = s[3];
        double a1, b1, a2, b2, a3, b3, a4, b4;
        ACC(v0, t0, w0, a1, b1);
        const double v1 = v0 + hh * a1, t1 = t0 + hh * w0, w1 = w0 + hh * b1;
        ACC(v1, t1, w1, a2, b2);
        const double v2 = v0 + hh * a2, t2 = t0 + hh * w1, w2 = w0 + hh * b2;
        ACC(v2, t2, w2, a3, b3);
        const double v3 = v0 + h * a3, t3 = t0 + h * w2, w3 = w0 + h * b3;
        ACC(v3, t3, w3, a4, b4);
        s[0] = x0 + h6 * (v0 + 2.0 * v1 + 2.0 * v2 + v3);
        s[1] = v0 + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
        s[2] = t0 + h6 * (w0 + 2.0 * w1 + 2.0 * w2 + w3);
        s[3] = w0 + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4);
        if (fabs(s[0]) >= x_max) {
            s[0] = copysign(x_max, s[0]);
            if (s[1] * s[0] > 0) {
                impacts[n_impacts++] = fabs(s[1]);
                s[1] = 0.0;
            }
        }
        if (fabs(s[2]) >= theta_max) {
            s[2] = copysign(theta_max, s[2]);
            if (s[3] * s[2] > 0) s[3] = 0.0;
        }
    }
#undef ACC
    return n_impacts;
}
