#include "param_store.h"

#include <string.h>

#include "bytes.h"
#include "crc16.h"
#include "hal.h"
#include "protocol_codes.h"
#include "rom.h"

enum { OFF_COMMIT = 0, OFF_VERSION = 1, OFF_GENERATION = 2, OFF_HASH = 4, OFF_COUNT = 6, OFF_DATA = 7 };

#define STORE_MAX_RECORDS ((STORE_SLOT_SIZE - OFF_DATA - 2u) / STORE_RECORD)

/* Every parameter must fit one slot: the table's rows counted at compile time. */
enum {
    TABLE_ROWS_COUNTED = 0
#define PARAM(id, name, type, def, min, max, unit, flags, desc) +1
#include "param_table.def"
#undef PARAM
};
static_assert(TABLE_ROWS_COUNTED <= STORE_MAX_RECORDS, "the parameter table no longer fits an EEPROM slot");

/* Layout 1 (protocol version 1, firmware 0.1.0): the values of that table in its order. Frozen: the
 * ids and types of table hash 0xEE98, never to be edited. */
static const uint8_t v1_ids[STORE_V1_COUNT] ROM = {1,  2,  3,  4,  5,  10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21,
                                                   22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 37, 40,
                                                   41, 42, 43, 44, 50, 51, 52, 53, 54, 60, 61, 70, 71, 72, 73};
static const uint8_t v1_types[STORE_V1_COUNT] ROM = {
    PT_F32, PT_F32, PT_F32, PT_F32, PT_U8,  PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32,
    PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32,
    PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_F32, PT_U8,  PT_U16, PT_U8,
    PT_U8,  PT_F32, PT_F32, PT_U8,  PT_F32, PT_U8,  PT_F32, PT_F32, PT_F32, PT_U16};

static uint16_t read_u16(uint16_t addr) {
    return (uint16_t)(hal_eeprom_read(addr) | ((uint16_t)hal_eeprom_read((uint16_t)(addr + 1u)) << 8));
}

static uint32_t read_u32(uint16_t addr) {
    uint32_t v = 0;
    for (uint8_t b = 0; b < 4; b++) v |= (uint32_t)hal_eeprom_read((uint16_t)(addr + b)) << (8 * b);
    return v;
}

static uint16_t record_size(uint8_t version) { return version == STORE_LAYOUT_V1 ? 4u : STORE_RECORD; }

/* Record i of a slot: id, type and raw value. */
static void read_record(uint16_t base, uint8_t version, uint8_t i, uint8_t *id, uint8_t *type, uint32_t *raw) {
    if (version == STORE_LAYOUT_V1) {
        *id = rom_read_byte(&v1_ids[i]);
        *type = rom_read_byte(&v1_types[i]);
        *raw = read_u32((uint16_t)(base + OFF_DATA + 4u * i));
    } else {
        const uint16_t at = (uint16_t)(base + OFF_DATA + STORE_RECORD * i);
        *id = hal_eeprom_read(at);
        *type = hal_eeprom_read((uint16_t)(at + 1u));
        *raw = read_u32((uint16_t)(at + 2u));
    }
}

static uint8_t bit_get(const uint8_t *bits, uint8_t id) { return (bits[id >> 3] >> (id & 7u)) & 1u; }
static void bit_set(uint8_t *bits, uint8_t id) { bits[id >> 3] = (uint8_t)(bits[id >> 3] | (1u << (id & 7u))); }
static void bit_clear(uint8_t *bits, uint8_t id) { bits[id >> 3] = (uint8_t)(bits[id >> 3] & ~(1u << (id & 7u))); }

/* A table value (default, min, max: held as float whatever the type) into the parameter. */
static void put_table_value(params_t *p, const param_desc_t *d, float v) {
    params_put_raw(p, d, d->type == PT_F32 ? float_bits(v) : (uint32_t)v);
}

/* Reads one slot into *out (from the defaults up). 1 when it holds a valid image (see param_store.h). */
static uint8_t slot_read(uint16_t base, params_t *out, store_report_t *rep, uint16_t *generation) {
    if (hal_eeprom_read(base + OFF_COMMIT) != STORE_COMMIT) return 0;
    const uint8_t version = hal_eeprom_read(base + OFF_VERSION);
    const uint16_t hash = read_u16(base + OFF_HASH);
    const uint8_t count = hal_eeprom_read(base + OFF_COUNT);
    if (version == STORE_LAYOUT_V1) {
        if (hash != STORE_V1_TABLE_HASH || count != STORE_V1_COUNT) return 0;
    } else if (version != STORE_LAYOUT_VERSION || count > STORE_MAX_RECORDS) {
        return 0;
    }
    const uint16_t end = (uint16_t)(OFF_DATA + record_size(version) * count);
    uint16_t crc = CRC16_INIT;
    for (uint16_t i = OFF_VERSION; i < end; i++) {
        if ((i & 31u) == 0) hal_watchdog_kick(); /* a slot takes ~11 ms on the AVR, a save reads two */
        crc = crc16_update(crc, hal_eeprom_read((uint16_t)(base + i)));
    }
    if (read_u16((uint16_t)(base + end)) != crc) return 0;

    const uint8_t same_table = version == STORE_LAYOUT_VERSION && hash == params_table_hash();
    uint8_t kept_ids[32]; /* bit per id: loaded from this image */
    memset(kept_ids, 0, sizeof kept_ids);
    params_defaults(out);
    rep->kept = rep->dropped = 0;
    for (uint8_t i = 0; i < count; i++) {
        uint8_t id, type;
        uint32_t raw;
        hal_watchdog_kick();
        read_record(base, version, i, &id, &type, &raw);
        /* this table's own image holds its rows in table order: the descriptor at the same index, without
         * a search (a search per record made reading a slot quadratic in the parameter count) */
        const param_desc_t *d = params_desc_at(i);
        if (!d || d->id != id) d = params_find(id);
        if (d && bit_get(kept_ids, id)) return 0; /* the same id twice: no store wrote this */
        if (!d || d->type != type || params_check_raw(d, raw) != ERR_OK) {
            rep->dropped++;
            continue;
        }
        params_put_raw(out, d, raw);
        bit_set(kept_ids, id);
        rep->kept++;
    }
    /* A parameter this image's table did not have starts at its default, except one marked NEW_OFF: it starts
     * at its maximum, which turns its feature off (catch_wide_theta: a catch the saved gains were not designed
     * with), until the user sets it. */
    if (!same_table) {
        for (uint8_t i = 0; i < params_count(); i++) {
            const param_desc_t *d = params_desc_at(i);
            if ((d->flags & PF_NEW_OFF) && !bit_get(kept_ids, d->id)) put_table_value(out, d, d->max);
        }
    }
    /* The rules: an image of this table must pass them as saved; a migrated one is repaired by
     * giving a kept value a rule names its default again (defaults alone pass every rule): the blamed
     * parameter if it was kept, else the left-hand one, else a RULE_SUM's added one, else the right-hand one. */
    uint8_t lhs, plus, rhs, blame;
    while (hal_watchdog_kick(), params_broken_rule(out, &lhs, &plus, &rhs, &blame)) {
        if (same_table) return 0;
        const uint8_t revert = bit_get(kept_ids, blame)                 ? blame
                               : bit_get(kept_ids, lhs)                 ? lhs
                               : (plus != 0 && bit_get(kept_ids, plus)) ? plus
                                                                        : rhs;
        if (!bit_get(kept_ids, revert)) return 0; /* cannot happen: the defaults pass the rules */
        const param_desc_t *d = params_find(revert);
        put_table_value(out, d, d->def);
        bit_clear(kept_ids, revert);
        rep->kept--;
        rep->dropped++;
    }
    rep->defaulted = (uint8_t)(params_count() - rep->kept);
    if (same_table && (rep->dropped != 0 || rep->defaulted != 0)) return 0;
    if (!same_table && rep->kept == 0) return 0; /* nothing of it survives: a blank store, fault and all */
    rep->source = same_table ? STORE_SOURCE_SAME_TABLE : STORE_SOURCE_MIGRATED;
    *generation = read_u16(base + OFF_GENERATION);
    return 1;
}

/* Serial-number arithmetic: a is newer than b when it is ahead by less than half the range. */
static uint8_t newer(uint16_t a, uint16_t b) { return (uint16_t)(a - b) != 0 && (uint16_t)(a - b) < 0x8000u; }

/* The newest valid slot into *out: 0 = A, 1 = B, -1 = none (out then undefined). */
static int8_t newest_slot(params_t *out, store_report_t *rep, uint16_t *generation) {
    int8_t best = -1;
    if (slot_read(STORE_SLOT_A, out, rep, generation)) best = 0;
    params_t other;
    store_report_t other_rep;
    uint16_t other_gen;
    if (slot_read(STORE_SLOT_B, &other, &other_rep, &other_gen) && (best < 0 || newer(other_gen, *generation))) {
        *out = other;
        *rep = other_rep;
        *generation = other_gen;
        best = 1;
    }
    return best;
}

uint8_t store_load(params_t *p, store_report_t *report) {
    params_t loaded;
    store_report_t rep;
    uint16_t generation;
    const uint8_t ok = newest_slot(&loaded, &rep, &generation) >= 0;
    if (ok) {
        *p = loaded;
    } else {
        rep.source = STORE_SOURCE_DEFAULTS;
        rep.kept = rep.dropped = 0;
        rep.defaulted = params_count();
    }
    if (report) *report = rep;
    return ok;
}

static void write_byte(uint16_t addr, uint8_t v, uint16_t *crc) {
    hal_eeprom_write(addr, v);
    if (crc) *crc = crc16_update(*crc, v);
}

static void write_u16(uint16_t addr, uint16_t v, uint16_t *crc) {
    write_byte(addr, (uint8_t)(v & 0xFFu), crc);
    write_byte((uint16_t)(addr + 1u), (uint8_t)(v >> 8), crc);
}

uint8_t store_save(const params_t *p) {
    params_t current_set;
    store_report_t rep;
    uint16_t generation = 0;
    const int8_t current = newest_slot(&current_set, &rep, &generation);
    /* Never overwrite the newest valid image: it is what a power cut falls back to. */
    const uint16_t base = current == 0 ? STORE_SLOT_B : STORE_SLOT_A;
    const uint16_t next_generation = current < 0 ? 1u : (uint16_t)(generation + 1u);
    const uint8_t count = params_count();

    hal_eeprom_write(base + OFF_COMMIT, 0x00);
    uint16_t crc = CRC16_INIT;
    write_byte(base + OFF_VERSION, STORE_LAYOUT_VERSION, &crc);
    write_u16(base + OFF_GENERATION, next_generation, &crc);
    write_u16(base + OFF_HASH, params_table_hash(), &crc);
    write_byte(base + OFF_COUNT, count, &crc);
    for (uint8_t i = 0; i < count; i++) {
        const param_desc_t *d = params_desc_at(i);
        const uint16_t at = (uint16_t)(base + OFF_DATA + STORE_RECORD * i);
        const uint32_t raw = params_get_raw(p, d);
        write_byte(at, d->id, &crc);
        write_byte((uint16_t)(at + 1u), d->type, &crc);
        for (uint8_t b = 0; b < 4; b++) write_byte((uint16_t)(at + 2u + b), (uint8_t)(raw >> (8 * b)), &crc);
    }
    write_u16((uint16_t)(base + OFF_DATA + STORE_RECORD * count), crc, 0);
    hal_eeprom_write(base + OFF_COMMIT, STORE_COMMIT);

    params_t check;
    uint16_t check_generation;
    return slot_read(base, &check, &rep, &check_generation) && check_generation == next_generation &&
           rep.source == STORE_SOURCE_SAME_TABLE;
}
