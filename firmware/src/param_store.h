/* param_store.h - the parameter set in EEPROM, stored by parameter id, safe against a power cut
 * at any byte, and carried over a firmware update that changes the parameter table.
 *
 * Two slots; a save writes the slot not holding the newest valid image:
 *   1. slot[0] (commit byte) := 0x00            -- slot now invalid
 *   2. header, records, CRC                     -- any cut here leaves the other slot in charge
 *   3. slot[0] := STORE_COMMIT (0xA5)           -- one byte write makes the new image valid
 * Slot layout 2 (little-endian), written by this firmware:
 *   0 commit u8 | 1 layout version u8 (2) | 2 generation u16 | 4 hash u16 of the table that wrote it |
 *   6 count u8 | 7 count x (id u8, type u8, value 4 bytes as on the wire) |
 *   CRC-16/CCITT-FALSE over bytes 1 .. 7 + 6 count - 1
 * Layout 1 (protocol version 1, read only): the same header with version 1 and count x 4-byte values
 * in the order of that firmware's table, whose ids and types are frozen in param_store.cpp; accepted
 * only with that table's hash (0xEE98) and count (49).
 *
 * Load: an image is usable when its commit byte, layout, CRC (and for layout 1 hash and count) are
 * right. An image written with this table (same hash) must hold every parameter, each in range, and
 * pass the rules, or it is not valid. An image from another table is migrated: a record whose id
 * is in this table with the same type and a value in range is kept, any other record is dropped,
 * parameters without a kept record take their default; when the set then breaks a rule, a kept
 * value the rule names goes back to its default (counted as dropped) until the rules pass. The valid
 * image with the newest generation (serial-number comparison) wins. */
#ifndef PARAM_STORE_H
#define PARAM_STORE_H

#include <stdint.h>

#include "params.h"

#define STORE_LAYOUT_VERSION 2u
#define STORE_LAYOUT_V1      1u
#define STORE_V1_TABLE_HASH  0xEE98u
#define STORE_V1_COUNT       49u
#define STORE_COMMIT         0xA5u
#define STORE_SLOT_SIZE      512u
#define STORE_SLOT_A         0u
#define STORE_SLOT_B         STORE_SLOT_SIZE
#define STORE_RECORD         6u

/* Where the parameters in RAM came from at boot (HELLO_INFO params_source). */
enum { STORE_SOURCE_DEFAULTS = 0, STORE_SOURCE_SAME_TABLE = 1, STORE_SOURCE_MIGRATED = 2 };

typedef struct {
    uint8_t source;    /* STORE_SOURCE_* */
    uint8_t kept;      /* saved values loaded */
    uint8_t dropped;   /* saved records not loaded: unknown id, other type, out of range, broke a rule */
    uint8_t defaulted; /* parameters of this table that took their default */
} store_report_t;

/* 1 = a valid image was loaded into *p; 0 = none (p untouched). report (may be null): what happened
 * (on 0: source DEFAULTS, kept 0, dropped 0, defaulted = every parameter). */
uint8_t store_load(params_t *p, store_report_t *report);
/* 1 = written (layout 2, this table's hash) and read back; 0 = read-back mismatch. */
uint8_t store_save(const params_t *p);

#endif
