/* Issue 11 item 3: calibration survives a firmware update. Images written by another parameter
 * table (a changed default, a new and a removed parameter) or in layout 1 (protocol version 1,
 * golden bytes from that firmware) are migrated: what still fits is kept, the rest defaulted, and
 * the board reports it without a fault. Images are built here from param_store.h's documented
 * layout with the test's own CRC and table parse. */
#include <map>

#include "core_rig.h"
#include "golden_store_v1.h"

using tu::f2u;
using tu::u2f;

namespace {

struct rec {
    uint8_t id, type;
    uint32_t raw;
};

void wipe() {
    hal_native_eeprom_set_write_budget(-1);
    memset(hal_native_eeprom(), 0xFF, HAL_EEPROM_SIZE);
}

/* a layout-2 image from records, as a firmware with table hash `hash` would have written it */
std::vector<uint8_t> image_v2(uint16_t gen, uint16_t hash, const std::vector<rec> &recs) {
    std::vector<uint8_t> im = {STORE_COMMIT, 2};
    tu::put_u16(im, gen);
    tu::put_u16(im, hash);
    im.push_back((uint8_t)recs.size());
    for (const rec &r : recs) {
        im.push_back(r.id);
        im.push_back(r.type);
        tu::put_u32(im, r.raw);
    }
    tu::put_u16(im, tu::ref_crc16(im.data() + 1, im.size() - 1));
    return im;
}

/* the current table's defaults as records */
std::vector<rec> default_records() {
    std::vector<rec> v;
    for (const auto &r : tu::load_def()) v.push_back({(uint8_t)r.id, tu::type_code(r), tu::def_raw(r)});
    return v;
}

rec *find(std::vector<rec> &v, const char *name) {
    for (const auto &r : tu::load_def())
        if (r.name == name)
            for (rec &x : v)
                if (x.id == r.id) return &x;
    ADD_FAILURE() << name;
    return &v[0];
}

void put(uint16_t base, const std::vector<uint8_t> &im) { memcpy(hal_native_eeprom() + base, im.data(), im.size()); }

const size_t N = tu::load_def().size();

/* What the golden image holds (golden_store_v1.h, written by firmware 0.1.0 from these values). */
void expect_golden_values(const params_t &p) {
    EXPECT_FLOAT_EQ(p.k_x, -55.5f);
    EXPECT_FLOAT_EQ(p.k_theta, -1200.25f);
    EXPECT_FLOAT_EQ(p.u_max, 25.0f);
    EXPECT_EQ(p.dir_invert, 1);
    EXPECT_EQ(p.jog_dac_code, 750);
    EXPECT_EQ(p.gray_min_code, 70);
    EXPECT_EQ(p.gray_max_code, 230);
    EXPECT_FLOAT_EQ(p.theta_zero_code, 149.5f);
    EXPECT_EQ(p.theta_invert, 1);
    EXPECT_FLOAT_EQ(p.x_m_per_count, 4.5e-5f);
    EXPECT_FLOAT_EQ(p.cart_soft_limit, 0.38f);
    EXPECT_EQ(p.capture_ticks, 30);
    EXPECT_FLOAT_EQ(p.k_xdot, -133.7107f) << "a value saved at its default stays";
}

class Migration : public ::testing::Test {
protected:
    void SetUp() override { wipe(); }
    void TearDown() override { hal_native_eeprom_set_write_budget(-1); }
};

TEST_F(Migration, GoldenBytesAreALayout1Image) {
    /* the vector itself against the layout-1 description (docs/protocol.md before issue 11) */
    const uint8_t *g = GOLDEN_STORE_V1;
    ASSERT_EQ(sizeof GOLDEN_STORE_V1, 7u + 4u * 49u + 2u);
    EXPECT_EQ(g[0], 0xA5);
    EXPECT_EQ(g[1], 1);
    EXPECT_EQ(g[2] | g[3] << 8, 1);
    EXPECT_EQ(g[4] | g[5] << 8, 0xEE98);
    EXPECT_EQ(g[6], 49);
    EXPECT_EQ(g[7 + 196] | g[7 + 197] << 8, tu::ref_crc16(g + 1, 7 + 196 - 1));
    /* k_x, the first value: -55.5f */
    EXPECT_EQ(tu::get_u32(tu::bytes(g + 7, g + 11), 0), f2u(-55.5f));
}

TEST_F(Migration, Layout1GoldenImageKeepsTheCalibration) {
    put(STORE_SLOT_A, std::vector<uint8_t>(GOLDEN_STORE_V1, GOLDEN_STORE_V1 + sizeof GOLDEN_STORE_V1));
    params_t p;
    params_defaults(&p);
    store_report_t rep;
    ASSERT_EQ(store_load(&p, &rep), 1);
    EXPECT_EQ(rep.source, STORE_SOURCE_MIGRATED);
    /* its capture_window (0.05) breaks issue 19's capture_window <= capture_reach (a new parameter, at its
     * default 0.0462): the saved value gives way to the default 0.0415, a release the default design recovers */
    EXPECT_EQ(rep.kept, 48);
    EXPECT_EQ(rep.dropped, 1);
    EXPECT_EQ(rep.defaulted, N - 48) << "parameters added since, and capture_window";
    EXPECT_FLOAT_EQ(p.capture_window, 0.0415f);
    expect_golden_values(p);
}

TEST_F(Migration, Layout1WithAnotherHashIsNotRead) {
    std::vector<uint8_t> im(GOLDEN_STORE_V1, GOLDEN_STORE_V1 + sizeof GOLDEN_STORE_V1);
    im[4] ^= 1; /* a layout-1 table this firmware does not know */
    const uint16_t crc = tu::ref_crc16(im.data() + 1, 7 + 196 - 1);
    im[203] = (uint8_t)crc;
    im[204] = (uint8_t)(crc >> 8);
    put(STORE_SLOT_A, im);
    params_t p;
    EXPECT_EQ(store_load(&p, nullptr), 0);
}

TEST_F(Migration, ChangedDefaultKeepsTheSavedValue) {
    /* the old firmware's table: the same rows, capture_ticks defaulting to 25 instead of 20 */
    std::vector<tu::def_row> old_rows = tu::load_def();
    for (auto &r : old_rows)
        if (r.name == "capture_ticks") r.def = 25.0f;
    const uint16_t old_hash = tu::rows_hash(old_rows);
    ASSERT_NE(old_hash, tu::def_hash());
    std::vector<rec> recs = default_records();
    find(recs, "capture_ticks")->raw = 25; /* saved at the old default */
    find(recs, "k_x")->raw = f2u(-70.0f);  /* and a tuned gain */
    put(STORE_SLOT_A, image_v2(4, old_hash, recs));
    params_t p;
    store_report_t rep;
    ASSERT_EQ(store_load(&p, &rep), 1);
    EXPECT_EQ(rep.source, STORE_SOURCE_MIGRATED);
    EXPECT_EQ(rep.kept, N);
    EXPECT_EQ(rep.dropped, 0);
    EXPECT_EQ(rep.defaulted, 0);
    EXPECT_EQ(p.capture_ticks, 25) << "a saved value is kept even where the old default was";
    EXPECT_FLOAT_EQ(p.k_x, -70.0f);
}

TEST_F(Migration, NewAndRemovedParameters) {
    /* the old table had no u_deadband (new here) and a parameter 200 that is gone */
    std::vector<rec> recs;
    for (const rec &r : default_records())
        if (r.id != PID_u_deadband) recs.push_back(r);
    recs.push_back({200, 2, f2u(1.5f)});
    find(recs, "k_theta")->raw = f2u(-1500.0f);
    put(STORE_SLOT_B, image_v2(9, 0x1234, recs));
    params_t p;
    store_report_t rep;
    ASSERT_EQ(store_load(&p, &rep), 1);
    EXPECT_EQ(rep.source, STORE_SOURCE_MIGRATED);
    EXPECT_EQ(rep.kept, N - 1);
    EXPECT_EQ(rep.dropped, 1) << "id 200";
    EXPECT_EQ(rep.defaulted, 1) << "u_deadband";
    EXPECT_FLOAT_EQ(p.k_theta, -1500.0f);
    EXPECT_FLOAT_EQ(p.u_deadband, 0.0f);
}

TEST_F(Migration, ANewCatchThresholdMarkedNewOffStartsOff) {
    /* An image saved before the wide catch (ids 119-123 unknown to its table), from a VFD rig whose design turned
     * the catch off (catch_theta_min 1 rad): the new threshold must not switch a catch with gains the rig was
     * never designed for on. catch_wide_theta is NEW_OFF: it loads at its maximum, 1 rad (never); the gains
     * kw_* load at their defaults, unused. */
    std::vector<rec> recs;
    for (const rec &r : default_records())
        if (r.id < PID_catch_wide_theta || r.id > PID_kw_thetadot) recs.push_back(r);
    find(recs, "catch_theta_min")->raw = f2u(1.0f);
    put(STORE_SLOT_A, image_v2(4, 0x29CB, recs));
    params_t p;
    store_report_t rep;
    ASSERT_EQ(store_load(&p, &rep), 1);
    EXPECT_EQ(rep.source, STORE_SOURCE_MIGRATED);
    EXPECT_EQ(rep.defaulted, 5) << "the five new parameters";
    EXPECT_FLOAT_EQ(p.catch_theta_min, 1.0f);
    EXPECT_FLOAT_EQ(p.catch_wide_theta, 1.0f) << "its maximum (the default is off too since issue 19)";
    EXPECT_FLOAT_EQ(p.kw_theta, -6834.782f) << "a plain new parameter: its default";
    /* the same table saved with the wide catch on keeps it */
    wipe();
    std::vector<rec> all = default_records();
    find(all, "catch_wide_theta")->raw = tu::f2u(0.035f); /* a design that enabled it */
    put(STORE_SLOT_A, image_v2(5, params_table_hash(), all));
    ASSERT_EQ(store_load(&p, &rep), 1);
    EXPECT_EQ(rep.source, STORE_SOURCE_SAME_TABLE);
    EXPECT_FLOAT_EQ(p.catch_wide_theta, 0.035f);
}

TEST_F(Migration, AnImageFromBeforeDesignIdKeepsArmingOnItsSavedGains) {
    /* issue 20: design_id 0 (its default) makes ARM answer NOT_DESIGNED. A board commissioned and saved before
     * the parameter existed holds a design of its own: design_id is NEW_OFF, so it loads at its maximum, 65535
     * ("a design"), and the board arms as before; an image saved with design_id keeps its value. */
    std::vector<rec> recs;
    for (const rec &r : default_records())
        if (r.id != PID_design_id) recs.push_back(r);
    find(recs, "k_theta")->raw = f2u(-1500.0f); /* the rig's own design */
    put(STORE_SLOT_A, image_v2(4, 0x034C, recs));
    params_t p;
    store_report_t rep;
    ASSERT_EQ(store_load(&p, &rep), 1);
    EXPECT_EQ(rep.source, STORE_SOURCE_MIGRATED);
    EXPECT_EQ(rep.defaulted, 1) << "design_id";
    EXPECT_EQ(p.design_id, 65535) << "NEW_OFF: its maximum, a design";
    EXPECT_FLOAT_EQ(p.k_theta, -1500.0f);
    wipe();
    std::vector<rec> all = default_records();
    put(STORE_SLOT_A, image_v2(5, params_table_hash(), all)); /* saved with design_id 0 */
    ASSERT_EQ(store_load(&p, &rep), 1);
    EXPECT_EQ(p.design_id, 0) << "the same table: the saved value";
}

TEST_F(Migration, TypeChangedOrOutOfRangeIsDropped) {
    std::vector<rec> recs = default_records();
    *find(recs, "jog_dac_code") = {PID_jog_dac_code, 2, f2u(700.0f)}; /* was F32 in the old table: now U16 */
    find(recs, "angle_limit")->raw = f2u(0.5f);                       /* beyond today's max 0.354 */
    find(recs, "k_x")->raw = f2u(-80.0f);
    put(STORE_SLOT_A, image_v2(2, 0x4321, recs));
    params_t p;
    store_report_t rep;
    ASSERT_EQ(store_load(&p, &rep), 1);
    EXPECT_EQ(rep.kept, N - 2);
    EXPECT_EQ(rep.dropped, 2);
    EXPECT_EQ(rep.defaulted, 2);
    EXPECT_EQ(p.jog_dac_code, 600) << "default";
    EXPECT_FLOAT_EQ(p.angle_limit, 0.30f) << "default";
    EXPECT_FLOAT_EQ(p.k_x, -80.0f);
}

TEST_F(Migration, ARuleBrokenByANewDefaultGivesTheSavedValueItsDefault) {
    /* the old table had no u_full_scale; today's default (30 N) is below the saved u_max 40 N,
     * which breaks u_max <= u_full_scale: u_max goes back to its default */
    std::vector<rec> recs;
    for (const rec &r : default_records())
        if (r.id != PID_u_full_scale) recs.push_back(r);
    find(recs, "u_max")->raw = f2u(40.0f);
    find(recs, "k_x")->raw = f2u(-90.0f);
    put(STORE_SLOT_A, image_v2(3, 0x5555, recs));
    params_t p;
    store_report_t rep;
    ASSERT_EQ(store_load(&p, &rep), 1);
    EXPECT_EQ(rep.kept, N - 2);
    EXPECT_EQ(rep.dropped, 1) << "u_max";
    EXPECT_EQ(rep.defaulted, 2) << "u_full_scale, u_max";
    EXPECT_FLOAT_EQ(p.u_max, 30.0f);
    EXPECT_FLOAT_EQ(p.k_x, -90.0f);
    uint8_t bad;
    EXPECT_EQ(params_check_set(&p, &bad), ERR_OK);
}

TEST_F(Migration, NewestValidSlotWinsAcrossLayouts) {
    put(STORE_SLOT_A,
        std::vector<uint8_t>(GOLDEN_STORE_V1, GOLDEN_STORE_V1 + sizeof GOLDEN_STORE_V1)); /* generation 1 */
    std::vector<rec> recs = default_records();
    find(recs, "k_x")->raw = f2u(-11.0f);
    put(STORE_SLOT_B, image_v2(2, tu::def_hash(), recs));
    params_t p;
    store_report_t rep;
    ASSERT_EQ(store_load(&p, &rep), 1);
    EXPECT_EQ(rep.source, STORE_SOURCE_SAME_TABLE);
    EXPECT_FLOAT_EQ(p.k_x, -11.0f);
    put(STORE_SLOT_B, image_v2(0, tu::def_hash(), recs)); /* older than the golden image now */
    ASSERT_EQ(store_load(&p, &rep), 1);
    EXPECT_EQ(rep.source, STORE_SOURCE_MIGRATED);
    expect_golden_values(p);
}

/* Power-cut safety across the migration: the first save after the update writes the other slot;
 * a cut at any byte leaves the migrated old image or the complete new one. */
TEST_F(Migration, PowerCutDuringTheFirstSaveAfterTheUpdate) {
    const std::vector<uint8_t> golden(GOLDEN_STORE_V1, GOLDEN_STORE_V1 + sizeof GOLDEN_STORE_V1);
    params_t migrated, changed;
    params_defaults(&migrated);
    put(STORE_SLOT_A, golden);
    ASSERT_EQ(store_load(&migrated, nullptr), 1);
    changed = migrated;
    changed.k_x = -44.0f;
    wipe();
    put(STORE_SLOT_A, golden);
    hal_native_eeprom_set_write_budget(-1);
    const uint32_t w0 = hal_native_eeprom_writes();
    ASSERT_EQ(store_save(&changed), 1);
    const uint32_t total = hal_native_eeprom_writes() - w0;
    EXPECT_EQ(memcmp(hal_native_eeprom(), golden.data(), golden.size()), 0) << "the layout-1 image stays";
    bool seen_new = false;
    for (uint32_t n = 0; n <= total; n++) {
        wipe();
        put(STORE_SLOT_A, golden);
        hal_native_eeprom_set_write_budget((int32_t)n);
        store_save(&changed);
        hal_native_eeprom_set_write_budget(-1);
        params_t p;
        params_defaults(&p);
        store_report_t rep;
        ASSERT_EQ(store_load(&p, &rep), 1) << "cut after " << n << " writes";
        const bool is_new = p.k_x == -44.0f;
        if (is_new) {
            EXPECT_EQ(rep.source, STORE_SOURCE_SAME_TABLE);
            seen_new = true;
        } else {
            EXPECT_FALSE(seen_new) << "once the new image is complete it stays, cut " << n;
            EXPECT_EQ(rep.source, STORE_SOURCE_MIGRATED);
            expect_golden_values(p);
        }
    }
    EXPECT_TRUE(seen_new);
}

/* Through the core: boot, HELLO_INFO's counts and boot flag, no fault; after SAVE_PARAMS and a
 * reboot the image is this table's. */
TEST(MigrationBoot, HelloReportsTheMigrationWithoutAFault) {
    rig::wipe_eeprom();
    put(STORE_SLOT_A, std::vector<uint8_t>(GOLDEN_STORE_V1, GOLDEN_STORE_V1 + sizeof GOLDEN_STORE_V1));
    rig::Rig r;
    r.boot();
    r.set_code(153);
    r.tick();
    EXPECT_EQ(r.state(), STATE_IDLE);
    EXPECT_EQ(r.fault(), FAULT_NONE);
    EXPECT_EQ(r.snapshot().params_defaulted, 0);
    tu::rframe h = r.cmd(MSG_HELLO);
    ASSERT_EQ(h.type, MSG_HELLO_INFO);
    ASSERT_EQ(h.payload.size(), 13u);
    EXPECT_EQ(h.payload[7], 1u << 2) << "boot_flags: params_migrated only";
    EXPECT_EQ(h.payload[10], 48) << "kept (capture_window gave way to capture_reach's rule)";
    EXPECT_EQ(h.payload[11], 1) << "dropped";
    EXPECT_EQ(h.payload[12], N - 48) << "defaulted";
    EXPECT_EQ(u2f(r.get_raw(PID_k_x)), -55.5f);
    EXPECT_EQ(r.get_raw(PID_capture_ticks), 30u);
    r.ack(MSG_SAVE_PARAMS);
    r.boot();
    h = r.cmd(MSG_HELLO);
    ASSERT_EQ(h.payload.size(), 13u);
    EXPECT_EQ(h.payload[7], 0) << "this table's image now";
    EXPECT_EQ(h.payload[10], N);
    EXPECT_EQ(h.payload[11], 0);
    EXPECT_EQ(h.payload[12], 0);
    EXPECT_EQ(u2f(r.get_raw(PID_k_x)), -55.5f);
}

} // namespace

TEST_F(Migration, AnImageFromAnotherTableThatKeepsNothingIsNoImage) {
    /* every record of an unknown id: nothing survives, so the board must not boot IDLE as if migrated */
    std::vector<tu::def_row> old_rows = tu::load_def();
    old_rows[0].def += 1.0f;
    const uint16_t old_hash = tu::rows_hash(old_rows);
    std::vector<rec> recs = default_records();
    for (auto &r : recs) r.id = 250; /* no such parameter here */
    recs.resize(1);
    put(STORE_SLOT_A, image_v2(4, old_hash, recs));
    params_t p;
    EXPECT_EQ(store_load(&p, nullptr), 0);
}

/* Issue 24 (doc gap 10): a RULE_SUM broken by a kept value that is the rule's added parameter, with the blamed,
 * left- and right-hand parameters not kept: the added one goes back to its default (before, the repair found no
 * kept parameter to revert and the whole image was treated as invalid: defaults and FAULT PARAMS_INVALID). */
TEST_F(Migration, ARuleSumBrokenByItsKeptAddedParameterRevertsThatOne) {
    std::vector<rec> recs;
    for (const rec &r : default_records())
        if (r.id != PID_cart_soft_limit && r.id != PID_rail_switch_x) recs.push_back(r);
    find(recs, "soft_limit_margin")->raw = f2u(0.2f); /* 0.40 + 0.2 > the default rail_switch_x */
    find(recs, "k_x")->raw = f2u(-90.0f);
    put(STORE_SLOT_A, image_v2(3, 0x5555, recs));
    params_t p;
    store_report_t rep;
    ASSERT_EQ(store_load(&p, &rep), 1) << "the migrated image is repairable";
    EXPECT_EQ(rep.kept, N - 3);
    EXPECT_EQ(rep.dropped, 1) << "soft_limit_margin";
    EXPECT_FLOAT_EQ(p.soft_limit_margin, 0.02f) << "its default";
    EXPECT_FLOAT_EQ(p.k_x, -90.0f);
    uint8_t bad;
    EXPECT_EQ(params_check_set(&p, &bad), ERR_OK);
}
