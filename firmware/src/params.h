/* params.h - the parameter set in RAM, generated from param_table.def. */
#ifndef PARAMS_H
#define PARAMS_H

#include <stdint.h>

enum param_type { PT_U8 = 0, PT_U16 = 1, PT_F32 = 2 };
/* PF_LIVE: settable while ARMED/RUNNING etc. (protocol.md); PF_NEW_OFF: an image saved by a table without
 * this parameter loads it at its maximum, the value that turns its feature off, not at its default. */
enum { PF_LIVE = 1u, PF_NEW_OFF = 2u };

/* PID_<name> = id */
enum param_id {
#define PARAM(id, name, type, def, min, max, unit, flags, desc) PID_##name = id,
#include "param_table.def"
#undef PARAM
};

#define PT_CTYPE_U8  uint8_t
#define PT_CTYPE_U16 uint16_t
#define PT_CTYPE_F32 float

/* One field per table row, named as in the table. */
typedef struct {
#define PARAM(id, name, type, def, min, max, unit, flags, desc) PT_CTYPE_##type name;
#include "param_table.def"
#undef PARAM
} params_t;

typedef struct {
    uint8_t id;
    uint8_t type;
    uint8_t flags;
    uint16_t offset; /* of the field in params_t */
    float def, min, max;
    const char *name; /* in flash on AVR: read with rom_read_byte (hal/rom.h) */
} param_desc_t;

uint8_t params_count(void);
/* Both return a pointer to one shared copy of the descriptor, valid until the next call. */
const param_desc_t *params_desc_at(uint8_t index);
const param_desc_t *params_find(uint8_t id);

void params_defaults(params_t *p);

/* The value as the 4 bytes the wire carries: float bits for F32, zero-extended integer otherwise. */
uint32_t params_get_raw(const params_t *p, const param_desc_t *d);

/* Checks a raw wire value against the descriptor: returns ERR_OK, ERR_NOT_A_NUMBER or ERR_OUT_OF_RANGE.
 * Integer types take the integer itself (not float bits). */
uint8_t params_check_raw(const param_desc_t *d, uint32_t raw);
void params_put_raw(params_t *p, const param_desc_t *d, uint32_t raw); /* no checks */

/* Cross-parameter rules (e.g. gray_min_code < gray_max_code). ERR_OK or ERR_PARAMS_INVALID with *bad_id. */
uint8_t params_check_set(const params_t *p, uint8_t *bad_id);

/* The first rule (table order) the set breaks: 1 and the ids it compares (plus: a RULE_SUM's added parameter,
 * 0 for a RULE) and blames; 0 when none. */
uint8_t params_broken_rule(const params_t *p, uint8_t *lhs_id, uint8_t *plus_id, uint8_t *rhs_id, uint8_t *blame_id);

/* CRC-16 over each row's id, type, name, NUL, and default/min/max as float32 LE, in table order. */
uint16_t params_table_hash(void);

#endif
