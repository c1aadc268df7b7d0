/* Supervisor transitions and faults (docs/protocol.md "Supervisor"), through core.h. */
#include "core_rig.h"
#include "excite.h"

using namespace rig;
using tu::bytes;

/* Code 155 upright-ish: theta = 2.5 counts = 0.0117 rad, inside the capture window, and
 * with the hand law a nonzero u, so "drive zeroed in the fault tick" is visible. */
class Sup : public Core {
protected:
    void running_with_output() {
        hand_params(0);
        r.set_code(155);
        r.tick();
        run();
        r.tick();
        ASSERT_EQ(r.state(), STATE_RUNNING);
        ASSERT_GT(r.out.dac_code, 0);
        ASSERT_EQ(r.out.drive_enable, 1);
    }
    void expect_fault_now(uint8_t fault, const char *what) {
        EXPECT_EQ(r.fault(), fault) << what;
        r.settle_braking(what);
        EXPECT_EQ(r.state(), STATE_FAULT) << what;
        EXPECT_EQ(r.fault(), fault) << what;
        EXPECT_TRUE(r.snap.fault_mask & (1u << (fault - 1))) << what;
        r.expect_drive_off(what);
        EXPECT_TRUE(r.out.lamps & CORE_LAMP_FAULT) << what;
        EXPECT_FALSE(r.out.lamps & CORE_LAMP_RUNNING) << what;
    }
};

TEST_F(Sup, ArmRefusedWithInvalidSensor) {
    r.set_code(50);
    r.tick();
    r.nack(MSG_ARM, {}, ERR_SENSOR_INVALID);
    r.set_code(229);
    r.tick();
    r.nack(MSG_ARM, {}, ERR_SENSOR_INVALID);
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    EXPECT_FALSE(r.out.lamps & CORE_LAMP_READY);
}

TEST_F(Sup, ArmRefusedWithLimitSwitchOrCartOutside) {
    r.in.switches = CORE_IN_LIMIT_NEG;
    r.tick();
    r.nack(MSG_ARM, {}, ERR_UNSAFE);
    r.in.switches = CORE_IN_LIMIT_POS;
    r.tick();
    r.nack(MSG_ARM, {}, ERR_UNSAFE);
    r.in.switches = 0;
    r.set_f(PID_x_m_per_count, 1e-3f);
    r.ack(MSG_ZERO_CART); /* a new scale unreferences the cart */
    r.move(401);          /* 0.401 m > 0.40 */
    r.tick();
    r.nack(MSG_ARM, {}, ERR_UNSAFE);
    r.move(-2); /* 0.399 m */
    r.tick();
    r.ack(MSG_ARM);
}

TEST_F(Sup, ArmWrongStateAndLamps) {
    r.ack(MSG_ARM);
    r.tick();
    EXPECT_EQ(r.state(), STATE_ARMED);
    EXPECT_TRUE(r.out.lamps & CORE_LAMP_ARMED);
    r.expect_drive_off("ARMED");
    r.nack(MSG_ARM, {}, ERR_WRONG_STATE);
}

TEST_F(Sup, ArmedToRunningAfterCaptureTicksInsideWindow) {
    hand_params(0);
    r.set_u(PID_capture_ticks, 5);
    r.set_code(160); /* 7.5 counts = 0.0352 rad, inside 0.05 */
    r.tick();
    r.ack(MSG_ARM);
    for (int i = 1; i <= 4; i++) {
        r.tick();
        EXPECT_EQ(r.state(), STATE_ARMED) << "after " << i << " ticks inside";
        r.expect_drive_off("ARMED");
    }
    r.set_code(164); /* 11.5 counts = 0.0540 rad: outside, counter restarts */
    r.tick();
    EXPECT_EQ(r.state(), STATE_ARMED);
    r.set_code(143); /* -9.5 counts = -0.0446 rad: inside */
    for (int i = 1; i <= 4; i++) {
        r.tick();
        EXPECT_EQ(r.state(), STATE_ARMED) << "after restart, " << i << " ticks inside";
    }
    r.tick();
    EXPECT_EQ(r.state(), STATE_RUNNING);
    EXPECT_TRUE(r.out.lamps & CORE_LAMP_RUNNING);
    EXPECT_EQ(r.out.drive_enable, 1);
}

TEST_F(Sup, ArmedStaysArmedOutsideWindowNoAngleFault) {
    hand_params(0);
    r.ack(MSG_ARM);
    r.set_code(217); /* 0.3027 rad: beyond angle_limit, but ANGLE_LIMIT is RUNNING only */
    r.tick(10);
    EXPECT_EQ(r.state(), STATE_ARMED);
    EXPECT_EQ(r.fault(), FAULT_NONE);
}

TEST_F(Sup, DisarmFromArmedAndRunning) {
    r.ack(MSG_DISARM); /* IDLE: a no-op */
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    r.ack(MSG_ARM);
    r.tick();
    r.ack(MSG_DISARM);
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    running_with_output();
    r.ack(MSG_DISARM);
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    r.expect_drive_off("after DISARM");
    r.ack(MSG_STOP);
    r.tick();
    r.nack(MSG_DISARM, {}, ERR_WRONG_STATE);
}

TEST_F(Sup, AngleLimitWhileRunning) {
    running_with_output();
    r.set_code(216); /* 63.5 counts = 0.29799 rad: still inside 0.30 */
    r.tick();
    EXPECT_EQ(r.state(), STATE_RUNNING);
    r.set_code(217); /* 64.5 counts = 0.30268 rad */
    r.tick();
    expect_fault_now(FAULT_ANGLE_LIMIT, "angle limit");
}

TEST_F(Sup, NegativeAngleLimitWhileRunning) {
    running_with_output();
    r.set_code(88); /* -64.5 counts */
    r.tick();
    expect_fault_now(FAULT_ANGLE_LIMIT, "negative angle limit");
}

TEST_F(Sup, CartSoftLimitWhileRunning) {
    hand_params(0);
    r.set_code(155);
    r.move(7990); /* 0.3995 m, placed in IDLE */
    r.tick(2);
    run();
    r.tick();
    ASSERT_EQ(r.state(), STATE_RUNNING);
    r.move(20); /* 0.4005 m */
    r.tick();
    expect_fault_now(FAULT_CART_LIMIT, "cart soft limit");
}

/* The predictive soft limit (docs/protocol.md "Stopping"): braking starts where x + xdot |xdot| / (2 brake_decel)
 * + xdot T would pass cart_soft_limit. By hand, brake_decel 3.84329 m/s^2: at 0.318 m moving 0.6 m/s (120 counts
 * a tick) towards +x the cart would stop at 0.318 + 0.36 / 7.687 + 0.006 = 0.371 m: no fault; 0.6 m/s towards
 * the centre: none; at 0.324 m moving 1.2 m/s it would stop at 0.324 + 1.44 / 7.687 + 0.012 = 0.523 m > 0.40 m:
 * CART_LIMIT with |x| still inside. */
TEST_F(Sup, ThePredictiveSoftLimitFiresOnTheStoppingPoint) {
    hand_params(0);
    r.set_code(155);
    r.move(6600 - 160 * 3); /* x = 0.306 m */
    r.tick(2);
    run();
    r.move(120); /* 0.6 m/s for two ticks: to 0.318 m */
    r.tick();
    r.move(120); /* 0.324 m */
    r.tick();
    EXPECT_EQ(r.state(), STATE_RUNNING) << "0.6 m/s stops at 0.38 m";
    r.move(-120); /* 0.6 m/s inwards */
    r.tick();
    EXPECT_EQ(r.state(), STATE_RUNNING);
    r.move(120 + 120); /* 0.33 m at 1.2 m/s: too fast */
    r.tick();
    EXPECT_EQ(r.fault(), FAULT_CART_LIMIT) << "x = " << r.snapshot().x;
    EXPECT_LT(r.snapshot().x, 0.40f);
    EXPECT_EQ(r.state(), STATE_BRAKING) << "a controlled stop";
    EXPECT_EQ(r.out.drive_enable, 1);
    EXPECT_EQ(r.out.direction, 0) << "braking a cart moving towards +x pushes towards -x";
    EXPECT_TRUE(r.out.lamps & CORE_LAMP_FAULT);
    r.settle_braking("at rest");
    EXPECT_EQ(r.state(), STATE_FAULT);
    r.expect_drive_off("braked");
}

TEST_F(Sup, CartSoftLimitWhileArmed) {
    hand_params(0);
    r.set_u(PID_capture_ticks, 1000);
    r.ack(MSG_ARM);
    r.tick();
    r.move(-8020);
    r.tick();
    expect_fault_now(FAULT_CART_LIMIT, "cart soft limit in ARMED");
}

TEST_F(Sup, SensorFaultWhileRunning) {
    running_with_output();
    float theta_before = r.snapshot().theta;
    r.set_code(229);
    r.tick();
    expect_fault_now(FAULT_SENSOR, "sensor out of window");
    EXPECT_EQ(r.snap.sensor_ok, 0);
    /* theta keeps its last valid value (documented step 1); the estimate may have moved by
     * one observer step, so only check that no angle was made out of code 229 */
    EXPECT_LT(fabsf(r.snap.theta), 0.35f);
    (void)theta_before;
}

TEST_F(Sup, SensorFaultWhileArmed) {
    hand_params(0);
    r.set_u(PID_capture_ticks, 1000);
    r.ack(MSG_ARM);
    r.tick();
    r.set_code(0);
    r.tick();
    expect_fault_now(FAULT_SENSOR, "sensor in ARMED");
}

TEST_F(Sup, LimitSwitchWhileRunning) {
    running_with_output();
    r.in.switches = CORE_IN_LIMIT_POS;
    r.tick();
    expect_fault_now(FAULT_LIMIT_SWITCH, "limit switch");
}

TEST_F(Sup, OverrunWhileRunning) {
    running_with_output();
    r.in.overrun = 1;
    r.tick();
    expect_fault_now(FAULT_OVERRUN, "overrun");
    EXPECT_GE(r.snap.overruns, 1);
}

TEST_F(Sup, OverrunInIdleCountedNoFault) {
    r.in.overrun = 1;
    r.tick(3);
    EXPECT_EQ(r.state(), STATE_IDLE);
    EXPECT_EQ(r.snap.overruns, 3);
}

TEST_F(Sup, FaultOrderOverrunFirst) {
    running_with_output();
    r.in.overrun = 1;
    r.in.switches = CORE_IN_LIMIT_NEG;
    r.set_code(20);
    r.tick();
    expect_fault_now(FAULT_OVERRUN, "overrun before limit switch and sensor");
}

TEST_F(Sup, FaultOrderLimitSwitchBeforeSensor) {
    running_with_output();
    r.in.switches = CORE_IN_LIMIT_NEG;
    r.set_code(20);
    r.tick();
    expect_fault_now(FAULT_LIMIT_SWITCH, "limit switch before sensor");
}

TEST_F(Sup, HeartbeatTimeoutWhileRunning) {
    running_with_output();
    r.ack(MSG_HEARTBEAT, {0xF4, 0x01}); /* 500 ms = 50 ticks */
    r.tick(45);
    EXPECT_EQ(r.state(), STATE_RUNNING);
    r.ack(MSG_HEARTBEAT, {0xF4, 0x01}); /* any valid frame resets the timer */
    r.tick(45);
    EXPECT_EQ(r.state(), STATE_RUNNING);
    r.cmd(MSG_GET_STATUS);
    r.tick(45);
    EXPECT_EQ(r.state(), STATE_RUNNING);
    int t = 45;
    while (r.state() == STATE_RUNNING && t < 60) {
        r.tick();
        t++;
    }
    EXPECT_GE(t, 49);
    EXPECT_LE(t, 52) << "fault about 50 ticks after the last frame";
    expect_fault_now(FAULT_HEARTBEAT, "heartbeat");
}

TEST_F(Sup, HeartbeatIgnoredInIdleAndWhenZero) {
    r.ack(MSG_HEARTBEAT, {0x0A, 0x00}); /* 10 ms */
    r.tick(100);
    EXPECT_EQ(r.state(), STATE_IDLE);
    r.ack(MSG_HEARTBEAT, {0x00, 0x00});
    running_with_output();
    r.tick(300);
    EXPECT_EQ(r.state(), STATE_RUNNING);
}

/* Issue 19: every u16 timeout works, up to 65535 ms (6554 ticks); STATUS reports whole ticks in ms, saturated
 * at 65535. (On the AVR the old 16-bit sum wrapped for 65527..65535 and turned the heartbeat off: a native int
 * does not wrap, so tests/pil/test_heartbeat_pil.py is the one that catches that on the real binary.) */
TEST_F(Sup, HeartbeatLargestTimeoutsWork) {
    const struct {
        uint16_t ms, status_ms;
    } cases[] = {{65520, 65520}, {65527, 65530}, {65530, 65530}, {65531, 65535}, {65535, 65535}};
    for (const auto &k : cases) {
        r.ack(MSG_HEARTBEAT, {(uint8_t)(k.ms & 0xFF), (uint8_t)(k.ms >> 8)});
        EXPECT_EQ(tu::get_u16(r.status(), 9), k.status_ms) << k.ms << " ms";
    }
    running_with_output();
    r.ack(MSG_HEARTBEAT, {0xFF, 0xFF}); /* 65535 ms -> 6554 ticks */
    r.tick(6550);
    EXPECT_EQ(r.state(), STATE_RUNNING);
    int t = 6550;
    while (r.state() == STATE_RUNNING && t < 6600) {
        r.tick();
        t++;
    }
    EXPECT_GE(t, 6553);
    EXPECT_LE(t, 6556) << "fault about 6554 ticks after the last frame";
    expect_fault_now(FAULT_HEARTBEAT, "heartbeat");
}

TEST_F(Sup, HeartbeatRoundedUpToTicks) {
    running_with_output();
    r.ack(MSG_HEARTBEAT, {0x0F, 0x00}); /* 15 ms -> 2 ticks */
    r.tick();
    EXPECT_EQ(r.state(), STATE_RUNNING);
    r.tick(3);
    EXPECT_EQ(r.state(), STATE_FAULT);
    EXPECT_EQ(r.fault(), FAULT_HEARTBEAT);
}

TEST_F(Sup, StopCommandFromEveryState) {
    r.ack(MSG_STOP);
    r.tick();
    expect_fault_now(FAULT_STOP_REQUESTED, "STOP in IDLE");
    r.ack(MSG_CLEAR_FAULT);
    r.tick();
    r.ack(MSG_ARM);
    r.tick();
    r.ack(MSG_STOP);
    r.tick();
    expect_fault_now(FAULT_STOP_REQUESTED, "STOP in ARMED");
    r.ack(MSG_CLEAR_FAULT);
    r.tick();
    running_with_output();
    r.ack(MSG_STOP);
    r.tick();
    expect_fault_now(FAULT_STOP_REQUESTED, "STOP in RUNNING");
    r.ack(MSG_STOP); /* in FAULT: still ACK */
    r.tick();
    EXPECT_EQ(r.state(), STATE_FAULT);
}

TEST_F(Sup, StopButton) {
    running_with_output();
    r.in.switches = CORE_IN_BTN_STOP;
    r.tick();
    expect_fault_now(FAULT_STOP_REQUESTED, "stop button");
    r.nack(MSG_CLEAR_FAULT, {}, ERR_UNSAFE); /* still held */
    r.in.switches = 0;
    r.tick();
    r.ack(MSG_CLEAR_FAULT);
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
}

TEST_F(Sup, ClearFault) {
    r.nack(MSG_CLEAR_FAULT, {}, ERR_WRONG_STATE);
    running_with_output();
    r.in.switches = CORE_IN_LIMIT_NEG;
    r.tick();
    expect_fault_now(FAULT_LIMIT_SWITCH, "limit");
    r.nack(MSG_CLEAR_FAULT, {}, ERR_UNSAFE);
    r.tick();
    EXPECT_EQ(r.state(), STATE_FAULT);
    r.in.switches = 0;
    r.set_code(240);
    r.tick();
    r.nack(MSG_CLEAR_FAULT, {}, ERR_SENSOR_INVALID);
    r.set_code(153);
    r.tick();
    r.ack(MSG_CLEAR_FAULT);
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    EXPECT_EQ(r.fault(), FAULT_NONE);
    EXPECT_EQ(r.snap.fault_mask, 0);
    r.expect_drive_off("after clear");
    EXPECT_TRUE(r.out.lamps & CORE_LAMP_READY);
}

TEST_F(Sup, FaultLatchesUntilCleared) {
    running_with_output();
    r.in.overrun = 1;
    r.tick();
    r.in.overrun = 0;
    r.tick(50);
    EXPECT_EQ(r.state(), STATE_FAULT);
    EXPECT_EQ(r.fault(), FAULT_OVERRUN);
    r.expect_drive_off("latched");
    /* a second fault adds to the mask, the first reason stays */
    r.in.switches = CORE_IN_BTN_STOP;
    r.tick();
    EXPECT_EQ(r.fault(), FAULT_OVERRUN);
    EXPECT_TRUE(r.snap.fault_mask & (1u << (FAULT_STOP_REQUESTED - 1)));
}

TEST_F(Sup, PanelArmButtonOnPressEdgeAndClearsFault) {
    r.in.switches = CORE_IN_BTN_ARM;
    r.tick();
    EXPECT_EQ(r.state(), STATE_ARMED);
    r.ack(MSG_DISARM);
    r.tick(); /* button still held: no new press */
    EXPECT_EQ(r.state(), STATE_IDLE);
    r.in.switches = 0;
    r.tick();
    r.ack(MSG_STOP);
    r.tick();
    EXPECT_EQ(r.state(), STATE_FAULT);
    r.in.switches = CORE_IN_BTN_ARM;
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE) << "arm button clears a fault";
    r.tick(3);
    EXPECT_EQ(r.state(), STATE_IDLE) << "held button does not also arm";
}

TEST_F(Sup, ZeroCart) {
    r.move(100);
    r.tick();
    EXPECT_NEAR(r.snap.x, 100 * 5e-5, 1e-7);
    r.ack(MSG_ZERO_CART);
    r.tick();
    EXPECT_NEAR(r.snap.x, 0.0, 1e-9);
    r.move(-40);
    r.tick();
    EXPECT_NEAR(r.snap.x, -40 * 5e-5, 1e-7);
    /* panel zero button */
    r.in.switches = CORE_IN_BTN_ZERO;
    r.tick();
    r.in.switches = 0;
    r.tick();
    EXPECT_NEAR(r.snap.x, 0.0, 1e-9);
    /* the zero button is ignored while ARMED */
    r.move(30);
    r.tick();
    r.set_u(PID_capture_ticks, 1000);
    r.ack(MSG_ARM);
    r.tick();
    r.in.switches = CORE_IN_BTN_ZERO;
    r.tick();
    r.in.switches = 0;
    r.tick();
    EXPECT_NEAR(r.snap.x, 30 * 5e-5, 1e-7) << "zero button in ARMED";
    r.ack(MSG_DISARM);
    r.tick();
    /* allowed in FAULT */
    r.ack(MSG_STOP);
    r.tick();
    r.move(10);
    r.tick();
    r.ack(MSG_ZERO_CART);
    r.tick();
    EXPECT_NEAR(r.snap.x, 0.0, 1e-9);
}

/* The zero button moves the reference like ZERO_CART does: the finite difference's previous sample moves
 * with it, so the first xdot after the zero is the cart's own motion (protocol.md: xdot = (x_k - x_k-1) / T,
 * both in the same reference), not the jump of x from where it stood to 0. */
TEST_F(Sup, PanelZeroLeavesNoSpikeInTheFiniteDifference) {
    r.move(1000); /* 5 cm from the fixture's zero, at rest */
    r.tick(2);
    EXPECT_NEAR(r.snap.x, 0.05, 1e-7);
    EXPECT_NEAR(r.snap.xdot, 0.0, 1e-6);
    r.in.switches = CORE_IN_BTN_ZERO; /* pressed: the zero is taken at the next tick's count */
    r.tick();
    EXPECT_NEAR(r.snap.x, 0.05, 1e-7);
    r.in.switches = 0;
    r.move(20); /* and the cart moves 20 counts = 1 mm in that tick */
    r.tick();
    EXPECT_NEAR(r.snap.x, 0.0, 1e-9) << "x = 0 at this tick's count";
    /* the cart moved 1 mm in 10 ms: +0.1 m/s (without the shift: (0 - 0.05) / 0.01 = -5 m/s) */
    EXPECT_NEAR(r.snap.xdot, 0.1, 1e-4);
    r.tick();
    EXPECT_NEAR(r.snap.x, 0.0, 1e-9);
    EXPECT_NEAR(r.snap.xdot, 0.0, 1e-6);

    /* the same with the sign flipped (x_invert 1: x = -(count - zero) * 5e-5 m) */
    r.set_u(PID_x_invert, 1);
    r.tick();
    r.move(-400); /* x = +0.02 m */
    r.tick(2);
    EXPECT_NEAR(r.snap.x, 0.02, 1e-7);
    EXPECT_NEAR(r.snap.xdot, 0.0, 1e-6);
    r.in.switches = CORE_IN_BTN_ZERO;
    r.tick();
    r.in.switches = 0;
    r.move(-10); /* +0.5 mm in the tick */
    r.tick();
    EXPECT_NEAR(r.snap.x, 0.0, 1e-9);
    EXPECT_NEAR(r.snap.xdot, 0.05, 1e-4); /* without the shift: (0 - 0.02) / 0.01 = -2 m/s */
    bytes st = r.status();
    EXPECT_TRUE(st[4] & (1u << 7)) << "referenced by the button";
}

/* The motion states, as docs/protocol.md lists them: ARMED, RUNNING, HOMING, EXCITE, FALL. In each (and in
 * no other) every motion fault is checked (step 3: an overrun latches OVERRUN), ZERO_CART and
 * RESTORE_DEFAULTS are refused with BUSY (the command table, "Homing", "Identification experiments"), the
 * zero button does nothing, and the lamp is ARMED's (HOMING, EXCITE, FALL light it) or RUNNING's. */
TEST_F(Sup, TheMotionStatesAgreeOnFaultsRefusalsAndLamps) {
    struct Case {
        uint8_t state;
        bool motion;
        uint8_t lamp;
    };
    const Case cases[] = {
        {STATE_IDLE, false, CORE_LAMP_READY},     {STATE_ARMED, true, CORE_LAMP_ARMED},
        {STATE_RUNNING, true, CORE_LAMP_RUNNING}, {STATE_HOMING, true, CORE_LAMP_ARMED},
        {STATE_EXCITE, true, CORE_LAMP_ARMED},    {STATE_FALL, true, CORE_LAMP_ARMED},
        {STATE_FAULT, false, CORE_LAMP_FAULT},
    };
    auto f32s = [](uint8_t signal, float a, float d) {
        bytes b = {signal};
        for (float v : {a, d, 0.0f, 0.0f}) tu::put_u32(b, tu::f2u(v));
        return b;
    };
    for (const Case &k : cases) {
        SCOPED_TRACE("state " + std::to_string(k.state));
        /* a fresh board as the fixture leaves it: IDLE, referenced at count 0, pendulum upright */
        eeprom_with_defaults();
        r.boot();
        r.set_code(153);
        r.tick();
        r.ack(MSG_ZERO_CART);
        r.set_u(PID_design_id, 1);
        r.tick();
        switch (k.state) {
        case STATE_ARMED:
            r.set_u(PID_capture_ticks, 1000);
            r.ack(MSG_ARM);
            break;
        case STATE_RUNNING: run(); break;
        case STATE_HOMING: r.ack(MSG_HOME); break;
        case STATE_EXCITE: r.ack(MSG_EXCITE, f32s(EXCITE_STEP, 3.0f, 10.0f)); break;
        case STATE_FALL: r.ack(MSG_EXCITE, f32s(EXCITE_FALL, 0.0f, 10.0f)); break;
        case STATE_FAULT: r.ack(MSG_STOP); break;
        default: break;
        }
        r.tick();
        ASSERT_EQ(r.state(), k.state) << "fault " << (int)r.fault();
        EXPECT_EQ(r.out.lamps, k.lamp);
        if (k.motion) {
            r.nack(MSG_ZERO_CART, {}, ERR_BUSY, 0);
            r.nack(MSG_RESTORE_DEFAULTS, {}, ERR_BUSY, 0);
        } else {
            r.ack(MSG_ZERO_CART);
            r.ack(MSG_RESTORE_DEFAULTS);
        }
        /* the zero button: x stays where the cart is in a motion state, else x := 0 */
        for (int i = 0; i < 20; i++) { /* 0.025 m/s: slower than homing's overspeed bound */
            r.move(5);
            r.tick();
        }
        r.tick();
        r.in.switches = CORE_IN_BTN_ZERO;
        r.tick();
        r.in.switches = 0;
        r.tick();
        ASSERT_EQ(r.state(), k.state);
        if (k.state != STATE_RUNNING) { /* RUNNING's x is the observer's, not the measured one */
            EXPECT_NEAR(r.snapshot().x, k.motion ? 100 * 5e-5 : 0.0, 1e-7);
        }
        /* a missed tick: a fault in a motion state, counted only otherwise */
        r.in.overrun = 1;
        r.tick();
        r.in.overrun = 0;
        if (k.motion) {
            EXPECT_EQ(r.state(), STATE_FAULT);
            EXPECT_EQ(r.fault(), FAULT_OVERRUN);
        } else {
            EXPECT_EQ(r.state(), k.state);
            EXPECT_FALSE(r.snapshot().fault_mask & (1u << (FAULT_OVERRUN - 1)));
        }
    }
}

TEST_F(Sup, JogInIdleOnly) {
    r.set_u(PID_jog_dac_code, 600);
    r.in.switches = CORE_IN_BTN_JOG_POS;
    r.tick();
    EXPECT_EQ(r.out.dac_code, 600);
    EXPECT_EQ(r.out.dac_word, 0x3000 | 600);
    EXPECT_EQ(r.out.direction, 1);
    EXPECT_EQ(r.out.drive_enable, 1);
    r.in.switches = CORE_IN_BTN_JOG_NEG;
    r.tick();
    EXPECT_EQ(r.out.dac_code, 600);
    EXPECT_EQ(r.out.direction, 0);
    r.in.switches = CORE_IN_BTN_JOG_NEG | CORE_IN_BTN_JOG_POS;
    r.tick();
    r.expect_drive_off("both jog buttons");
    r.in.switches = CORE_IN_BTN_JOG_POS | CORE_IN_LIMIT_POS;
    r.tick();
    r.expect_drive_off("jog into the closed +x limit switch");
    r.in.switches = CORE_IN_BTN_JOG_NEG | CORE_IN_LIMIT_POS;
    r.tick();
    EXPECT_EQ(r.out.dac_code, 600) << "jog away from the closed switch";
    r.in.switches = 0;
    r.tick();
    r.expect_drive_off("released");
    r.set_f(PID_x_m_per_count, 1e-3f);
    r.ack(MSG_ZERO_CART); /* a new scale unreferences the cart */
    r.move(-405);
    r.in.switches = CORE_IN_BTN_JOG_NEG;
    r.tick();
    r.expect_drive_off("jog beyond the -x soft limit");
    r.in.switches = CORE_IN_BTN_JOG_POS;
    r.tick();
    EXPECT_EQ(r.out.dac_code, 600);
    /* not in ARMED or FAULT */
    r.in.switches = 0;
    r.tick(); /* released at rest: no braking stop */
    r.move(405);
    r.tick();
    r.ack(MSG_ARM);
    r.in.switches = CORE_IN_BTN_JOG_POS;
    r.tick();
    r.expect_drive_off("jog in ARMED");
    r.ack(MSG_STOP);
    r.tick();
    r.expect_drive_off("jog in FAULT");
}

TEST_F(Sup, JogDirectionInverted) {
    r.set_u(PID_dir_invert, 1);
    r.in.switches = CORE_IN_BTN_JOG_POS;
    r.tick();
    EXPECT_EQ(r.out.direction, 0);
}
