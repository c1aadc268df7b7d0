/* Safety fixes of issue 11 that the native core can show: SAVE_PARAMS only with the drive off
 * and the outputs made safe before the EEPROM writes block the loop (2a). */
#include "core_rig.h"

using namespace rig;

namespace {

class Safety : public Core {};

TEST_F(Safety, SaveRefusedWhileJogging) {
    r.in.switches = CORE_IN_BTN_JOG_POS;
    r.tick();
    ASSERT_EQ(r.out.drive_enable, 1) << "panel jog in IDLE drives the cart";
    const uint32_t writes = hal_native_eeprom_writes();
    r.nack(MSG_SAVE_PARAMS, {}, ERR_BUSY, 0);
    EXPECT_EQ(hal_native_eeprom_writes(), writes) << "nothing written";
    /* the jog goes on, and the limit switch still stops it in the next tick */
    r.tick();
    EXPECT_EQ(r.out.drive_enable, 1);
    r.in.switches = CORE_IN_BTN_JOG_POS | CORE_IN_LIMIT_POS;
    r.tick();
    r.expect_drive_off("limit switch closed while jogging");
}

TEST_F(Safety, SaveAcceptedOnceTheJogEnds) {
    r.in.switches = CORE_IN_BTN_JOG_NEG;
    r.tick();
    ASSERT_EQ(r.out.drive_enable, 1);
    r.in.switches = 0;
    r.tick();
    ASSERT_EQ(r.out.drive_enable, 0);
    r.set_f(PID_u_max, 20.0f);
    const uint32_t calls = hal_native_drive_safe_calls(), writes = hal_native_eeprom_writes();
    r.ack(MSG_SAVE_PARAMS);
    EXPECT_EQ(hal_native_drive_safe_calls(), calls + 1) << "outputs made safe for the save";
    EXPECT_EQ(hal_native_drive_safe_at_write(), writes) << "... before the first EEPROM byte";
    EXPECT_GT(hal_native_eeprom_writes(), writes);
}

TEST_F(Safety, SaveRefusedWhileArmedOrRunning) {
    r.set_u(PID_capture_ticks, 1);
    r.ack(MSG_ZERO_CART);
    r.tick();
    r.ack(MSG_ARM);
    const uint32_t calls = hal_native_drive_safe_calls();
    r.nack(MSG_SAVE_PARAMS, {}, ERR_BUSY, 0);
    r.tick(2);
    ASSERT_EQ(r.state(), STATE_RUNNING);
    r.nack(MSG_SAVE_PARAMS, {}, ERR_BUSY, 0);
    EXPECT_EQ(hal_native_drive_safe_calls(), calls) << "a refused save does not touch the outputs";
}

}  // namespace

/* 2d: an illegal quadrature transition (both channels changed: at least one edge missed) while
 * ARMED or RUNNING latches FAULT ENCODER in that tick; x and the soft limits are no longer known. */
namespace {

class EncoderFault : public Core {
  protected:
    void illegal_edge() {
        r.phase = (r.phase + 2) & 3;
        core_quad_edge(QUAD_FWD[r.phase]);
    }
};

TEST_F(EncoderFault, IllegalTransitionWhileRunningLatchesAFault) {
    r.set_u(PID_capture_ticks, 1);
    r.ack(MSG_ZERO_CART);
    r.tick();
    run();
    r.move(40);
    r.tick();
    ASSERT_EQ(r.state(), STATE_RUNNING);
    const uint16_t before = r.snapshot().quad_illegal;
    illegal_edge();
    r.tick();
    EXPECT_EQ(r.state(), STATE_FAULT);
    EXPECT_EQ(r.fault(), FAULT_ENCODER);
    EXPECT_EQ(r.snapshot().quad_illegal, before + 1);
    r.expect_drive_off("tick of the missed edge");
}

TEST_F(EncoderFault, IllegalTransitionWhileArmedLatchesAFault) {
    r.ack(MSG_ZERO_CART);
    r.set_code(200); /* outside the capture window: stays ARMED */
    r.tick();
    r.ack(MSG_ARM);
    r.tick();
    ASSERT_EQ(r.state(), STATE_ARMED);
    illegal_edge();
    r.tick();
    EXPECT_EQ(r.fault(), FAULT_ENCODER);
}

TEST_F(EncoderFault, IllegalTransitionInIdleIsCountedOnly) {
    illegal_edge();
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    EXPECT_EQ(r.snapshot().quad_illegal, 1);
    /* an old event does not fault a later arming */
    r.ack(MSG_ZERO_CART);
    r.set_code(200);
    r.tick();
    r.ack(MSG_ARM);
    r.tick(3);
    EXPECT_EQ(r.state(), STATE_ARMED);
}

}  // namespace
