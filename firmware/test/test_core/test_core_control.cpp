/* Control law and estimators in RUNNING, against values computed by hand / in double here. */
#include "core_rig.h"

using namespace rig;
using tu::bytes;

static const double T = 0.01;
static const double RPC = 0.0046927; /* theta_rad_per_count set by hand_params */
static const double MPC = 5e-5;      /* x_m_per_count */
static const double K[4] = {-10, -2, -100, -5};

static double theta_of(int code) { return (code - 152.5) * RPC; }

/* exact DAC code before rounding */
static double code_exact(double u, double fs = 30.0) { return fabs(u) / fs * 4095.0; }

/* The force the DAC code delivers (dac_word.h): sign(u) * round(|u| / fs * 4095) * fs / 4095.
 * The core reports this as u and feeds it to the observer. */
static double applied(double u, double fs = 30.0) {
    const double code = floor(code_exact(u, fs) + 0.5);
    return (u > 0 ? 1.0 : -1.0) * code * fs / 4095.0;
}

static void expect_code(const Rig &r, double u, const char *what, double fs = 30.0) {
    double c = code_exact(u, fs);
    EXPECT_LE(fabs(r.out.dac_code - c), 1.0) << what << ": code " << r.out.dac_code << " exact " << c;
    if (fabs(c - floor(c) - 0.5) > 0.01) { /* round to nearest */
        EXPECT_EQ(r.out.dac_code, (uint16_t)floor(c + 0.5)) << what;
    }
    EXPECT_EQ(r.out.dac_word, 0x3000 | r.out.dac_code) << what;
}

class Control : public Core {};

TEST_F(Control, FiniteDifferenceHandComputed) {
    hand_params(0);
    r.set_code(153);
    r.tick();
    run();
    r.tick(); /* steady: both velocities 0 */
    EXPECT_NEAR(r.snap.xdot, 0.0, 1e-6);
    EXPECT_NEAR(r.snap.thetadot, 0.0, 1e-6);
    /* u = -K x at theta = +0.5 count: 100 * 0.00234635 = 0.234635 N */
    EXPECT_NEAR(r.snap.u, applied(0.234635), 1e-4);
    EXPECT_EQ(r.out.dac_code, 32); /* 0.234635 / 30 * 4095 = 32.03 */
    EXPECT_EQ(r.out.direction, 1);
    EXPECT_EQ(r.out.drive_enable, 1);

    /* step 1: cart +40 counts, code 153 -> 155
     * x = 0.002, xdot = 0.2, theta = 0.01173175, thetadot = (0.01173175 - 0.00234635) / 0.01 = 0.93854
     * u = 10*0.002 + 2*0.2 + 100*0.01173175 + 5*0.93854 = 6.285875 N -> code 858.02 */
    r.move(40);
    r.set_code(155);
    r.tick();
    EXPECT_NEAR(r.snap.x, 0.002, 1e-6);
    EXPECT_NEAR(r.snap.xdot, 0.2, 1e-4);
    EXPECT_NEAR(r.snap.theta, 0.01173175, 1e-6);
    EXPECT_NEAR(r.snap.thetadot, 0.93854, 1e-4);
    EXPECT_NEAR(r.snap.u, applied(6.285875), 1e-3);
    EXPECT_EQ(r.out.dac_code, 858);
    EXPECT_EQ(r.out.dac_word, 0x3000 | 858);
    EXPECT_EQ(r.out.direction, 1);
    EXPECT_EQ(r.out.drive_enable, 1);
    EXPECT_EQ(r.snap.quad_count, 40);

    /* step 2: cart -100 counts (to -60), code 150
     * x = -0.003, xdot = -0.5, theta = -0.01173175, thetadot = -2.34635
     * u = -0.03 - 1.0 - 1.173175 - 11.73175 = -13.934925 N -> code 1902.12, direction 0 */
    r.move(-100);
    r.set_code(150);
    r.tick();
    EXPECT_NEAR(r.snap.x, -0.003, 1e-6);
    EXPECT_NEAR(r.snap.xdot, -0.5, 1e-4);
    EXPECT_NEAR(r.snap.thetadot, -2.34635, 1e-4);
    EXPECT_NEAR(r.snap.u, applied(-13.934925), 1e-3);
    EXPECT_EQ(r.out.dac_code, 1902);
    EXPECT_EQ(r.out.direction, 0);

    /* step 3: saturation at u_max = 20 (LIVE): cart +200 (to 140), code 160
     * x = 0.007, xdot = 1.0, theta = 0.03519525, thetadot = 4.6927
     * u = 0.07 + 2 + 3.519525 + 23.4635 = 29.053 -> 20 N -> code 2730 */
    r.set_f(PID_u_max, 20.0f);
    r.move(200);
    r.set_code(160);
    r.tick();
    EXPECT_NEAR(r.snap.u, applied(20.0), 1e-5);
    EXPECT_EQ(r.out.dac_code, 2730);
    EXPECT_EQ(r.out.direction, 1);
}

/* u_comp (issue 20): the drive gets u_comp's code (round(1 N / 30 N * 4095) = 137) more than u's own code, ramped in
 * as 8 x the net code below 137 / 8 = 17; telemetry's u (and the observer) get the net force, u's own code. The same
 * hand-computed u as FiniteDifferenceHandComputed. */
TEST_F(Control, FrictionCompensationAddsToTheCommand) {
    hand_params(0);
    r.set_f(PID_u_comp, 1.0f);
    r.set_code(153);
    r.tick();
    run();
    r.tick();
    /* u = 0.234635 N: code 32 >= 17, + 137 = 169 */
    EXPECT_EQ(r.out.dac_code, 169);
    EXPECT_NEAR(r.snap.u, applied(0.234635), 1e-4);
    r.set_f(PID_u_comp, 4.0f);
    r.tick();
    /* u_comp 4 N: code 546, ramp 68; 32 < 68: + 8 x 32 = 256 -> 288 */
    EXPECT_EQ(r.out.dac_code, 288);
    EXPECT_NEAR(r.snap.u, applied(0.234635), 1e-4);
    r.set_f(PID_u_comp, 1.0f);
    r.move(40);
    r.set_code(155);
    r.tick();
    /* u = 6.285875 N: 858 + 137 = 995 */
    EXPECT_EQ(r.out.dac_code, 995);
    EXPECT_NEAR(r.snap.u, applied(6.285875), 1e-3);
    EXPECT_EQ(r.out.direction, 1);
    r.move(-100);
    r.set_code(150);
    r.tick();
    /* u = -13.934925 N: 1902 + 137 = 2039, direction 0 */
    EXPECT_EQ(r.out.dac_code, 2039);
    EXPECT_NEAR(r.snap.u, applied(-13.934925), 1e-3);
    EXPECT_EQ(r.out.direction, 0);
    /* saturated at u_max 20 N (code 2730): the code stays u_max's, the net force is 2730 - 137 codes */
    r.set_f(PID_u_max, 20.0f);
    r.move(200);
    r.set_code(160);
    r.tick();
    EXPECT_EQ(r.out.dac_code, 2730);
    EXPECT_NEAR(r.snap.u, (2730 - 137) * 30.0 / 4095.0, 1e-4);
}

TEST_F(Control, FiniteDifferenceWithAllSignsInverted) {
    hand_params(0);
    r.ack(MSG_SET_PARAM,
          cat({Rig::pair_u(PID_x_invert, 1), Rig::pair_u(PID_theta_invert, 1), Rig::pair_u(PID_dir_invert, 1)}));
    r.ack(MSG_ZERO_CART); /* a new cart sign unreferences the cart */
    r.set_code(153);
    r.tick();
    run();
    r.tick();
    r.move(40);
    r.set_code(155);
    r.tick();
    /* every state component flips: u = -6.285875, code 858, direction from u < 0 is 0, inverted 1 */
    EXPECT_NEAR(r.snap.x, -0.002, 1e-6);
    EXPECT_NEAR(r.snap.xdot, -0.2, 1e-4);
    EXPECT_NEAR(r.snap.theta, -0.01173175, 1e-6);
    EXPECT_NEAR(r.snap.thetadot, -0.93854, 1e-4);
    EXPECT_NEAR(r.snap.u, applied(-6.285875), 1e-3);
    EXPECT_EQ(r.out.dac_code, 858);
    EXPECT_EQ(r.out.direction, 1);
}

TEST_F(Control, DeadBandInRunning) {
    hand_params(0);
    r.set_f(PID_u_deadband, 7.0f); /* LIVE */
    r.set_code(153);
    r.tick();
    run();
    r.tick();
    r.move(40);
    r.set_code(155);
    r.tick(); /* |u| = 6.29 < 7 */
    EXPECT_EQ(r.out.dac_code, 0);
    r.move(-100);
    r.set_code(150);
    r.tick(); /* |u| = 13.93 */
    EXPECT_EQ(r.out.dac_code, 1902);
}

TEST_F(Control, GainChangeWhileRunningTakesEffectNextTick) {
    hand_params(0);
    r.set_code(155);
    r.tick();
    run();
    r.tick(); /* steady at theta = 0.01173175: u = 1.173175 */
    EXPECT_NEAR(r.snap.u, applied(1.173175), 1e-4);
    r.ack(MSG_SET_PARAM, cat({Rig::pair_f(PID_k_theta, -200.0f), Rig::pair_f(PID_k_x, -1.0f)}));
    r.tick();
    EXPECT_NEAR(r.snap.u, applied(2.34635), 1e-4);
}

/* The documented current-estimator form, in double:
 *   x_hat_k = x_bar_k + L (y_k - C x_bar_k);  u_k = sat(-K x_hat_k);  x_bar_k+1 = A x_hat_k + B u_k
 * where the u_k fed to the prediction is the force the DAC code delivers (see applied()).
 * with x_bar = (x, 0, theta, 0) on the tick ARMED -> RUNNING. */
struct Obs {
    double A[4][4], B[4], L[4][2];
    double delay = 0; /* the fraction of the tick the drive held the previous u (the step's measured time / T) */
    double u_prev = 0;
    double Ld[2]; /* the angle-zero error's row (obs_l40, obs_l41); d_bar starts at 0 */
    double xbar[4], dbar;
    double xhat[4], u, u_cmd;
    /* The matrices as the board holds them: rounded to float. */
    void load(const double a[4][4], const double b[4], const double l[4][2]) {
        for (int i = 0; i < 4; i++) {
            for (int j = 0; j < 4; j++) A[i][j] = (float)a[i][j];
            B[i] = (float)b[i];
            for (int j = 0; j < 2; j++) L[i][j] = (float)l[i][j];
        }
        Ld[0] = Ld[1] = 0;
    }
    double umax = 30;
    int saturated_ticks = 0;
    void start(double x, double th) {
        xbar[0] = x;
        xbar[1] = 0;
        xbar[2] = th;
        xbar[3] = 0;
        dbar = 0;
        u_prev = 0;
    }
    void step(double x, double th) {
        double e0 = x - xbar[0], e1 = th - xbar[2] - dbar;
        for (int i = 0; i < 4; i++) xhat[i] = xbar[i] + L[i][0] * e0 + L[i][1] * e1;
        dbar += Ld[0] * e0 + Ld[1] * e1; /* d_hat, and the next d_bar (d' = d) */
        u = 0;
        for (int i = 0; i < 4; i++) u -= K[i] * xhat[i];
        if (fabs(u) > umax) {
            u = u > 0 ? umax : -umax;
            saturated_ticks++;
        }
        u_cmd = u;
        u = applied(u_cmd); /* the force the DAC code delivers is what the prediction uses */
        for (int i = 0; i < 4; i++) {
            xbar[i] = B[i] * (u + delay * (u_prev - u));
            for (int j = 0; j < 4; j++) xbar[i] += A[i][j] * xhat[j];
        }
        u_prev = u;
    }
};

/* An observer model and gain by hand (no physics: every entry exercised), shared by the ARMED-observer tests. */
static const double HAND_A[4][4] = {
    {1, 0.01, 0.001, 0}, {0.02, 0.95, 0.1, 0.003}, {0, 0, 1.001, 0.01}, {0.05, -0.01, 0.3, 0.99}};
static const double HAND_B[4] = {0.0001, 0.02, -0.0002, -0.04};
static const double HAND_L[4][2] = {{0.5, 0.01}, {3.0, -0.2}, {0.02, 0.6}, {-0.5, 4.0}};

/* The board's estimate and u after a tick against the reference observer's. */
static void expect_estimate(Rig &r, const Obs &o, size_t k) {
    const float got[4] = {r.snap.x, r.snap.xdot, r.snap.theta, r.snap.thetadot};
    for (int i = 0; i < 4; i++)
        EXPECT_NEAR(got[i], o.xhat[i], 1e-5 + 1e-4 * fabs(o.xhat[i])) << "tick " << k << " state " << i;
    EXPECT_NEAR(r.snap.u, o.u, 1e-4 + 1e-4 * fabs(o.u)) << "tick " << k;
}

static void set_observer(Core *c, Rig &r, const Obs &o) {
    bytes a, b;
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) {
            bytes p = Rig::pair_f((uint8_t)(PID_obs_a00 + 4 * i + j), (float)o.A[i][j]);
            (i < 2 ? a : b).insert((i < 2 ? a : b).end(), p.begin(), p.end());
        }
    r.ack(MSG_SET_PARAM, a); /* 8 pairs */
    r.ack(MSG_SET_PARAM, b);
    bytes bl;
    for (int i = 0; i < 4; i++) {
        bytes p = Rig::pair_f((uint8_t)(PID_obs_b0 + i), (float)o.B[i]);
        bl.insert(bl.end(), p.begin(), p.end());
    }
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 2; j++) {
            bytes p = Rig::pair_f((uint8_t)(PID_obs_l00 + 2 * i + j), (float)o.L[i][j]);
            bl.insert(bl.end(), p.begin(), p.end());
        }
    ASSERT_EQ(bl.size(), 60u);
    r.ack(MSG_SET_PARAM, bl); /* 12 pairs */
    bytes ld = Rig::pair_f(PID_obs_l40, (float)o.Ld[0]);
    const bytes ld1 = Rig::pair_f(PID_obs_l41, (float)o.Ld[1]);
    ld.insert(ld.end(), ld1.begin(), ld1.end());
    r.ack(MSG_SET_PARAM, ld);
    (void)c;
}

static void run_observer_sequence(Rig &r, Obs &o) {
    /* (count, code) per tick; the first is the ARMED -> RUNNING tick */
    const int meas[][2] = {{0, 153}, {40, 155}, {100, 154}, {60, 150}, {60, 150}, {-20, 149}};
    int count = 0;
    for (size_t k = 0; k < sizeof meas / sizeof meas[0]; k++) {
        r.move(meas[k][0] - count);
        count = meas[k][0];
        r.set_code((uint8_t)meas[k][1]);
        double x = count * MPC, th = theta_of(meas[k][1]);
        if (k == 0) {
            r.ack(MSG_ARM);
            o.start(x, th);
        }
        r.tick();
        o.step(x, th);
        ASSERT_EQ(r.state(), STATE_RUNNING) << "tick " << k;
        expect_estimate(r, o, k);
        expect_code(r, o.u_cmd, "observer");
        EXPECT_EQ(r.out.direction, o.u > 0 ? 1 : 0) << "tick " << k;
    }
}

TEST_F(Control, ObserverHandMatricesOneStepAtATime) {
    hand_params(1);
    Obs o;
    o.load(HAND_A, HAND_B, HAND_L);
    o.Ld[0] = 0.03; /* the angle-zero error's row: d learnt from both innovations while RUNNING */
    o.Ld[1] = 0.08;
    set_observer(this, r, o);
    r.set_code(153);
    r.tick();
    run_observer_sequence(r, o);
}

TEST_F(Control, ObserverHandSecondTickByHand) {
    /* A = I, B = 0, L = diag-like: one correction step written out by hand.
     * Tick 0 (transition): x_bar = (0, 0, 0.00234635, 0), x_hat = x_bar, u = 100*0.00234635 = 0.234635,
     *   x_bar1 = A x_hat + B u = x_hat.
     * Tick 1: y = (0.002, 0.01173175); innovation e = (0.002, 0.0093854)
     *   L = [[0.5,0],[10,0],[0,0.5],[0,20]] -> x_hat = (0.001, 0.02, 0.00703905, 0.187708)
     *   u = 10*0.001 + 2*0.02 + 100*0.00703905 + 5*0.187708 = 0.01 + 0.04 + 0.703905 + 0.93854 = 1.692445 */
    hand_params(1);
    Obs o{};
    o.umax = 30;
    for (int i = 0; i < 4; i++) o.A[i][i] = 1;
    o.L[0][0] = 0.5;
    o.L[1][0] = 10;
    o.L[2][1] = 0.5;
    o.L[3][1] = 20;
    set_observer(this, r, o);
    r.set_code(153);
    r.tick();
    r.ack(MSG_ARM);
    r.tick();
    ASSERT_EQ(r.state(), STATE_RUNNING);
    EXPECT_NEAR(r.snap.x, 0.0, 1e-9);
    EXPECT_NEAR(r.snap.xdot, 0.0, 1e-9);
    EXPECT_NEAR(r.snap.theta, 0.00234635, 1e-7);
    EXPECT_NEAR(r.snap.thetadot, 0.0, 1e-9);
    EXPECT_NEAR(r.snap.u, applied(0.234635), 1e-5);
    r.move(40);
    r.set_code(155);
    r.tick();
    EXPECT_NEAR(r.snap.x, 0.001, 1e-7);
    EXPECT_NEAR(r.snap.xdot, 0.02, 1e-6);
    EXPECT_NEAR(r.snap.theta, 0.00703905, 1e-7);
    EXPECT_NEAR(r.snap.thetadot, 0.187708, 1e-5);
    EXPECT_NEAR(r.snap.u, applied(1.692445), 1e-4);
    EXPECT_EQ(r.out.dac_code, 231); /* 1.692445 / 30 * 4095 = 231.02 */
}

TEST_F(Control, ObserverWithTheTableDefaultMatrices) {
    /* the shipped observer (A, B, L from param_table.def, parsed here), hand gains */
    hand_params(1);
    std::vector<tu::def_row> rows = tu::load_def();
    Obs o;
    auto val = [&](int id) {
        for (const auto &d : rows)
            if (d.id == id) return (double)d.def;
        ADD_FAILURE() << "no id " << id;
        return 0.0;
    };
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) o.A[i][j] = val(PID_obs_a00 + 4 * i + j);
    for (int i = 0; i < 4; i++) o.B[i] = val(PID_obs_b0 + i);
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 2; j++) o.L[i][j] = val(PID_obs_l00 + 2 * i + j);
    o.Ld[0] = val(PID_obs_l40);
    o.Ld[1] = val(PID_obs_l41);
    r.set_code(153);
    r.tick();
    run_observer_sequence(r, o);
}

TEST_F(Control, ObserverSaturatedUFedBack) {
    hand_params(1);
    r.set_f(PID_u_max, 0.5f);
    /* the sequence moves the cart at up to 0.5 m/s: with 0.5 N on 6.2 kg no braking stop could end inside the
     * soft limit (CART_LIMIT, predictive); a 0.1 kg cart brakes at 3.84 m/s^2 again */
    r.set_f(PID_cart_mass, 0.1f);
    Obs o{};
    o.umax = 0.5;
    const double A[4][4] = {{1, 0.01, 0, 0}, {0, 1, 0.05, 0}, {0, 0, 1, 0.01}, {0, 0, 0.2, 1}};
    const double B[4] = {0.001, 0.1, -0.001, -0.2};
    const double L[4][2] = {{0.3, 0}, {1, 0}, {0, 0.4}, {0, 2}};
    o.load(A, B, L);
    set_observer(this, r, o);
    r.set_code(153);
    r.tick();
    run_observer_sequence(r, o);
    EXPECT_GE(o.saturated_ticks, 2) << "the sequence must exercise saturation";
}

/* A start with capture_ticks 4 replayed from (count, code) pairs: ARMED on the first, three ARMED ticks, each
 * followed by armed(k, x, theta, o) (the reference observer's ARMED tick), then RUNNING, each RUNNING tick j checked
 * against the reference observer after gain(j, o) has set its L. */
template <typename Armed, typename Gain>
static void replay_start(Rig &r, Obs &o, const int (*meas)[2], size_t n, Armed armed, Gain gain) {
    r.set_code(153);
    r.tick();
    int count = 0;
    for (size_t k = 0; k < n; k++) {
        r.move(meas[k][0] - count);
        count = meas[k][0];
        r.set_code((uint8_t)meas[k][1]);
        const double x = count * MPC, th = theta_of(meas[k][1]);
        if (k == 0) {
            r.ack(MSG_ARM);
            o.start(x, th);
        }
        r.tick();
        if (k < 3) {
            ASSERT_EQ(r.state(), STATE_ARMED) << "tick " << k;
            armed(k, x, th, o);
            continue;
        }
        gain(k - 3, o);
        o.step(x, th);
        ASSERT_EQ(r.state(), STATE_RUNNING) << "tick " << k;
        expect_estimate(r, o, k);
    }
}

/* held_start's ARMED ticks as the reference sees them: x_bar = (x, 0, mean of the ARMED angles, 0). */
static auto held_mean() {
    return [sum = 0.0](size_t k, double x, double th, Obs &o) mutable {
        sum += th;
        const double held[4] = {x, 0, sum / (double)(k + 1), 0};
        memcpy(o.xbar, held, sizeof held);
    };
}

static void no_gain_change(size_t, Obs &) {}

TEST_F(Control, ObserverRunsWhileArmedWithTheZeroErrorHeld) {
    /* capture_ticks 4: three ARMED ticks (drive off, u = 0 predicted, d held) before RUNNING, whose
     * first estimate continues that run instead of restarting from one sample. */
    hand_params(1);
    r.set_u(PID_capture_ticks, 4);
    Obs o;
    o.load(HAND_A, HAND_B, HAND_L);
    o.Ld[0] = 0.03;
    o.Ld[1] = 0.08;
    set_observer(this, r, o);
    const int meas[][2] = {{0, 153}, {10, 154}, {30, 154}, {20, 155}, {60, 154}, {80, 153}};
    auto armed = [&](size_t k, double x, double th, Obs &ref) {
        EXPECT_EQ(r.out.drive_enable, 0) << "tick " << k;
        /* the reference observer, ARMED: u = 0 applied, d held */
        const double e0 = x - ref.xbar[0], e1 = th - ref.xbar[2] - ref.dbar;
        double xh[4];
        for (int i = 0; i < 4; i++) xh[i] = ref.xbar[i] + ref.L[i][0] * e0 + ref.L[i][1] * e1;
        for (int i = 0; i < 4; i++) {
            ref.xbar[i] = 0;
            for (int j = 0; j < 4; j++) ref.xbar[i] += ref.A[i][j] * xh[j];
        }
    };
    replay_start(r, o, meas, sizeof meas / sizeof meas[0], armed, no_gain_change);
}

TEST_F(Control, HeldStartTakesTheArmedPendulumAsHeldAndStartsFromItsMean) {
    /* held_start 1, capture_ticks 4: three ARMED ticks in which the model does not run; RUNNING's first
     * correction starts from x_bar = (x of the last ARMED tick, 0, mean of the ARMED angles, 0), d = 0. */
    hand_params(1);
    r.set_u(PID_capture_ticks, 4);
    r.set_u(PID_held_start, 1);
    Obs o;
    o.load(HAND_A, HAND_B, HAND_L);
    set_observer(this, r, o);
    const int meas[][2] = {{0, 153}, {0, 154}, {0, 155}, {20, 155}, {60, 154}};
    replay_start(r, o, meas, sizeof meas / sizeof meas[0], held_mean(), no_gain_change);
}

TEST_F(Control, ObserverPredictionBlendsThePreviousUOverTheMeasuredStepTime) {
    /* The drive holds the previous tick's output while the step computes: with the platform's last_step_us 1000
     * (a tenth of the tick) the prediction takes u_eff = u + 0.1 (u_prev - u), u_prev 0 on RUNNING's first tick
     * (the drive was off). The held start's replay, the reference observer told the same fraction. */
    hand_params(1);
    r.set_u(PID_capture_ticks, 4);
    r.set_u(PID_held_start, 1);
    r.in.last_step_us = 1000;
    Obs o;
    o.load(HAND_A, HAND_B, HAND_L);
    o.delay = 0.1;
    set_observer(this, r, o);
    const int meas[][2] = {{0, 153}, {0, 154}, {0, 155}, {20, 155}, {60, 154}, {110, 153}, {150, 152}};
    replay_start(r, o, meas, sizeof meas / sizeof meas[0], held_mean(), no_gain_change);
}

TEST_F(Control, HeldStartCapturesOnTheHeldMeanNotOneSample) {
    /* A noisy angle: codes 160, 145, 160, ... read +-0.0352 rad, each outside capture_window 0.03, their mean
     * inside. Without held_start the capture never comes; with it the capture tests the held mean through the
     * previous tick (the first ARMED tick, before there is a mean, the sample): by hand, the means after ticks
     * 0, 1, 2, 3 are 0.0352, 0, 0.0117, 0, so ticks 2-5 count and RUNNING comes on tick 5 (capture_ticks 4). */
    for (int held = 0; held <= 1; held++) {
        hand_params(1);
        r.set_f(PID_capture_window, 0.03f);
        r.set_u(PID_capture_ticks, 4);
        r.set_u(PID_held_start, (uint32_t)held);
        r.set_code(160);
        r.tick();
        r.ack(MSG_ARM);
        int running_at = -1;
        for (int k = 0; k < 12 && running_at < 0; k++) {
            r.set_code(k % 2 ? 145 : 160);
            r.tick();
            if (r.state() == STATE_RUNNING)
                running_at = k;
            else
                ASSERT_EQ(r.state(), STATE_ARMED) << "held_start " << held << " tick " << k;
        }
        EXPECT_EQ(running_at, held ? 5 : -1) << "held_start " << held;
        r.ack(MSG_DISARM);
        r.tick(200);
    }
}

TEST_F(Control, TimeVaryingStartTakesTheKalmanGainsOfTheHeldStartThenTheSteadyOne) {
    /* held_start 1, capture_ticks 4 (three ARMED ticks: the held mean of 3 samples), kf_start_ticks 3: RUNNING's
     * ticks 0-2 take L(k) of the Riccati recursion from P(0) = diag(q^2/12, 1e-12, r_theta/3, 1e-12), tick 3 on
     * the steady obs_l. By hand, L(0): P(0) is diagonal, so only x from x (P00 / (P00 + q^2/12) = 1/2) and theta
     * from theta ((r/3) / (r/3 + r) = 1/4); L(1), L(2) from a double-precision recursion written here. */
    hand_params(1);
    r.set_u(PID_capture_ticks, 4);
    r.set_u(PID_held_start, 1);
    r.set_u(PID_kf_start_ticks, 3);
    const double sigma = 0.01, force = 2.0;
    r.set_f(PID_kf_theta_noise_std, (float)sigma);
    r.set_f(PID_kf_force_std, (float)force);
    Obs o;
    const double A[4][4] = {{1, 0.01, 0.001, 0}, {0, 0.95, 0.1, 0.003}, {0, 0, 1.001, 0.01}, {0, -0.01, 0.3, 0.99}};
    const double B[4] = {0.0001, 0.02, -0.0002, -0.04};
    const double Lss[4][2] = {{0.5, 0.01}, {3.0, -0.2}, {0.02, 0.6}, {-0.5, 4.0}};
    o.load(A, B, Lss);
    set_observer(this, r, o);
    const double rx = MPC * MPC / 12.0, rt = sigma * sigma + RPC * RPC / 12.0;
    double P[4][4] = {{rx, 0, 0, 0}, {0, 1e-12, 0, 0}, {0, 0, rt / 3.0, 0}, {0, 0, 0, 1e-12}};
    double Lk[3][4][2];
    for (int k = 0; k < 3; k++) {
        const double s00 = P[0][0] + rx, s01 = P[0][2], s11 = P[2][2] + rt, det = s00 * s11 - s01 * s01;
        for (int i = 0; i < 4; i++) {
            Lk[k][i][0] = (P[i][0] * s11 - P[i][2] * s01) / det;
            Lk[k][i][1] = (P[i][2] * s00 - P[i][0] * s01) / det;
        }
        double M[4][4], N[4][4];
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) M[i][j] = P[i][j] - Lk[k][i][0] * P[0][j] - Lk[k][i][1] * P[2][j];
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) {
                N[i][j] = 0;
                for (int m = 0; m < 4; m++) N[i][j] += o.A[i][m] * M[m][j];
            }
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) {
                P[i][j] = force * force * o.B[i] * o.B[j];
                for (int m = 0; m < 4; m++) P[i][j] += N[i][m] * o.A[j][m];
            }
    }
    EXPECT_NEAR(Lk[0][0][0], 0.5, 1e-12);
    EXPECT_NEAR(Lk[0][2][1], 0.25, 1e-12);
    EXPECT_NE(Lk[2][1][0], 0.0); /* the recursion has moved on: xdot now learns from x */
    const int meas[][2] = {{0, 153}, {0, 154}, {0, 155}, {20, 155}, {60, 154}, {110, 153}, {150, 153}, {200, 152}};
    replay_start(r, o, meas, sizeof meas / sizeof meas[0], held_mean(), [&](size_t j, Obs &ref) {
        for (int i = 0; i < 4; i++)
            for (int c = 0; c < 2; c++) ref.L[i][c] = j < 3 ? Lk[j][i][c] : (float)Lss[i][c];
    });
}

TEST_F(Control, TimeVaryingStartWithoutTheWorkBetweenTicksRunsTheSteadyGain) {
    /* A platform that never calls core_background: no gain is ever computed, so the step keeps obs_l (the held
     * start's own behaviour, HeldStartTakesTheArmedPendulumAsHeldAndStartsFromItsMean). */
    hand_params(1);
    r.set_u(PID_capture_ticks, 2);
    r.set_u(PID_held_start, 1);
    r.set_u(PID_kf_start_ticks, 100);
    Obs o;
    const double A[4][4] = {{1, 0.01, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0.01}, {0, 0, 0.2, 1}};
    const double B[4] = {0.0001, 0.02, -0.0002, -0.04};
    const double L[4][2] = {{0.5, 0.01}, {3.0, -0.2}, {0.02, 0.6}, {-0.5, 4.0}};
    o.load(A, B, L);
    set_observer(this, r, o);
    r.set_code(153);
    core_tick(&r.in, &r.out);
    r.ack(MSG_ARM);
    o.start(0, theta_of(153));
    for (int k = 0; k < 4; k++) {
        r.set_code(154);
        core_tick(&r.in, &r.out);
        core_get_snapshot(&r.snap);
        if (r.snap.state == STATE_ARMED) {
            const double held[4] = {0, 0, theta_of(154), 0};
            memcpy(o.xbar, held, sizeof held);
            continue;
        }
        ASSERT_EQ(r.snap.state, STATE_RUNNING);
        o.step(0, theta_of(154));
        EXPECT_NEAR(r.snap.xdot, o.xhat[1], 1e-5 + 1e-4 * fabs(o.xhat[1])) << "tick " << k;
        EXPECT_NEAR(r.snap.thetadot, o.xhat[3], 1e-5 + 1e-4 * fabs(o.xhat[3])) << "tick " << k;
    }
}

TEST_F(Control, CatchRunsFromReleaseAndHandsOverToTheLqrWhereTheCartStands) {
    /* Observer A = I, B = 0, L = identity on (x, theta) with rates from nothing: x_hat = y, rates 0.
     * Released at |theta| >= catch_theta_min: u = -kc_theta theta (no x term); once |theta| <
     * catch_exit_theta (rates 0 < their limits) the LQR takes over with its target at the cart. */
    hand_params(1);
    Obs o{};
    for (int i = 0; i < 4; i++) o.A[i][i] = 1;
    o.L[0][0] = 1;
    o.L[2][1] = 1;
    set_observer(this, r, o);
    r.ack(MSG_SET_PARAM, cat({Rig::pair_f(PID_kc_xdot, -7.0f), Rig::pair_f(PID_kc_theta, -300.0f),
                              Rig::pair_f(PID_kc_thetadot, -9.0f), Rig::pair_f(PID_catch_theta_min, 0.02f),
                              Rig::pair_f(PID_catch_exit_theta, 0.005f), Rig::pair_f(PID_return_rate, 0.5f)}));
    r.set_code(157); /* theta = 4.5 counts = 0.0211 rad */
    r.tick();
    r.move(2000); /* x = 0.1 m: inside the soft limit */
    r.tick();     /* at rest there before ARM (the jump would read as 10 m/s) */
    r.ack(MSG_ARM);
    r.tick();
    ASSERT_EQ(r.state(), STATE_RUNNING);
    const double th0 = theta_of(157);
    EXPECT_NEAR(r.snap.u, applied(300.0 * th0), 1e-3) << "the catch: no x term";
    r.set_code(155); /* 0.0117 rad: still catching */
    r.tick();
    EXPECT_NEAR(r.snap.u, applied(300.0 * theta_of(155)), 1e-3);
    r.set_code(153); /* 0.0023 rad < catch_exit_theta: hand-over, target x_ref = 0.1 m */
    r.tick();
    const double x = 2000 * MPC, th = theta_of(153);
    /* LQR with the target r = (0.1, -0.5 * 0.1, 0, 0): -(k_x (x - 0.1) + k_xdot (0 + 0.05) + k_theta th) */
    EXPECT_NEAR(r.snap.u, applied(-(-10.0 * (x - 0.1) + -2.0 * 0.05 + -100.0 * th)), 1e-3);
    r.tick(); /* the target moves towards 0: x_ref = 0.1 (1 - 0.5 T) */
    const double xr = 0.1 * (1 - 0.5 * 0.01);
    EXPECT_NEAR(r.snap.u, applied(-(-10.0 * (x - xr) + -2.0 * 0.5 * xr + -100.0 * th)), 1e-3);
}

/* Observer A = diag(1, 0, 1, 0), B = 0, L = (1, 1/T) on x and 1 on theta: x_hat = y, xdot_hat the finite
 * difference of x, thetadot_hat = 0, so each tick's estimate is known by hand. */
static Obs difference_observer() {
    Obs o{};
    o.A[0][0] = o.A[2][2] = 1;
    o.L[0][0] = 1;
    o.L[1][0] = 1.0 / T;
    o.L[2][1] = 1;
    return o;
}

TEST_F(Control, WideCatchRunsItsOwnGainsAndHandsOverAsTheCartTurnsBack) {
    /* Released at |theta| >= catch_wide_theta: u = -(kw_x x + kw_xdot xdot + kw_theta theta + kw_thetadot
     * thetadot). Once the cart has run towards the lean at catch_exit_xdot or faster, the first tick it
     * stops doing so (xdot towards the lean <= 0) hands over to the LQR with its target where the cart is. */
    hand_params(1);
    set_observer(this, r, difference_observer());
    r.ack(MSG_SET_PARAM, cat({Rig::pair_f(PID_catch_theta_min, 0.02f), Rig::pair_f(PID_catch_wide_theta, 0.03f),
                              Rig::pair_f(PID_kw_x, 2.0f), Rig::pair_f(PID_kw_xdot, -3.0f),
                              Rig::pair_f(PID_kw_theta, -400.0f), Rig::pair_f(PID_kw_thetadot, -9.0f),
                              Rig::pair_f(PID_catch_exit_xdot, 0.05f), Rig::pair_f(PID_return_rate, 0.5f)}));
    r.set_code(160); /* theta = 7.5 counts = 0.0352 rad: beyond catch_wide_theta */
    r.move(2000);    /* x = 0.1 m */
    r.tick();
    r.ack(MSG_ARM);
    r.tick();
    ASSERT_EQ(r.state(), STATE_RUNNING);
    const auto wide = [](double x, double xdot, double th) { return -(2.0 * x - 3.0 * xdot - 400.0 * th); };
    int count = 2000;
    /* ticks: counts moved, Gray code; the cart runs out (+x, towards the lean), slows, then turns back */
    const int steps[][2] = {{40, 159}, {10, 158}, {1, 158}};
    for (const auto &s : steps) {
        r.move(s[0]);
        count += s[0];
        r.set_code((uint8_t)s[1]);
        r.tick();
        const double x = count * MPC, xdot = s[0] * MPC / T, th = theta_of(s[1]);
        ASSERT_EQ(r.state(), STATE_RUNNING);
        EXPECT_NEAR(r.snap.xdot, xdot, 1e-4);
        EXPECT_NEAR(r.snap.u, applied(wide(x, xdot, th)), 1e-3) << "the wide catch, x moved " << s[0];
    }
    r.move(-1); /* xdot -0.005 m/s: the cart has turned back */
    count -= 1;
    r.tick();
    const double x = count * MPC, xdot = -MPC / T, th = theta_of(158);
    /* LQR with the target r = (x, -0.5 x, 0, 0): -(k_x 0 + k_xdot (xdot + 0.5 x) + k_theta th) */
    EXPECT_NEAR(r.snap.u, applied(-(-2.0 * (xdot + 0.5 * x) + -100.0 * th)), 1e-3) << "hand-over as it turns";
}

TEST_F(Control, BelowCatchWideThetaTheCatchIgnoresTheCartTurningBack) {
    /* The small catch hands over only when the pendulum stands still over the cart (or at catch_max_ticks). */
    hand_params(1);
    set_observer(this, r, difference_observer());
    r.ack(MSG_SET_PARAM, cat({Rig::pair_f(PID_kc_xdot, -7.0f), Rig::pair_f(PID_kc_theta, -300.0f),
                              Rig::pair_f(PID_kc_thetadot, -9.0f), Rig::pair_f(PID_catch_theta_min, 0.02f),
                              Rig::pair_f(PID_catch_wide_theta, 0.05f), Rig::pair_f(PID_catch_exit_xdot, 0.05f)}));
    r.set_code(157); /* 0.0211 rad: the small catch */
    r.tick();
    r.ack(MSG_ARM);
    r.tick();
    ASSERT_EQ(r.state(), STATE_RUNNING);
    r.move(40);
    r.tick();
    EXPECT_NEAR(r.snap.u, applied(-(-7.0 * 0.2 - 300.0 * theta_of(157))), 1e-3);
    r.move(-10); /* turned back at 0.05 m/s */
    r.tick();
    EXPECT_NEAR(r.snap.u, applied(-(-7.0 * -0.05 - 300.0 * theta_of(157))), 1e-3) << "still the small catch";
}

TEST_F(Control, TheCatchRunsCatchMaxTicksTicksThenHandsOver) {
    /* docs/protocol.md: hand-over "catch_max_ticks ticks after entry": with 3, the catch law on the entry tick
     * and the two after it, the LQR (target at the cart) on the third tick after entry. */
    hand_params(1);
    set_observer(this, r, difference_observer());
    r.ack(MSG_SET_PARAM, cat({Rig::pair_f(PID_kc_xdot, -7.0f), Rig::pair_f(PID_kc_theta, -300.0f),
                              Rig::pair_f(PID_kc_thetadot, -9.0f), Rig::pair_f(PID_catch_theta_min, 0.02f),
                              Rig::pair_u(PID_catch_max_ticks, 3), Rig::pair_f(PID_return_rate, 0.5f)}));
    r.set_code(157); /* 0.0211 rad, held there: never "still" */
    r.move(2000);
    r.tick();
    r.ack(MSG_ARM);
    r.tick();
    ASSERT_EQ(r.state(), STATE_RUNNING);
    const double th = theta_of(157), x = 2000 * MPC;
    EXPECT_NEAR(r.snap.u, applied(300.0 * th + 7.0 * r.snap.xdot), 1e-3) << "entry tick: the catch";
    for (int k = 1; k <= 2; k++) {
        r.tick();
        EXPECT_NEAR(r.snap.u, applied(300.0 * th), 1e-3) << "tick " << k << " after entry: the catch";
    }
    r.tick();
    /* the LQR with r = (x, -0.5 x, 0, 0): -(k_xdot (0 + 0.5 x) + k_theta th) */
    EXPECT_NEAR(r.snap.u, applied(-(-2.0 * 0.5 * x + -100.0 * th)), 1e-3) << "tick 3 after entry: hand-over";
}

TEST_F(Control, NoCatchBelowCatchThetaMin) {
    hand_params(1);
    Obs o{};
    for (int i = 0; i < 4; i++) o.A[i][i] = 1;
    o.L[0][0] = 1;
    o.L[2][1] = 1;
    set_observer(this, r, o);
    r.set_code(155); /* 0.0117 rad < catch_theta_min 0.02 (default) */
    r.tick();
    r.ack(MSG_ARM);
    r.tick();
    ASSERT_EQ(r.state(), STATE_RUNNING);
    EXPECT_NEAR(r.snap.u, applied(100.0 * theta_of(155)), 1e-3) << "the LQR from the first tick";
}

TEST_F(Control, DivergingObserverLatchesEstimatorFaultWithTheDriveOff) {
    /* An observer "design" that is no design: every A entry 1000, L = 0. The estimate grows a
     * thousandfold per tick; float overflows within 13 ticks (1000^13 > 3.4e38), and the command
     * that is no longer a finite number must latch ESTIMATOR with zero output in that tick. */
    hand_params(1);
    bytes a;
    for (uint8_t id = PID_obs_a00; id <= PID_obs_a33; id++) {
        bytes p = Rig::pair_f(id, 1000.0f);
        a.insert(a.end(), p.begin(), p.end());
        if (a.size() == 60) { /* 12 pairs per frame */
            r.ack(MSG_SET_PARAM, a);
            a.clear();
        }
    }
    if (!a.empty()) r.ack(MSG_SET_PARAM, a);
    run();
    int ticks = 0;
    while (r.state() == STATE_RUNNING && ticks < 40) {
        r.tick();
        ticks++;
    }
    EXPECT_LE(ticks, 20);
    EXPECT_EQ(r.state(), STATE_FAULT);
    EXPECT_EQ(r.fault(), FAULT_ESTIMATOR);
    r.expect_drive_off("tick of the estimator fault");
}
