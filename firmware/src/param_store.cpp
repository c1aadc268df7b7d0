#include "param_store.h"

#include "crc16.h"
#include "hal.h"
#include "protocol_codes.h"

enum {
    OFF_COMMIT = 0,
    OFF_VERSION = 1,
    OFF_GENERATION = 2,
    OFF_HASH = 4,
    OFF_COUNT = 6,
    OFF_DATA = 7
};

static uint16_t slot_data_end(uint8_t count) { return (uint16_t)(OFF_DATA + 4u * count); }


static uint16_t read_u16(uint16_t addr) {
    return (uint16_t)(hal_eeprom_read(addr) | ((uint16_t)hal_eeprom_read((uint16_t)(addr + 1u)) << 8));
}

static uint32_t read_u32(uint16_t addr) {
    uint32_t v = 0;
    for (uint8_t b = 0; b < 4; b++) v |= (uint32_t)hal_eeprom_read((uint16_t)(addr + b)) << (8 * b);
    return v;
}

/* Checks one slot completely; 1 and its generation when it holds a usable image. */
static uint8_t slot_valid(uint16_t base, uint16_t *generation) {
    const uint8_t count = params_count();
    if (slot_data_end(count) + 2u > STORE_SLOT_SIZE) return 0;
    if (hal_eeprom_read(base + OFF_COMMIT) != STORE_COMMIT) return 0;
    if (hal_eeprom_read(base + OFF_VERSION) != STORE_LAYOUT_VERSION) return 0;
    if (read_u16(base + OFF_HASH) != params_table_hash()) return 0;
    if (hal_eeprom_read(base + OFF_COUNT) != count) return 0;
    uint16_t crc = CRC16_INIT;
    const uint16_t end = slot_data_end(count);
    for (uint16_t i = OFF_VERSION; i < end; i++) crc = crc16_update(crc, hal_eeprom_read((uint16_t)(base + i)));
    if (read_u16((uint16_t)(base + end)) != crc) return 0;
    params_t set;
    params_defaults(&set);
    for (uint8_t i = 0; i < count; i++) {
        const param_desc_t *d = params_desc_at(i);
        const uint32_t raw = read_u32((uint16_t)(base + OFF_DATA + 4u * i));
        if (params_check_raw(d, raw) != ERR_OK) return 0;
        params_put_raw(&set, d, raw);
    }
    uint8_t bad_id;
    if (params_check_set(&set, &bad_id) != ERR_OK) return 0; /* the rules are part of "valid" */
    *generation = read_u16(base + OFF_GENERATION);
    return 1;
}

/* Serial-number arithmetic: a is newer than b when it is ahead by less than half the range. */
static uint8_t newer(uint16_t a, uint16_t b) { return (uint16_t)(a - b) != 0 && (uint16_t)(a - b) < 0x8000u; }

/* Which slot holds the newest valid image: 0 = A, 1 = B, -1 = none. */
static int8_t newest_slot(uint16_t *generation) {
    uint16_t gen_a = 0, gen_b = 0;
    const uint8_t a = slot_valid(STORE_SLOT_A, &gen_a);
    const uint8_t b = slot_valid(STORE_SLOT_B, &gen_b);
    if (a && (!b || !newer(gen_b, gen_a))) {
        *generation = gen_a;
        return 0;
    }
    if (b) {
        *generation = gen_b;
        return 1;
    }
    return -1;
}

uint8_t store_load(params_t *p) {
    uint16_t generation;
    const int8_t slot = newest_slot(&generation);
    if (slot < 0) return 0;
    const uint16_t base = slot ? STORE_SLOT_B : STORE_SLOT_A;
    params_t loaded = *p;
    for (uint8_t i = 0; i < params_count(); i++) {
        const param_desc_t *d = params_desc_at(i);
        params_put_raw(&loaded, d, read_u32((uint16_t)(base + OFF_DATA + 4u * i)));
    }
    uint8_t bad_id;
    if (params_check_set(&loaded, &bad_id) != ERR_OK) return 0;
    *p = loaded;
    return 1;
}

static void write_u16(uint16_t addr, uint16_t v, uint16_t *crc) {
    const uint8_t lo = (uint8_t)(v & 0xFFu), hi = (uint8_t)(v >> 8);
    hal_eeprom_write(addr, lo);
    hal_eeprom_write((uint16_t)(addr + 1u), hi);
    if (crc) {
        *crc = crc16_update(*crc, lo);
        *crc = crc16_update(*crc, hi);
    }
}

uint8_t store_save(const params_t *p) {
    uint16_t generation = 0;
    const int8_t current = newest_slot(&generation);
    /* Never overwrite the newest valid image: it is what a power cut falls back to. */
    const uint16_t base = current == 0 ? STORE_SLOT_B : STORE_SLOT_A;
    const uint16_t next_generation = current < 0 ? 1u : (uint16_t)(generation + 1u);
    const uint8_t count = params_count();

    hal_eeprom_write(base + OFF_COMMIT, 0x00);
    uint16_t crc = CRC16_INIT;
    hal_eeprom_write(base + OFF_VERSION, STORE_LAYOUT_VERSION);
    crc = crc16_update(crc, STORE_LAYOUT_VERSION);
    write_u16(base + OFF_GENERATION, next_generation, &crc);
    write_u16(base + OFF_HASH, params_table_hash(), &crc);
    hal_eeprom_write(base + OFF_COUNT, count);
    crc = crc16_update(crc, count);
    for (uint8_t i = 0; i < count; i++) {
        const uint32_t raw = params_get_raw(p, params_desc_at(i));
        for (uint8_t b = 0; b < 4; b++) {
            const uint8_t byte = (uint8_t)(raw >> (8 * b));
            hal_eeprom_write((uint16_t)(base + OFF_DATA + 4u * i + b), byte);
            crc = crc16_update(crc, byte);
        }
    }
    write_u16((uint16_t)(base + slot_data_end(count)), crc, 0);
    hal_eeprom_write(base + OFF_COMMIT, STORE_COMMIT);

    uint16_t check_generation;
    return slot_valid(base, &check_generation) && check_generation == next_generation;
}
