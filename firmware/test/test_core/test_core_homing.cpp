/* Issue 11 item 2b: the cart is referenced before it may be armed, by ZERO_CART with the cart at the
 * centre or by HOME: slowly to the -x limit switch, back off, x from the switch's known position
 * (home_switch_x), to x = 0, every fault active. The cart here is a plant of this test's own: a
 * 6.23 kg cart with 0.3 kg/s viscous friction (seed002) driven by the DAC's force
 * (code / 4095 * 30 N, direction 1 = +x), a quadrature count every 5e-5 m, the -x switch closed at
 * true x <= -0.45 m and the +x one at >= +0.45 m. The board boots with the cart at true x = +0.12 m,
 * so its unreferenced x is off by 0.12 m. */
#include "core_rig.h"

using namespace rig;

namespace {

struct Cart {
    double x = 0.12, v = 0.0;
    int32_t counts = 0; /* counts moved since boot */
    double vmax = 0.0;
    uint8_t switches() const {
        return (uint8_t)((x <= -0.45 ? CORE_IN_LIMIT_NEG : 0) | (x >= 0.45 ? CORE_IN_LIMIT_POS : 0));
    }
    /* 10 ms with the outputs held, 100 substeps */
    void step(const core_outputs_t &o) {
        const double f = o.drive_enable ? (o.direction ? 1.0 : -1.0) * o.dac_code / 4095.0 * 30.0 : 0.0;
        for (int i = 0; i < 100; i++) {
            v += (f - 0.3 * v) / 6.23 * 1e-4;
            x += v * 1e-4;
        }
        if (fabs(v) > vmax) vmax = fabs(v);
    }
};

class Homing : public ::testing::Test {
protected:
    Rig r;
    Cart cart;
    const double x0 = 0.12;
    void SetUp() override {
        eeprom_with_defaults();
        r.boot();
        r.set_code(153);
        r.tick();
        r.ack(MSG_SET_PARAM, Rig::pair_u(PID_design_id, 1)); /* gains accepted for this rig: ARM may close the loop */
    }
    void TearDown() override { hal_native_eeprom_set_write_budget(-1); }
    /* one tick of the closed loop: sensors from the cart, the core's outputs drive it */
    void tick(uint8_t extra_switches = 0) {
        const int32_t target = (int32_t)floor((cart.x - x0) / 5e-5);
        r.move(target - cart.counts);
        cart.counts = target;
        r.in.switches = (uint8_t)(cart.switches() | extra_switches);
        r.tick();
        cart.step(r.out);
    }
    /* A controlled stop of this test's cart: ticks while BRAKING (at most 1 s); returns them. The cart's
     * travel meanwhile is at most v^2 / (2 brake_decel) + v T plus the loop's lag (checked by the callers). */
    int brake_to_rest(uint8_t extra = 0) {
        int t = 0;
        while (t < 100 && r.state() == STATE_BRAKING) {
            tick(extra);
            t++;
        }
        EXPECT_NE(r.state(), STATE_BRAKING);
        return t;
    }
    int run_until_not_homing(int max_ticks, uint8_t extra = 0) {
        int t = 0;
        while (t < max_ticks && r.state() == STATE_HOMING) {
            tick(extra);
            t++;
        }
        return t;
    }
};

TEST_F(Homing, ArmRefusedUntilReferenced) {
    EXPECT_EQ(r.state(), STATE_IDLE);
    r.nack(MSG_ARM, {}, ERR_NOT_REFERENCED);
    EXPECT_FALSE(r.out.lamps & CORE_LAMP_READY) << "READY: may arm";
    EXPECT_FALSE(r.snapshot().state != STATE_IDLE);
    /* the panel's arm button is refused too */
    r.in.switches = CORE_IN_BTN_ARM;
    r.tick();
    r.in.switches = 0;
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    bytes st = r.status();
    EXPECT_FALSE(st[4] & (1u << 7)) << "flags.referenced";
    /* ZERO_CART with the cart at the centre references it */
    r.ack(MSG_ZERO_CART);
    r.tick();
    st = r.status();
    EXPECT_TRUE(st[4] & (1u << 7));
    EXPECT_TRUE(r.out.lamps & CORE_LAMP_READY);
    r.ack(MSG_ARM);
    EXPECT_EQ(r.state(), STATE_ARMED);
}

TEST_F(Homing, ZeroThenArmWithoutATickBetween) {
    cart.x = 0.3; /* the board's x is 0 here, but for the test it is irrelevant: ZERO says centre */
    r.move(1000); /* the cart was pushed 5 cm since boot */
    r.tick();
    r.ack(MSG_ZERO_CART);
    r.ack(MSG_ARM); /* the host's next frame, before any tick */
    EXPECT_EQ(r.state(), STATE_ARMED);
    r.tick();
    EXPECT_NEAR(r.snapshot().x, 0.0f, 1e-6);
    EXPECT_NEAR(r.snapshot().xdot, 0.0f, 1e-6) << "no jump in the finite difference";
}

TEST_F(Homing, PanelZeroReferencesAndPanelArmThenArms) {
    r.in.switches = CORE_IN_BTN_ZERO;
    r.tick();
    r.in.switches = 0;
    r.tick();
    r.in.switches = CORE_IN_BTN_ARM;
    r.tick();
    EXPECT_EQ(r.state(), STATE_ARMED);
}

TEST_F(Homing, AMissedEdgeUnreferences) {
    r.ack(MSG_ZERO_CART);
    r.tick();
    r.phase = (r.phase + 2) & 3;
    core_quad_edge(QUAD_FWD[r.phase]); /* both channels at once */
    r.tick();
    r.nack(MSG_ARM, {}, ERR_NOT_REFERENCED);
}

TEST_F(Homing, HomeFindsTheSwitchAndStopsAtTheCentre) {
    r.ack(MSG_HOME);
    EXPECT_EQ(r.state(), STATE_HOMING);
    /* first it drives towards -x */
    for (int i = 0; i < 20; i++) tick();
    EXPECT_EQ(r.out.drive_enable, 1);
    EXPECT_EQ(r.out.direction, 0) << "towards -x";
    EXPECT_LT(cart.v, 0.0);
    /* arguments the doc gives: it must not arm meanwhile, nor zero, nor take non-live parameters */
    r.nack(MSG_ARM, {}, ERR_WRONG_STATE);
    r.nack(MSG_ZERO_CART, {}, ERR_BUSY);
    r.nack(MSG_SET_PARAM, Rig::pair_f(PID_x_m_per_count, 4e-5f), ERR_BUSY, PID_x_m_per_count);
    r.nack(MSG_SAVE_PARAMS, {}, ERR_BUSY);
    double xmin = cart.x;
    int t = 0;
    while (t < 3000 && r.state() == STATE_HOMING) {
        tick();
        xmin = std::min(xmin, cart.x);
        t++;
    }
    ASSERT_EQ(r.state(), STATE_IDLE) << "fault " << (int)r.fault() << " after " << t << " ticks";
    EXPECT_LE(xmin, -0.45) << "reached the -x switch";
    EXPECT_GT(xmin, -0.46) << "and stopped before the rail end";
    EXPECT_LT(cart.vmax, 0.08 * 1.3) << "slowly: home_speed 0.08 m/s";
    /* the board's x now is the true x (the switch's position known), and the cart rests at the centre */
    r.tick();
    /* x is set in the first tick the switch reads open: within (home_speed / 4) T = 0.25 mm of where it
     * opened, plus a count either way */
    EXPECT_NEAR(r.snapshot().x, cart.x, 0.25e-3 + 1e-4);
    EXPECT_NEAR(cart.x, 0.0, 0.003);
    r.expect_drive_off("homed");
    bytes st = r.status();
    EXPECT_TRUE(st[4] & (1u << 7)) << "referenced";
    r.ack(MSG_ARM);
}

TEST_F(Homing, HomeFromTheSwitchItself) {
    cart.x = -0.452; /* standing on the -x switch at boot */
    tick();
    r.ack(MSG_HOME);
    run_until_not_homing(3000);
    EXPECT_EQ(r.state(), STATE_IDLE);
    EXPECT_NEAR(cart.x, 0.0, 0.003);
}

TEST_F(Homing, TheOtherSwitchIsAFault) {
    r.ack(MSG_HOME);
    for (int i = 0; i < 30; i++) tick();
    tick(CORE_IN_LIMIT_POS); /* the +x switch closes (miswired, or the cart goes the wrong way) */
    EXPECT_EQ(r.state(), STATE_BRAKING) << "a controlled stop: the cart moves at home_speed";
    EXPECT_EQ(r.fault(), FAULT_LIMIT_SWITCH);
    EXPECT_EQ(r.out.drive_enable, 1);
    EXPECT_EQ(r.out.direction, 1) << "braking a cart that moves towards -x pushes towards +x";
    const double x_at_fault = cart.x;
    brake_to_rest(CORE_IN_LIMIT_POS);
    EXPECT_EQ(r.state(), STATE_FAULT);
    r.expect_drive_off("+x switch while homing");
    EXPECT_LT(fabs(cart.v), 0.011);
    /* 0.08 m/s at 3.84 m/s^2: 0.8 mm, plus a tick's travel and the speed loop's lag */
    EXPECT_LT(fabs(cart.x - x_at_fault), 0.006);
}

TEST_F(Homing, NoSwitchWithinTheTimeoutIsAFault) {
    r.set_u(PID_home_timeout_ticks, 200); /* 2 s: at 0.08 m/s the switch is 7 s away */
    r.ack(MSG_HOME);
    const int t = run_until_not_homing(1000);
    EXPECT_EQ(r.fault(), FAULT_HOMING);
    EXPECT_GE(t, 200);
    EXPECT_LE(t, 202);
    brake_to_rest();
    EXPECT_EQ(r.state(), STATE_FAULT);
    r.expect_drive_off("timeout");
}

TEST_F(Homing, StopDisarmAndMissedEdgesWhileHoming) {
    r.ack(MSG_HOME);
    for (int i = 0; i < 30; i++) tick();
    r.ack(MSG_DISARM);
    tick();
    EXPECT_EQ(r.state(), STATE_BRAKING) << "DISARM of a moving cart brakes it";
    brake_to_rest();
    EXPECT_EQ(r.state(), STATE_IDLE) << "DISARM ends homing";
    r.expect_drive_off("disarmed");
    r.nack(MSG_ARM, {}, ERR_NOT_REFERENCED); /* not referenced by an aborted homing */

    r.ack(MSG_HOME);
    for (int i = 0; i < 30; i++) tick();
    r.ack(MSG_STOP);
    tick();
    EXPECT_EQ(r.fault(), FAULT_STOP_REQUESTED);
    brake_to_rest();
    EXPECT_EQ(r.state(), STATE_FAULT);
    r.expect_drive_off("stopped");

    r.ack(MSG_CLEAR_FAULT);
    tick();
    r.ack(MSG_HOME);
    for (int i = 0; i < 30; i++) tick();
    r.phase = (r.phase + 2) & 3;
    core_quad_edge(QUAD_FWD[r.phase]);
    tick();
    EXPECT_EQ(r.fault(), FAULT_ENCODER);
    EXPECT_EQ(r.state(), STATE_FAULT) << "stop category 0: x is unknown, the drive is cut at once";
    r.expect_drive_off("missed edge");
}

/* Homing's u goes through RUNNING's output path (protocol.md "Homing": the same saturation u_max, dead
 * band and DAC scaling), so a clipped u sets flags.u_saturated (bit 5: "|u| was clipped to u_max this
 * tick") in TELEMETRY like RUNNING's. First HOMING tick, cart at rest (finite-difference xdot 0), seeking
 * the -x switch: u = home_gain (v_ref - xdot) = 60 * (-0.1 - 0) = -6 N. */
TEST_F(Homing, ASaturatedHomingForceIsFlaggedInTelemetry) {
    r.set_f(PID_home_speed, 0.1f); /* the hand computation's speed (the default is 0.08 m/s) */
    r.ack(MSG_TELEMETRY_CFG, {1});
    /* u_max 30 N (default): -6 N is not clipped: code round(6 / 30 * 4095) = 819, no flag */
    r.ack(MSG_HOME);
    r.drain_all();
    tick();
    r.drain();
    ASSERT_EQ(r.telemetry.size(), 1u);
    bytes t = r.telemetry[0].payload;
    EXPECT_EQ(t.at(31), STATE_HOMING);
    EXPECT_EQ(tu::get_u16(t, 29), 819);
    EXPECT_FLOAT_EQ(tu::get_f32(t, 25), -819.0f * 30.0f / 4095.0f);
    EXPECT_FALSE(t.at(33) & (1u << 5)) << "u_saturated without a clip";
    r.ack(MSG_DISARM);
    tick();

    /* u_max 2 N: -6 N is clipped to -2 N: code 2 / 30 * 4095 = 273 exactly, u = -2 N, towards -x, flagged */
    r.set_f(PID_u_max, 2.0f);
    r.ack(MSG_HOME);
    r.drain_all();
    tick();
    r.drain();
    ASSERT_EQ(r.telemetry.size(), 1u);
    t = r.telemetry[0].payload;
    EXPECT_EQ(t.at(31), STATE_HOMING);
    EXPECT_EQ(tu::get_u16(t, 29), 273);
    EXPECT_FLOAT_EQ(tu::get_f32(t, 25), -2.0f);
    EXPECT_TRUE(t.at(33) & (1u << 5)) << "u_saturated";
    EXPECT_FALSE(t.at(33) & (1u << 0)) << "direction 0: towards -x";
    EXPECT_TRUE(t.at(33) & (1u << 1)) << "drive_enabled";
}

TEST_F(Homing, HomeRefusedWhenNotIdleOrUnsafe) {
    r.in.switches = CORE_IN_LIMIT_POS;
    r.tick();
    r.nack(MSG_HOME, {}, ERR_UNSAFE);
    r.in.switches = CORE_IN_BTN_STOP;
    r.tick();
    EXPECT_EQ(r.state(), STATE_FAULT);
    r.nack(MSG_HOME, {}, ERR_WRONG_STATE);
    r.in.switches = 0;
    r.tick();
    r.ack(MSG_CLEAR_FAULT);
    r.set_code(10); /* angle sensor out of its window */
    r.tick();
    r.nack(MSG_HOME, {}, ERR_SENSOR_INVALID);
    r.nack(MSG_HOME, {0}, ERR_BAD_LENGTH);
}

} // namespace

/* x = 0 was set with the scale, sign and switch position of the time: a SET_PARAM that changes one of them
   leaves the cart unreferenced; one that writes the same values (a whole parameter file) does not. */
TEST_F(Homing, ANewScaleSignOrSwitchPositionUnreferences) {
    r.ack(MSG_ZERO_CART);
    r.set_f(PID_x_m_per_count, 5e-5f); /* the default again: unchanged */
    r.set_u(PID_x_invert, 0);
    r.ack(MSG_ARM);
    r.ack(MSG_DISARM);
    r.set_f(PID_x_m_per_count, 6e-5f);
    r.nack(MSG_ARM, {}, ERR_NOT_REFERENCED);
    r.ack(MSG_ZERO_CART);
    r.set_u(PID_x_invert, 1);
    r.nack(MSG_ARM, {}, ERR_NOT_REFERENCED);
    r.ack(MSG_ZERO_CART);
    r.set_f(PID_home_switch_x, -0.40f);
    r.nack(MSG_ARM, {}, ERR_NOT_REFERENCED);
    r.ack(MSG_ZERO_CART);
    r.ack(MSG_ARM);
}

/* Issue 19: RESTORE_DEFAULTS changes parameters as SET_PARAM does, so it unreferences the cart the same way
   when it gives x_invert, x_m_per_count or home_switch_x another value; restoring what is already the default
   does not. */
TEST_F(Homing, RestoreDefaultsOfAReferencingParameterUnreferences) {
    r.set_u(PID_x_invert, 1);
    r.ack(MSG_ZERO_CART);
    r.ack(MSG_ARM);
    r.ack(MSG_DISARM);
    r.ack(MSG_RESTORE_DEFAULTS); /* x_invert 1 -> 0 */
    r.nack(MSG_ARM, {}, ERR_NOT_REFERENCED);
    r.ack(MSG_ZERO_CART);
    r.ack(MSG_RESTORE_DEFAULTS);           /* nothing that x = 0 depends on changes */
    r.nack(MSG_ARM, {}, ERR_NOT_DESIGNED); /* but the gains are the shipped ones again */
    r.set_u(PID_design_id, 1);
    r.ack(MSG_ARM);
}

/* issue 24 (found by the fuzz target's homing seeds): a cart that does not move while the seek commands it
 * latches FAULT STALL after 100 ticks, the drive off in that very tick and TELEMETRY u 0 with it (before, u
 * still carried the withdrawn seek force, -4.8 N, while the drive was off) */
TEST_F(Homing, AStuckCartFaultsStallWithTheDriveOffAndUZero) {
    r.ack(MSG_HOME);
    int ticks = 0;
    while (ticks < 150 && r.state() == STATE_HOMING) {
        r.tick(); /* the cart never moves */
        ticks++;
    }
    EXPECT_EQ(r.state(), STATE_FAULT);
    EXPECT_EQ(r.fault(), FAULT_STALL);
    EXPECT_EQ(ticks, 100);
    r.expect_drive_off("stall");
    EXPECT_EQ(r.snap.u, 0.0f);
}
