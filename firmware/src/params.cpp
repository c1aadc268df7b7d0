#include "params.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "bytes.h"
#include "crc16.h"
#include "protocol_codes.h"
#include "rom.h"

#define LIVE    PF_LIVE
#define NEW_OFF PF_NEW_OFF

/* Names are in flash too: one string per row, declared separately so PROGMEM applies to each. */
#define PARAM(id, name, type, def, min, max, unit, flags, desc) static const char name_##name[] ROM = #name;
#include "param_table.def"
#undef PARAM

static const param_desc_t rom_table[] ROM = {
#define PARAM(id, name, type, def, min, max, unit, flags, desc) \
    {id, PT_##type, flags, (uint16_t)offsetof(params_t, name), def, min, max, name_##name},
#include "param_table.def"
#undef PARAM
};

#define TABLE_ROWS ((uint8_t)(sizeof rom_table / sizeof rom_table[0]))

static_assert(sizeof(params_t) <= 0xFFFF, "param offsets are stored in 16 bits");

/* params_find searches the rows by bisection: the table must list its ids in increasing order. */
static constexpr uint8_t table_ids[] = {
#define PARAM(id, name, type, def, min, max, unit, flags, desc) id,
#include "param_table.def"
#undef PARAM
};
static constexpr bool ids_increase(unsigned i) {
    return i + 1u >= sizeof table_ids || (table_ids[i] < table_ids[i + 1u] && ids_increase(i + 1u));
}
static_assert(ids_increase(0), "param_table.def must list its PARAM rows in increasing id order");

/* Descriptors are copied out of flash one at a time into this buffer (main context only). */
static param_desc_t current;

uint8_t params_count(void) { return TABLE_ROWS; }

const param_desc_t *params_desc_at(uint8_t index) {
    if (index >= TABLE_ROWS) return NULL;
    rom_copy(&current, &rom_table[index], sizeof current);
    return &current;
}

/* By bisection over the ids (increasing, checked above): 7 reads of flash instead of up to 76. A linear
 * search took 13 % of the CPU under a command storm on the AVR (a 10-pair SET_PARAM finds each pair's row
 * and three rows per rule), enough, with the table's growth, to fall behind the line. */
const param_desc_t *params_find(uint8_t id) {
    uint8_t lo = 0, hi = TABLE_ROWS; /* the row, if any, is in [lo, hi) */
    while (lo < hi) {
        const uint8_t mid = (uint8_t)((lo + hi) / 2u);
        const uint8_t at = rom_read_byte(&rom_table[mid].id);
        if (at == id) return params_desc_at(mid);
        if (at < id) {
            lo = (uint8_t)(mid + 1u);
        } else {
            hi = mid;
        }
    }
    return NULL;
}

uint32_t params_get_raw(const params_t *p, const param_desc_t *d) {
    const uint8_t *field = (const uint8_t *)p + d->offset;
    switch (d->type) {
    case PT_U8: return *field;
    case PT_U16: {
        uint16_t v;
        memcpy(&v, field, sizeof v);
        return v;
    }
    default: {
        float v;
        memcpy(&v, field, sizeof v);
        return float_bits(v);
    }
    }
}

void params_put_raw(params_t *p, const param_desc_t *d, uint32_t raw) {
    uint8_t *field = (uint8_t *)p + d->offset;
    switch (d->type) {
    case PT_U8: *field = (uint8_t)raw; break;
    case PT_U16: {
        const uint16_t v = (uint16_t)raw;
        memcpy(field, &v, sizeof v);
        break;
    }
    default: {
        const float v = bits_float(raw);
        memcpy(field, &v, sizeof v);
        break;
    }
    }
}

uint8_t params_check_raw(const param_desc_t *d, uint32_t raw) {
    float value;
    if (d->type == PT_F32) {
        value = bits_float(raw);
        if (!isfinite(value)) return ERR_NOT_A_NUMBER;
    } else {
        /* Integers travel as u32; anything beyond 16 bits cannot be in range. */
        if (raw > 0xFFFFu) return ERR_OUT_OF_RANGE;
        value = (float)raw;
    }
    if (value < d->min || value > d->max) return ERR_OUT_OF_RANGE;
    return ERR_OK;
}

void params_defaults(params_t *p) {
    memset(p, 0, sizeof *p);
    for (uint8_t i = 0; i < TABLE_ROWS; i++) {
        const param_desc_t *d = params_desc_at(i);
        if (d->type == PT_F32) {
            params_put_raw(p, d, float_bits(d->def));
        } else {
            params_put_raw(p, d, (uint32_t)d->def);
        }
    }
}

enum { RULE_LT = 0, RULE_LE = 1 };
#define RULE_OP_LT RULE_LT
#define RULE_OP_LE RULE_LE

typedef struct {
    uint8_t lhs, plus, op, rhs, blame; /* lhs (+ plus, when not 0) op rhs */
} param_rule_t;

/* RULE and RULE_SUM lines in table order: a rule's place is its line's. */
static const param_rule_t rom_rules[] ROM = {
#define PARAM(id, name, type, def, min, max, unit, flags, desc)
#define RULE(lhs, op, rhs, blame)           {PID_##lhs, 0, RULE_OP_##op, PID_##rhs, PID_##blame},
#define RULE_SUM(lhs, plus, op, rhs, blame) {PID_##lhs, PID_##plus, RULE_OP_##op, PID_##rhs, PID_##blame},
#include "param_table.def"
#undef RULE_SUM
#undef RULE
#undef PARAM
};

/* A parameter's value as a float, whatever its type (for comparisons across types). */
static float value_of(const params_t *p, uint8_t id) {
    const param_desc_t *d = params_find(id);
    const uint32_t raw = params_get_raw(p, d);
    return d->type == PT_F32 ? bits_float(raw) : (float)raw;
}

uint8_t params_check_set(const params_t *p, uint8_t *bad_id) {
    for (uint8_t i = 0; i < TABLE_ROWS; i++) {
        const param_desc_t *d = params_desc_at(i);
        if (params_check_raw(d, params_get_raw(p, d)) != ERR_OK) {
            *bad_id = d->id;
            return ERR_PARAMS_INVALID;
        }
    }
    uint8_t lhs, plus, rhs;
    if (params_broken_rule(p, &lhs, &plus, &rhs, bad_id)) return ERR_PARAMS_INVALID;
    return ERR_OK;
}

uint8_t params_broken_rule(const params_t *p, uint8_t *lhs_id, uint8_t *plus_id, uint8_t *rhs_id, uint8_t *blame_id) {
    for (uint8_t i = 0; i < sizeof rom_rules / sizeof rom_rules[0]; i++) {
        param_rule_t r;
        rom_copy(&r, &rom_rules[i], sizeof r);
        const float lhs = value_of(p, r.lhs) + (r.plus ? value_of(p, r.plus) : 0.0f), rhs = value_of(p, r.rhs);
        if (r.op == RULE_LT ? !(lhs < rhs) : !(lhs <= rhs)) {
            *lhs_id = r.lhs;
            *plus_id = r.plus;
            *rhs_id = r.rhs;
            *blame_id = r.blame;
            return 1;
        }
    }
    return 0;
}

/* The table is constant, so its hash is computed once: on the AVR it costs ~14 ms, more than a tick. */
static uint16_t table_hash;
static uint8_t table_hash_known;

static uint16_t compute_table_hash(void) {
    uint16_t crc = CRC16_INIT;
    for (uint8_t i = 0; i < TABLE_ROWS; i++) {
        const param_desc_t *d = params_desc_at(i);
        crc = crc16_update(crc, d->id);
        crc = crc16_update(crc, d->type);
        for (const char *c = d->name; rom_read_byte(c) != 0; c++) crc = crc16_update(crc, rom_read_byte(c));
        crc = crc16_update(crc, 0);
        const float limits[3] = {d->def, d->min, d->max};
        for (uint8_t k = 0; k < 3; k++) {
            const uint32_t bits = float_bits(limits[k]);
            for (uint8_t b = 0; b < 4; b++) crc = crc16_update(crc, (uint8_t)(bits >> (8 * b)));
        }
    }
    return crc;
}

uint16_t params_table_hash(void) {
    if (!table_hash_known) {
        table_hash = compute_table_hash();
        table_hash_known = 1;
    }
    return table_hash;
}
