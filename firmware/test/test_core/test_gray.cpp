/* Gray-code absolute encoder: decoding against the definition, calibration window and angle. */
#include <gtest/gtest.h>

#include <math.h>

#include "gray.h"
#include "test_util.h"

/* Binary from Gray by the definition: b_i = XOR of g_j for all j >= i (bit-by-bit loop). */
static uint8_t def_gray_to_binary(uint8_t g) {
    uint8_t b = 0;
    for (int i = 7; i >= 0; i--) {
        int x = 0;
        for (int j = i; j <= 7; j++) x ^= (g >> j) & 1;
        b |= (uint8_t)(x << i);
    }
    return b;
}

TEST(Gray, AllCodesToBinaryMatchDefinition) {
    for (int g = 0; g < 256; g++) EXPECT_EQ(gray_to_binary((uint8_t)g), def_gray_to_binary((uint8_t)g)) << "gray " << g;
}

TEST(Gray, FromBinaryMatchesDefinitionAndRoundTrips) {
    for (int b = 0; b < 256; b++) {
        EXPECT_EQ(gray_from_binary((uint8_t)b), (uint8_t)(b ^ (b >> 1))) << "binary " << b;
        EXPECT_EQ(gray_to_binary(gray_from_binary((uint8_t)b)), b);
        EXPECT_EQ(gray_from_binary(gray_to_binary((uint8_t)b)), b);
    }
}

TEST(Gray, NeighbouringCodesDifferInOneBit) {
    for (int b = 0; b < 255; b++) {
        uint8_t d = (uint8_t)(gray_from_binary((uint8_t)b) ^ gray_from_binary((uint8_t)(b + 1)));
        EXPECT_EQ(__builtin_popcount(d), 1) << b;
    }
}

/* The defaults of param_table.def: window 77..228, zero 152.5, 0.0046927 rad per count. */
static gray_cal_t default_cal(uint8_t invert = 0) {
    gray_cal_t c;
    c.min_code = 77;
    c.max_code = 228;
    c.invert = invert;
    c.zero_code = 152.5f;
    c.rad_per_count = 0.0046927f;
    return c;
}

TEST(Gray, WindowEdges) {
    gray_cal_t c = default_cal();
    for (int code = 0; code < 256; code++) {
        uint8_t out_code = 0xAA;
        float th = 123.0f;
        uint8_t ok = gray_angle(&c, tu::ref_gray((uint8_t)code), &out_code, &th);
        bool inside = code >= 77 && code <= 228;
        EXPECT_EQ(ok, inside ? 1 : 0) << "code " << code;
        if (inside) {
            EXPECT_EQ(out_code, code);
        } else {
            EXPECT_EQ(th, 123.0f) << "theta must be untouched for invalid code " << code;
        }
    }
}

TEST(Gray, AngleAtWindowEdgesIsMinus20p3AndPlus20p3Degrees) {
    gray_cal_t c = default_cal();
    const double edge = 20.3 * M_PI / 180.0; /* 0.35430 rad */
    const double one_count = 0.0046927;
    uint8_t code;
    float th = 0;
    ASSERT_EQ(gray_angle(&c, tu::ref_gray(77), &code, &th), 1);
    EXPECT_NEAR(th, -edge, one_count);
    EXPECT_NEAR(th, (77 - 152.5) * 0.0046927, 1e-5); /* exact calibration formula */
    ASSERT_EQ(gray_angle(&c, tu::ref_gray(228), &code, &th), 1);
    EXPECT_NEAR(th, +edge, one_count);
    EXPECT_NEAR(th, (228 - 152.5) * 0.0046927, 1e-5);
    ASSERT_EQ(gray_angle(&c, tu::ref_gray(152), &code, &th), 1);
    EXPECT_NEAR(th, -0.5 * 0.0046927, 1e-6);
}

TEST(Gray, InvertFlipsTheSign) {
    gray_cal_t c = default_cal(0), ci = default_cal(1);
    for (int code = 77; code <= 228; code++) {
        uint8_t k;
        float a = 0, b = 0;
        ASSERT_EQ(gray_angle(&c, tu::ref_gray((uint8_t)code), &k, &a), 1);
        ASSERT_EQ(gray_angle(&ci, tu::ref_gray((uint8_t)code), &k, &b), 1);
        EXPECT_FLOAT_EQ(a, -b) << code;
        EXPECT_NEAR(b, -(code - 152.5) * 0.0046927, 1e-5);
    }
}

TEST(Gray, RawPortIsGrayNotBinary) {
    /* binary 100 read as if it were Gray decodes to something else: the port carries Gray. */
    gray_cal_t c = default_cal();
    uint8_t k = 0;
    float th;
    gray_angle(&c, tu::ref_gray(100), &k, &th);
    EXPECT_EQ(k, 100);
    EXPECT_NEAR(th, (100 - 152.5) * 0.0046927, 1e-5);
}
