/* param_store.h - the parameter set in EEPROM, safe against a power cut at any byte.
 *
 * Two slots; a save writes the slot not holding the newest image:
 *   1. slot[0] (commit byte) := 0x00            -- slot now invalid
 *   2. header, data, CRC                        -- any cut here leaves the other slot in charge
 *   3. slot[0] := STORE_COMMIT (0xA5)           -- one byte write makes the new image valid
 * Slot layout (little-endian):
 *   0 commit u8 | 1 layout version u8 | 2 generation u16 | 4 table hash u16 | 6 count u8 |
 *   7 count x 4-byte values in table order | CRC-16 over bytes 1..(7 + 4 count - 1)
 * Load picks the valid slot (commit, version, hash, CRC, every value in range) with the
 * newest generation (serial-number comparison). */
#ifndef PARAM_STORE_H
#define PARAM_STORE_H

#include <stdint.h>

#include "params.h"

#define STORE_LAYOUT_VERSION 1u
#define STORE_COMMIT 0xA5u
#define STORE_SLOT_SIZE 512u
#define STORE_SLOT_A 0u
#define STORE_SLOT_B STORE_SLOT_SIZE

/* 1 = a valid image was loaded into *p; 0 = none (p untouched). */
uint8_t store_load(params_t *p);
/* 1 = written and read back; 0 = read-back mismatch. */
uint8_t store_save(const params_t *p);

#endif
