/* The identification signals (excite.cpp): payload checks and the generated commands. */
#include <gtest/gtest.h>

#include <algorithm>

#include <math.h>
#include <string.h>

#include "excite.h"
#include "protocol_codes.h"

namespace {
const float T = 0.01f;

std::vector<uint8_t> payload(uint8_t signal, float a, float d, float f0 = 0.0f, float f1 = 0.0f) {
    std::vector<uint8_t> p(EXCITE_PAYLOAD_LEN);
    p[0] = signal;
    float v[4] = {a, d, f0, f1};
    memcpy(&p[1], v, sizeof v); /* little-endian host, as the wire */
    return p;
}

uint8_t parse(const std::vector<uint8_t> &p, excite_t *e, uint8_t *field, float u_max = 30.0f) {
    return excite_parse(p.data(), (uint8_t)p.size(), u_max, T, e, field);
}
} // namespace

TEST(Excite, RefusesWhatIsOutsideItsLimitsNamingTheField) {
    excite_t e;
    uint8_t f;
    std::vector<uint8_t> p = payload(EXCITE_STEP, 5.0f, 1.0f);
    EXPECT_EQ(excite_parse(p.data(), 16, 30.0f, T, &e, &f), ERR_BAD_LENGTH);
    EXPECT_EQ(parse(payload(4, 5.0f, 1.0f), &e, &f), ERR_OUT_OF_RANGE);
    EXPECT_EQ(f, EXCITE_FIELD_SIGNAL);
    EXPECT_EQ(parse(payload(EXCITE_STEP, 31.0f, 1.0f), &e, &f), ERR_OUT_OF_RANGE); /* above u_max */
    EXPECT_EQ(f, EXCITE_FIELD_AMPLITUDE);
    EXPECT_EQ(parse(payload(EXCITE_STEP, 0.0f, 1.0f), &e, &f), ERR_OUT_OF_RANGE);
    EXPECT_EQ(f, EXCITE_FIELD_AMPLITUDE);
    EXPECT_EQ(parse(payload(EXCITE_STEP, 5.0f, 30.5f), &e, &f), ERR_OUT_OF_RANGE);
    EXPECT_EQ(f, EXCITE_FIELD_DURATION);
    EXPECT_EQ(parse(payload(EXCITE_STEP, 5.0f, 0.0f), &e, &f), ERR_OUT_OF_RANGE);
    EXPECT_EQ(f, EXCITE_FIELD_DURATION);
    EXPECT_EQ(parse(payload(EXCITE_STEP, NAN, 1.0f), &e, &f), ERR_NOT_A_NUMBER);
    EXPECT_EQ(f, EXCITE_FIELD_AMPLITUDE);
    EXPECT_EQ(parse(payload(EXCITE_CHIRP, 5.0f, 1.0f, 2.0f, 1.0f), &e, &f), ERR_OUT_OF_RANGE);
    EXPECT_EQ(f, EXCITE_FIELD_F_END);
    EXPECT_EQ(parse(payload(EXCITE_CHIRP, 5.0f, 1.0f, 0.0f, 1.0f), &e, &f), ERR_OUT_OF_RANGE);
    EXPECT_EQ(f, EXCITE_FIELD_F_START);
    EXPECT_EQ(parse(payload(EXCITE_CHIRP, 5.0f, 1.0f, 1.0f, 11.0f), &e, &f), ERR_OUT_OF_RANGE);
    EXPECT_EQ(parse(payload(EXCITE_PRBS, 5.0f, 1.0f, 60.0f), &e, &f), ERR_OUT_OF_RANGE);
    EXPECT_EQ(f, EXCITE_FIELD_F_START);
    /* a PRBS needs one bit within the experiment: 0.5 bit/s over 1 s is refused, 1 bit/s over 1 s taken;
       the fuzzer's f_start of 1e-30 (a bit period past uint16_t, undefined behaviour) is refused too */
    EXPECT_EQ(parse(payload(EXCITE_PRBS, 5.0f, 1.0f, 0.5f), &e, &f), ERR_OUT_OF_RANGE);
    EXPECT_EQ(f, EXCITE_FIELD_F_START);
    EXPECT_EQ(parse(payload(EXCITE_PRBS, 5.0f, 30.0f, 1e-30f), &e, &f), ERR_OUT_OF_RANGE);
    EXPECT_EQ(parse(payload(EXCITE_PRBS, 5.0f, 1.0f, 1.0f), &e, &f), ERR_OK);
    EXPECT_EQ(e.bit_ticks, 100u);
    EXPECT_EQ(parse(payload(EXCITE_FALL, 1.0f, 5.0f), &e, &f), ERR_OUT_OF_RANGE); /* a fall drives nothing */
    EXPECT_EQ(f, EXCITE_FIELD_AMPLITUDE);
    EXPECT_EQ(parse(payload(EXCITE_FALL, 0.0f, 5.0f), &e, &f), ERR_OK);
}

TEST(Excite, StepHoldsItsSignedAmplitudeForTheDuration) {
    excite_t e;
    uint8_t f;
    ASSERT_EQ(parse(payload(EXCITE_STEP, -4.0f, 0.5f), &e, &f), ERR_OK);
    EXPECT_EQ(e.ticks, 50);
    for (int k = 0; k < 50; k++) {
        ASSERT_FALSE(excite_done(&e));
        EXPECT_FLOAT_EQ(excite_next(&e, T), -4.0f);
    }
    EXPECT_TRUE(excite_done(&e));
    EXPECT_FLOAT_EQ(excite_next(&e, T), 0.0f);
}

TEST(Excite, ChirpStartsAtTheAmplitudeAndSweepsItsFrequency) {
    excite_t e;
    uint8_t f;
    ASSERT_EQ(parse(payload(EXCITE_CHIRP, -3.0f, 10.0f, 1.0f, 3.0f), &e, &f), ERR_OK);
    std::vector<float> u;
    while (!excite_done(&e)) u.push_back(excite_next(&e, T));
    ASSERT_EQ(u.size(), 1000u);
    EXPECT_FLOAT_EQ(u[0], 3.0f); /* |amplitude|, cos starts at +1 */
    /* zero crossings: phase = 2 pi (f0 t + (f1 - f0) t^2 / (2 D)) = 2 pi (1 * 10 + 2 * 100 / 20) = 2 pi * 20 */
    int crossings = 0;
    for (size_t k = 1; k < u.size(); k++) crossings += (u[k - 1] > 0) != (u[k] > 0);
    EXPECT_NEAR(crossings, 40, 1);
    for (float v : u) EXPECT_LE(fabsf(v), 3.0f + 1e-6f);
}

/* The chirp tick by tick against docs/protocol.md's recurrence, computed here in double: u_k = |A| cos phi_k,
 * phi_0 = 0, phi_k+1 = phi_k + 2 pi f_k T, f_k = f_start + (f_end - f_start) k / N, N = 7 s / T = 700 (not a
 * power of two, so k / N is inexact in float). The board's float phase may drift by rounding only. */
TEST(Excite, ChirpFollowsTheDocumentedRecurrence) {
    excite_t e;
    uint8_t f;
    ASSERT_EQ(parse(payload(EXCITE_CHIRP, 4.0f, 7.0f, 0.5f, 9.5f), &e, &f), ERR_OK);
    const int N = 700;
    ASSERT_EQ(e.ticks, N);
    double phi = 0.0, worst = 0.0;
    for (int k = 0; k < N; k++) {
        const double expect = 4.0 * cos(phi);
        const float u = excite_next(&e, T);
        worst = std::max(worst, fabs(u - expect));
        phi += 2.0 * M_PI * (0.5 + (9.5 - 0.5) * k / (double)N) * (double)T;
    }
    EXPECT_LT(worst, 1e-4) << "|u - u_doc| at most 0.0025 % of the amplitude (float rounding)";
    EXPECT_TRUE(excite_done(&e));
}

TEST(Excite, PrbsSwingsBetweenPlusAndMinusInWholeBits) {
    excite_t e;
    uint8_t f;
    ASSERT_EQ(parse(payload(EXCITE_PRBS, 2.0f, 4.0f, 10.0f), &e, &f), ERR_OK);
    EXPECT_EQ(e.bit_ticks, 10);
    std::vector<float> u;
    while (!excite_done(&e)) u.push_back(excite_next(&e, T));
    int plus = 0;
    for (size_t k = 0; k < u.size(); k++) {
        EXPECT_EQ(fabsf(u[k]), 2.0f);
        if (k % 10) {
            EXPECT_EQ(u[k], u[k - 1]); /* changes only at a bit boundary */
        }
        plus += u[k] > 0;
    }
    EXPECT_GT(plus, 100);
    EXPECT_LT(plus, 300);
}

TEST(Excite, FallTestCommandsNothing) {
    excite_t e;
    uint8_t f;
    ASSERT_EQ(parse(payload(EXCITE_FALL, 0.0f, 5.0f), &e, &f), ERR_OK);
    while (!excite_done(&e)) EXPECT_EQ(excite_next(&e, T), 0.0f);
    EXPECT_EQ(e.ticks, 500);
}
