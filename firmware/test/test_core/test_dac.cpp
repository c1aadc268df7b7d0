/* MCP4921 command word (datasheet DS21897, register 5-1) and u -> code / direction. */
#include <gtest/gtest.h>

#include <math.h>

#include <algorithm>

#include "dac_word.h"

TEST(DacWord, DatasheetBitLayout) {
    /* bit15 A/B = 0, bit14 BUF = 0, bit13 GA = 1 (1x), bit12 SHDN = 1, bits 11..0 data */
    EXPECT_EQ(dac_word(0), 0x3000);
    EXPECT_EQ(dac_word(4095), 0x3FFF);
    EXPECT_EQ(dac_word(2048), 0x3800);
    EXPECT_EQ(dac_word(1), 0x3001);
    EXPECT_EQ(dac_word(0x0A5A), 0x3A5A);
    for (uint32_t c = 0; c <= 4095; c++) {
        uint16_t w = dac_word((uint16_t)c);
        EXPECT_EQ((w >> 15) & 1, 0) << c;
        EXPECT_EQ((w >> 14) & 1, 0) << c;
        EXPECT_EQ((w >> 13) & 1, 1) << c;
        EXPECT_EQ((w >> 12) & 1, 1) << c;
        EXPECT_EQ(w & 0x0FFF, c);
    }
}

TEST(DacWord, CodeClampedTo4095) {
    EXPECT_EQ(dac_word(4096), 0x3FFF);
    EXPECT_EQ(dac_word(0xFFFF), 0x3FFF);
}

static dac_cfg_t cfg(float u_max, float fs, float db = 0.0f, uint8_t inv = 0) {
    dac_cfg_t c;
    c.u_max = u_max;
    c.u_full_scale = fs;
    c.deadband = db;
    c.comp = 0.0f;
    c.dir_invert = inv;
    return c;
}

TEST(DacFromU, ScalingExactValues) {
    dac_cfg_t c = cfg(30.0f, 30.0f);
    /* code = |u| / u_full_scale * 4095 */
    EXPECT_EQ(dac_from_u(&c, 0.0f).code, 0);
    EXPECT_EQ(dac_from_u(&c, 30.0f).code, 4095);
    EXPECT_EQ(dac_from_u(&c, 10.0f).code, 1365); /* 10/30*4095 = 1365 exactly */
    EXPECT_EQ(dac_from_u(&c, 6.0f).code, 819);   /* 6/30*4095 = 819 */
    EXPECT_EQ(dac_from_u(&c, -20.0f).code, 2730);
    dac_cfg_t d = cfg(5000.0f, 4095.0f); /* one newton per code */
    for (int k = 0; k <= 4095; k += 13) EXPECT_EQ(dac_from_u(&d, (float)k).code, k) << k;
}

/* The rounding rule (dac_word.cpp: round to nearest; dac_word.h does not say): code =
 * floor(|u| / u_full_scale * 4095 + 0.5). Half scale 15 N -> 2047.5 -> 2048. */
TEST(DacFromU, HalfScaleRoundsTo2048) {
    dac_cfg_t c = cfg(30.0f, 30.0f);
    EXPECT_EQ(dac_from_u(&c, 15.0f).code, 2048);
    EXPECT_EQ(dac_from_u(&c, 7.5f).code, 1024); /* 1023.75 */
    EXPECT_EQ(dac_from_u(&c, 0.01f).code, 1);   /* 1.365 */
    EXPECT_EQ(dac_from_u(&c, 0.003f).code, 0);  /* 0.4095 */
    EXPECT_EQ(dac_from_u(&c, 29.999f).code, 4095);
}

TEST(DacFromU, NonIntegralCodesRoundToNearest) {
    dac_cfg_t c = cfg(30.0f, 30.0f);
    for (float u = 0.013f; u < 30.0f; u += 0.37f) {
        double exact = (double)u / 30.0 * 4095.0;
        uint16_t code = dac_from_u(&c, u).code;
        EXPECT_LE(fabs(code - exact), 1.0) << u;
        double frac = exact - floor(exact);
        if (fabs(frac - 0.5) > 1e-3) {
            EXPECT_EQ(code, (uint16_t)floor(exact + 0.5)) << u << " " << exact;
        }
    }
}

TEST(DacFromU, SaturationAtUMax) {
    dac_cfg_t c = cfg(20.0f, 30.0f);
    dac_cmd_t r = dac_from_u(&c, 25.0f);
    EXPECT_FLOAT_EQ(r.u_sat, 20.0f);
    EXPECT_EQ(r.saturated, 1);
    EXPECT_EQ(r.code, 2730);
    EXPECT_EQ(r.direction, 1);
    r = dac_from_u(&c, -1000.0f);
    EXPECT_FLOAT_EQ(r.u_sat, -20.0f);
    EXPECT_EQ(r.saturated, 1);
    EXPECT_EQ(r.code, 2730);
    EXPECT_EQ(r.direction, 0);
    /* u_sat is the force the code delivers: 19 N -> round(19/30*4095) = 2594 -> 2594*30/4095 N */
    r = dac_from_u(&c, 19.0f);
    EXPECT_EQ(r.code, 2594);
    EXPECT_FLOAT_EQ(r.u_sat, 2594.0f * 30.0f / 4095.0f);
    EXPECT_EQ(r.saturated, 0);
    r = dac_from_u(&c, -19.0f);
    EXPECT_FLOAT_EQ(r.u_sat, -2594.0f * 30.0f / 4095.0f);
    EXPECT_EQ(r.saturated, 0);
}

/* docs/protocol.md "Actuator output": code = round(|u| / u_full_scale * 4095), at most 4095 and at most the
 * code of u_max, floor(u_max / u_full_scale * 4095 + 0.01): the force a code delivers is never above u_max
 * (rounding to nearest alone could pass it by half a step). Codes by hand. */
TEST(DacFromU, RoundingNeverPassesUMax) {
    /* u_max 5 N of 30 N: 5 / 30 * 4095 = 682.5; round gives 683 (5.0037 N > 5 N), u_max's code is 682 */
    dac_cfg_t c = cfg(5.0f, 30.0f);
    dac_cmd_t r = dac_from_u(&c, 5.0f);
    EXPECT_EQ(r.code, 682);
    EXPECT_FLOAT_EQ(r.u_sat, 682.0f * 30.0f / 4095.0f); /* 4.99634 N */
    EXPECT_LE(r.u_sat, 5.0f);
    EXPECT_EQ(r.saturated, 0) << "5 N is not clipped by u_max 5 N";
    EXPECT_EQ(r.direction, 1);
    r = dac_from_u(&c, -50.0f); /* clipped to -5 N: the same code, towards -x */
    EXPECT_EQ(r.code, 682);
    EXPECT_FLOAT_EQ(r.u_sat, -682.0f * 30.0f / 4095.0f);
    EXPECT_EQ(r.saturated, 1);
    EXPECT_EQ(r.direction, 0);
    EXPECT_EQ(dac_from_u(&c, 4.999f).code, 682); /* 682.36 */
    EXPECT_EQ(dac_from_u(&c, 4.997f).code, 682); /* 682.09 */
    EXPECT_EQ(dac_from_u(&c, 4.99f).code, 681);  /* 681.14: below u_max's code, plain rounding */

    /* u_max 10.005 N: 1365.68, so u_max's code is 1365; 10.004 N (1365.55) would round to 1366 */
    c = cfg(10.005f, 30.0f);
    EXPECT_EQ(dac_from_u(&c, 10.004f).code, 1365);
    EXPECT_EQ(dac_from_u(&c, 11.0f).code, 1365);
    EXPECT_EQ(dac_from_u(&c, 10.0f).code, 1365);  /* 1365 exactly */
    EXPECT_EQ(dac_from_u(&c, 9.996f).code, 1364); /* 1364.45 */

    /* a u_max that is an exact code keeps it: 20 N of 30 N is 2730, 30 N of 30 N is 4095 */
    c = cfg(20.0f, 30.0f);
    EXPECT_EQ(dac_from_u(&c, 20.0f).code, 2730);
    EXPECT_EQ(dac_from_u(&c, 19.999f).code, 2730); /* 2729.86 */
    c = cfg(30.0f, 30.0f);
    EXPECT_EQ(dac_from_u(&c, 30.0f).code, 4095);
    EXPECT_EQ(dac_from_u(&c, 29.997f).code, 4095); /* 4094.59 */

    /* a u_max below one step: 0.005 N of 30 N is 0.68 of a step, code 0 (round alone would give 1) */
    c = cfg(0.005f, 30.0f);
    r = dac_from_u(&c, 1.0f);
    EXPECT_EQ(r.code, 0);
    EXPECT_EQ(r.u_sat, 0.0f);
    EXPECT_EQ(r.direction, 0);
    EXPECT_EQ(r.saturated, 1);
}

/* The same rule over many u_max and u, the documented formula evaluated here in double (values within a
 * thousandth of a step of a rounding boundary are skipped: float and double may fall either side). */
TEST(DacFromU, CodeIsTheDocumentedMinimum) {
    for (float u_max = 0.05f; u_max <= 30.0f; u_max += 0.731f) {
        dac_cfg_t c = cfg(u_max, 30.0f);
        const double s_max = (double)u_max / 30.0 * 4095.0 + 0.01;
        for (float u = -32.0f; u <= 32.0f; u += 0.0917f) {
            const double m = std::min(fabs((double)u), (double)u_max);
            const double s = m / 30.0 * 4095.0 + 0.5;
            if (fabs(s - floor(s + 0.5)) < 1e-3 || fabs(s_max - floor(s_max + 0.5)) < 1e-3) continue;
            const double expect = std::min(floor(s), floor(s_max));
            const dac_cmd_t r = dac_from_u(&c, u);
            ASSERT_EQ(r.code, (uint16_t)expect) << "u_max " << u_max << " u " << u;
            /* at most u_max (+ the documented hundredth of a step) */
            EXPECT_LE((double)r.code * 30.0 / 4095.0, (double)u_max + 0.01 * 30.0 / 4095.0)
                << "u_max " << u_max << " u " << u;
        }
    }
}

TEST(DacFromU, UMaxAboveFullScaleClampsCode) {
    dac_cfg_t c = cfg(100.0f, 30.0f);
    dac_cmd_t r = dac_from_u(&c, 60.0f);
    EXPECT_EQ(r.code, 4095);
    EXPECT_FLOAT_EQ(r.u_sat, 30.0f); /* the DAC clips at full scale: 30 N is what is applied */
}

TEST(DacFromU, DeadBand) {
    /* Reading of the contract: |u| below the dead band gives code 0; above it the plain
     * scaling applies (no offset / compensation). */
    dac_cfg_t c = cfg(5000.0f, 4095.0f, 10.0f);
    EXPECT_EQ(dac_from_u(&c, 9.5f).code, 0);
    EXPECT_EQ(dac_from_u(&c, -9.5f).code, 0);
    EXPECT_EQ(dac_from_u(&c, 0.0f).code, 0);
    EXPECT_EQ(dac_from_u(&c, 11.0f).code, 11);
    EXPECT_EQ(dac_from_u(&c, -200.0f).code, 200);
}

TEST(DacFromU, DirectionFromSignAndInvert) {
    dac_cfg_t c = cfg(30.0f, 30.0f, 0.0f, 0);
    dac_cfg_t ci = cfg(30.0f, 30.0f, 0.0f, 1);
    EXPECT_EQ(dac_from_u(&c, 1.0f).direction, 1);
    EXPECT_EQ(dac_from_u(&c, -1.0f).direction, 0);
    EXPECT_EQ(dac_from_u(&ci, 1.0f).direction, 0);
    EXPECT_EQ(dac_from_u(&ci, -1.0f).direction, 1);
    EXPECT_EQ(dac_from_u(&c, 0.0f).direction, 0);
    /* code does not depend on the inversion */
    EXPECT_EQ(dac_from_u(&ci, -10.0f).code, 1365);
}

TEST(DacFromU, NonFiniteGivesZero) {
    dac_cfg_t c = cfg(30.0f, 30.0f);
    const float bad[] = {NAN, -NAN, INFINITY, -INFINITY};
    for (float u : bad) {
        dac_cmd_t r = dac_from_u(&c, u);
        EXPECT_EQ(r.code, 0);
        EXPECT_EQ(r.u_sat, 0.0f);
        EXPECT_FALSE(isnan(r.u_sat));
    }
}
