/* Link layer against the golden vectors (tools/gen_golden_frames.py: PyPI cobs + binascii). */
#include <gtest/gtest.h>

#include "frame.h"
#include "test_util.h"

using tu::bytes;

namespace {

struct Got {
    uint8_t type, seq;
    bytes payload;
};

struct Sink {
    std::vector<Got> got;
};

void on_frame(void *ctx, uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len) {
    Sink *s = (Sink *)ctx;
    Got g;
    g.type = type;
    g.seq = seq;
    g.payload.assign(payload, payload + len);
    s->got.push_back(g);
}

struct Rx {
    frame_rx_t rx;
    Sink sink;
    Rx() { frame_rx_init(&rx, on_frame, &sink); }
    void feed(const bytes &b) {
        for (uint8_t c : b) frame_rx_byte(&rx, c);
    }
    int errors() const { return rx.crc_errors + rx.cobs_errors + rx.overflows + rx.too_short; }
};

const std::vector<tu::golden> &vectors() {
    static std::vector<tu::golden> v = tu::load_golden();
    return v;
}

/* positions of COBS code bytes in an encoded frame (without its delimiter) */
std::vector<size_t> code_positions(const bytes &enc) {
    std::vector<size_t> p;
    size_t i = 0;
    while (i < enc.size()) {
        p.push_back(i);
        i += enc[i];
    }
    return p;
}

} // namespace

TEST(Golden, FileFoundAndCoversTheMessages) {
    ASSERT_FALSE(tu::golden_path().empty()) << "golden_frames.txt not found (set GOLDEN_FRAMES)";
    const auto &v = vectors();
    ASSERT_GE(v.size(), 30u);
    bool has64 = false, has_zero = false;
    for (const auto &g : v) {
        if (g.payload.size() == 64) has64 = true;
        for (uint8_t b : g.payload) has_zero |= (b == 0);
        /* the file agrees with the test's own reference framing too */
        EXPECT_EQ(tu::to_hex(tu::ref_frame(g.type, g.seq, g.payload)), tu::to_hex(g.framed)) << g.name;
    }
    EXPECT_TRUE(has64);
    EXPECT_TRUE(has_zero);
}

TEST(Frame, SizeConstants) {
    EXPECT_EQ(FRAME_MAX_RAW, 68u);
    EXPECT_EQ(FRAME_MAX_ENCODED, 70u); /* 69 COBS bytes + delimiter */
}

TEST(Frame, EncodeReproducesGoldenVectors) {
    for (const auto &g : vectors()) {
        uint8_t out[FRAME_MAX_ENCODED + 16];
        memset(out, 0xEE, sizeof out);
        uint16_t n = frame_encode(g.type, g.seq, g.payload.data(), (uint8_t)g.payload.size(), out);
        EXPECT_EQ(tu::to_hex(out, n), tu::to_hex(g.framed)) << g.name;
        for (size_t i = FRAME_MAX_ENCODED; i < sizeof out; i++) ASSERT_EQ(out[i], 0xEE) << g.name;
    }
}

TEST(Frame, EncodeRefusesOversizedPayload) {
    uint8_t p[65] = {0};
    uint8_t out[FRAME_MAX_ENCODED + 64];
    EXPECT_EQ(frame_encode(1, 0, p, 65, out), 0);
}

TEST(Frame, RxDeliversEveryGoldenVector) {
    for (const auto &g : vectors()) {
        Rx r;
        r.feed(g.framed);
        ASSERT_EQ(r.sink.got.size(), 1u) << g.name;
        EXPECT_EQ(r.sink.got[0].type, g.type) << g.name;
        EXPECT_EQ(r.sink.got[0].seq, g.seq) << g.name;
        EXPECT_EQ(tu::to_hex(r.sink.got[0].payload), tu::to_hex(g.payload)) << g.name;
        EXPECT_EQ(r.rx.ok, 1) << g.name;
        EXPECT_EQ(r.errors(), 0) << g.name;
    }
}

TEST(Frame, BackToBackFramesAllDelivered) {
    Rx r;
    bytes all;
    for (const auto &g : vectors()) all.insert(all.end(), g.framed.begin(), g.framed.end());
    r.feed(all);
    ASSERT_EQ(r.sink.got.size(), vectors().size());
    for (size_t i = 0; i < vectors().size(); i++) {
        EXPECT_EQ(r.sink.got[i].type, vectors()[i].type);
        EXPECT_EQ(r.sink.got[i].payload, vectors()[i].payload);
    }
    EXPECT_EQ(r.rx.ok, vectors().size());
    EXPECT_EQ(r.errors(), 0);
}

TEST(Frame, LeadingAndMultipleDelimitersHarmless) {
    /* Reading: an empty piece between delimiters delivers nothing; whether it is counted
     * as too_short is left open (docs list "empty" under rx_too_short), so only the
     * absence of wrong deliveries and of CRC/COBS/overflow counts is checked. */
    Rx r;
    const auto &g = vectors().at(0);
    bytes s = {0, 0, 0};
    s.insert(s.end(), g.framed.begin(), g.framed.end());
    s.push_back(0);
    s.push_back(0);
    s.insert(s.end(), g.framed.begin(), g.framed.end());
    r.feed(s);
    ASSERT_EQ(r.sink.got.size(), 2u);
    EXPECT_EQ(r.sink.got[1].type, g.type);
    EXPECT_EQ(r.rx.ok, 2);
    EXPECT_EQ(r.rx.crc_errors, 0);
    EXPECT_EQ(r.rx.cobs_errors, 0);
    EXPECT_EQ(r.rx.overflows, 0);
}

TEST(Frame, FlippingEachByteIsRejected) {
    for (const auto &g : vectors()) {
        bytes enc(g.framed.begin(), g.framed.end() - 1);
        std::vector<size_t> codes = code_positions(enc);
        for (size_t i = 0; i < enc.size(); i++) {
            for (uint8_t mask : {0x01, 0x80, 0x5A}) {
                bytes bad = enc;
                bad[i] ^= mask;
                if (bad[i] == 0) continue; /* would split the frame: covered elsewhere */
                bad.push_back(0);
                Rx r;
                r.feed(bad);
                bool is_code = std::find(codes.begin(), codes.end(), i) != codes.end();
                EXPECT_EQ(r.sink.got.size(), 0u) << g.name << " byte " << i << " mask " << (int)mask;
                EXPECT_EQ(r.rx.ok, 0);
                EXPECT_EQ(r.errors(), 1) << g.name << " byte " << i;
                if (!is_code) {
                    EXPECT_EQ(r.rx.crc_errors, 1) << g.name << " data byte " << i;
                }
                /* the receiver recovers: the good frame right after is delivered */
                r.feed(g.framed);
                ASSERT_EQ(r.sink.got.size(), 1u) << g.name << " byte " << i;
                EXPECT_EQ(r.sink.got[0].payload, g.payload);
            }
        }
    }
}

TEST(Frame, TruncatedFramesRejected) {
    for (const auto &g : vectors()) {
        bytes enc(g.framed.begin(), g.framed.end() - 1);
        for (size_t keep = 1; keep < enc.size(); keep++) {
            bytes t(enc.begin(), enc.begin() + keep);
            t.push_back(0);
            Rx r;
            r.feed(t);
            EXPECT_EQ(r.sink.got.size(), 0u) << g.name << " keep " << keep;
            EXPECT_EQ(r.errors(), 1) << g.name << " keep " << keep;
            r.feed(g.framed);
            EXPECT_EQ(r.sink.got.size(), 1u);
        }
    }
}

TEST(Frame, SpecificErrorCounters) {
    { /* decodes to 2 bytes: too short */
        Rx r;
        r.feed({0x03, 0x01, 0x02, 0x00});
        EXPECT_EQ(r.rx.too_short, 1);
        EXPECT_EQ(r.errors(), 1);
    }
    { /* decodes to 3 bytes: too short */
        Rx r;
        r.feed({0x04, 0x01, 0x02, 0x03, 0x00});
        EXPECT_EQ(r.rx.too_short, 1);
        EXPECT_EQ(r.errors(), 1);
    }
    { /* code byte points past the end */
        Rx r;
        r.feed({0x09, 0x01, 0x02, 0x03, 0x04, 0x00});
        EXPECT_EQ(r.rx.cobs_errors, 1);
        EXPECT_EQ(r.errors(), 1);
    }
    { /* valid COBS, 4 bytes, wrong CRC */
        Rx r;
        r.feed({0x05, 0x01, 0x00 + 0x07, 0x12, 0x34, 0x00});
        EXPECT_EQ(r.rx.crc_errors, 1);
        EXPECT_EQ(r.errors(), 1);
    }
    { /* CRC sent big-endian instead of little-endian */
        bytes raw = {0x01, 0x2A};
        uint16_t c = tu::ref_crc16(raw.data(), 2);
        ASSERT_NE(c >> 8, c & 0xFF);
        raw.push_back((uint8_t)(c >> 8));
        raw.push_back((uint8_t)c);
        bytes w = tu::ref_cobs_encode(raw);
        w.push_back(0);
        Rx r;
        r.feed(w);
        EXPECT_EQ(r.rx.crc_errors, 1);
        EXPECT_EQ(r.sink.got.size(), 0u);
    }
}

TEST(Frame, GarbageDeliversNothing) {
    Rx r;
    uint32_t x = 7;
    bytes junk;
    for (int i = 0; i < 5000; i++) {
        x = x * 1103515245u + 12345u;
        junk.push_back((uint8_t)(x >> 16));
    }
    r.feed(junk);
    r.feed({0});
    /* a random piece can pass a 16-bit CRC only by chance; with this seed none does */
    int bad = 0;
    size_t ref_ok = tu::ref_parse(junk, &bad).size();
    EXPECT_EQ(r.sink.got.size(), ref_ok);
    EXPECT_EQ(r.rx.ok, ref_ok);
    EXPECT_GT(r.errors(), 0);
    /* still in sync afterwards */
    const auto &g = vectors().at(2);
    r.feed(g.framed);
    ASSERT_EQ(r.sink.got.size(), ref_ok + 1);
    EXPECT_EQ(r.sink.got.back().payload, g.payload);
}

TEST(Frame, OversizedThenGoodFrame) {
    for (size_t n : {71u, 72u, 100u, 500u}) {
        Rx r;
        bytes big(n, 0x42);
        big.push_back(0);
        r.feed(big);
        EXPECT_EQ(r.sink.got.size(), 0u) << n;
        EXPECT_EQ(r.rx.overflows, 1) << n;
        EXPECT_EQ(r.errors(), 1) << n;
        const auto &g = vectors().at(3);
        r.feed(g.framed);
        ASSERT_EQ(r.sink.got.size(), 1u) << n;
        EXPECT_EQ(r.sink.got[0].payload, g.payload);
    }
}

TEST(Frame, OversizedFrameWithValidTailNotDelivered) {
    /* garbage without delimiter followed by a complete frame: the frame's bytes are part
     * of the oversized run and must not be delivered (or delivered only if the buffer
     * logic resynchronised at the delimiter, which it cannot). */
    Rx r;
    bytes s(80, 0x33);
    const auto &g = vectors().at(2);
    s.insert(s.end(), g.framed.begin(), g.framed.end());
    r.feed(s);
    EXPECT_EQ(r.sink.got.size(), 0u);
    EXPECT_EQ(r.rx.overflows, 1);
    r.feed(g.framed);
    EXPECT_EQ(r.sink.got.size(), 1u);
}

TEST(Frame, SeventyByteRunRejectedButCounted) {
    /* exactly FRAME_MAX_ENCODED non-zero bytes: too long to be a frame (at most 69 COBS bytes) */
    Rx r;
    bytes s(70, 0x44);
    s.push_back(0);
    r.feed(s);
    EXPECT_EQ(r.sink.got.size(), 0u);
    EXPECT_EQ(r.errors(), 1);
}

TEST(Frame, MaxFrameRoundTripThroughEncoder) {
    uint8_t p[64];
    for (int i = 0; i < 64; i++) p[i] = (uint8_t)(i * 7);
    uint8_t out[FRAME_MAX_ENCODED];
    uint16_t n = frame_encode(0x85, 9, p, 64, out);
    ASSERT_GT(n, 0);
    ASSERT_LE(n, FRAME_MAX_ENCODED);
    Rx r;
    r.feed(bytes(out, out + n));
    ASSERT_EQ(r.sink.got.size(), 1u);
    EXPECT_EQ(r.sink.got[0].payload, bytes(p, p + 64));
}

TEST(Frame, CountersSaturate) {
    Rx r;
    for (int i = 0; i < 70000; i++) r.feed({0x03, 0x01, 0x02, 0x00});
    EXPECT_EQ(r.rx.too_short, 65535);
}
