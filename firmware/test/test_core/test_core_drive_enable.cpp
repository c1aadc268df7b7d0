/* docs/protocol.md "Actuator output": the VFD enable output is 1 in every tick that drives the cart, also
 * with code 0 (every RUNNING tick, every HOMING tick but the one in which the -x switch is found, every
 * EXCITE tick, a panel jog in IDLE), and 0 in ARMED, FALL, FAULT and IDLE without a jog. The cases the
 * other tests do not pin: the homing tick that finds the switch, and a drive in the dead band. */
#include "core_rig.h"
#include "excite.h"

using namespace rig;

namespace {

class DriveEnable : public Core {};

TEST_F(DriveEnable, HomingIsOffOnlyInTheTickTheSwitchIsFound) {
    r.ack(MSG_HOME);
    r.tick();
    ASSERT_EQ(r.state(), STATE_HOMING);
    EXPECT_EQ(r.out.drive_enable, 1) << "seeking the -x switch";
    EXPECT_EQ(r.out.direction, 0);
    EXPECT_GT(r.out.dac_code, 0);
    r.in.switches = CORE_IN_LIMIT_NEG;
    r.tick();
    ASSERT_EQ(r.state(), STATE_HOMING);
    r.expect_drive_off("the tick the -x switch is found");
    r.tick();
    ASSERT_EQ(r.state(), STATE_HOMING);
    EXPECT_EQ(r.out.drive_enable, 1) << "backing off the switch";
    EXPECT_EQ(r.out.direction, 1);
    r.in.switches = 0;
    r.tick();
    ASSERT_EQ(r.state(), STATE_HOMING);
    EXPECT_EQ(r.out.drive_enable, 1) << "the tick the switch opens (x set, towards x = 0)";
}

TEST_F(DriveEnable, OnInTheDeadBand) {
    r.set_f(PID_u_deadband, 6.0f);
    bytes p = {EXCITE_STEP};
    for (float v : {5.0f, 1.0f, 0.0f, 0.0f}) tu::put_u32(p, tu::f2u(v));
    r.ack(MSG_EXCITE, p);
    r.tick();
    ASSERT_EQ(r.state(), STATE_EXCITE);
    EXPECT_EQ(r.out.dac_code, 0);
    EXPECT_EQ(r.out.direction, 0);
    EXPECT_EQ(r.out.drive_enable, 1);
    r.ack(MSG_DISARM);
    r.tick();
    r.expect_drive_off("IDLE after DISARM");
}

} // namespace
