/* EEPROM parameter store: round trip, corruption of each byte, a power cut at each byte; layout 2
 * (records by id). Migration from other tables and layout 1: test_param_migration.cpp. */
#include <gtest/gtest.h>

#include "def_table.h"
#include "hal.h"
#include "param_store.h"
#include "params.h"
#include "test_util.h"

using tu::f2u;

namespace {

const size_t N_PARAMS = tu::load_def().size();
const size_t IMAGE_LEN =
    7 + 6 * N_PARAMS + 2; /* header, (id, type, value) per parameter, CRC (param_store.h layout 2) */

void wipe() {
    hal_native_eeprom_set_write_budget(-1);
    memset(hal_native_eeprom(), 0xFF, HAL_EEPROM_SIZE);
}

std::vector<uint8_t> snapshot() {
    return std::vector<uint8_t>(hal_native_eeprom(), hal_native_eeprom() + HAL_EEPROM_SIZE);
}
void restore(const std::vector<uint8_t> &s) { memcpy(hal_native_eeprom(), s.data(), HAL_EEPROM_SIZE); }

/* compares by value through the descriptors (no struct padding involved) */
bool same(const params_t &a, const params_t &b) {
    for (uint8_t i = 0; i < params_count(); i++) {
        const param_desc_t *d = params_desc_at(i);
        if (params_get_raw(&a, d) != params_get_raw(&b, d)) return false;
    }
    return true;
}

params_t set_a() {
    params_t p;
    params_defaults(&p);
    return p;
}

params_t set_b() { /* every value different from the defaults, all in range */
    params_t p;
    params_defaults(&p);
    for (uint8_t i = 0; i < params_count(); i++) {
        const param_desc_t *d = params_desc_at(i);
        if (d->type == PT_F32) {
            float v = d->def + 0.25f * (d->max - d->def);
            if (v == d->def) v = d->min;
            params_put_raw(&p, d, f2u(v));
        } else {
            uint32_t v = (uint32_t)d->def + 1;
            if (v > (uint32_t)d->max) v = (uint32_t)d->def - 1;
            params_put_raw(&p, d, v);
        }
    }
    p.gray_min_code = 80;
    p.gray_max_code = 200;
    return p;
}

params_t set_c() {
    params_t p;
    params_defaults(&p);
    p.k_x = 12.5f;
    p.capture_ticks = 99;
    p.gray_min_code = 60;
    return p;
}

/* which slot a save changed */
int changed_slot(const std::vector<uint8_t> &before, const std::vector<uint8_t> &after) {
    bool a = memcmp(before.data() + STORE_SLOT_A, after.data() + STORE_SLOT_A, STORE_SLOT_SIZE) != 0;
    bool b = memcmp(before.data() + STORE_SLOT_B, after.data() + STORE_SLOT_B, STORE_SLOT_SIZE) != 0;
    if (a && !b) return 0;
    if (b && !a) return 1;
    return -1;
}

/* A slot image built from the layout in param_store.h with the test's own CRC and its own
 * parse of param_table.def: does not use the firmware's store code. values in table order. */
std::vector<uint8_t> handmade_image(uint16_t gen, const std::vector<uint32_t> &values, uint16_t hash = 0,
                                    uint8_t version = 2) {
    if (hash == 0) hash = tu::def_hash();
    const auto rows = tu::load_def();
    std::vector<uint8_t> im;
    im.push_back(STORE_COMMIT);
    im.push_back(version);
    tu::put_u16(im, gen);
    tu::put_u16(im, hash);
    im.push_back((uint8_t)values.size());
    for (size_t i = 0; i < values.size(); i++) {
        im.push_back((uint8_t)rows.at(i).id);
        im.push_back(rows.at(i).type == "U8" ? 0 : rows.at(i).type == "U16" ? 1 : 2);
        tu::put_u32(im, values[i]);
    }
    uint16_t crc = tu::ref_crc16(im.data() + 1, im.size() - 1);
    tu::put_u16(im, crc);
    return im;
}

void put_image(uint16_t base, const std::vector<uint8_t> &im) {
    memcpy(hal_native_eeprom() + base, im.data(), im.size());
}

std::vector<uint32_t> def_values() {
    std::vector<uint32_t> v;
    for (const auto &r : tu::load_def()) v.push_back(tu::def_raw(r));
    return v;
}

/* index of a row of param_table.def in table order, from the test's own parse */
size_t row_index(const char *name) {
    const auto rows = tu::load_def();
    for (size_t i = 0; i < rows.size(); i++)
        if (rows[i].name == name) return i;
    ADD_FAILURE() << "no row " << name;
    return 0;
}

} // namespace

class Store : public ::testing::Test {
protected:
    void SetUp() override { wipe(); }
    void TearDown() override { hal_native_eeprom_set_write_budget(-1); }
};

TEST_F(Store, BlankEepromLoadsNothing) {
    params_t p = set_c(), q = set_c();
    EXPECT_EQ(store_load(&p, nullptr), 0);
    EXPECT_TRUE(same(p, q)) << "p must be untouched";
}

TEST_F(Store, AllZeroEepromLoadsNothing) {
    memset(hal_native_eeprom(), 0x00, HAL_EEPROM_SIZE);
    params_t p;
    EXPECT_EQ(store_load(&p, nullptr), 0);
}

TEST_F(Store, RoundTrip) {
    params_t b = set_b(), p = set_a();
    ASSERT_EQ(store_save(&b), 1);
    EXPECT_EQ(store_load(&p, nullptr), 1);
    EXPECT_TRUE(same(p, b));
    EXPECT_FALSE(same(set_a(), set_b()));
}

/* Issue 19: a save reads both slots before its first write (~11 ms each on the AVR): the reads must feed the
 * 32 ms watchdog themselves, at least once per record, or a save late in a tick resets the chip. */
TEST_F(Store, ReadingASlotKicksTheWatchdogPerRecord) {
    params_t a = set_a(), b = set_b(), p;
    ASSERT_EQ(store_save(&a), 1);
    ASSERT_EQ(store_save(&b), 1); /* both slots valid */
    uint32_t k0 = hal_native_watchdog_kicks();
    ASSERT_EQ(store_load(&p, nullptr), 1);
    EXPECT_GE(hal_native_watchdog_kicks() - k0, 2u * N_PARAMS) << "both slots read, one kick per record at least";
    const uint32_t w0 = hal_native_eeprom_writes();
    k0 = hal_native_watchdog_kicks();
    hal_native_eeprom_set_write_budget(0); /* stop at the first write: what ran before it */
    store_save(&a);
    hal_native_eeprom_set_write_budget(-1);
    EXPECT_EQ(hal_native_eeprom_writes(), w0);
    EXPECT_GE(hal_native_watchdog_kicks() - k0, 2u * N_PARAMS) << "kicks during the save's slot reads";
}

TEST_F(Store, ImageLayoutAsDocumented) {
    params_t a = set_a();
    ASSERT_EQ(store_save(&a), 1);
    std::vector<uint8_t> s = snapshot();
    int slot = s[STORE_SLOT_A] == STORE_COMMIT ? 0 : 1;
    const uint8_t *im = s.data() + (slot ? STORE_SLOT_B : STORE_SLOT_A);
    EXPECT_EQ(im[0], STORE_COMMIT);
    EXPECT_EQ(im[1], 2) << "layout version";
    EXPECT_EQ(im[4] | (im[5] << 8), tu::def_hash());
    EXPECT_EQ(im[6], N_PARAMS);
    std::vector<uint32_t> dv = def_values();
    const auto rows = tu::load_def();
    for (size_t i = 0; i < dv.size(); i++) {
        const uint8_t *rec = im + 7 + 6 * i;
        EXPECT_EQ(rec[0], rows[i].id) << "record " << i;
        EXPECT_EQ(rec[1], rows[i].type == "U8" ? 0 : rows[i].type == "U16" ? 1 : 2) << "record " << i;
        uint32_t v = (uint32_t)rec[2] | ((uint32_t)rec[3] << 8) | ((uint32_t)rec[4] << 16) | ((uint32_t)rec[5] << 24);
        EXPECT_EQ(v, dv[i]) << "value " << i;
    }
    uint16_t crc = tu::ref_crc16(im + 1, 7 + 6 * N_PARAMS - 1);
    EXPECT_EQ(im[IMAGE_LEN - 2] | (im[IMAGE_LEN - 1] << 8), crc);
}

TEST_F(Store, LoadsHandmadeImage) {
    std::vector<uint32_t> v = def_values();
    v[0] = f2u(7.75f); /* k_x */
    v[row_index("capture_ticks")] = 33;
    put_image(STORE_SLOT_B, handmade_image(5, v));
    params_t p = set_a();
    store_report_t rep;
    ASSERT_EQ(store_load(&p, &rep), 1);
    EXPECT_FLOAT_EQ(p.k_x, 7.75f);
    EXPECT_EQ(p.capture_ticks, 33);
    EXPECT_EQ(p.gray_min_code, 77);
    EXPECT_EQ(rep.source, STORE_SOURCE_SAME_TABLE);
    EXPECT_EQ(rep.kept, N_PARAMS);
    EXPECT_EQ(rep.dropped, 0);
    EXPECT_EQ(rep.defaulted, 0);
}

/* An image written with this very table (same hash) must be exactly right, or it is not valid:
 * nothing to migrate, so a missing or bad value means corruption or a bug. */
TEST_F(Store, RejectsWrongVersionOrAnInexactImageOfThisTable) {
    std::vector<uint32_t> v = def_values();
    params_t p;
    put_image(STORE_SLOT_A, handmade_image(1, v, 0, 3));
    EXPECT_EQ(store_load(&p, nullptr), 0) << "unknown layout version";
    wipe();
    put_image(STORE_SLOT_A, handmade_image(1, v, tu::def_hash(), 1));
    EXPECT_EQ(store_load(&p, nullptr), 0) << "layout 1 with another hash than the one layout-1 table";
    wipe();
    std::vector<uint32_t> shorter(v.begin(), v.end() - 1);
    put_image(STORE_SLOT_A, handmade_image(1, shorter));
    EXPECT_EQ(store_load(&p, nullptr), 0) << "a parameter missing";
    wipe();
    std::vector<uint32_t> bad = v;
    bad[0] = f2u(1e6f); /* k_x beyond 100000 */
    put_image(STORE_SLOT_A, handmade_image(1, bad));
    EXPECT_EQ(store_load(&p, nullptr), 0) << "value out of range";
    wipe();
    bad = v;
    bad[0] = 0x7FC00000u; /* NaN */
    put_image(STORE_SLOT_A, handmade_image(1, bad));
    EXPECT_EQ(store_load(&p, nullptr), 0) << "NaN value";
    wipe();
    std::vector<uint8_t> im = handmade_image(1, v);
    im[0] = 0x00; /* not committed */
    put_image(STORE_SLOT_A, im);
    EXPECT_EQ(store_load(&p, nullptr), 0) << "commit byte";
}

TEST_F(Store, NewerGenerationWinsWithSerialNumberWrap) {
    std::vector<uint32_t> va = def_values(), vb = def_values();
    va[0] = f2u(1.0f);
    vb[0] = f2u(2.0f);
    params_t p;
    put_image(STORE_SLOT_A, handmade_image(7, va));
    put_image(STORE_SLOT_B, handmade_image(8, vb));
    ASSERT_EQ(store_load(&p, nullptr), 1);
    EXPECT_FLOAT_EQ(p.k_x, 2.0f);
    put_image(STORE_SLOT_A, handmade_image(9, va));
    ASSERT_EQ(store_load(&p, nullptr), 1);
    EXPECT_FLOAT_EQ(p.k_x, 1.0f);
    /* 0x0000 is newer than 0xFFFF */
    put_image(STORE_SLOT_A, handmade_image(0xFFFF, va));
    put_image(STORE_SLOT_B, handmade_image(0x0000, vb));
    ASSERT_EQ(store_load(&p, nullptr), 1);
    EXPECT_FLOAT_EQ(p.k_x, 2.0f);
    put_image(STORE_SLOT_A, handmade_image(0x0001, va));
    ASSERT_EQ(store_load(&p, nullptr), 1);
    EXPECT_FLOAT_EQ(p.k_x, 1.0f);
}

TEST_F(Store, SavesAlternateSlotsAndLastWins) {
    params_t sets[3] = {set_a(), set_b(), set_c()};
    int prev_slot = -1;
    for (int k = 0; k < 6; k++) {
        std::vector<uint8_t> before = snapshot();
        ASSERT_EQ(store_save(&sets[k % 3]), 1);
        int slot = changed_slot(before, snapshot());
        if (k > 0 || slot >= 0) {
            ASSERT_GE(slot, 0) << "save " << k << " must touch exactly one slot";
            if (prev_slot >= 0) {
                EXPECT_NE(slot, prev_slot) << "save " << k;
            }
            prev_slot = slot;
        }
        params_t p = set_a();
        ASSERT_EQ(store_load(&p, nullptr), 1);
        EXPECT_TRUE(same(p, sets[k % 3])) << "save " << k;
    }
}

TEST_F(Store, SaveAfterRebootWithHandmadeImageGoesToTheOtherSlot) {
    std::vector<uint32_t> v = def_values();
    put_image(STORE_SLOT_A, handmade_image(40, v));
    params_t b = set_b(), p;
    std::vector<uint8_t> before = snapshot();
    ASSERT_EQ(store_save(&b), 1);
    EXPECT_EQ(changed_slot(before, snapshot()), 1);
    ASSERT_EQ(store_load(&p, nullptr), 1);
    EXPECT_TRUE(same(p, b));
    /* the old slot is intact */
    EXPECT_EQ(memcmp(before.data(), snapshot().data(), STORE_SLOT_SIZE), 0);
}

TEST_F(Store, CorruptEachByteOfTheOnlyImage) {
    params_t b = set_b();
    ASSERT_EQ(store_save(&b), 1);
    std::vector<uint8_t> good = snapshot();
    int slot = good[STORE_SLOT_A] == STORE_COMMIT ? 0 : 1;
    uint16_t base = slot ? STORE_SLOT_B : STORE_SLOT_A;
    for (size_t i = 0; i < IMAGE_LEN; i++) {
        for (uint8_t mask : {0x01, 0x80, 0xFF}) {
            restore(good);
            hal_native_eeprom()[base + i] ^= mask;
            params_t p = set_c(), q = set_c();
            EXPECT_EQ(store_load(&p, nullptr), 0) << "byte " << i << " mask " << (int)mask;
            EXPECT_TRUE(same(p, q)) << "byte " << i;
        }
    }
}

TEST_F(Store, CorruptEachByteOfEitherSlotFallsBackNeverMixes) {
    params_t a = set_a(), b = set_b();
    std::vector<uint8_t> s0 = snapshot();
    ASSERT_EQ(store_save(&a), 1);
    std::vector<uint8_t> s1 = snapshot();
    ASSERT_EQ(store_save(&b), 1);
    std::vector<uint8_t> good = snapshot();
    int slot_a = changed_slot(s0, s1), slot_b = changed_slot(s1, good);
    ASSERT_GE(slot_a, 0);
    ASSERT_GE(slot_b, 0);
    ASSERT_NE(slot_a, slot_b);
    for (int s = 0; s < 2; s++) {
        uint16_t base = s ? STORE_SLOT_B : STORE_SLOT_A;
        for (size_t i = 0; i < IMAGE_LEN + 4; i++) {
            restore(good);
            hal_native_eeprom()[base + i] ^= 0x5A;
            params_t p = set_c();
            ASSERT_EQ(store_load(&p, nullptr), 1) << "slot " << s << " byte " << i;
            bool in_image = i < IMAGE_LEN;
            const params_t &expect = (s == slot_b && in_image) ? a : b;
            EXPECT_TRUE(same(p, expect)) << "slot " << s << " byte " << i
                                         << (same(p, a)   ? " got old"
                                             : same(p, b) ? " got new"
                                                          : " got a MIX");
        }
    }
}

/* Power cut after n byte writes of a save, for every n: after the "reboot" the store holds
 * the complete old set or the complete new set, never a mix; once the new one is there it stays. */
static void power_cut_sweep(bool two_old_images) {
    params_t a = set_a(), b = set_b(), c = set_c();
    if (two_old_images) {
        ASSERT_EQ(store_save(&c), 1);
    }
    ASSERT_EQ(store_save(&a), 1);
    std::vector<uint8_t> old_image = snapshot();
    uint32_t w0 = hal_native_eeprom_writes();
    ASSERT_EQ(store_save(&b), 1);
    uint32_t W = hal_native_eeprom_writes() - w0;
    ASSERT_GE(W, 2u);
    bool seen_new = false;
    for (uint32_t n = 0; n <= W + 2; n++) {
        restore(old_image);
        hal_native_eeprom_set_write_budget((int32_t)n);
        uint8_t ok = store_save(&b);
        hal_native_eeprom_set_write_budget(-1);
        if (n < W) {
            EXPECT_EQ(ok, 0) << "save with power lost after " << n << " of " << W << " writes reported success";
        }
        params_t p = set_c();
        if (two_old_images) {
            ASSERT_EQ(store_load(&p, nullptr), 1) << "n=" << n;
        } else {
            ASSERT_EQ(store_load(&p, nullptr), 1) << "old image lost at n=" << n;
        }
        bool is_old = same(p, a), is_new = same(p, b);
        EXPECT_TRUE(is_old || is_new) << "mixed or foreign set after a cut at write " << n << " of " << W;
        if (n == 0) {
            EXPECT_TRUE(is_old);
        }
        if (n >= W) {
            EXPECT_TRUE(is_new) << n;
        }
        if (seen_new) {
            EXPECT_TRUE(is_new) << "went back to old at n=" << n;
        }
        seen_new |= is_new;
    }
}

TEST_F(Store, PowerCutAtEachByteOneOldImage) { power_cut_sweep(false); }
TEST_F(Store, PowerCutAtEachByteTwoOldImages) { power_cut_sweep(true); }

TEST_F(Store, PowerCutDuringFirstSaveLeavesNothingOrNew) {
    params_t b = set_b();
    uint32_t w0 = hal_native_eeprom_writes();
    ASSERT_EQ(store_save(&b), 1);
    uint32_t W = hal_native_eeprom_writes() - w0;
    for (uint32_t n = 0; n < W; n++) {
        wipe();
        hal_native_eeprom_set_write_budget((int32_t)n);
        store_save(&b);
        hal_native_eeprom_set_write_budget(-1);
        params_t p = set_c();
        uint8_t r = store_load(&p, nullptr);
        if (r) {
            EXPECT_TRUE(same(p, b)) << n;
        } else
            EXPECT_TRUE(same(p, set_c())) << n;
        if (n + 1 < W) {
            EXPECT_EQ(r, 0) << "image valid before its last write, n=" << n;
        }
    }
}

/* 2j: docs/protocol.md: "the valid slot (... every value in range, cross rules) with the newest
 * generation wins". A newer image whose values are each in range but break a rule is not valid:
 * the older valid image is loaded, not the defaults. */
TEST_F(Store, NewestSlotBreakingARuleLosesToTheOlderValidSlot) {
    std::vector<uint32_t> older = def_values(), newer = def_values();
    older[0] = f2u(3.5f); /* k_x: marks the older image */
    const size_t u_max = row_index("u_max"), u_full_scale = row_index("u_full_scale");
    newer[u_max] = f2u(40.0f);        /* u_max 40 N: in its range [0, 500] ... */
    newer[u_full_scale] = f2u(30.0f); /* ... but above u_full_scale: breaks u_max <= u_full_scale */
    put_image(STORE_SLOT_A, handmade_image(10, older));
    put_image(STORE_SLOT_B, handmade_image(11, newer));
    params_t p = set_a();
    ASSERT_EQ(store_load(&p, nullptr), 1) << "the older image is valid";
    EXPECT_FLOAT_EQ(p.k_x, 3.5f);
    EXPECT_FLOAT_EQ(p.u_max, 30.0f);
    /* and a save does not overwrite the image that was loaded */
    ASSERT_EQ(store_save(&p), 1);
    EXPECT_EQ(hal_native_eeprom()[STORE_SLOT_A], STORE_COMMIT) << "slot A (loaded) kept";
    params_t q = set_b();
    ASSERT_EQ(store_load(&q, nullptr), 1);
    EXPECT_TRUE(same(p, q));
}

TEST_F(Store, OnlyImageBreakingARuleLoadsNothing) {
    std::vector<uint32_t> v = def_values();
    v[row_index("u_max")] = f2u(40.0f); /* u_max > u_full_scale (30) */
    put_image(STORE_SLOT_A, handmade_image(3, v));
    params_t p = set_c(), q = set_c();
    EXPECT_EQ(store_load(&p, nullptr), 0);
    EXPECT_TRUE(same(p, q));
}
