/* protocol_layout.h's portable path (field by field through bytes.h, for a big-endian machine) against the
 * struct's own bytes, which on this little-endian machine are the wire's: for every LAYOUT of protocol_defs.def. */
#define LAYOUT_WIRE_ORDER 0
#include "protocol_layout.h"

#include <gtest/gtest.h>

#include <vector>

namespace {

template <typename T, typename Pack, typename Unpack>
void check_layout(const char *name, unsigned declared, Pack pack, Unpack unpack) {
    ASSERT_EQ(sizeof(T), declared) << name;
    std::vector<uint8_t> pattern(sizeof(T));
    for (size_t i = 0; i < pattern.size(); i++) pattern[i] = (uint8_t)(0x11 + 37 * i);
    T v;
    memcpy(&v, pattern.data(), sizeof v); /* little-endian memory: these bytes are the payload */
    std::vector<uint8_t> out(sizeof(T) + 1, 0xEE);
    EXPECT_EQ(pack(&v, out.data()), declared) << name;
    EXPECT_EQ(std::vector<uint8_t>(out.begin(), out.begin() + declared), pattern) << name << ": packed bytes";
    EXPECT_EQ(out[declared], 0xEE) << name << ": wrote past its length";
    T back;
    memset(&back, 0, sizeof back);
    unpack(pattern.data(), &back);
    EXPECT_EQ(memcmp(&back, &v, sizeof v), 0) << name << ": unpacked fields";
}

TEST(Layout, PortablePackerIsTheStructsLittleEndianBytes) {
#define LAYOUT(msg)                  check_layout<payload_##msg##_t>(#msg, PAYLOAD_##msg, pack_##msg, unpack_##msg);
#define LAYOUT_REPEAT(msg, min, max) LAYOUT(msg)
#include "protocol_defs.def"
}

TEST(Layout, HandCountedLengths) {
    /* the wire of protocol version 3, counted by hand from docs/protocol.md's tables */
    EXPECT_EQ(PAYLOAD_HELLO_INFO, 13);
    EXPECT_EQ(PAYLOAD_TELEMETRY, 42);
    EXPECT_EQ(PAYLOAD_STATUS, 38);
    EXPECT_EQ(PAYLOAD_PARAM_VALUE, 6);
    EXPECT_EQ(PAYLOAD_NACK, 3);
    EXPECT_EQ(PAYLOAD_ACK, 1);
    EXPECT_EQ(PAYLOAD_EXCITE, 17);
    EXPECT_EQ(PAYLOAD_SET_PARAM, 5);
    EXPECT_EQ(PAYLOAD_SET_PARAM_MIN, 1);
    EXPECT_EQ(PAYLOAD_SET_PARAM_MAX, 12);
    EXPECT_EQ(PAYLOAD_HELLO, 0);
    EXPECT_EQ(PAYLOAD_GET_STATUS, 0);
}

} // namespace
