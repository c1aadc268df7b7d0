/* Parameter table: defaults, descriptors, range checks and table hash. */
#include <gtest/gtest.h>

#include <math.h>

#include "def_table.h"
#include "params.h"
#include "protocol_codes.h"
#include "test_util.h"

using tu::f2u;

TEST(Params, DefaultsByHandFromTheDefFile) {
    params_t p;
    memset(&p, 0xCC, sizeof p);
    params_defaults(&p);
    EXPECT_EQ(p.gray_min_code, 77);
    EXPECT_EQ(p.gray_max_code, 228);
    EXPECT_FLOAT_EQ(p.theta_zero_code, 152.5f);
    EXPECT_FLOAT_EQ(p.theta_rad_per_count, 0.0046927f);
    EXPECT_FLOAT_EQ(p.u_max, 30.0f);
    EXPECT_FLOAT_EQ(p.u_full_scale, 30.0f);
    EXPECT_EQ(p.estimator, 1);
    EXPECT_EQ(p.dir_invert, 0);
    /* the default design's reach sweep at 30 N (pendulum gains; docs/control.md "Reach"): 0.0462 rad, the
     * window 0.9 of it on the 0.0005 rad grid */
    EXPECT_FLOAT_EQ(p.capture_window, 0.0415f);
    EXPECT_FLOAT_EQ(p.capture_reach, 0.0462f);
    EXPECT_FLOAT_EQ(p.catch_wide_theta, 1.0f);
    EXPECT_EQ(p.capture_ticks, 20);
    EXPECT_EQ(p.jog_max_counts,
              15); /* 0.075 m/s at 5e-5 m per count: a coasting jog meets the end stop below 0.10 m/s */
    EXPECT_EQ(p.jog_dac_code, 600);
    EXPECT_FLOAT_EQ(p.x_m_per_count, 5.0e-5f);
    EXPECT_FLOAT_EQ(p.angle_limit, 0.30f);
    EXPECT_FLOAT_EQ(p.cart_soft_limit, 0.40f);
    EXPECT_FLOAT_EQ(p.obs_a00, 1.0f);
}

TEST(Params, TableMatchesDefFileRowByRow) {
    std::vector<tu::def_row> rows = tu::load_def();
    ASSERT_EQ(rows.size(), 83u) << "param_table.def not found or not parsed: " << tu::def_path();
    ASSERT_EQ(params_count(), rows.size());
    params_t p;
    params_defaults(&p);
    for (size_t i = 0; i < rows.size(); i++) {
        const tu::def_row &r = rows[i];
        const param_desc_t *d = params_desc_at((uint8_t)i);
        ASSERT_NE(d, nullptr);
        EXPECT_EQ(d->id, r.id) << r.name;
        EXPECT_STREQ(d->name, r.name.c_str());
        int t = r.type == "U8" ? PT_U8 : r.type == "U16" ? PT_U16 : PT_F32;
        EXPECT_EQ(d->type, t) << r.name;
        EXPECT_EQ(d->flags & PF_LIVE, r.live ? PF_LIVE : 0) << r.name;
        EXPECT_FLOAT_EQ(d->def, r.def) << r.name;
        EXPECT_FLOAT_EQ(d->min, r.min) << r.name;
        EXPECT_FLOAT_EQ(d->max, r.max) << r.name;
        EXPECT_EQ(params_find((uint8_t)r.id), d) << r.name;
        EXPECT_EQ(params_get_raw(&p, d), tu::def_raw(r)) << r.name;
        EXPECT_EQ(params_check_raw(d, tu::def_raw(r)), ERR_OK) << r.name << " default out of its own range";
    }
    EXPECT_EQ(params_desc_at((uint8_t)rows.size()), nullptr);
}

TEST(Params, FindUnknownIds) {
    EXPECT_EQ(params_find(0), nullptr);
    EXPECT_EQ(params_find(6), nullptr);
    EXPECT_EQ(params_find(200), nullptr);
    EXPECT_EQ(params_find(255), nullptr);
    ASSERT_NE(params_find(3), nullptr);
    EXPECT_STREQ(params_find(3)->name, "k_theta");
}

TEST(Params, TableHashMatchesIndependentPython) {
    /* Computed over param_table.def, independently of the firmware:
     * python3 -c "import re,struct,binascii; T={'U8':0,'U16':1,'F32':2}; \
     *   f=lambda s: struct.pack('<f',float(s.strip().rstrip('f'))); \
     *   R=[m.groups() for m in (re.match(r'\s*PARAM\(\s*(\d+),\s*(\w+),\s*(\w+),\s*([^,]+),\s*([^,]+),\s*([^,]+),',l) \
     *      for l in open('firmware/src/param_table.def')) if m]; \
     *   print(hex(binascii.crc_hqx(b''.join(bytes([int(i),T[t]])+n.encode()+b'\0'+f(d)+f(a)+f(b) \
     *      for i,n,t,d,a,b in R),0xFFFF)))"
     * -> 0x52dd (83 rows: issue 23's time-varying start 100-102; 0x35d4 with 80: issue 23's held_start 7; 0x3858 with 79 rows: issue 20's design_id 99, ARM's gate on the shipped gains; 0x034c with 78 rows: issue 19's stopping parameters 90-96 and the jog's speed governor 97, issue 20's
     * friction compensation 98, the wide catch off, capture_window 0.0415 and
     * capture_reach 0.0462 from the reach sweep; 0xeae3 without 98; 0x65d0 without 97; 0xcaa0 with 0.041 and 0.0461 from a sweep whose refinement skipped a point; 0x7e9c before that; 0xa0e4 with 69,
     * the wide catch's 119-123; 0x29cb with 64, when issue 13 added obs_l40, obs_l41 and
     * the catch's 110-118; 0x693a with the 53 rows
     * of issue 11's home_* parameters, 0xee98 with 49). Re-run and update when the table changes. */
    EXPECT_EQ(params_table_hash(), 0x52dd);
}

TEST(Params, HashRecomputedFromParsedDef) {
    /* same rule, computed here from the run-time parse with the reference CRC */
    std::vector<tu::def_row> rows = tu::load_def();
    ASSERT_FALSE(rows.empty());
    std::vector<uint8_t> b;
    for (const auto &r : rows) {
        b.push_back((uint8_t)r.id);
        b.push_back(r.type == "U8" ? 0 : r.type == "U16" ? 1 : 2);
        b.insert(b.end(), r.name.begin(), r.name.end());
        b.push_back(0);
        tu::put_u32(b, f2u(r.def));
        tu::put_u32(b, f2u(r.min));
        tu::put_u32(b, f2u(r.max));
    }
    EXPECT_EQ(params_table_hash(), tu::ref_crc16(b.data(), b.size()));
}

TEST(Params, CheckRawF32) {
    const param_desc_t *d = params_find(PID_u_max); /* 0 .. 500 */
    ASSERT_NE(d, nullptr);
    EXPECT_EQ(params_check_raw(d, f2u(0.0f)), ERR_OK);
    EXPECT_EQ(params_check_raw(d, f2u(500.0f)), ERR_OK);
    EXPECT_EQ(params_check_raw(d, f2u(250.5f)), ERR_OK);
    EXPECT_EQ(params_check_raw(d, f2u(500.001f)), ERR_OUT_OF_RANGE);
    EXPECT_EQ(params_check_raw(d, f2u(-0.001f)), ERR_OUT_OF_RANGE);
    EXPECT_EQ(params_check_raw(d, f2u(1e30f)), ERR_OUT_OF_RANGE);
    EXPECT_EQ(params_check_raw(d, 0x7FC00000u), ERR_NOT_A_NUMBER); /* quiet NaN */
    EXPECT_EQ(params_check_raw(d, 0xFFC00000u), ERR_NOT_A_NUMBER); /* negative NaN */
    EXPECT_EQ(params_check_raw(d, 0x7F800001u), ERR_NOT_A_NUMBER); /* signalling NaN */
    EXPECT_EQ(params_check_raw(d, f2u(INFINITY)), ERR_NOT_A_NUMBER);
    EXPECT_EQ(params_check_raw(d, f2u(-INFINITY)), ERR_NOT_A_NUMBER);
    const param_desc_t *k = params_find(PID_k_x);
    EXPECT_EQ(params_check_raw(k, f2u(-100000.0f)), ERR_OK);
    EXPECT_EQ(params_check_raw(k, f2u(-100001.0f)), ERR_OUT_OF_RANGE);
}

TEST(Params, CheckRawIntegers) {
    const param_desc_t *e = params_find(PID_estimator); /* U8 0..1 */
    ASSERT_NE(e, nullptr);
    EXPECT_EQ(params_check_raw(e, 0), ERR_OK);
    EXPECT_EQ(params_check_raw(e, 1), ERR_OK);
    EXPECT_EQ(params_check_raw(e, 2), ERR_OUT_OF_RANGE);
    EXPECT_EQ(params_check_raw(e, 0xFFFFFFFFu), ERR_OUT_OF_RANGE);
    EXPECT_EQ(params_check_raw(e, f2u(1.0f)), ERR_OUT_OF_RANGE); /* float bits are not the integer */
    const param_desc_t *g = params_find(PID_gray_min_code);      /* U8 0..255 */
    EXPECT_EQ(params_check_raw(g, 255), ERR_OK);
    EXPECT_EQ(params_check_raw(g, 256), ERR_OUT_OF_RANGE); /* must not wrap to 0 */
    EXPECT_EQ(params_check_raw(g, 0x100 + 77), ERR_OUT_OF_RANGE);
    const param_desc_t *j = params_find(PID_jog_dac_code); /* U16 0..4095 */
    EXPECT_EQ(params_check_raw(j, 4095), ERR_OK);
    EXPECT_EQ(params_check_raw(j, 4096), ERR_OUT_OF_RANGE);
    EXPECT_EQ(params_check_raw(j, 0x10000), ERR_OUT_OF_RANGE);
    const param_desc_t *c = params_find(PID_capture_ticks); /* U16 1..1000 */
    EXPECT_EQ(params_check_raw(c, 0), ERR_OUT_OF_RANGE);
    EXPECT_EQ(params_check_raw(c, 1), ERR_OK);
    EXPECT_EQ(params_check_raw(c, 1000), ERR_OK);
    EXPECT_EQ(params_check_raw(c, 1001), ERR_OUT_OF_RANGE);
}

TEST(Params, PutGetRaw) {
    params_t p;
    params_defaults(&p);
    params_put_raw(&p, params_find(PID_k_xdot), f2u(-1.5f));
    EXPECT_FLOAT_EQ(p.k_xdot, -1.5f);
    params_put_raw(&p, params_find(PID_capture_ticks), 321);
    EXPECT_EQ(p.capture_ticks, 321);
    params_put_raw(&p, params_find(PID_dir_invert), 1);
    EXPECT_EQ(p.dir_invert, 1);
    EXPECT_EQ(params_get_raw(&p, params_find(PID_capture_ticks)), 321u);
    EXPECT_EQ(params_get_raw(&p, params_find(PID_k_xdot)), f2u(-1.5f));
    EXPECT_EQ(params_get_raw(&p, params_find(PID_dir_invert)), 1u);
    /* neighbours untouched */
    EXPECT_EQ(params_get_raw(&p, params_find(PID_k_x)), tu::def_raw(tu::load_def().at(0)));
}

TEST(Params, CheckSetCrossRules) {
    params_t p;
    params_defaults(&p);
    uint8_t bad = 0;
    EXPECT_EQ(params_check_set(&p, &bad), ERR_OK);
    p.gray_min_code = 228;
    p.gray_max_code = 228;
    bad = 0;
    EXPECT_EQ(params_check_set(&p, &bad), ERR_PARAMS_INVALID);
    EXPECT_TRUE(bad == PID_gray_min_code || bad == PID_gray_max_code) << (int)bad;
    p.gray_min_code = 230;
    EXPECT_EQ(params_check_set(&p, &bad), ERR_PARAMS_INVALID);
    p.gray_min_code = 150; /* theta_zero_code 152.5 stays inside the window */
    p.gray_max_code = 155;
    EXPECT_EQ(params_check_set(&p, &bad), ERR_OK);
    /* u_comp above u_max would drive every nonzero u at u_max: refused, blamed on u_comp */
    p.u_comp = 30.5f;
    bad = 0;
    EXPECT_EQ(params_check_set(&p, &bad), ERR_PARAMS_INVALID);
    EXPECT_EQ(bad, PID_u_comp);
    p.u_comp = 30.0f;
    EXPECT_EQ(params_check_set(&p, &bad), ERR_OK);
}
