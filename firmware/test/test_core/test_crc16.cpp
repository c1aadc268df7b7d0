/* CRC-16/CCITT-FALSE. Expected values from Python: binascii.crc_hqx(data, 0xFFFF). */
#include <gtest/gtest.h>

#include "crc16.h"
#include "test_util.h"

TEST(Crc16, CheckValue123456789) {
    const char *s = "123456789";
    EXPECT_EQ(crc16((const uint8_t *)s, 9), 0x29B1);
}

TEST(Crc16, EmptyIsInit) {
    EXPECT_EQ(crc16(nullptr, 0), 0xFFFF);
    EXPECT_EQ(CRC16_INIT, 0xFFFFu);
}

TEST(Crc16, HandValuesFromPythonCrcHqx) {
    /* python3 -c "import binascii; print(hex(binascii.crc_hqx(bytes([...]), 0xFFFF)))" */
    const uint8_t z[] = {0x00};
    const uint8_t ff[] = {0xFF};
    const uint8_t a[] = {'A'};
    const uint8_t hello[] = {0x01, 0x2A};
    const uint8_t set[] = {0x02, 0x07, 0x03};
    EXPECT_EQ(crc16(z, 1), 0xE1F0);
    EXPECT_EQ(crc16(ff, 1), 0xFF00);
    EXPECT_EQ(crc16(a, 1), 0xB915);
    EXPECT_EQ(crc16(hello, 2), 0xAB16);
    EXPECT_EQ(crc16(set, 3), 0x0B08);
    uint8_t all[256];
    for (int i = 0; i < 256; i++) all[i] = (uint8_t)i;
    EXPECT_EQ(crc16(all, 256), 0x3FBD);
}

TEST(Crc16, UpdateIsIncremental) {
    const char *s = "123456789";
    uint16_t c = CRC16_INIT;
    for (int i = 0; i < 9; i++) c = crc16_update(c, (uint8_t)s[i]);
    EXPECT_EQ(c, 0x29B1);
}

TEST(Crc16, MatchesBitwiseReferenceOnPseudoRandomData) {
    uint32_t x = 12345;
    for (int n = 0; n < 100; n++) {
        uint8_t d[70];
        for (int i = 0; i < n % 70; i++) {
            x = x * 1103515245u + 12345u;
            d[i] = (uint8_t)(x >> 16);
        }
        EXPECT_EQ(crc16(d, n % 70), tu::ref_crc16(d, n % 70));
    }
}
