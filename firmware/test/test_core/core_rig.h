/* core_rig.h - drives the core through core.h only, like the board or the simulator would.
 * Frames are built and parsed with the test's own CRC/COBS (test_util.h). The core keeps
 * static state: core_init() re-initialises all of it; the native EEPROM persists across
 * core_init(), so boot() after a save is a reboot. */
#ifndef CORE_RIG_H
#define CORE_RIG_H

#include <gtest/gtest.h>

#include <math.h>

#include "core.h"
#include "def_table.h"
#include "hal.h"
#include "param_store.h"
#include "params.h"
#include "protocol_codes.h"
#include "test_util.h"

namespace rig {

using tu::bytes;
using tu::rframe;

/* Forward x4 sequence with ab = (A << 1) | B: 00 -> 01 -> 11 -> 10 (see test_encoder.cpp). */
static const uint8_t QUAD_FWD[4] = {0b00, 0b01, 0b11, 0b10};

inline void wipe_eeprom() {
    hal_native_eeprom_set_write_budget(-1);
    memset(hal_native_eeprom(), 0xFF, HAL_EEPROM_SIZE);
}

/* a valid image of the defaults, as a previous SAVE_PARAMS would have left it */
inline void eeprom_with_defaults() {
    wipe_eeprom();
    params_t p;
    params_defaults(&p);
    store_save(&p);
}

struct Rig {
    core_inputs_t in;
    core_outputs_t out;
    core_snapshot_t snap;
    int phase = 0; /* index into QUAD_FWD */
    uint8_t seq = 0x10;
    std::vector<rframe> telemetry; /* TELEMETRY frames seen so far */
    int bad_pieces = 0;

    Rig() {
        memset(&in, 0, sizeof in);
        memset(&out, 0, sizeof out);
        memset(&snap, 0, sizeof snap);
    }

    void boot(uint8_t flags = 0) {
        memset(&in, 0, sizeof in);
        memset(&out, 0xA5, sizeof out);
        core_init(flags);
        phase = 0;
        core_quad_edge(QUAD_FWD[0]); /* the pins' levels at boot: 00 */
        telemetry.clear();
        drain_all();
    }
    void set_code(uint8_t code) { in.gray_port = tu::ref_gray(code); }
    void move(int32_t steps) {
        while (steps > 0) {
            phase = (phase + 1) & 3;
            core_quad_edge(QUAD_FWD[phase]);
            steps--;
        }
        while (steps < 0) {
            phase = (phase + 3) & 3;
            core_quad_edge(QUAD_FWD[phase]);
            steps++;
        }
    }
    void tick(int n = 1) {
        for (int i = 0; i < n; i++) {
            memset(&out, 0xA5, sizeof out);
            core_tick(&in, &out);
            core_background(); /* as the board's main loop does after every step */
        }
        core_get_snapshot(&snap);
    }
    core_snapshot_t snapshot() {
        core_get_snapshot(&snap);
        return snap;
    }
    uint8_t state() { return snapshot().state; }
    uint8_t fault() { return snapshot().fault; }

    bytes read_tx() {
        bytes b;
        uint8_t buf[64];
        uint16_t n;
        while ((n = core_tx_read(buf, sizeof buf)) > 0) b.insert(b.end(), buf, buf + n);
        return b;
    }
    /* every frame the core sent since the last drain; telemetry is kept aside */
    std::vector<rframe> drain() {
        std::vector<rframe> all = tu::ref_parse(read_tx(), &bad_pieces), replies;
        for (auto &f : all) {
            if (f.type == MSG_TELEMETRY)
                telemetry.push_back(f);
            else
                replies.push_back(f);
        }
        return replies;
    }
    void drain_all() {
        drain();
        telemetry.clear();
    }
    void send_raw(const bytes &b) { core_rx(b.data(), (uint16_t)b.size()); }
    void send(uint8_t type, const bytes &payload, uint8_t s) { send_raw(tu::ref_frame(type, s, payload)); }

    /* one command, one reply with the same seq */
    rframe cmd(uint8_t type, const bytes &payload = bytes()) {
        seq++;
        send(type, payload, seq);
        std::vector<rframe> r = drain();
        EXPECT_EQ(r.size(), 1u) << "replies to type 0x" << std::hex << (int)type;
        if (r.empty()) return rframe{0, 0, bytes()};
        EXPECT_EQ(r[0].seq, seq);
        return r[0];
    }
    /* expect ACK for type */
    void ack(uint8_t type, const bytes &payload = bytes()) {
        rframe r = cmd(type, payload);
        EXPECT_EQ(r.type, MSG_ACK) << "cmd 0x" << std::hex << (int)type << describe(r);
        if (r.type == MSG_ACK) {
            EXPECT_EQ(r.payload, bytes({type}));
        }
    }
    /* expect NACK(type, err, detail) */
    void nack(uint8_t type, const bytes &payload, uint8_t err, int detail = -1) {
        rframe r = cmd(type, payload);
        ASSERT_EQ(r.type, MSG_NACK) << "cmd 0x" << std::hex << (int)type << describe(r);
        ASSERT_EQ(r.payload.size(), 3u);
        EXPECT_EQ(r.payload[0], type);
        EXPECT_EQ(r.payload[1], err) << "cmd 0x" << std::hex << (int)type;
        if (detail >= 0) {
            EXPECT_EQ(r.payload[2], detail);
        }
    }
    static std::string describe(const rframe &r) {
        return " (got type 0x" + tu::to_hex(&r.type, 1) + " payload " + tu::to_hex(r.payload) + ")";
    }

    static bytes pair_f(uint8_t id, float v) {
        bytes b = {id};
        tu::put_u32(b, tu::f2u(v));
        return b;
    }
    static bytes pair_u(uint8_t id, uint32_t v) {
        bytes b = {id};
        tu::put_u32(b, v);
        return b;
    }
    void set_f(uint8_t id, float v) { ack(MSG_SET_PARAM, pair_f(id, v)); }
    void set_u(uint8_t id, uint32_t v) { ack(MSG_SET_PARAM, pair_u(id, v)); }
    uint32_t get_raw(uint8_t id) {
        rframe r = cmd(MSG_GET_PARAM, {id});
        EXPECT_EQ(r.type, MSG_PARAM_VALUE);
        if (r.type != MSG_PARAM_VALUE || r.payload.size() != 6) return 0xDEADBEEF;
        EXPECT_EQ(r.payload[0], id);
        return tu::get_u32(r.payload, 2);
    }
    bytes status() {
        rframe r = cmd(MSG_GET_STATUS);
        EXPECT_EQ(r.type, MSG_STATUS);
        EXPECT_EQ(r.payload.size(), 38u);
        return r.payload;
    }

    /* A controlled stop on a rig whose cart moves only when a test moves it: a jump of the count reads as a
     * speed for one tick, so BRAKING finds the cart at rest on the next and ends within a few ticks. */
    void settle_braking(const char *where) {
        for (int i = 0; i < 5 && state() == STATE_BRAKING; i++) tick();
        EXPECT_NE(state(), STATE_BRAKING) << where;
    }
    void expect_drive_off(const char *where) {
        EXPECT_EQ(out.dac_code, 0) << where;
        EXPECT_EQ(out.dac_word, 0x3000) << where;
        EXPECT_EQ(out.drive_enable, 0) << where;
    }
};

/* Fixture: valid EEPROM with the defaults, booted, one tick with the pendulum upright
 * (code 153: theta = +0.5 count) and the cart at 0, referenced there by ZERO_CART (ARM needs a
 * referenced cart), design_id 1 (ARM needs gains someone designed for the rig: these tests choose theirs):
 * IDLE, sensors valid. */
class Core : public ::testing::Test {
protected:
    Rig r;
    void SetUp() override {
        eeprom_with_defaults();
        r.boot();
        r.set_code(153);
        r.tick();
        ASSERT_EQ(r.state(), STATE_IDLE);
        r.ack(MSG_ZERO_CART);
        r.ack(MSG_SET_PARAM, Rig::pair_u(PID_design_id, 1));
        r.tick();
        ASSERT_TRUE(r.snapshot().quad_count == 0);
    }
    void TearDown() override { hal_native_eeprom_set_write_budget(-1); }

    /* a calibration and a law chosen for hand computation */
    void hand_params(uint8_t estimator) {
        r.ack(MSG_SET_PARAM,
              cat({Rig::pair_f(PID_theta_zero_code, 152.5f), Rig::pair_f(PID_theta_rad_per_count, 0.0046927f),
                   Rig::pair_u(PID_theta_invert, 0), Rig::pair_f(PID_x_m_per_count, 5e-5f),
                   Rig::pair_u(PID_x_invert, 0), Rig::pair_u(PID_estimator, estimator),
                   Rig::pair_u(PID_gray_min_code, 77), Rig::pair_u(PID_gray_max_code, 228)}));
        r.ack(MSG_SET_PARAM, cat({Rig::pair_f(PID_k_x, -10.0f), Rig::pair_f(PID_k_xdot, -2.0f),
                                  Rig::pair_f(PID_k_theta, -100.0f), Rig::pair_f(PID_k_thetadot, -5.0f),
                                  Rig::pair_f(PID_u_max, 30.0f), Rig::pair_f(PID_u_full_scale, 30.0f),
                                  Rig::pair_f(PID_u_deadband, 0.0f), Rig::pair_u(PID_dir_invert, 0)}));
        r.ack(MSG_SET_PARAM, cat({Rig::pair_f(PID_angle_limit, 0.30f), Rig::pair_f(PID_cart_soft_limit, 0.40f),
                                  Rig::pair_f(PID_capture_reach, 0.05f), Rig::pair_f(PID_capture_window, 0.05f),
                                  Rig::pair_u(PID_capture_ticks, 1)}));
    }
    static bytes cat(std::initializer_list<bytes> l) {
        bytes b;
        for (const bytes &x : l) b.insert(b.end(), x.begin(), x.end());
        return b;
    }
    /* ARM and tick (sensors unchanged) until RUNNING */
    void run() {
        r.ack(MSG_ARM);
        for (int i = 0; i < 1100 && r.state() != STATE_RUNNING; i++) r.tick();
        ASSERT_EQ(r.state(), STATE_RUNNING);
    }
};

} // namespace rig

#endif
