/* The core through core.h: boot, HELLO, parameters, malformed input, telemetry, status.
 * Expected behaviour from docs/protocol.md. */
#include "core_rig.h"

using namespace rig;
using tu::bytes;
using tu::rframe;

static const uint8_t SENSOR_OK_FLAG = 1u << 2;

TEST(CoreBoot, SafeOutputsAreZero) {
    core_outputs_t o;
    memset(&o, 0xA5, sizeof o);
    core_safe_outputs(&o);
    EXPECT_EQ(o.dac_word, 0x3000);
    EXPECT_EQ(o.dac_code, 0);
    EXPECT_EQ(o.drive_enable, 0);
}

TEST(CoreBoot, FirstTicksOutputZeroInIdle) {
    eeprom_with_defaults();
    Rig r;
    r.boot();
    r.set_code(153);
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    EXPECT_EQ(r.fault(), FAULT_NONE);
    r.expect_drive_off("first tick");
    EXPECT_EQ(r.snap.params_defaulted, 0);
    EXPECT_EQ(r.snap.tick, 1u);
    EXPECT_FALSE(r.out.lamps & CORE_LAMP_READY) << "not referenced yet: may not arm";
    r.ack(MSG_ZERO_CART);
    r.tick();
    EXPECT_TRUE(r.out.lamps & CORE_LAMP_READY);
    EXPECT_FALSE(r.out.lamps & (CORE_LAMP_FAULT | CORE_LAMP_RUNNING | CORE_LAMP_ARMED));
}

TEST(CoreBoot, BlankEepromGivesDefaultsAndFaultParamsInvalid) {
    wipe_eeprom();
    Rig r;
    r.boot();
    EXPECT_EQ(r.state(), STATE_FAULT);
    EXPECT_EQ(r.fault(), FAULT_PARAMS_INVALID);
    EXPECT_EQ(r.snapshot().params_defaulted, 1);
    EXPECT_EQ(r.snap.fault_mask, 1u << (FAULT_PARAMS_INVALID - 1));
    r.set_code(153);
    r.tick();
    r.expect_drive_off("boot fault");
    EXPECT_TRUE(r.out.lamps & CORE_LAMP_FAULT);
    rframe h = r.cmd(MSG_HELLO);
    ASSERT_EQ(h.type, MSG_HELLO_INFO);
    ASSERT_EQ(h.payload.size(), 13u);
    EXPECT_EQ(h.payload[7], 0x01); /* boot_flags: defaulted */
    EXPECT_EQ(h.payload[8], STATE_FAULT);
    EXPECT_EQ(h.payload[9], FAULT_PARAMS_INVALID);
    EXPECT_EQ(h.payload[10], 0);                     /* kept */
    EXPECT_EQ(h.payload[11], 0);                     /* dropped */
    EXPECT_EQ(h.payload[12], tu::load_def().size()); /* defaulted: all */
    /* the defaults are in use */
    std::vector<tu::def_row> rows = tu::load_def();
    EXPECT_EQ(r.get_raw(PID_gray_min_code), 77u);
    EXPECT_EQ(r.get_raw(PID_k_x), tu::def_raw(rows.at(0)));
    /* telemetry flag bit 6: params defaulted */
    r.ack(MSG_TELEMETRY_CFG, {1});
    r.tick();
    r.drain();
    ASSERT_EQ(r.telemetry.size(), 1u);
    EXPECT_TRUE(r.telemetry[0].payload.at(33) & (1u << 6));
    /* ARM refused in FAULT; CLEAR_FAULT acknowledges, then the rig may arm */
    r.nack(MSG_ARM, {}, ERR_WRONG_STATE);
    r.ack(MSG_CLEAR_FAULT);
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    r.nack(MSG_ARM, {}, ERR_NOT_REFERENCED);
    r.ack(MSG_ZERO_CART);
    r.tick();
    /* a blank board has the shipped gains (Table I's pendulum): the loop does not close on them */
    r.nack(MSG_ARM, {}, ERR_NOT_DESIGNED);
    r.ack(MSG_SET_PARAM, Rig::pair_u(PID_design_id, 0xBEEF)); /* what pendulum gains writes: its design's id */
    r.ack(MSG_ARM);
}

TEST(CoreBoot, CorruptEepromGivesFaultParamsInvalid) {
    eeprom_with_defaults();
    uint8_t *e = hal_native_eeprom();
    int slot = e[STORE_SLOT_A] == STORE_COMMIT ? STORE_SLOT_A : STORE_SLOT_B;
    e[slot + 20] ^= 0x10;
    Rig r;
    r.boot();
    EXPECT_EQ(r.state(), STATE_FAULT);
    EXPECT_EQ(r.fault(), FAULT_PARAMS_INVALID);
    EXPECT_EQ(r.snapshot().params_defaulted, 1);
}

/* issue 20: a SAVE of the set in use ends "running on unsaved defaults" without a reboot; HELLO_INFO's boot
 * flags still say what boot found */
TEST(CoreBoot, SaveClearsParamsDefaultedButNotTheBootFlag) {
    Rig r;
    r.boot(); /* a blank EEPROM */
    EXPECT_EQ(r.snapshot().params_defaulted, 1);
    r.set_code(153);
    r.tick();
    r.ack(MSG_SAVE_PARAMS);
    r.tick();
    EXPECT_EQ(r.snapshot().params_defaulted, 0);
    rframe h = r.cmd(MSG_HELLO);
    ASSERT_EQ(h.payload.size(), 13u);
    EXPECT_EQ(h.payload[7] & 0x01, 0x01); /* BOOT_FLAG_PARAMS_DEFAULTED: what boot found */
}

/* issue 24: STATUS's params_defaulted is the current value, not only the latest tick's: set from boot (before
 * the first tick), cleared by the ACK of a SAVE_PARAMS before the next tick; a failed or refused save leaves it */
TEST(CoreBoot, StatusParamsDefaultedFromBootAndClearedByTheSaveAtOnce) {
    const uint8_t DEFAULTED = 1u << 6;
    wipe_eeprom();
    Rig r;
    r.boot();
    EXPECT_TRUE(r.status().at(4) & DEFAULTED) << "before the first tick";
    r.set_code(153);
    r.tick();
    EXPECT_TRUE(r.status().at(4) & DEFAULTED);
    r.ack(MSG_SAVE_PARAMS);
    EXPECT_FALSE(r.status().at(4) & DEFAULTED) << "the save acknowledged, no tick since";
    r.ack(MSG_RESTORE_DEFAULTS); /* RAM only: the flag says whether a save happened, not what the set is */
    r.tick();
    EXPECT_FALSE(r.status().at(4) & DEFAULTED);
    r.boot(); /* the saved image loads */
    EXPECT_FALSE(r.status().at(4) & DEFAULTED);
}

TEST(CoreBoot, WatchdogResetLatchesFault) {
    eeprom_with_defaults();
    Rig r;
    r.boot(CORE_BOOT_WATCHDOG_RESET);
    EXPECT_EQ(r.state(), STATE_FAULT);
    EXPECT_EQ(r.fault(), FAULT_WATCHDOG_RESET);
    rframe h = r.cmd(MSG_HELLO);
    ASSERT_EQ(h.payload.size(), 13u);
    EXPECT_EQ(h.payload[7], 0x02);
    EXPECT_EQ(h.payload[9], FAULT_WATCHDOG_RESET);
}

TEST(CoreBoot, SaveParamsSurvivesReboot) {
    eeprom_with_defaults();
    Rig r;
    r.boot();
    r.set_code(153);
    r.tick();
    r.set_f(PID_k_x, 4.25f);
    r.set_u(PID_capture_ticks, 77);
    r.ack(MSG_SAVE_PARAMS);
    r.boot(); /* reboot */
    EXPECT_EQ(r.state(), STATE_IDLE);
    EXPECT_EQ(r.snapshot().params_defaulted, 0);
    EXPECT_EQ(tu::u2f(r.get_raw(PID_k_x)), 4.25f);
    EXPECT_EQ(r.get_raw(PID_capture_ticks), 77u);
    /* RESTORE_DEFAULTS is RAM only */
    r.ack(MSG_RESTORE_DEFAULTS);
    EXPECT_EQ(r.get_raw(PID_capture_ticks), 20u);
    r.boot();
    EXPECT_EQ(r.get_raw(PID_capture_ticks), 77u);
}

TEST_F(Core, HelloInfo) {
    rframe h = r.cmd(MSG_HELLO);
    ASSERT_EQ(h.type, MSG_HELLO_INFO);
    ASSERT_EQ(h.payload.size(), 13u);
    EXPECT_EQ(h.payload[0], 3); /* protocol version (3: EXCITE, the EXCITE and FALL states) */
    /* fw version: core.h's CORE_FW_VERSION_*, its one home (the host package's too: tests/test_version.py) */
    EXPECT_EQ(h.payload[1], CORE_FW_VERSION_MAJOR);
    EXPECT_EQ(h.payload[2], CORE_FW_VERSION_MINOR);
    EXPECT_EQ(h.payload[3], CORE_FW_VERSION_PATCH);
    /* the image of this table: every parameter kept, none dropped or defaulted */
    EXPECT_EQ(h.payload[10], tu::load_def().size());
    EXPECT_EQ(h.payload[11], 0);
    EXPECT_EQ(h.payload[12], 0);
    EXPECT_EQ(tu::get_u16(h.payload, 4), tu::def_hash());
    EXPECT_EQ(core_param_table_hash(), tu::def_hash());
    EXPECT_EQ(h.payload[6], tu::load_def().size());
    EXPECT_EQ(h.payload[7], 0); /* boot flags */
    EXPECT_EQ(h.payload[8], STATE_IDLE);
    EXPECT_EQ(h.payload[9], FAULT_NONE);
}

TEST_F(Core, GetParam) {
    std::vector<tu::def_row> rows = tu::load_def();
    for (const auto &d : rows) {
        rframe f = r.cmd(MSG_GET_PARAM, {(uint8_t)d.id});
        ASSERT_EQ(f.type, MSG_PARAM_VALUE) << d.name;
        ASSERT_EQ(f.payload.size(), 6u);
        EXPECT_EQ(f.payload[0], d.id);
        EXPECT_EQ(f.payload[1], d.type == "U8" ? 0 : d.type == "U16" ? 1 : 2) << d.name;
        /* the defaults, but design_id, which the fixture set to 1 */
        EXPECT_EQ(tu::get_u32(f.payload, 2), d.name == "design_id" ? 1u : tu::def_raw(d)) << d.name;
    }
    r.nack(MSG_GET_PARAM, {200}, ERR_UNKNOWN_PARAM, 200);
    r.nack(MSG_GET_PARAM, {0}, ERR_UNKNOWN_PARAM, 0);
    r.nack(MSG_GET_PARAM, {}, ERR_BAD_LENGTH);
    r.nack(MSG_GET_PARAM, {3, 4}, ERR_BAD_LENGTH);
}

TEST_F(Core, SetParamOneAndSeveral) {
    r.set_f(PID_k_x, -1.5f);
    EXPECT_EQ(tu::u2f(r.get_raw(PID_k_x)), -1.5f);
    r.ack(MSG_SET_PARAM, cat({Rig::pair_f(PID_k_xdot, 2.5f), Rig::pair_u(PID_capture_ticks, 33),
                              Rig::pair_u(PID_dir_invert, 1), Rig::pair_f(PID_u_deadband, 0.75f)}));
    EXPECT_EQ(tu::u2f(r.get_raw(PID_k_xdot)), 2.5f);
    EXPECT_EQ(r.get_raw(PID_capture_ticks), 33u);
    EXPECT_EQ(r.get_raw(PID_dir_invert), 1u);
    EXPECT_EQ(tu::u2f(r.get_raw(PID_u_deadband)), 0.75f);
    /* 12 pairs is the maximum */
    bytes twelve;
    for (int i = 0; i < 12; i++) twelve = cat({twelve, Rig::pair_f((uint8_t)(PID_obs_a00 + i), 0.125f * i)});
    r.ack(MSG_SET_PARAM, twelve);
    EXPECT_EQ(tu::u2f(r.get_raw(PID_obs_a00 + 11)), 0.125f * 11);
}

TEST_F(Core, SetParamAllOrNone) {
    uint32_t kx = r.get_raw(PID_k_x), kxd = r.get_raw(PID_k_xdot);
    /* second pair NaN */
    r.nack(MSG_SET_PARAM, cat({Rig::pair_f(PID_k_x, 1.0f), Rig::pair_u(PID_k_xdot, 0x7FC00000u)}), ERR_NOT_A_NUMBER,
           PID_k_xdot);
    EXPECT_EQ(r.get_raw(PID_k_x), kx);
    /* infinity */
    r.nack(MSG_SET_PARAM, cat({Rig::pair_f(PID_k_x, 1.0f), Rig::pair_f(PID_u_max, INFINITY)}), ERR_NOT_A_NUMBER,
           PID_u_max);
    EXPECT_EQ(r.get_raw(PID_k_x), kx);
    /* out of range in the middle */
    r.nack(MSG_SET_PARAM,
           cat({Rig::pair_f(PID_k_x, 1.0f), Rig::pair_f(PID_u_max, 600.0f), Rig::pair_f(PID_k_xdot, 2.0f)}),
           ERR_OUT_OF_RANGE, PID_u_max);
    EXPECT_EQ(r.get_raw(PID_k_x), kx);
    EXPECT_EQ(r.get_raw(PID_k_xdot), kxd);
    /* unknown id last */
    r.nack(MSG_SET_PARAM, cat({Rig::pair_f(PID_k_x, 1.0f), Rig::pair_f(6, 1.0f)}), ERR_UNKNOWN_PARAM, 6);
    EXPECT_EQ(r.get_raw(PID_k_x), kx);
    /* integer type given 2 (range 0..1) and given float bits */
    r.nack(MSG_SET_PARAM, cat({Rig::pair_f(PID_k_x, 1.0f), Rig::pair_u(PID_estimator, 2)}), ERR_OUT_OF_RANGE,
           PID_estimator);
    r.nack(MSG_SET_PARAM, Rig::pair_f(PID_capture_ticks, 20.0f), ERR_OUT_OF_RANGE, PID_capture_ticks);
    r.nack(MSG_SET_PARAM, Rig::pair_u(PID_gray_min_code, 256 + 77), ERR_OUT_OF_RANGE, PID_gray_min_code);
    EXPECT_EQ(r.get_raw(PID_k_x), kx);
    EXPECT_EQ(r.get_raw(PID_capture_ticks), 20u);
    EXPECT_EQ(r.get_raw(PID_gray_min_code), 77u);
    /* the resulting set must pass the cross-parameter rules */
    rframe f = r.cmd(MSG_SET_PARAM, cat({Rig::pair_f(PID_k_x, 1.0f), Rig::pair_u(PID_gray_min_code, 228)}));
    ASSERT_EQ(f.type, MSG_NACK);
    EXPECT_EQ(f.payload.at(1), ERR_PARAMS_INVALID);
    EXPECT_EQ(r.get_raw(PID_k_x), kx);
    EXPECT_EQ(r.get_raw(PID_gray_min_code), 77u);
    /* but a pair that is fine only together with the other is accepted */
    r.ack(MSG_SET_PARAM, cat({Rig::pair_u(PID_gray_max_code, 250), Rig::pair_u(PID_gray_min_code, 229),
                              Rig::pair_f(PID_theta_zero_code, 240.0f)}));
    EXPECT_EQ(r.get_raw(PID_gray_min_code), 229u);
}

TEST_F(Core, SetParamBadLengths) {
    r.nack(MSG_SET_PARAM, {}, ERR_BAD_LENGTH);
    r.nack(MSG_SET_PARAM, {PID_k_x, 0, 0, 0}, ERR_BAD_LENGTH);
    r.nack(MSG_SET_PARAM, cat({Rig::pair_f(PID_k_x, 1.0f), {PID_k_xdot}}), ERR_BAD_LENGTH);
    bytes b61(61, 0);
    for (int i = 0; i < 61; i += 5) b61[i] = PID_k_x;
    r.nack(MSG_SET_PARAM, b61, ERR_BAD_LENGTH);
}

TEST_F(Core, LiveParamsWhileRunningOthersBusy) {
    hand_params(0);
    run();
    r.set_f(PID_k_x, -11.0f);      /* LIVE */
    r.set_u(PID_capture_ticks, 5); /* LIVE */
    r.nack(MSG_SET_PARAM, Rig::pair_u(PID_estimator, 1), ERR_BUSY, PID_estimator);
    r.nack(MSG_SET_PARAM, Rig::pair_f(PID_x_m_per_count, 1e-4f), ERR_BUSY, PID_x_m_per_count);
    /* a LIVE pair with a non-LIVE one: none applied */
    r.nack(MSG_SET_PARAM, cat({Rig::pair_f(PID_k_x, -12.0f), Rig::pair_u(PID_dir_invert, 1)}), ERR_BUSY,
           PID_dir_invert);
    EXPECT_EQ(tu::u2f(r.get_raw(PID_k_x)), -11.0f);
    EXPECT_EQ(r.get_raw(PID_estimator), 0u);
    r.nack(MSG_SAVE_PARAMS, {}, ERR_BUSY);
    r.nack(MSG_RESTORE_DEFAULTS, {}, ERR_BUSY);
    r.nack(MSG_ZERO_CART, {}, ERR_BUSY);
    /* ARMED behaves the same */
    r.ack(MSG_DISARM);
    r.tick();
    r.set_u(PID_capture_ticks, 1000);
    r.ack(MSG_ARM);
    r.tick();
    ASSERT_EQ(r.state(), STATE_ARMED);
    r.nack(MSG_SET_PARAM, Rig::pair_u(PID_estimator, 1), ERR_BUSY, PID_estimator);
    r.set_f(PID_k_theta, -50.0f);
    r.nack(MSG_SAVE_PARAMS, {}, ERR_BUSY);
}

TEST_F(Core, MalformedInputCountedAndAnswered) {
    /* bad CRC: no answer, counted */
    bytes f = tu::ref_frame(MSG_HELLO, 1, {});
    f[1] ^= 0x40;
    r.send_raw(f);
    EXPECT_TRUE(r.drain().empty());
    /* truncated / too short: decodes to 2 bytes */
    r.send_raw({0x03, 0x01, 0x02, 0x00});
    EXPECT_TRUE(r.drain().empty());
    /* COBS error */
    r.send_raw({0x09, 0x01, 0x02, 0x00});
    EXPECT_TRUE(r.drain().empty());
    /* oversized */
    r.send_raw(bytes(100, 0x31));
    r.send_raw({0x00});
    EXPECT_TRUE(r.drain().empty());
    /* unknown type */
    r.nack(0x55, {}, ERR_UNKNOWN_MESSAGE);
    r.nack(0x3E, {1, 2}, ERR_UNKNOWN_MESSAGE);
    /* wrong lengths */
    r.nack(MSG_HELLO, {0}, ERR_BAD_LENGTH);
    r.nack(MSG_ARM, {1}, ERR_BAD_LENGTH);
    r.nack(MSG_HEARTBEAT, {1}, ERR_BAD_LENGTH);
    r.nack(MSG_HEARTBEAT, {1, 2, 3}, ERR_BAD_LENGTH);
    r.nack(MSG_TELEMETRY_CFG, {}, ERR_BAD_LENGTH);
    r.nack(MSG_TELEMETRY_CFG, {1, 1}, ERR_BAD_LENGTH);
    r.nack(MSG_GET_STATUS, {0}, ERR_BAD_LENGTH);
    EXPECT_EQ(r.state(), STATE_IDLE) << "a malformed ARM must not arm";
    bytes s = r.status();
    EXPECT_EQ(tu::get_u16(s, 14), 1) << "rx_crc_errors";
    EXPECT_EQ(tu::get_u16(s, 16), 1) << "rx_cobs_errors";
    EXPECT_EQ(tu::get_u16(s, 18), 1) << "rx_overflows";
    EXPECT_EQ(tu::get_u16(s, 20), 1) << "rx_too_short";
    EXPECT_EQ(tu::get_u16(s, 22), 9) << "nacks_sent";
    EXPECT_EQ(tu::get_u16(s, 12), 12) << "rx_ok: ZERO_CART and SET_PARAM design_id (fixture), 9 NACKed, GET_STATUS";
    core_snapshot_t sn = r.snapshot();
    EXPECT_EQ(sn.rx_crc_errors, 1);
    EXPECT_EQ(sn.rx_cobs_errors, 1);
    EXPECT_EQ(sn.rx_overflows, 1);
    EXPECT_EQ(sn.rx_too_short, 1);
    EXPECT_EQ(sn.nacks_sent, 9);
    /* the receiver is still in sync */
    EXPECT_EQ(r.cmd(MSG_HELLO).type, MSG_HELLO_INFO);
}

TEST_F(Core, MalformedInputSplitAcrossCallsAndTicks) {
    bytes f = tu::ref_frame(MSG_HELLO, 0x77, {});
    for (uint8_t b : f) {
        r.send_raw({b});
        r.tick(); /* a frame in pieces between ticks */
    }
    std::vector<rframe> rep = r.drain();
    ASSERT_EQ(rep.size(), 1u);
    EXPECT_EQ(rep[0].type, MSG_HELLO_INFO);
    EXPECT_EQ(rep[0].seq, 0x77);
}

TEST_F(Core, RepliesInOrderAndNeverTruncated) {
    /* the host sends 60 requests (420 bytes) before reading anything: the board answers while the
     * replies fit, holds the next 128 received bytes, and loses the rest (counted as an rx
     * overflow); every reply it sends is whole and in order, none is dropped */
    for (int i = 0; i < 60; i++) r.send(MSG_GET_PARAM, {PID_k_x}, (uint8_t)i);
    int bad = 0;
    std::vector<rframe> got = tu::ref_parse(r.read_tx(), &bad);
    EXPECT_EQ(bad, 0);
    ASSERT_GT(got.size(), 5u);
    ASSERT_LT(got.size(), 60u);
    for (size_t i = 0; i < got.size(); i++) {
        EXPECT_EQ(got[i].type, MSG_PARAM_VALUE);
        EXPECT_EQ(got[i].seq, i);
    }
    EXPECT_EQ(r.snapshot().tx_dropped, 0);
    EXPECT_GE(r.snapshot().rx_overflows, 1);
}

/* Issue 24: a host that once sent too far ahead lost its next command. 40 GET_STATUS at once (240 bytes):
 * the replies that fit are answered, 128 bytes are held, the rest is lost (one rx_overflows); the frame the
 * loss cut (its start held, its end lost) must not run into the next frame. docs/protocol.md: the frames the
 * lost bytes belonged to get no reply, and the receiver resynchronises on the next delimiter. */
TEST_F(Core, OverflowOfTheHoldResynchronisesOnTheNextDelimiter) {
    const core_snapshot_t before = r.snapshot();
    bytes burst;
    for (int i = 0; i < 40; i++) {
        const bytes f = tu::ref_frame(MSG_GET_STATUS, (uint8_t)i, {});
        ASSERT_EQ(f.size(), 6u);
        burst.insert(burst.end(), f.begin(), f.end());
    }
    r.send_raw(burst);
    int bad = 0;
    const std::vector<rframe> got = tu::ref_parse(r.read_tx(), &bad);
    EXPECT_EQ(bad, 0);
    /* answered in order from seq 0, every one a whole STATUS; fewer than 40 */
    ASSERT_GT(got.size(), 5u);
    ASSERT_LT(got.size(), 40u);
    for (size_t i = 0; i < got.size(); i++) {
        EXPECT_EQ(got[i].type, MSG_STATUS);
        EXPECT_EQ(got[i].seq, i);
    }
    const core_snapshot_t mid = r.snapshot();
    EXPECT_EQ(mid.rx_overflows, before.rx_overflows + 1) << "one run of lost bytes, counted once";
    EXPECT_EQ(mid.rx_cobs_errors, before.rx_cobs_errors);
    EXPECT_EQ(mid.rx_crc_errors, before.rx_crc_errors);
    /* every reply read: the next command is answered, with no receive error */
    rframe hello = r.cmd(MSG_HELLO);
    EXPECT_EQ(hello.type, MSG_HELLO_INFO);
    const core_snapshot_t after = r.snapshot();
    EXPECT_EQ(after.rx_cobs_errors, before.rx_cobs_errors) << "the cut frame swallowed the next one";
    EXPECT_EQ(after.rx_crc_errors, before.rx_crc_errors);
    EXPECT_EQ(after.rx_overflows, mid.rx_overflows);
}

/* The same with a loss inside a frame sent in two pieces: the host reads every reply in between, then
 * sends the frame's end and a HELLO. The end is dropped up to its delimiter (the frame's start was lost),
 * and the HELLO that follows in the same call is answered. */
TEST_F(Core, OverflowOfTheHoldDropsTheRestOfTheCutFrame) {
    bytes burst;
    for (int i = 0; i < 40; i++) {
        const bytes f = tu::ref_frame(MSG_GET_STATUS, (uint8_t)i, {});
        burst.insert(burst.end(), f.begin(), f.end());
    }
    /* a long frame whose start is lost and whose end comes in a later call */
    const bytes big = tu::ref_frame(MSG_SET_PARAM, 0x55, Rig::pair_f(PID_k_x, -40.0f));
    burst.insert(burst.end(), big.begin(), big.begin() + 3);
    r.send_raw(burst);
    std::vector<rframe> got = tu::ref_parse(r.read_tx());
    bytes rest(big.begin() + 3, big.end());
    const bytes hello = tu::ref_frame(MSG_HELLO, 0x66, {});
    rest.insert(rest.end(), hello.begin(), hello.end());
    r.send_raw(rest);
    const std::vector<rframe> more = tu::ref_parse(r.read_tx());
    got.insert(got.end(), more.begin(), more.end());
    ASSERT_FALSE(got.empty());
    for (const rframe &f : got) EXPECT_NE(f.seq, 0x55) << "a frame cut by the loss was answered";
    EXPECT_EQ(got.back().type, MSG_HELLO_INFO);
    EXPECT_EQ(got.back().seq, 0x66);
    EXPECT_EQ(r.snapshot().rx_cobs_errors, 0);
    EXPECT_EQ(r.snapshot().rx_crc_errors, 0);
}

TEST_F(Core, StatusFields) {
    r.move(1234);
    r.ack(MSG_HEARTBEAT, {0xF4, 0x01}); /* 500 ms */
    r.ack(MSG_TELEMETRY_CFG, {10});
    r.in.last_step_us = 812;
    r.tick();
    r.in.last_step_us = 300;
    r.tick();
    r.drain_all();
    bytes s = r.status();
    EXPECT_EQ(s[0], STATE_IDLE);
    EXPECT_EQ(s[1], FAULT_NONE);
    EXPECT_EQ(tu::get_u16(s, 2), 0);
    EXPECT_TRUE(s[4] & SENSOR_OK_FLAG);
    EXPECT_EQ(tu::get_u32(s, 5), 4u) << "tick (two in the fixture)";
    EXPECT_EQ(tu::get_u16(s, 9), 500);
    EXPECT_EQ(s[11], 10);
    EXPECT_EQ(tu::get_u16(s, 12), 5) << "rx_ok: ZERO_CART and SET_PARAM design_id (fixture), HEARTBEAT, TELEMETRY_CFG, "
                                        "GET_STATUS";
    EXPECT_EQ(tu::get_u16(s, 30), 300) << "step_us";
    EXPECT_EQ(tu::get_u16(s, 32), 812) << "step_us_max";
    EXPECT_EQ((int32_t)tu::get_u32(s, 34), 1234);
    core_snapshot_t sn = r.snapshot();
    EXPECT_EQ(sn.quad_count, 1234);
    EXPECT_EQ(sn.step_us, 300);
    EXPECT_EQ(sn.step_us_max, 812);
}

TEST_F(Core, TelemetryOffAtBootThenDecimated) {
    r.tick(10);
    r.drain();
    EXPECT_TRUE(r.telemetry.empty());
    r.ack(MSG_TELEMETRY_CFG, {3});
    for (int i = 0; i < 30; i++) {
        r.tick();
        r.drain();
    }
    ASSERT_EQ(r.telemetry.size(), 10u);
    for (size_t i = 1; i < r.telemetry.size(); i++) {
        EXPECT_EQ((uint8_t)(r.telemetry[i].seq - r.telemetry[i - 1].seq), 1);
        EXPECT_EQ(tu::get_u32(r.telemetry[i].payload, 0) - tu::get_u32(r.telemetry[i - 1].payload, 0), 3u);
    }
    r.ack(MSG_TELEMETRY_CFG, {1});
    r.telemetry.clear();
    for (int i = 0; i < 7; i++) {
        r.tick();
        r.drain(); /* the host reads every tick: 7 frames do not fit the 256-byte buffer */
    }
    EXPECT_EQ(r.telemetry.size(), 7u);
    EXPECT_EQ(r.snapshot().tx_dropped, 0);
    r.ack(MSG_TELEMETRY_CFG, {0});
    r.telemetry.clear();
    r.tick(7);
    r.drain();
    EXPECT_EQ(r.telemetry.size(), 0u);
    /* an unread host: telemetry is dropped whole, never cut, and replies still get through */
    r.ack(MSG_TELEMETRY_CFG, {1});
    r.tick(20);
    EXPECT_GT(r.snapshot().tx_dropped, 0);
    int bad = 0;
    tu::ref_parse(r.read_tx(), &bad);
    EXPECT_EQ(bad, 0);
}

TEST_F(Core, TelemetryFieldLayout) {
    r.move(-321);
    core_quad_edge(QUAD_FWD[(r.phase + 2) & 3]);      /* one illegal transition (both bits) */
    core_quad_edge(QUAD_FWD[r.phase]);                /* and back: illegal again */
    r.send_raw({0x05, 0x01, 0x02, 0x03, 0x04, 0x00}); /* 4 bytes with a wrong CRC */
    r.drain();
    r.set_code(160);
    r.in.last_step_us = 777;
    r.in.overrun = 1; /* in IDLE: counted, no fault */
    r.ack(MSG_TELEMETRY_CFG, {1});
    r.tick();
    r.drain();
    ASSERT_EQ(r.telemetry.size(), 1u);
    const bytes &p = r.telemetry[0].payload;
    ASSERT_EQ(p.size(), 42u);
    core_snapshot_t s = r.snapshot();
    EXPECT_EQ(tu::get_u32(p, 0), s.tick);
    EXPECT_EQ(tu::get_u32(p, 0), 3u);
    EXPECT_EQ(p[4], tu::ref_gray(160));
    EXPECT_EQ((int32_t)tu::get_u32(p, 5), -321);
    EXPECT_NEAR(tu::get_f32(p, 9), -321 * 5e-5, 1e-6) << "x";
    EXPECT_EQ(tu::get_f32(p, 13), s.xdot);
    EXPECT_NEAR(tu::get_f32(p, 17), (160 - 152.5) * 0.0046927, 1e-5) << "theta";
    EXPECT_EQ(tu::get_f32(p, 21), s.thetadot);
    EXPECT_EQ(tu::get_f32(p, 25), 0.0f) << "u in IDLE";
    EXPECT_EQ(tu::get_u16(p, 29), 0) << "dac_code";
    EXPECT_EQ(p[31], STATE_IDLE);
    EXPECT_EQ(p[32], FAULT_NONE);
    EXPECT_EQ(p[33] & 0x7F, SENSOR_OK_FLAG) << "flags";
    EXPECT_EQ(tu::get_u16(p, 34), 777) << "step_us";
    EXPECT_EQ(tu::get_u16(p, 36), 1) << "overruns";
    EXPECT_EQ(tu::get_u16(p, 38), 2) << "quad_illegal";
    EXPECT_EQ(tu::get_u16(p, 40), 1) << "rx_errors";
    EXPECT_EQ(s.quad_illegal, 2);
    EXPECT_EQ(s.overruns, 1);
    EXPECT_EQ(s.state, STATE_IDLE);
    /* limit switch flags */
    r.in.overrun = 0;
    r.in.switches = CORE_IN_LIMIT_NEG;
    r.tick();
    r.drain();
    ASSERT_EQ(r.telemetry.size(), 2u);
    EXPECT_EQ(r.telemetry[1].payload[33] & ((1u << 3) | (1u << 4)), 1u << 3);
    r.in.switches = CORE_IN_LIMIT_POS;
    r.tick();
    r.drain();
    EXPECT_EQ(r.telemetry[2].payload[33] & ((1u << 3) | (1u << 4)), 1u << 4);
    /* sensor invalid clears bit 2 */
    r.in.switches = 0;
    r.set_code(10);
    r.tick();
    r.drain();
    EXPECT_EQ(r.telemetry[3].payload[33] & SENSOR_OK_FLAG, 0);
}

TEST_F(Core, RepliesHaveRoomWhenTelemetryFillsTheBuffer) {
    /* docs/protocol.md: when the 256-byte transmit buffer cannot hold a frame it is dropped,
     * "telemetry first; replies only if the host never reads". Reading: telemetry must not
     * crowd out a reply; a host that was slow to read still gets the answer to its command. */
    r.ack(MSG_TELEMETRY_CFG, {1});
    r.tick(10); /* the host reads nothing for 100 ms */
    EXPECT_GT(r.snapshot().tx_dropped, 0);
    r.send(MSG_HELLO, {}, 0x42);
    std::vector<rframe> rep = r.drain();
    ASSERT_EQ(rep.size(), 1u) << "the HELLO_INFO reply was dropped to make room for telemetry";
    EXPECT_EQ(rep[0].type, MSG_HELLO_INFO);
    EXPECT_EQ(rep[0].seq, 0x42);
}

TEST_F(Core, ThetaKeepsLastValidValueWhenSensorInvalid) {
    hand_params(0);
    r.set_code(160);
    r.tick();
    EXPECT_NEAR(r.snap.theta, (160 - 152.5) * 0.0046927, 1e-6);
    EXPECT_EQ(r.snap.sensor_ok, 1);
    EXPECT_EQ(r.snap.gray_code, 160);
    r.set_code(20);
    r.tick();
    EXPECT_EQ(r.snap.sensor_ok, 0);
    EXPECT_EQ(r.snap.gray_raw, tu::ref_gray(20));
    EXPECT_NEAR(r.snap.theta, (160 - 152.5) * 0.0046927, 1e-6) << "theta keeps its last valid value";
    EXPECT_EQ(r.state(), STATE_IDLE) << "no sensor fault in IDLE";
    EXPECT_FALSE(r.out.lamps & CORE_LAMP_READY);
}
