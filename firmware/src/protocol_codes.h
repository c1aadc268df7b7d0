/* protocol_codes.h - message ids, error codes, states, faults and flag bits as C enums, from protocol_defs.def. */
#ifndef PROTOCOL_CODES_H
#define PROTOCOL_CODES_H

enum msg_id {
#define MSG(id, name, dir, desc) MSG_##name = id,
#include "protocol_defs.def"
};

enum err_code {
#define ERR(code, name, desc) ERR_##name = code,
#include "protocol_defs.def"
};

enum sup_state {
#define STATE(code, name, desc) STATE_##name = code,
#include "protocol_defs.def"
};

enum fault_code {
#define FAULT(code, name, desc) FAULT_##name = code,
#include "protocol_defs.def"
};

enum telemetry_flag {
#define FLAG(bit, name, desc) TLM_FLAG_##name = 1u << (bit),
#include "protocol_defs.def"
};

enum boot_flag {
#define BOOT(bit, name, desc) BOOT_FLAG_##name = 1u << (bit),
#include "protocol_defs.def"
};

/* A fault's stop category (STOP_CATEGORY lines): 1 a controlled stop (BRAKING, then drive off), 0 the drive cut at once. */
static inline uint8_t fault_stop_category(uint8_t fault) {
    switch (fault) {
/* clang-format 14 folds the #include into this one-line macro body (a case label): kept as laid out */
// clang-format off
#define STOP_CATEGORY(fault, category, desc) \
    case FAULT_##fault: return category;
#include "protocol_defs.def"
        // clang-format on
    default: return 0;
    }
}

#endif
