/* The actuator's scaling is derived from u_max and u_full_scale once, where the parameters change (core's
 * dac_scale_t: 4095 / u_full_scale and u_max's code), not every tick. A stale copy would drive the cart with
 * the old limit, so every path that changes them is checked through the DAC code on the outputs: SET_PARAM
 * (u_max LIVE under a running experiment, u_full_scale in IDLE), RESTORE_DEFAULTS and the EEPROM load at boot.
 * Codes by hand from docs/protocol.md "Actuator output":
 * code = min(round(|u| / u_full_scale * 4095), floor(u_max / u_full_scale * 4095 + 0.01), 4095). */
#include "core_rig.h"
#include "excite.h"

using namespace rig;

namespace {

bytes step_payload(float amplitude, float duration_s) {
    bytes b = {EXCITE_STEP};
    for (float v : {amplitude, duration_s, 0.0f, 0.0f}) tu::put_u32(b, tu::f2u(v));
    return b;
}

class DacParams : public Core {
protected:
    /* the code of an EXCITE step of amplitude u on its first tick, then back to IDLE */
    uint16_t step_code(float u) {
        r.ack(MSG_EXCITE, step_payload(u, 1.0f));
        r.tick();
        EXPECT_EQ(r.state(), STATE_EXCITE);
        EXPECT_EQ(r.out.drive_enable, 1);
        const uint16_t code = r.out.dac_code;
        EXPECT_EQ(r.out.dac_word, 0x3000 | code);
        r.ack(MSG_DISARM);
        r.tick();
        EXPECT_EQ(r.state(), STATE_IDLE);
        return code;
    }
};

/* u_max is LIVE: lowered and raised under a running step, the code follows on the next tick. */
TEST_F(DacParams, UMaxBySetParamUnderARunningStepChangesTheCode) {
    r.ack(MSG_SET_PARAM, cat({Rig::pair_f(PID_u_max, 30.0f), Rig::pair_f(PID_u_full_scale, 30.0f),
                              Rig::pair_f(PID_u_deadband, 0.0f), Rig::pair_u(PID_dir_invert, 0)}));
    r.ack(MSG_EXCITE, step_payload(10.0f, 1.0f));
    r.tick();
    ASSERT_EQ(r.state(), STATE_EXCITE);
    EXPECT_EQ(r.out.dac_code, 1365); /* 10 / 30 * 4095 */
    r.set_f(PID_u_max, 5.0f);
    r.tick();
    EXPECT_EQ(r.out.dac_code, 682); /* clipped to 5 N: 682.5 steps, u_max's code floor(682.51) = 682 */
    EXPECT_NEAR(r.snapshot().u, 682.0f * 30.0f / 4095.0f, 1e-5f);
    r.set_f(PID_u_max, 10.005f);
    r.tick();
    EXPECT_EQ(r.out.dac_code, 1365); /* 10 N unclipped; u_max's code floor(1365.69) = 1365 */
    r.set_f(PID_u_max, 0.005f);
    r.tick();
    EXPECT_EQ(r.out.dac_code, 0); /* below one step (0.68): nothing applied */
    EXPECT_EQ(r.out.direction, 0);
    r.set_f(PID_u_max, 20.0f);
    r.tick();
    EXPECT_EQ(r.out.dac_code, 1365);
    EXPECT_EQ(r.state(), STATE_EXCITE);
}

/* u_full_scale (not LIVE) in IDLE: both the scaling and u_max's code follow it. */
TEST_F(DacParams, UFullScaleBySetParamChangesScaleAndCap) {
    r.ack(MSG_SET_PARAM,
          cat({Rig::pair_f(PID_u_max, 5.0f), Rig::pair_f(PID_u_full_scale, 30.0f), Rig::pair_f(PID_u_deadband, 0.0f)}));
    EXPECT_EQ(step_code(5.0f), 682); /* 682.5 steps, capped at u_max's 682 */
    r.set_f(PID_u_full_scale, 15.0f);
    EXPECT_EQ(step_code(5.0f), 1365); /* 5 / 15 * 4095 = 1365, u_max's code 1365 too (a stale cap: 682) */
    EXPECT_EQ(step_code(2.0f), 546);  /* 2 / 15 * 4095 (a stale 4095 / 30: 273) */
    r.set_f(PID_u_full_scale, 60.0f);
    EXPECT_EQ(step_code(5.0f), 341); /* 341.25 */
    EXPECT_EQ(step_code(2.0f), 137); /* 136.5 rounds up; u_max's code 341 */
}

/* RESTORE_DEFAULTS (u_max 30 N of 30 N) lifts a lower u_max's cap. */
TEST_F(DacParams, RestoreDefaultsRefreshesTheScaling) {
    r.ack(MSG_SET_PARAM, cat({Rig::pair_f(PID_u_max, 5.0f), Rig::pair_f(PID_u_full_scale, 15.0f)}));
    EXPECT_EQ(step_code(5.0f), 1365);
    r.ack(MSG_RESTORE_DEFAULTS);
    ASSERT_EQ(tu::u2f(r.get_raw(PID_u_max)), 30.0f);
    ASSERT_EQ(tu::u2f(r.get_raw(PID_u_full_scale)), 30.0f);
    ASSERT_EQ(tu::u2f(r.get_raw(PID_u_deadband)), 0.0f);
    r.tick();
    EXPECT_EQ(step_code(20.0f), 2730); /* a stale 5 N of 15 N: clipped to 5 N, 1365 */
    EXPECT_EQ(step_code(5.0f), 683);   /* 682.5 rounds up, u_max's code is 4095 now (stale: 1365) */
}

/* The EEPROM load at boot: the saved u_max and u_full_scale, not the defaults', set the scaling. */
TEST_F(DacParams, EepromLoadAtBootSetsTheScaling) {
    r.ack(MSG_SET_PARAM, cat({Rig::pair_f(PID_u_max, 8.0f), Rig::pair_f(PID_u_full_scale, 24.0f)}));
    r.ack(MSG_SAVE_PARAMS);
    r.boot();
    r.set_code(153);
    r.tick();
    ASSERT_EQ(r.state(), STATE_IDLE);
    ASSERT_EQ(tu::u2f(r.get_raw(PID_u_max)), 8.0f);
    r.ack(MSG_ZERO_CART);
    r.tick();
    EXPECT_EQ(step_code(8.0f), 1365); /* 8 / 24 * 4095; the defaults' 30 N of 30 N would give 1092 */
    EXPECT_EQ(step_code(4.0f), 683);  /* 682.5 rounds up, below u_max's 1365 */
}

} // namespace
