/* protocol_layout.h - every message's payload, generated from the LAYOUT/FIELD lines of protocol_defs.def.
 *
 * For a message NAME with a LAYOUT block:
 *   payload_NAME_t                    a struct of its fields (named as in the .def), to fill by name;
 *   pack_NAME(&fields, out)           writes them to out in the declared order, little-endian;
 *   unpack_NAME(in, &fields)          reads them back (one element of a LAYOUT_REPEAT message);
 * and for every message PAYLOAD_NAME, the payload's length in bytes (one element's for LAYOUT_REPEAT, 0 for a
 * message without a layout), with PAYLOAD_NAME_MIN / _MAX the element counts of a LAYOUT_REPEAT message.
 * A field added to the .def changes the struct, the packer and the length at once; static_asserts hold the
 * struct to the declared length and every payload to the frame's 64 bytes.
 * All compile-time: no table of the layouts exists at run time (no flash, no RAM).
 */
#ifndef PROTOCOL_LAYOUT_H
#define PROTOCOL_LAYOUT_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "bytes.h"
#include "frame.h"
#include "protocol_codes.h"

/* the field types of the .def: C type, size, packer, reader */
typedef uint8_t fld_u8_t;
typedef uint16_t fld_u16_t;
typedef uint32_t fld_u32_t;
typedef int32_t fld_i32_t;
typedef float fld_f32_t;
typedef uint32_t fld_raw4_t; /* a parameter value's 4 bytes, as params_get_raw() gives them */
enum { FLD_SIZE_u8 = 1, FLD_SIZE_u16 = 2, FLD_SIZE_u32 = 4, FLD_SIZE_i32 = 4, FLD_SIZE_f32 = 4, FLD_SIZE_raw4 = 4 };
static_assert(sizeof(float) == 4, "f32 fields are IEEE 754 single precision");

static inline uint8_t *put_fld_u8(uint8_t *p, uint8_t v) { return put_u8(p, v); }
static inline uint8_t *put_fld_u16(uint8_t *p, uint16_t v) { return put_u16(p, v); }
static inline uint8_t *put_fld_u32(uint8_t *p, uint32_t v) { return put_u32(p, v); }
static inline uint8_t *put_fld_i32(uint8_t *p, int32_t v) { return put_u32(p, (uint32_t)v); }
static inline uint8_t *put_fld_f32(uint8_t *p, float v) { return put_f32(p, v); }
static inline uint8_t *put_fld_raw4(uint8_t *p, uint32_t v) { return put_u32(p, v); }
static inline uint8_t get_fld_u8(const uint8_t *p) { return p[0]; }
static inline uint16_t get_fld_u16(const uint8_t *p) { return get_u16(p); }
static inline uint32_t get_fld_u32(const uint8_t *p) { return get_u32(p); }
static inline int32_t get_fld_i32(const uint8_t *p) { return (int32_t)get_u32(p); }
static inline float get_fld_f32(const uint8_t *p) { return get_f32(p); }
static inline uint32_t get_fld_raw4(const uint8_t *p) { return get_u32(p); }

/* ---- lengths: a compile-time sum over the FIELD lines (C++11 constexpr, for avr-gcc 5) */
struct layout_field_t {
    uint8_t msg;
    uint8_t size;
};
static constexpr layout_field_t LAYOUT_FIELDS[] = {
#define FIELD(msg, name, type, unit, desc) {MSG_##msg, FLD_SIZE_##type},
#include "protocol_defs.def"
    {0, 0} /* sentinel */
};
constexpr unsigned layout_size(uint8_t msg, size_t i = 0) {
    return i >= sizeof LAYOUT_FIELDS / sizeof LAYOUT_FIELDS[0]
               ? 0u
               : (LAYOUT_FIELDS[i].msg == msg ? LAYOUT_FIELDS[i].size : 0u) + layout_size(msg, i + 1);
}

enum payload_length {
#define MSG(id, name, dir, desc) PAYLOAD_##name = layout_size(MSG_##name),
#include "protocol_defs.def"
#define LAYOUT_REPEAT(msg, min, max) PAYLOAD_##msg##_MIN = min, PAYLOAD_##msg##_MAX = max,
#include "protocol_defs.def"
};

/* every frame fits the link layer's payload */
#define LAYOUT(msg) \
    static_assert(PAYLOAD_##msg > 0 && PAYLOAD_##msg <= FRAME_MAX_PAYLOAD, #msg "'s payload fits a frame");
#define LAYOUT_REPEAT(msg, min, max)                                                                               \
    static_assert(                                                                                                 \
        PAYLOAD_##msg > 0 && (min) >= 1 && (min) <= (max) && (unsigned)PAYLOAD_##msg * (max) <= FRAME_MAX_PAYLOAD, \
        #msg "'s payload fits a frame");
#include "protocol_defs.def"

/* ---- structs: packed, so on a little-endian machine (the AVR, x86) a struct's bytes are its payload */
#define LAYOUT(msg)                        struct __attribute__((packed)) payload_##msg##_t {
#define LAYOUT_REPEAT(msg, min, max)       LAYOUT(msg)
#define FIELD(msg, name, type, unit, desc) fld_##type##_t name;
#define END_LAYOUT(msg) \
    }                   \
    ;                   \
    static_assert(sizeof(payload_##msg##_t) == PAYLOAD_##msg, #msg ": the struct is the declared fields, unpadded");
#include "protocol_defs.def"

#ifdef LAYOUT_WIRE_ORDER /* set by a test, to run the portable path on this machine */
#elif defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
#define LAYOUT_WIRE_ORDER 1 /* the struct's memory is the wire's byte order: pack and unpack copy */
#else
#define LAYOUT_WIRE_ORDER 0 /* field by field, through bytes.h */
#endif

/* ---- packers: the fields in the declared order; return the length written (PAYLOAD_NAME) */
#define LAYOUT(msg)                                                                            \
    static inline uint8_t pack_##msg(const payload_##msg##_t *s, uint8_t out[PAYLOAD_##msg]) { \
        if (LAYOUT_WIRE_ORDER) {                                                               \
            memcpy(out, s, PAYLOAD_##msg);                                                     \
            return PAYLOAD_##msg;                                                              \
        }                                                                                      \
        uint8_t *p = out;
#define LAYOUT_REPEAT(msg, min, max)       LAYOUT(msg)
#define FIELD(msg, name, type, unit, desc) p = put_fld_##type(p, s->name);
#define END_LAYOUT(msg)        \
    return (uint8_t)(p - out); \
    }
#include "protocol_defs.def"

/* ---- readers (the caller has checked the length) */
#define LAYOUT(msg)                                                                          \
    static inline void unpack_##msg(const uint8_t in[PAYLOAD_##msg], payload_##msg##_t *s) { \
        if (LAYOUT_WIRE_ORDER) {                                                             \
            memcpy(s, in, PAYLOAD_##msg);                                                    \
            return;                                                                          \
        }                                                                                    \
        const uint8_t *p = in;
#define LAYOUT_REPEAT(msg, min, max) LAYOUT(msg)
#define FIELD(msg, name, type, unit, desc) \
    s->name = get_fld_##type(p);           \
    p += FLD_SIZE_##type;
#define END_LAYOUT(msg) \
    (void)p;            \
    }
#include "protocol_defs.def"

#endif
