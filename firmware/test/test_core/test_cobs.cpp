/* COBS against the canonical examples (Cheshire & Baker; the Wikipedia table). */
#include <gtest/gtest.h>

#include "cobs.h"
#include "test_util.h"

using tu::bytes;

static bytes enc(const bytes &in) {
    std::vector<uint8_t> out(COBS_MAX_ENCODED(in.size()) + 8, 0xEE);
    size_t n = cobs_encode(in.data(), in.size(), out.data());
    EXPECT_LE(n, COBS_MAX_ENCODED(in.size()));
    for (size_t i = COBS_MAX_ENCODED(in.size()); i < out.size(); i++) EXPECT_EQ(out[i], 0xEE) << "wrote past the bound";
    out.resize(n);
    return out;
}

static int dec(const bytes &in, bytes *out, size_t out_max = 1024) {
    out->assign(out_max + 8, 0xEE);
    int n = cobs_decode(in.data(), in.size(), out->data(), out_max);
    for (size_t i = out_max; i < out->size(); i++) EXPECT_EQ((*out)[i], 0xEE) << "wrote past out_max";
    if (n >= 0) out->resize((size_t)n);
    return n;
}

static bytes seq(int from, int to) { /* inclusive */
    bytes b;
    for (int i = from; i <= to; i++) b.push_back((uint8_t)i);
    return b;
}

struct Ex {
    bytes raw, coded;
};

static std::vector<Ex> examples() {
    std::vector<Ex> v;
    v.push_back({{0x00}, {0x01, 0x01}});
    v.push_back({{0x00, 0x00}, {0x01, 0x01, 0x01}});
    v.push_back({{0x00, 0x11, 0x00}, {0x01, 0x02, 0x11, 0x01}});
    v.push_back({{0x11, 0x22, 0x00, 0x33}, {0x03, 0x11, 0x22, 0x02, 0x33}});
    v.push_back({{0x11, 0x22, 0x33, 0x44}, {0x05, 0x11, 0x22, 0x33, 0x44}});
    v.push_back({{0x11, 0x00, 0x00, 0x00}, {0x02, 0x11, 0x01, 0x01, 0x01}});
    v.push_back({{}, {0x01}});
    { /* 01 02 ... FE (254 bytes) -> FF 01 02 ... FE */
        Ex e;
        e.raw = seq(1, 254);
        e.coded.push_back(0xFF);
        e.coded.insert(e.coded.end(), e.raw.begin(), e.raw.end());
        v.push_back(e);
    }
    { /* 00 01 02 ... FE (255 bytes) -> 01 FF 01 02 ... FE */
        Ex e;
        e.raw = seq(0, 254);
        e.coded = {0x01, 0xFF};
        bytes t = seq(1, 254);
        e.coded.insert(e.coded.end(), t.begin(), t.end());
        v.push_back(e);
    }
    { /* 01 02 ... FE FF (255 bytes) -> FF 01 02 ... FE 02 FF */
        Ex e;
        e.raw = seq(1, 255);
        e.coded.push_back(0xFF);
        bytes t = seq(1, 254);
        e.coded.insert(e.coded.end(), t.begin(), t.end());
        e.coded.push_back(0x02);
        e.coded.push_back(0xFF);
        v.push_back(e);
    }
    { /* 02 03 ... FF 00 (255 bytes) -> FF 02 03 ... FF 01 01 */
        Ex e;
        e.raw = seq(2, 255);
        e.raw.push_back(0x00);
        e.coded.push_back(0xFF);
        bytes t = seq(2, 255);
        e.coded.insert(e.coded.end(), t.begin(), t.end());
        e.coded.push_back(0x01);
        e.coded.push_back(0x01);
        v.push_back(e);
    }
    { /* 03 04 ... FF 00 01 (255 bytes) -> FE 03 04 ... FF 02 01 */
        Ex e;
        e.raw = seq(3, 255);
        e.raw.push_back(0x00);
        e.raw.push_back(0x01);
        e.coded.push_back(0xFE);
        bytes t = seq(3, 255);
        e.coded.insert(e.coded.end(), t.begin(), t.end());
        e.coded.push_back(0x02);
        e.coded.push_back(0x01);
        v.push_back(e);
    }
    return v;
}

TEST(Cobs, CanonicalExamplesEncode) {
    int i = 0;
    for (const Ex &e : examples()) {
        EXPECT_EQ(tu::to_hex(enc(e.raw)), tu::to_hex(e.coded)) << "example " << i;
        EXPECT_EQ(tu::to_hex(tu::ref_cobs_encode(e.raw)), tu::to_hex(e.coded)) << "reference, example " << i;
        i++;
    }
}

TEST(Cobs, CanonicalExamplesDecode) {
    int i = 0;
    for (const Ex &e : examples()) {
        bytes out;
        int n = dec(e.coded, &out);
        EXPECT_EQ(n, (int)e.raw.size()) << "example " << i;
        EXPECT_EQ(tu::to_hex(out), tu::to_hex(e.raw)) << "example " << i;
        i++;
    }
}

TEST(Cobs, EncodedHasNoZeroAndRoundTrips) {
    uint32_t x = 99;
    for (int n = 0; n < 600; n += 7) {
        bytes raw(n);
        for (int i = 0; i < n; i++) {
            x = x * 1103515245u + 12345u;
            uint8_t r = (uint8_t)(x >> 16);
            raw[i] = (r < 40) ? 0 : r; /* plenty of zeros */
        }
        if (n % 3 == 0)
            for (int i = 0; i < n; i++) raw[i] = raw[i] ? raw[i] : 1; /* long non-zero runs */
        bytes e = enc(raw);
        for (uint8_t b : e) ASSERT_NE(b, 0);
        EXPECT_EQ(tu::to_hex(e), tu::to_hex(tu::ref_cobs_encode(raw))) << n;
        bytes d;
        ASSERT_EQ(dec(e, &d), n);
        EXPECT_EQ(d, raw);
    }
}

TEST(Cobs, MaxEncodedBound) {
    EXPECT_EQ(COBS_MAX_ENCODED(0u), 1u);
    EXPECT_EQ(COBS_MAX_ENCODED(68u), 69u);
    EXPECT_EQ(COBS_MAX_ENCODED(254u), 256u);
    /* the worst case for 68 bytes: no zeros -> 69 bytes */
    bytes raw(68, 0x55);
    EXPECT_EQ(enc(raw).size(), 69u);
}

TEST(Cobs, MalformedRejected) {
    bytes out;
    EXPECT_EQ(dec({0x05, 0x11, 0x22}, &out), -1);       /* code points past the end */
    EXPECT_EQ(dec({0x03, 0x11, 0x00, 0x22}, &out), -1); /* zero inside */
    EXPECT_EQ(dec({0x00}, &out), -1);                   /* zero code */
    EXPECT_EQ(dec({0x02, 0x11, 0x00}, &out), -1);       /* zero as a code byte */
    EXPECT_EQ(dec({0x01, 0x03, 0x11}, &out), -1);       /* second block too short */
    bytes ff(1, 0xFF);
    ff.insert(ff.end(), 250, 0x42); /* FF block with only 250 bytes */
    EXPECT_EQ(dec(ff, &out), -1);
}

TEST(Cobs, DecodeRespectsOutMax) {
    bytes coded = {0x05, 0x11, 0x22, 0x33, 0x44}; /* 4 bytes */
    bytes out;
    EXPECT_EQ(dec(coded, &out, 4), 4);
    EXPECT_EQ(dec(coded, &out, 3), -1);
    bytes coded0 = {0x03, 0x11, 0x22, 0x02, 0x33}; /* 11 22 00 33 */
    EXPECT_EQ(dec(coded0, &out, 4), 4);
    EXPECT_EQ(dec(coded0, &out, 3), -1);
    EXPECT_EQ(dec(coded0, &out, 0), -1);
}
