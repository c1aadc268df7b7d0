/* Issue 12: the identification experiments through the core (EXCITE message, EXCITE and FALL states): refused
 * with its reason (payload limits with the field, unreferenced cart, not IDLE, unsafe), the signal on the drive
 * through the RUNNING output path, every limit active, IDLE with the drive off at the end. */
#include "core_rig.h"
#include "excite.h"

using namespace rig;

namespace {

bytes excite_payload(uint8_t signal, float a, float d, float f0 = 0.0f, float f1 = 0.0f) {
    bytes b = {signal};
    for (float v : {a, d, f0, f1}) tu::put_u32(b, tu::f2u(v));
    return b;
}

class ExciteCore : public Core {};

TEST_F(ExciteCore, BadPayloadsAreRefusedNamingTheField) {
    bytes p = excite_payload(EXCITE_STEP, 5.0f, 1.0f);
    p.pop_back();
    r.nack(MSG_EXCITE, p, ERR_BAD_LENGTH, 0);
    r.nack(MSG_EXCITE, excite_payload(EXCITE_STEP, 31.0f, 1.0f), ERR_OUT_OF_RANGE,
           EXCITE_FIELD_AMPLITUDE); /* > u_max */
    r.nack(MSG_EXCITE, excite_payload(EXCITE_STEP, 5.0f, 31.0f), ERR_OUT_OF_RANGE, EXCITE_FIELD_DURATION);
    r.nack(MSG_EXCITE, excite_payload(EXCITE_CHIRP, 5.0f, 1.0f, 2.0f, 1.0f), ERR_OUT_OF_RANGE, EXCITE_FIELD_F_END);
    r.nack(MSG_EXCITE, excite_payload(EXCITE_STEP, NAN, 1.0f), ERR_NOT_A_NUMBER, EXCITE_FIELD_AMPLITUDE);
    r.nack(MSG_EXCITE, excite_payload(7, 5.0f, 1.0f), ERR_OUT_OF_RANGE, EXCITE_FIELD_SIGNAL);
    r.set_f(PID_u_max, 10.0f); /* the limit is the live u_max */
    r.nack(MSG_EXCITE, excite_payload(EXCITE_STEP, -12.0f, 1.0f), ERR_OUT_OF_RANGE, EXCITE_FIELD_AMPLITUDE);
    EXPECT_EQ(r.state(), STATE_IDLE);
}

TEST(ExciteUnreferenced, RefusedUntilTheCartIsReferenced) {
    eeprom_with_defaults();
    Rig r;
    r.boot();
    r.set_code(153);
    r.tick();
    r.nack(MSG_EXCITE, excite_payload(EXCITE_CHIRP, 5.0f, 1.0f, 1.0f, 2.0f), ERR_NOT_REFERENCED, 0);
    r.nack(MSG_EXCITE, excite_payload(EXCITE_FALL, 0.0f, 5.0f), ERR_NOT_REFERENCED, 0);
    r.ack(MSG_ZERO_CART);
    r.ack(MSG_EXCITE, excite_payload(EXCITE_FALL, 0.0f, 5.0f));
}

TEST_F(ExciteCore, OnlyFromIdleAndSafe) {
    r.ack(MSG_ARM);
    r.nack(MSG_EXCITE, excite_payload(EXCITE_STEP, 5.0f, 1.0f), ERR_WRONG_STATE, 0);
    r.ack(MSG_DISARM);
    r.in.switches = CORE_IN_LIMIT_NEG;
    r.tick();
    r.nack(MSG_EXCITE, excite_payload(EXCITE_STEP, 5.0f, 1.0f), ERR_UNSAFE, 0);
}

TEST_F(ExciteCore, StepDrivesThroughTheOutputPathThenIdleWithTheDriveOff) {
    r.ack(MSG_EXCITE, excite_payload(EXCITE_STEP, -5.0f, 0.5f));
    r.tick();
    EXPECT_EQ(r.state(), STATE_EXCITE);
    EXPECT_EQ(r.out.dac_code, 683); /* round(5 / 30 * 4095) */
    EXPECT_EQ(r.out.direction, 0);  /* towards -x */
    EXPECT_EQ(r.out.drive_enable, 1);
    EXPECT_NEAR(r.snapshot().u, -5.0f, 0.01f);
    r.ack(MSG_SET_PARAM, Rig::pair_u(PID_capture_ticks, 5)); /* a LIVE parameter may change */
    r.nack(MSG_SET_PARAM, Rig::pair_u(PID_estimator, 0), ERR_BUSY, PID_estimator);
    r.nack(MSG_ZERO_CART, bytes(), ERR_BUSY, 0);
    r.nack(MSG_SAVE_PARAMS, bytes(), ERR_BUSY, 0);
    r.tick(49);
    EXPECT_EQ(r.state(), STATE_EXCITE); /* 50 ticks = 0.5 s */
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    r.expect_drive_off("after the step");
    EXPECT_EQ(r.fault(), FAULT_NONE);
}

/* EXCITE's u goes through RUNNING's output path (protocol.md: "clipped to u_max ..."), and u_max is LIVE:
 * lowered under a running step, the step is clipped and flags.u_saturated (bit 5) says so in TELEMETRY. */
TEST_F(ExciteCore, AClippedExperimentForceIsFlaggedInTelemetry) {
    r.ack(MSG_TELEMETRY_CFG, {1});
    r.ack(MSG_EXCITE, excite_payload(EXCITE_STEP, 5.0f, 1.0f));
    r.drain_all();
    r.tick();
    r.drain();
    ASSERT_EQ(r.telemetry.size(), 1u);
    bytes t = r.telemetry[0].payload;
    EXPECT_EQ(t.at(31), STATE_EXCITE);
    EXPECT_EQ(tu::get_u16(t, 29), 683); /* round(5 / 30 * 4095 = 682.5), u_max 30 */
    EXPECT_FALSE(t.at(33) & (1u << 5)) << "5 N under u_max 30 N is not clipped";
    r.set_f(PID_u_max, 2.0f);
    r.drain_all();
    r.tick();
    r.drain();
    ASSERT_EQ(r.telemetry.size(), 1u);
    t = r.telemetry[0].payload;
    EXPECT_EQ(t.at(31), STATE_EXCITE);
    EXPECT_EQ(tu::get_u16(t, 29), 273); /* 2 / 30 * 4095 = 273 exactly */
    EXPECT_FLOAT_EQ(tu::get_f32(t, 25), 2.0f);
    EXPECT_TRUE(t.at(33) & (1u << 5)) << "u_saturated";
    EXPECT_TRUE(t.at(33) & (1u << 0)) << "direction 1: towards +x";
}

TEST_F(ExciteCore, EveryLimitStaysActive) {
    r.ack(MSG_EXCITE, excite_payload(EXCITE_CHIRP, 8.0f, 10.0f, 1.0f, 3.0f));
    r.tick(3);
    ASSERT_EQ(r.state(), STATE_EXCITE);
    r.in.switches = CORE_IN_LIMIT_POS;
    r.tick();
    EXPECT_EQ(r.fault(), FAULT_LIMIT_SWITCH);
    r.expect_drive_off("limit switch");
    r.in.switches = 0;
    r.tick();
    r.ack(MSG_CLEAR_FAULT);

    r.ack(MSG_EXCITE, excite_payload(EXCITE_STEP, 3.0f, 10.0f));
    r.tick();
    r.move(8001); /* 0.40005 m: beyond cart_soft_limit 0.4 */
    r.tick();
    EXPECT_EQ(r.fault(), FAULT_CART_LIMIT);
    r.settle_braking("soft limit");
    r.expect_drive_off("soft limit");
    r.move(-8001);
    r.tick();
    r.ack(MSG_CLEAR_FAULT);

    r.ack(MSG_EXCITE, excite_payload(EXCITE_STEP, 3.0f, 10.0f));
    r.tick();
    r.ack(MSG_STOP);
    r.tick();
    EXPECT_EQ(r.fault(), FAULT_STOP_REQUESTED);
    r.expect_drive_off("stop");
    r.ack(MSG_CLEAR_FAULT);

    r.ack(MSG_HEARTBEAT, {100, 0}); /* 100 ms */
    r.ack(MSG_EXCITE, excite_payload(EXCITE_STEP, 3.0f, 10.0f));
    r.tick(12);
    EXPECT_EQ(r.fault(), FAULT_HEARTBEAT);
    r.expect_drive_off("heartbeat");
    r.ack(MSG_HEARTBEAT, {0, 0});
    r.ack(MSG_CLEAR_FAULT);

    r.ack(MSG_EXCITE, excite_payload(EXCITE_STEP, 3.0f, 10.0f));
    r.tick();
    r.ack(MSG_DISARM); /* DISARM ends it early */
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    r.expect_drive_off("disarm");
}

TEST_F(ExciteCore, FallKeepsTheDriveOffAndEndsAtTheAngleLimitWithoutAFault) {
    r.ack(MSG_EXCITE, excite_payload(EXCITE_FALL, 0.0f, 5.0f));
    for (int code = 153; code < 153 + 60; code += 2) { /* 0.3 rad = 63.9 counts from 152.5 */
        r.set_code((uint8_t)code);
        r.tick();
        ASSERT_EQ(r.state(), STATE_FALL) << code;
        r.expect_drive_off("fall");
    }
    r.set_code(153 + 64);
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    EXPECT_EQ(r.fault(), FAULT_NONE);
}

TEST_F(ExciteCore, FallEndsAtItsDuration) {
    r.ack(MSG_EXCITE, excite_payload(EXCITE_FALL, 0.0f, 0.2f));
    r.tick(20);
    EXPECT_EQ(r.state(), STATE_FALL);
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
}

} // namespace

/* issue 20: ARM closes the loop only on gains someone designed for the rig (design_id nonzero): the last of
 * ARM's checks, after the state, the reference, the sensors, the switches and the rules; the experiments
 * (EXCITE, FALL) and HOME need no design; RESTORE_DEFAULTS brings the shipped gains and the refusal back */
TEST_F(Core, ArmRefusedOnTheShippedGainsUntilADesignIsFlashed) {
    r.set_u(PID_design_id, 0);
    r.nack(MSG_ARM, {}, ERR_NOT_DESIGNED);
    EXPECT_EQ(r.state(), STATE_IDLE);
    r.in.switches = CORE_IN_LIMIT_POS; /* an unsafe board answers UNSAFE first */
    r.tick();
    r.nack(MSG_ARM, {}, ERR_UNSAFE);
    r.in.switches = 0;
    r.tick();
    r.ack(MSG_EXCITE, excite_payload(EXCITE_FALL, 0.0f, 1.0f)); /* a fall test needs no controller */
    r.ack(MSG_DISARM);
    r.tick(200);
    r.set_u(PID_design_id, 1);
    r.ack(MSG_ARM);
    r.ack(MSG_DISARM);
    r.tick(200);
    r.ack(MSG_RESTORE_DEFAULTS);
    r.nack(MSG_ARM, {}, ERR_NOT_DESIGNED);
}
