// Smoke test of the native test set-up (GoogleTest + sanitizers + src/ linked in):
// the CRC-16/CCITT-FALSE check value from crc16.h.
#include <gtest/gtest.h>

#include <stdint.h>

#include "crc16.h"

TEST(Smoke, Crc16CheckValue) {
    EXPECT_EQ(crc16(reinterpret_cast<const uint8_t *>("123456789"), 9), 0x29B1);
}
