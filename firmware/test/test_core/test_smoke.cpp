// Smoke test of the native test set-up: GoogleTest from Debian, sanitizers, include path src/.
// It deliberately links nothing from src/ (so it passes before any module exists); the
// modules' own tests live beside it. Placeholder: replace or drop once real tests exist.
#include <gtest/gtest.h>

#include <stddef.h>
#include <stdint.h>

#include "crc16.h" // include path src/ works

namespace {
// Bitwise reference of CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection).
uint16_t crc16_reference(const uint8_t *data, size_t len) {
    uint16_t crc = CRC16_INIT;
    for (size_t i = 0; i < len; ++i) {
        crc = static_cast<uint16_t>(crc ^ (static_cast<uint16_t>(data[i]) << 8));
        for (int bit = 0; bit < 8; ++bit) {
            crc = (crc & 0x8000u) ? static_cast<uint16_t>((crc << 1) ^ 0x1021u) : static_cast<uint16_t>(crc << 1);
        }
    }
    return crc;
}
} // namespace

TEST(Smoke, Crc16ReferenceCheckValue) {
    EXPECT_EQ(crc16_reference(reinterpret_cast<const uint8_t *>("123456789"), 9), 0x29B1);
}
