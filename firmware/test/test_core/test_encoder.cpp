/* Quadrature cart encoder, x4 decoding.
 * Sign convention (the contract as briefed; encoder.h only says "+1 / -1"): with
 * ab = (A << 1) | B, the Gray sequence 00 -> 01 -> 11 -> 10 -> 00 is FORWARD (+1 per step),
 * the reverse 00 -> 10 -> 11 -> 01 -> 00 is backward (-1 per step). */
#include <gtest/gtest.h>

#include "encoder.h"

static const uint8_t FWD[4] = {0b00, 0b01, 0b11, 0b10};

/* Expected transition from the definition: position in the forward cycle. */
static int expected_step(uint8_t p, uint8_t n) {
    int ip = -1, in = -1;
    for (int i = 0; i < 4; i++) {
        if (FWD[i] == p) ip = i;
        if (FWD[i] == n) in = i;
    }
    int d = (in - ip + 4) % 4;
    if (d == 0) return 0;
    if (d == 1) return +1;
    if (d == 3) return -1;
    return ENC_ILLEGAL; /* both bits changed */
}

TEST(Encoder, TransitionTableAll16) {
    for (uint8_t p = 0; p < 4; p++)
        for (uint8_t n = 0; n < 4; n++) {
            int both = ((p ^ n) == 3);
            EXPECT_EQ(expected_step(p, n) == ENC_ILLEGAL, both);
            EXPECT_EQ(enc_transition(p, n), expected_step(p, n)) << "prev " << (int)p << " new " << (int)n;
        }
}

TEST(Encoder, ForwardCyclesCount4N) {
    enc_init(0, 0);
    const int N = 250;
    for (int c = 0; c < N; c++)
        for (int k = 1; k <= 4; k++) enc_edge(FWD[k % 4]);
    EXPECT_EQ(enc_count(), 4 * N);
    EXPECT_EQ(enc_illegal_count(), 0);
}

TEST(Encoder, BackwardCyclesCountMinus4N) {
    enc_init(0, 1000);
    const int N = 300;
    for (int c = 0; c < N; c++)
        for (int k = 1; k <= 4; k++) enc_edge(FWD[(4 - k) % 4]);
    EXPECT_EQ(enc_count(), 1000 - 4 * N);
    EXPECT_EQ(enc_illegal_count(), 0);
}

TEST(Encoder, StartsFromAnyPhase) {
    enc_init(0b11, -5);
    enc_edge(0b10); /* forward from 11 */
    enc_edge(0b00);
    EXPECT_EQ(enc_count(), -3);
    enc_edge(0b10); /* back */
    EXPECT_EQ(enc_count(), -4);
}

TEST(Encoder, IllegalTransitionsCountedAndCountUnchanged) {
    enc_init(0, 0);
    enc_edge(0b01); /* +1 */
    EXPECT_EQ(enc_count(), 1);
    enc_edge(0b10); /* 01 -> 10: both changed */
    EXPECT_EQ(enc_count(), 1);
    EXPECT_EQ(enc_illegal_count(), 1);
    enc_edge(0b01); /* 10 -> 01: both changed */
    EXPECT_EQ(enc_count(), 1);
    EXPECT_EQ(enc_illegal_count(), 2);
    enc_edge(0b11); /* 01 -> 11: +1, decoding continues from the new state */
    EXPECT_EQ(enc_count(), 2);
    enc_edge(0b00); /* 11 -> 00 illegal */
    EXPECT_EQ(enc_illegal_count(), 3);
    EXPECT_EQ(enc_count(), 2);
    enc_edge(0b10); /* 00 -> 10: -1 */
    EXPECT_EQ(enc_count(), 1);
}

TEST(Encoder, RepeatedSameLevelIsNoChange) {
    enc_init(0b01, 7);
    for (int i = 0; i < 10; i++) enc_edge(0b01);
    EXPECT_EQ(enc_count(), 7);
    EXPECT_EQ(enc_illegal_count(), 0);
}

TEST(Encoder, BouncingNetsZero) {
    enc_init(0, 0);
    /* A bounces: 00 -> 10 -> 00 -> 10 -> 00 ... (A toggles, B stays low) */
    for (int i = 0; i < 101; i++) enc_edge((i % 2 == 0) ? 0b10 : 0b00);
    /* odd number of toggles leaves A high: net one step backward (00 -> 10 is -1) */
    EXPECT_EQ(enc_count(), -1);
    enc_edge(0b00);
    EXPECT_EQ(enc_count(), 0);
    /* B bounces around 11 */
    enc_init(0b11, 50);
    for (int i = 0; i < 200; i++) enc_edge((i % 2 == 0) ? 0b10 : 0b11);
    EXPECT_EQ(enc_count(), 50);
    EXPECT_EQ(enc_illegal_count(), 0);
}

TEST(Encoder, InitResetsIllegalCounter) {
    enc_init(0, 0);
    enc_edge(0b11);
    EXPECT_EQ(enc_illegal_count(), 1);
    enc_init(0, 0);
    EXPECT_EQ(enc_illegal_count(), 0);
}

TEST(Encoder, SetCount) {
    enc_init(0, 0);
    enc_edge(0b01);
    enc_edge(0b11);
    enc_set_count(0);
    EXPECT_EQ(enc_count(), 0);
    enc_edge(0b10); /* decoding state kept: 11 -> 10 forward */
    EXPECT_EQ(enc_count(), 1);
    enc_set_count(-2147483647 - 1);
    EXPECT_EQ(enc_count(), INT32_MIN);
    enc_set_count(123456789);
    EXPECT_EQ(enc_count(), 123456789);
}

TEST(Encoder, LargeCountsUse32Bits) {
    enc_init(0, 70000);
    for (int k = 1; k <= 8; k++) enc_edge(FWD[k % 4]);
    EXPECT_EQ(enc_count(), 70008);
}

TEST(Encoder, TakeIllegalIsAFlagClearedByReading) {
    enc_init(0, 0);
    EXPECT_EQ(enc_take_illegal(), 0);
    enc_edge(0b11); /* 00 -> 11: illegal */
    enc_edge(0b00); /* 11 -> 00: illegal */
    EXPECT_EQ(enc_take_illegal(), 1);
    EXPECT_EQ(enc_take_illegal(), 0) << "cleared by the read";
    enc_edge(0b01); /* legal */
    EXPECT_EQ(enc_take_illegal(), 0);
    for (int i = 0; i < 70000; i++) enc_edge((i & 1) ? 0b01 : 0b10); /* 01 <-> 10: illegal every time */
    EXPECT_EQ(enc_illegal_count(), 0xFFFF) << "the counter saturates";
    EXPECT_EQ(enc_take_illegal(), 1);
    enc_edge(0b01); /* from 01 (70000 is even: last was 01): no change */
    enc_edge(0b10);
    EXPECT_EQ(enc_take_illegal(), 1) << "the flag still sees events once the counter saturated";
}
