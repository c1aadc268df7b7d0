/*
 * fuzz_core.cpp - coverage-guided fuzz target for the portable firmware core (docs/fuzzing.md).
 *
 * Drives the core through core.h only (plus the native HAL's EEPROM array and write budget),
 * with a mix of operations decoded from the fuzz input: serial bytes into core_rx, well-formed
 * frames for every host-to-board message of protocol_defs.def, ticks with sensor and switch
 * values, quadrature edges, transmit reads, reboots over a mutated EEPROM, power cuts during
 * SAVE_PARAMS. After every operation it checks invariants against its own model, built from
 * docs/protocol.md and the generated definitions (protocol_defs.def, param_table.def), never
 * from the core's internals:
 *
 *   - the transmit stream is whole, valid frames (own COBS and CRC), of board-to-host types,
 *     with the payload lengths of their LAYOUT lines (fields read at the offsets those lines give); every valid host frame gets exactly one reply with
 *     its seq (ACK/NACK naming the command, or the named reply), unless tx_dropped counts it;
 *   - the receive counters are exactly what the documented receiver predicts; no counter ever
 *     goes backwards; nacks_sent counts every NACK;
 *   - SET_PARAM is all or none and accepted exactly when the docs say so; parameters read back
 *     always pass their ranges and the RULE lines; what the board reports is what was set;
 *   - the drive is off outside RUNNING and a panel jog in IDLE (and states whose names say
 *     they move the cart: HOM*, EXCIT*); |u| <= u_max (+ the documented hundredth of a DAC step);
 *   - a power cut at any byte of a SAVE leaves the old or the new parameter set after reboot;
 *   - no state change without a valid, accepted command, a panel press, the capture, or a
 *     latched fault whose reason holds.
 *
 * On a violation it prints what and why and aborts: libFuzzer saves the reproducer. Built by
 * firmware/fuzz/fuzz.py with clang's -fsanitize=fuzzer, or with FUZZ_STANDALONE (g++) as a
 * random-input driver with the same checks.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <algorithm>
#include <deque>
#include <vector>

#include "core.h"
#include "hal.h"
#include "dac_word.h"   /* DAC_MAX_CODE */
#include "supervisor.h" /* sup_motion_state: the firmware's one list of motion states, checked against the docs' */

/* ------------------------------------------------------------------ definitions */

enum { DIR_H2B = 0, DIR_B2H = 1 };

struct MsgDef {
    uint8_t id;
    const char *name;
    int dir;
    const char *desc;
};
static const MsgDef MSGS[] = {
#define MSG(id, name, dir, desc) {id, #name, DIR_##dir, desc},
#include "protocol_defs.def"
};
/* The payload layouts: the .def's FIELD lines (in wire order) and LAYOUT_REPEAT counts. */
struct FieldDef {
    const char *msg, *name, *type;
};
static const FieldDef FIELDS[] = {
#define FIELD(msg, name, type, unit, desc) {#msg, #name, #type},
#include "protocol_defs.def"
    {nullptr, nullptr, nullptr}};
struct RepeatDef {
    const char *msg;
    int min, max;
};
static const RepeatDef REPEATS[] = {
#define LAYOUT_REPEAT(msg, min, max) {#msg, min, max},
#include "protocol_defs.def"
    {nullptr, 0, 0}};
#define N_MSGS (sizeof MSGS / sizeof MSGS[0])

struct CodeDef {
    int code;
    const char *name;
};
static const CodeDef ERRS[] = {
#define ERR(code, name, desc) {code, #name},
#include "protocol_defs.def"
};
static const CodeDef STATES[] = {
#define STATE(code, name, desc) {code, #name},
#include "protocol_defs.def"
};
static const CodeDef FAULTS[] = {
#define FAULT(code, name, desc) {code, #name},
#include "protocol_defs.def"
};
/* Flag bits (TELEMETRY and STATUS `flags`) and boot flags (HELLO_INFO `boot_flags`) by name. */
enum flag_bits {
#define FLAG(bit, name, desc) HF_##name = bit,
#include "protocol_defs.def"
};
enum boot_bits {
#define BOOT(bit, name, desc) HB_##name = bit,
#include "protocol_defs.def"
};
/* STOP_CATEGORY lines: what a fault does to a moving cart (1 = braked to rest, 0 = cut at once). */
struct StopDef {
    const char *fault;
    int category;
};
static const StopDef STOPS[] = {
#define STOP_CATEGORY(fault, category, desc) {#fault, category},
#include "protocol_defs.def"
    {nullptr, 0}};

enum { HT_U8 = 0, HT_U16 = 1, HT_F32 = 2 }; /* PARAM_VALUE's type byte: table order of the type names */
#define LIVE 1u
#define NEW_OFF 2u
struct ParamDef {
    uint8_t id;
    const char *name;
    uint8_t type;
    uint8_t flags;
    float def, min, max;
};
static const ParamDef PARAMS[] = {
#define PARAM(id, name, type, def, min, max, unit, flags, desc) {id, #name, HT_##type, (uint8_t)(flags), def, min, max},
#define RULE(lhs, op, rhs, blame)
#define RULE_SUM(lhs, plus, op, rhs, blame)
#include "param_table.def"
#undef PARAM
#undef RULE
#undef RULE_SUM
};
#define N_PARAMS (sizeof PARAMS / sizeof PARAMS[0])

enum param_ids {
#define PARAM(id, name, type, def, min, max, unit, flags, desc) HP_##name = id,
#define RULE(lhs, op, rhs, blame)
#define RULE_SUM(lhs, plus, op, rhs, blame)
#include "param_table.def"
#undef PARAM
#undef RULE
#undef RULE_SUM
};
enum { HOP_LT = 0, HOP_LE = 1 };
/* RULE (lhs op rhs) and RULE_SUM (lhs + plus op rhs, in float32: docs/protocol.md "Stopping") lines, in
 * the table's order, which is the order the docs check them in. plus = 0: a plain RULE. */
struct RuleDef {
    uint8_t lhs, plus, op, rhs, blame;
};
static const RuleDef RULES[] = {
#define PARAM(id, name, type, def, min, max, unit, flags, desc)
#define RULE(lhs, op, rhs, blame) {HP_##lhs, 0, HOP_##op, HP_##rhs, HP_##blame},
#define RULE_SUM(lhs, plus, op, rhs, blame) {HP_##lhs, HP_##plus, HOP_##op, HP_##rhs, HP_##blame},
#include "param_table.def"
#undef PARAM
#undef RULE
#undef RULE_SUM
    {0, 0, 0, 0, 0} /* sentinel: the table may have no rules */
};
#define N_RULES (sizeof RULES / sizeof RULES[0] - 1)
#undef LIVE
#undef NEW_OFF

static int code_of(const CodeDef *t, size_t n, const char *name) {
    for (size_t i = 0; i < n; i++)
        if (strcmp(t[i].name, name) == 0) return t[i].code;
    return -1;
}
static const MsgDef *msg_by_id(uint8_t id) {
    for (size_t i = 0; i < N_MSGS; i++)
        if (MSGS[i].id == id) return &MSGS[i];
    return nullptr;
}
static int msg_id(const char *name) {
    for (size_t i = 0; i < N_MSGS; i++)
        if (strcmp(MSGS[i].name, name) == 0) return MSGS[i].id;
    return -1;
}
static int param_index(uint8_t id) {
    for (size_t i = 0; i < N_PARAMS; i++)
        if (PARAMS[i].id == id) return (int)i;
    return -1;
}
#define NSTATES (sizeof STATES / sizeof STATES[0])
#define NFAULTS (sizeof FAULTS / sizeof FAULTS[0])
#define NERRS (sizeof ERRS / sizeof ERRS[0])

/* Codes by name, resolved once (-1 when a name is gone from the .def). */
static struct Codes {
    int idle, armed, running, fault, homing, excite, fall, braking;
    int e_ok, e_unknown_message, e_bad_length, e_unknown_param, e_out_of_range, e_nan, e_busy, e_params_invalid;
    int e_eeprom_failed, e_wrong_state, e_not_referenced, e_not_designed;
    int pid_design_id; /* the id of design_id (ARM's gate), -1 when the table has none */
    int f_encoder, f_braking, f_direction, f_overspeed, f_stall;
    int f_none, f_stop, f_overrun, f_limit, f_sensor, f_cart, f_angle, f_heartbeat, f_estimator;
    int m_hello, m_get_param, m_set_param, m_save, m_restore, m_arm, m_disarm, m_stop, m_clear, m_zero, m_heartbeat,
        m_telemetry_cfg, m_get_status, m_home, m_excite;
    int m_hello_info, m_ack, m_nack, m_param_value, m_telemetry, m_status;
    uint32_t motion_states; /* bit per motion state (docs: ARMED, RUNNING, HOMING, EXCITE, FALL, BRAKING) */
    uint32_t drive_states;  /* bit per state the drive may be on in (docs: RUNNING, HOMING, EXCITE, BRAKING) */
    uint32_t category0;     /* bit (code - 1) per fault of stop category 0 (cut at once) */
    bool ready;
} K;

static CodeDef MODELLED_FAULTS[16];
static size_t N_MODELLED;

#define CHECK_INIT(cond, ...)                                       \
    do {                                                            \
        if (!(cond)) {                                              \
            fprintf(stderr, "fuzz_core: model out of date: ");      \
            fprintf(stderr, __VA_ARGS__);                           \
            fprintf(stderr, "\n");                                  \
            abort();                                                \
        }                                                           \
    } while (0)

static void init_codes() {
    if (K.ready) return;
    K.idle = code_of(STATES, NSTATES, "IDLE");
    K.armed = code_of(STATES, NSTATES, "ARMED");
    K.running = code_of(STATES, NSTATES, "RUNNING");
    K.fault = code_of(STATES, NSTATES, "FAULT");
    K.homing = code_of(STATES, NSTATES, "HOMING");
    K.excite = code_of(STATES, NSTATES, "EXCITE");
    K.fall = code_of(STATES, NSTATES, "FALL");
    K.braking = code_of(STATES, NSTATES, "BRAKING");
    K.e_ok = code_of(ERRS, NERRS, "OK");
    K.e_unknown_message = code_of(ERRS, NERRS, "UNKNOWN_MESSAGE");
    K.e_bad_length = code_of(ERRS, NERRS, "BAD_LENGTH");
    K.e_unknown_param = code_of(ERRS, NERRS, "UNKNOWN_PARAM");
    K.e_out_of_range = code_of(ERRS, NERRS, "OUT_OF_RANGE");
    K.e_nan = code_of(ERRS, NERRS, "NOT_A_NUMBER");
    K.e_busy = code_of(ERRS, NERRS, "BUSY");
    K.e_params_invalid = code_of(ERRS, NERRS, "PARAMS_INVALID");
    K.e_eeprom_failed = code_of(ERRS, NERRS, "EEPROM_FAILED");
    K.e_wrong_state = code_of(ERRS, NERRS, "WRONG_STATE");
    K.e_not_referenced = code_of(ERRS, NERRS, "NOT_REFERENCED");
    K.e_not_designed = code_of(ERRS, NERRS, "NOT_DESIGNED");
    K.pid_design_id = -1;
    for (size_t i = 0; i < N_PARAMS; i++)
        if (strcmp(PARAMS[i].name, "design_id") == 0) K.pid_design_id = PARAMS[i].id;
    K.f_none = code_of(FAULTS, NFAULTS, "NONE");
    K.f_stop = code_of(FAULTS, NFAULTS, "STOP_REQUESTED");
    K.f_overrun = code_of(FAULTS, NFAULTS, "OVERRUN");
    K.f_limit = code_of(FAULTS, NFAULTS, "LIMIT_SWITCH");
    K.f_sensor = code_of(FAULTS, NFAULTS, "SENSOR");
    K.f_cart = code_of(FAULTS, NFAULTS, "CART_LIMIT");
    K.f_angle = code_of(FAULTS, NFAULTS, "ANGLE_LIMIT");
    K.f_heartbeat = code_of(FAULTS, NFAULTS, "HEARTBEAT");
    K.f_estimator = code_of(FAULTS, NFAULTS, "ESTIMATOR");
    K.f_encoder = code_of(FAULTS, NFAULTS, "ENCODER");
    K.f_braking = code_of(FAULTS, NFAULTS, "BRAKING");
    K.f_direction = code_of(FAULTS, NFAULTS, "DIRECTION");
    K.f_overspeed = code_of(FAULTS, NFAULTS, "OVERSPEED");
    K.f_stall = code_of(FAULTS, NFAULTS, "STALL");
    K.m_hello = msg_id("HELLO");
    K.m_get_param = msg_id("GET_PARAM");
    K.m_set_param = msg_id("SET_PARAM");
    K.m_save = msg_id("SAVE_PARAMS");
    K.m_restore = msg_id("RESTORE_DEFAULTS");
    K.m_arm = msg_id("ARM");
    K.m_disarm = msg_id("DISARM");
    K.m_stop = msg_id("STOP");
    K.m_clear = msg_id("CLEAR_FAULT");
    K.m_zero = msg_id("ZERO_CART");
    K.m_heartbeat = msg_id("HEARTBEAT");
    K.m_telemetry_cfg = msg_id("TELEMETRY_CFG");
    K.m_get_status = msg_id("GET_STATUS");
    K.m_home = msg_id("HOME");
    K.m_excite = msg_id("EXCITE");
    K.m_hello_info = msg_id("HELLO_INFO");
    K.m_ack = msg_id("ACK");
    K.m_nack = msg_id("NACK");
    K.m_param_value = msg_id("PARAM_VALUE");
    K.m_telemetry = msg_id("TELEMETRY");
    K.m_status = msg_id("STATUS");
    N_MODELLED = 0;
    const char *modelled[] = {"STOP_REQUESTED", "OVERRUN", "LIMIT_SWITCH", "SENSOR", "ENCODER", "CART_LIMIT",
                              "ANGLE_LIMIT", "HEARTBEAT", "ESTIMATOR", "DIRECTION"};
    for (const char *n : modelled) {
        const int c = code_of(FAULTS, NFAULTS, n);
        if (c >= 0) MODELLED_FAULTS[N_MODELLED++] = CodeDef{c, n};
    }
    /* docs/protocol.md: "BUSY while ARMED, RUNNING, HOMING, EXCITE or FALL" and "BRAKING counts as a motion
     * state for every BUSY rule"; the drive "is off in every state but RUNNING, HOMING and EXCITE, except for a
     * panel jog in IDLE", and a braking stop drives the cart to rest. */
    const char *motion[] = {"ARMED", "RUNNING", "HOMING", "EXCITE", "FALL", "BRAKING"};
    const char *drive[] = {"RUNNING", "HOMING", "EXCITE", "BRAKING"};
    K.motion_states = K.drive_states = 0;
    for (const char *n : motion) {
        const int c = code_of(STATES, NSTATES, n);
        if (c >= 0) K.motion_states |= 1u << (c & 31);
    }
    for (const char *n : drive) {
        const int c = code_of(STATES, NSTATES, n);
        if (c >= 0) K.drive_states |= 1u << (c & 31);
    }
    /* The firmware's one list (supervisor.h) must be the docs' list: a new motion state there fails here,
     * so no state can go unmodelled by the BUSY rules. */
    for (size_t i = 0; i < NSTATES; i++) {
        const bool docs = (K.motion_states >> (STATES[i].code & 31)) & 1u;
        CHECK_INIT(docs == (sup_motion_state((uint8_t)STATES[i].code) != 0),
                   "state %s: motion state in supervisor.h %d, in docs/protocol.md %d", STATES[i].name,
                   sup_motion_state((uint8_t)STATES[i].code), docs);
    }
    K.category0 = 0;
    for (const StopDef *d = STOPS; d->fault; d++) {
        const int c = code_of(FAULTS, NFAULTS, d->fault);
        if (c > 0 && d->category == 0) K.category0 |= 1u << (c - 1);
    }
    for (size_t i = 0; i < NFAULTS; i++) { /* every fault reason has its category */
        bool found = FAULTS[i].code == 0;
        for (const StopDef *d = STOPS; d->fault; d++)
            if (strcmp(d->fault, FAULTS[i].name) == 0) found = true;
        CHECK_INIT(found, "fault %s has no STOP_CATEGORY line", FAULTS[i].name);
    }
    K.ready = true;
}

/* A message's payload, from its FIELD lines: fixed fields, or one element repeated rep_min..rep_max times. */
struct Field {
    char name[32];
    char type[8];
    uint8_t size;
    bool is_float;
};
struct PayloadSpec {
    enum { UNKNOWN, FIXED, REPEAT } kind = UNKNOWN;
    int nfields = 0;
    Field fields[24];
    int size = 0; /* one element's size */
    int rep_min = 0, rep_max = 0;
};

static int type_size(const char *t) {
    if (!strcmp(t, "u8")) return 1;
    if (!strcmp(t, "u16")) return 2;
    if (!strcmp(t, "u32") || !strcmp(t, "i32") || !strcmp(t, "f32") || !strcmp(t, "raw4")) return 4;
    return -1;
}

/* The spec of message `name` from the FIELD and LAYOUT_REPEAT lines; UNKNOWN for a type the model lacks. */
static PayloadSpec layout_spec(const char *name) {
    PayloadSpec ps;
    ps.kind = PayloadSpec::FIXED;
    for (const FieldDef *f = FIELDS; f->msg; f++) {
        if (strcmp(f->msg, name) != 0) continue;
        const int sz = type_size(f->type);
        if (sz < 0 || ps.nfields >= (int)(sizeof ps.fields / sizeof ps.fields[0])) return PayloadSpec();
        Field &fd = ps.fields[ps.nfields++];
        snprintf(fd.name, sizeof fd.name, "%s", f->name);
        snprintf(fd.type, sizeof fd.type, "%s", f->type);
        fd.size = (uint8_t)sz;
        fd.is_float = strcmp(f->type, "f32") == 0;
        ps.size += sz;
    }
    for (const RepeatDef *r = REPEATS; r->msg; r++) {
        if (strcmp(r->msg, name) != 0) continue;
        ps.kind = PayloadSpec::REPEAT;
        ps.rep_min = r->min;
        ps.rep_max = r->max;
    }
    return ps;
}

/* The offset of a field in a message's payload, from the FIELD lines (abort when the model names a field the
 * .def does not have: the model is out of date). */
static int field_offset(const char *msg, const char *field) {
    int off = 0;
    for (const FieldDef *f = FIELDS; f->msg; f++) {
        if (strcmp(f->msg, msg) != 0) continue;
        if (strcmp(f->name, field) == 0) return off;
        off += type_size(f->type);
    }
    CHECK_INIT(false, "%s has no field %s in protocol_defs.def", msg, field);
    return -1;
}

/* The offsets the model reads the board's replies at, resolved once (field_offset). */
static struct Offsets {
    int t_tick, t_dac_code, t_state, t_fault, t_flags;
    int n_cmd, n_error, n_detail, a_cmd;
    int v_id, v_type, v_raw;
    int h_protocol_version, h_fw_major, h_fw_minor, h_fw_patch, h_param_table_hash, h_param_count, h_boot_flags,
        h_state, h_fault;
    int s_state, s_fault, s_fault_mask, s_flags, s_tick, s_heartbeat_timeout_ms, s_telemetry_decimation, s_rx_ok,
        s_rx_crc_errors, s_rx_cobs_errors, s_rx_overflows, s_rx_too_short, s_nacks_sent, s_tx_dropped,
        s_quad_illegal, s_overruns, s_quad_count;
    int e_amplitude; /* EXCITE's first float; the other three follow it (f32 each) */
    int e_signal, e_len;
    int p_id, p_raw, p_len; /* SET_PARAM's element */
    int g_id, g_len, c_decimation, c_len, b_timeout_ms, b_len;
} O;

static void init_offsets() {
#define OFF(var, msg, field) O.var = field_offset(#msg, #field)
    OFF(t_tick, TELEMETRY, tick);
    OFF(t_dac_code, TELEMETRY, dac_code);
    OFF(t_state, TELEMETRY, state);
    OFF(t_fault, TELEMETRY, fault);
    OFF(t_flags, TELEMETRY, flags);
    OFF(n_cmd, NACK, cmd);
    OFF(n_error, NACK, error);
    OFF(n_detail, NACK, detail);
    OFF(a_cmd, ACK, cmd);
    OFF(v_id, PARAM_VALUE, id);
    OFF(v_type, PARAM_VALUE, type);
    OFF(v_raw, PARAM_VALUE, raw);
    OFF(h_protocol_version, HELLO_INFO, protocol_version);
    OFF(h_fw_major, HELLO_INFO, fw_major);
    OFF(h_fw_minor, HELLO_INFO, fw_minor);
    OFF(h_fw_patch, HELLO_INFO, fw_patch);
    OFF(h_param_table_hash, HELLO_INFO, param_table_hash);
    OFF(h_param_count, HELLO_INFO, param_count);
    OFF(h_boot_flags, HELLO_INFO, boot_flags);
    OFF(h_state, HELLO_INFO, state);
    OFF(h_fault, HELLO_INFO, fault);
    OFF(s_state, STATUS, state);
    OFF(s_fault, STATUS, fault);
    OFF(s_fault_mask, STATUS, fault_mask);
    OFF(s_flags, STATUS, flags);
    OFF(s_tick, STATUS, tick);
    OFF(s_heartbeat_timeout_ms, STATUS, heartbeat_timeout_ms);
    OFF(s_telemetry_decimation, STATUS, telemetry_decimation);
    OFF(s_rx_ok, STATUS, rx_ok);
    OFF(s_rx_crc_errors, STATUS, rx_crc_errors);
    OFF(s_rx_cobs_errors, STATUS, rx_cobs_errors);
    OFF(s_rx_overflows, STATUS, rx_overflows);
    OFF(s_rx_too_short, STATUS, rx_too_short);
    OFF(s_nacks_sent, STATUS, nacks_sent);
    OFF(s_tx_dropped, STATUS, tx_dropped);
    OFF(s_quad_illegal, STATUS, quad_illegal);
    OFF(s_overruns, STATUS, overruns);
    OFF(s_quad_count, STATUS, quad_count);
    OFF(e_amplitude, EXCITE, amplitude);
    OFF(e_signal, EXCITE, signal);
    OFF(p_id, SET_PARAM, id);
    OFF(p_raw, SET_PARAM, raw);
    OFF(g_id, GET_PARAM, id);
    OFF(c_decimation, TELEMETRY_CFG, decimation);
    OFF(b_timeout_ms, HEARTBEAT, timeout_ms);
#undef OFF
    O.e_len = layout_spec("EXCITE").size;
    O.p_len = layout_spec("SET_PARAM").size;
    O.g_len = layout_spec("GET_PARAM").size;
    O.c_len = layout_spec("TELEMETRY_CFG").size;
    O.b_len = layout_spec("HEARTBEAT").size;
    CHECK_INIT(field_offset("EXCITE", "duration_s") == O.e_amplitude + 4 &&
                   field_offset("EXCITE", "f_start") == O.e_amplitude + 8 &&
                   field_offset("EXCITE", "f_end") == O.e_amplitude + 12,
               "EXCITE's floats amplitude, duration_s, f_start, f_end are no longer consecutive");
}

/* Whether a payload length fits the spec (true also when the spec is unknown). */
static bool length_fits(const PayloadSpec &ps, int len) {
    switch (ps.kind) {
    case PayloadSpec::FIXED: return len == ps.size;
    case PayloadSpec::REPEAT: return ps.size > 0 && len % ps.size == 0 && len / ps.size >= ps.rep_min && len / ps.size <= ps.rep_max;
    default: return true;
    }
}

static PayloadSpec SPECS[N_MSGS];
static int ANSWERED_BY[N_MSGS]; /* message id named by "answered by X" in the description, else -1 */
static int H2B_INDEX[N_MSGS];
static int N_H2B;

static void init_specs() {
    static bool done;
    if (done) return;
    init_codes();
    init_offsets();
    N_H2B = 0;
    for (size_t i = 0; i < N_MSGS; i++) {
        SPECS[i] = layout_spec(MSGS[i].name);
        ANSWERED_BY[i] = -1;
        const char *a = strstr(MSGS[i].desc, "answered by ");
        if (a) {
            char name[32] = {0};
            if (sscanf(a + 12, "%31[A-Z_0-9]", name) == 1) ANSWERED_BY[i] = msg_id(name);
        }
        if (MSGS[i].dir == DIR_H2B) H2B_INDEX[N_H2B++] = (int)i;
    }
    done = true;
}

/* ------------------------------------------------------------------ failure reporting */

static bool g_trace; /* FUZZ_TRACE=1: print every operation, frame taken and frame sent */
#define TRACE(...)                            \
    do {                                      \
        if (g_trace) fprintf(stderr, __VA_ARGS__); \
    } while (0)
static const uint8_t *g_input;
static size_t g_input_size;
static unsigned g_op_index;
static const char *g_op_name = "prelude";
extern "C" void fuzz_save_input(void); /* standalone driver: writes the reproducer */

[[noreturn]] static void fail(const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "\n=== fuzz_core invariant violated (op %u, %s) ===\n", g_op_index, g_op_name);
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
#ifdef FUZZ_STANDALONE
    fuzz_save_input();
#endif
    abort();
}
#define CHECK(cond, ...) \
    do {                 \
        if (!(cond)) fail(__VA_ARGS__); \
    } while (0)

/* ------------------------------------------------------------------ reference codec */

static uint16_t ref_crc16(const uint8_t *d, size_t n) {
    uint16_t crc = 0xFFFF;
    for (size_t i = 0; i < n; i++) {
        crc ^= (uint16_t)(d[i] << 8);
        for (int b = 0; b < 8; b++) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
    return crc;
}

/* COBS (Cheshire & Baker) of n bytes, written from the description. */
static size_t ref_cobs_encode(const uint8_t *in, size_t n, uint8_t *out) {
    size_t code_pos = 0, w = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_pos] = code;
            code_pos = w++;
            code = 1;
            continue;
        }
        out[w++] = in[i];
        if (++code == 0xFF && i + 1 < n) {
            out[code_pos] = code;
            code_pos = w++;
            code = 1;
        }
    }
    out[code_pos] = code;
    return w;
}

static bool ref_cobs_decode(const uint8_t *in, size_t n, std::vector<uint8_t> *out) {
    out->clear();
    size_t i = 0;
    while (i < n) {
        const uint8_t code = in[i];
        if (code == 0 || i + code > n) return false;
        for (size_t k = 1; k < code; k++) {
            if (in[i + k] == 0) return false;
            out->push_back(in[i + k]);
        }
        i += code;
        if (code != 0xFF && i < n) out->push_back(0);
    }
    return true;
}

static std::vector<uint8_t> make_frame(uint8_t type, uint8_t seq, const uint8_t *payload, size_t len) {
    uint8_t raw[2 + 255 + 2];
    raw[0] = type;
    raw[1] = seq;
    if (len) memcpy(raw + 2, payload, len);
    const uint16_t crc = ref_crc16(raw, 2 + len);
    raw[2 + len] = (uint8_t)crc;
    raw[3 + len] = (uint8_t)(crc >> 8);
    uint8_t enc[300];
    const size_t n = ref_cobs_encode(raw, 4 + len, enc);
    std::vector<uint8_t> f(enc, enc + n);
    f.push_back(0);
    return f;
}

static uint16_t le16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static uint32_t le32(const uint8_t *p) { return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24); }
static float bits_float(uint32_t u) {
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}
static uint32_t float_bits(float f) {
    uint32_t u;
    memcpy(&u, &f, sizeof u);
    return u;
}

/* ------------------------------------------------------------------ the model */

typedef std::vector<uint32_t> ParamSet; /* raw wire values in table order */

static ParamSet default_set() {
    ParamSet s(N_PARAMS);
    for (size_t i = 0; i < N_PARAMS; i++)
        s[i] = PARAMS[i].type == HT_F32 ? float_bits(PARAMS[i].def) : (uint32_t)PARAMS[i].def;
    return s;
}

static float value_f(const ParamSet &s, uint8_t id) {
    const int i = param_index(id);
    if (i < 0) return NAN;
    return PARAMS[i].type == HT_F32 ? bits_float(s[i]) : (float)s[i];
}

/* ERR code of one raw value against its row (the docs: finite, inside [min, max]; integers as u32). */
static int check_raw(const ParamDef &d, uint32_t raw) {
    if (d.type == HT_F32) {
        const float v = bits_float(raw);
        if (!isfinite(v)) return K.e_nan;
        if (v < d.min || v > d.max) return K.e_out_of_range;
        return K.e_ok;
    }
    if ((float)raw < d.min || (float)raw > d.max) return K.e_out_of_range;
    return K.e_ok;
}

/* First failing RULE's index, or -1. */
static int failing_rule(const ParamSet &s) {
    for (size_t r = 0; r < N_RULES; r++) {
        const float l = value_f(s, RULES[r].lhs) + (RULES[r].plus ? value_f(s, RULES[r].plus) : 0.0f);
        const float rr = value_f(s, RULES[r].rhs);
        const bool ok = RULES[r].op == HOP_LT ? l < rr : l <= rr;
        if (!ok) return (int)r;
    }
    return -1;
}

static void check_set_valid(const ParamSet &s, const char *where) {
    for (size_t i = 0; i < N_PARAMS; i++) {
        CHECK(check_raw(PARAMS[i], s[i]) == K.e_ok, "%s: parameter %s = 0x%08x outside its range [%g, %g]", where,
              PARAMS[i].name, s[i], (double)PARAMS[i].min, (double)PARAMS[i].max);
    }
    const int r = failing_rule(s);
    CHECK(r < 0, "%s: parameters break RULE %d (%g vs %g)", where, r, (double)value_f(s, RULES[r].lhs),
          (double)value_f(s, RULES[r].rhs));
}

enum ReplyKind { R_ACK, R_NACK, R_NAMED, R_ANY };
struct Expect {
    uint8_t seq, cmd;
    ReplyKind kind;  /* predicted from nacks_sent: ACK/named vs NACK */
    int named;       /* message id of the named reply, -1 = ACK */
    int want_error;  /* exact NACK error when predicted, -1 = any */
    int forbid_error; /* a NACK error the model rules out, -1 = none */
    int want_detail; /* exact NACK detail when predicted, -1 = any */
    int param_id;    /* GET_PARAM: id asked for */
    uint32_t param_raw;
    bool param_known;
    int flag_defaulted; /* GET_STATUS: STATUS flags.params_defaulted, -1 = not predicted */
    int32_t heartbeat_ms; /* GET_STATUS: heartbeat_timeout_ms, -1 = not predicted */
    int decimation;       /* GET_STATUS: telemetry_decimation */
    int boot_defaulted; /* HELLO: boot_flags.params_defaulted, -1 = not predicted */
    core_snapshot_t snap0, snap; /* around the call that took the command: STATUS / HELLO_INFO lie between */
    bool snap_exact;             /* nothing else was taken in that call: STATUS equals snap */
};

struct Model {
    /* receiver (docs: "What the receiver does with bad input") */
    std::vector<uint8_t> rxbuf;
    bool discarding = false;
    std::deque<uint8_t> hold; /* bytes the board holds back until a reply fits */
    bool losing = false;
    bool skip = false; /* the rest of a frame a loss cut is skipped up to its delimiter */
    uint16_t ok = 0, crc = 0, cobs = 0, ovf = 0, short_ = 0;
    /* transmit stream */
    std::vector<uint8_t> txbuf;
    std::vector<Expect> expect;
    size_t expect_head = 0;
    uint8_t decimation = 0;          /* TELEMETRY_CFG; off after boot */
    uint8_t telemetry_next = 0;      /* seq of the next TELEMETRY frame generated */
    std::vector<uint64_t> telemetry; /* (seq << 32 | tick) of generated frames not dropped, in order */
    size_t telemetry_head = 0;
    uint16_t nacks_seen = 0;
    int last_value_id = -1; /* the latest PARAM_VALUE */
    uint32_t last_value = 0;
    bool drive_on = false;    /* the latest tick's drive enable */
    bool edges_missed = false; /* an illegal quadrature transition since the latest tick */
    /* parameters */
    ParamSet params;
    bool params_known = false;
    std::vector<ParamSet> persisted; /* candidate sets a reboot may load */
    bool persisted_none = true;      /* a reboot may find no valid image */
    bool persisted_known = true;
    /* encoder */
    int prev_ab = -1;
    int32_t count = 0;
    uint16_t illegal = 0;
    int32_t zero = 0;
    bool zero_request = false; /* a zero is due: at the command's count, or the next tick's (see below) */
    bool zero_maybe = false;   /* a zero button press the model could not decide: it may re-reference next tick */
    int32_t zero_now = 0;       /* the count when it was asked for */
    bool zero_two = false;      /* zero is one of {zero, zero_b} until a snapshot tells */
    int32_t zero_b = 0;
    bool x_known = true;        /* false after a state this model does not know (homing sets x itself) */
    /* supervisor side */
    uint8_t switches_prev = 0;
    uint16_t heartbeat_ticks = 0;
    uint32_t last_frame_tick = 0;
    bool heartbeat_known = true;
    int capture = 0;
    bool capture_known = true;
    /* docs "Estimators", held_start: the held mean of theta the capture tests (the firmware's est_hold, in the same
     * float operations); valid once the observer has started, known while the parameters were */
    bool held_valid = false, held_known = true;
    float held_theta = 0.0f;
    uint16_t held_n = 0;
    /* referenced (docs "Referenced"): ZERO_CART or the zero button; cleared by a missed edge, a scale/sign/switch
     * change, a reboot; HOME makes it unknown to this model (kept, or set at the locate) */
    enum { REF_NO, REF_YES, REF_UNKNOWN } ref = REF_NO;
    int32_t count_prev = 0;    /* the count of the previous tick (the measured speed) */
    bool moving_prev = false;  /* the previous tick ended in a motion state other than BRAKING, or jogging */
    bool jog_prev = false;     /* the previous tick jogged (IDLE with the drive on) */
    uint8_t jog_switches = 0;  /* the rail switches when the jog began */
    uint16_t mask_prev = 0;    /* fault_mask at the end of the previous tick */
    unsigned braking_ticks = 0; /* consecutive ticks ending in BRAKING */
    float brake_v0 = 0;         /* |xdot| when the braking stop began */
    /* FAULT DIRECTION (docs "Homing", "Jog"): the previous output's push, the speed change against it so far */
    int push_prev = 0;
    float push_dv = 0, v_prev = 0;
    int hello_seen = -1;        /* seq of the latest HELLO_INFO */
    /* docs "Flag bits": params_defaulted = no valid image at boot and no SAVE_PARAMS since (STATUS: current,
     * from boot; TELEMETRY: the tick's) */
    bool boot_defaulted = false;
    bool saved = false;
    unsigned home_unmoved = 0; /* consecutive HOMING ticks without a count change (STALL needs 100) */
    core_snapshot_t snap;
    core_inputs_t last_in;
} M;

static void sat_inc(uint16_t *c) {
    if (*c != 0xFFFF) (*c)++;
}

static core_snapshot_t snapshot() {
    core_snapshot_t s;
    core_get_snapshot(&s);
    return s;
}

static void check_monotone(const core_snapshot_t &a, const core_snapshot_t &b) {
#define MONO(f) CHECK(b.f >= a.f, "counter " #f " went backwards: %u -> %u", (unsigned)a.f, (unsigned)b.f)
    MONO(tick);
    MONO(step_us_max);
    MONO(overruns);
    MONO(quad_illegal);
    MONO(rx_ok);
    MONO(rx_crc_errors);
    MONO(rx_cobs_errors);
    MONO(rx_overflows);
    MONO(rx_too_short);
    MONO(nacks_sent);
    MONO(tx_dropped);
#undef MONO
}

static bool known_code(const CodeDef *t, size_t n, int c) {
    for (size_t i = 0; i < n; i++)
        if (t[i].code == c) return true;
    return false;
}

/* Facts that hold in every snapshot. */
static void check_snapshot(const core_snapshot_t &s) {
    CHECK(known_code(STATES, NSTATES, s.state), "state %u not in protocol_defs.def", s.state);
    CHECK(known_code(FAULTS, NFAULTS, s.fault), "fault %u not in protocol_defs.def", s.fault);
    if (s.state == K.fault) {
        CHECK(s.fault != K.f_none, "FAULT state without a reason");
        CHECK(s.fault_mask & (1u << (s.fault - 1)), "fault %u not in fault_mask 0x%04x", s.fault, s.fault_mask);
    } else if (s.state == K.braking) {
        /* a fault's braking stop has its reason latched; a DISARM's or a motion's end has none */
        if (s.fault != K.f_none)
            CHECK(s.fault_mask & (1u << (s.fault - 1)), "fault %u not in fault_mask 0x%04x", s.fault, s.fault_mask);
        else
            CHECK(s.fault_mask == 0, "BRAKING without a reason but fault_mask 0x%04x", s.fault_mask);
    } else {
        CHECK(s.fault == K.f_none && s.fault_mask == 0, "state %u with fault %u mask 0x%04x", s.state, s.fault,
              s.fault_mask);
    }
    for (int bit = 0; bit < 16; bit++)
        if (s.fault_mask & (1u << bit)) CHECK(known_code(FAULTS, NFAULTS, bit + 1), "fault_mask bit %d unknown", bit);
    CHECK(s.rx_ok == M.ok && s.rx_crc_errors == M.crc && s.rx_cobs_errors == M.cobs && s.rx_overflows == M.ovf &&
              s.rx_too_short == M.short_,
          "rx counters ok/crc/cobs/overflow/short = %u/%u/%u/%u/%u, the documented receiver says %u/%u/%u/%u/%u",
          s.rx_ok, s.rx_crc_errors, s.rx_cobs_errors, s.rx_overflows, s.rx_too_short, M.ok, M.crc, M.cobs, M.ovf,
          M.short_);
    CHECK(s.quad_illegal == M.illegal, "quad_illegal %u, model %u", s.quad_illegal, M.illegal);
    CHECK(s.nacks_sent >= M.nacks_seen, "nacks_sent %u but %u NACK frames seen", s.nacks_sent, M.nacks_seen);
}

/* ------------------------------------------------------------------ transmit side */

static void on_tx_frame(const std::vector<uint8_t> &raw) {
    CHECK(raw.size() >= 4 && raw.size() <= 68, "transmitted frame of %zu raw bytes", raw.size());
    const size_t body = raw.size() - 2;
    CHECK(ref_crc16(raw.data(), body) == le16(&raw[body]), "transmitted frame with a bad CRC");
    const uint8_t type = raw[0], seq = raw[1];
    const uint8_t *pl = raw.data() + 2;
    const int len = (int)body - 2;
    const MsgDef *m = msg_by_id(type);
    const bool nack = m && (int)type == K.m_nack && length_fits(SPECS[m - MSGS], len);
    TRACE("  sent 0x%02x seq %u len %d%s%s\n", type, seq, len, nack ? " NACK error " : "",
          nack ? (pl[O.n_error] < NERRS ? ERRS[pl[O.n_error]].name : "?") : "");
    CHECK(m && m->dir == DIR_B2H, "transmitted frame of type 0x%02x, not a board-to-host message", type);
    const size_t mi = (size_t)(m - MSGS);
    CHECK(length_fits(SPECS[mi], len), "%s with a %d-byte payload", m->name, len);

    if (type == K.m_telemetry) {
        CHECK(M.telemetry_head < M.telemetry.size(), "TELEMETRY (seq %u) the decimation did not ask for", seq);
        const uint64_t want = M.telemetry[M.telemetry_head++];
        CHECK(seq == (uint8_t)(want >> 32), "TELEMETRY seq %u, expected %u", seq, (unsigned)(uint8_t)(want >> 32));
        {
            const uint8_t state = pl[O.t_state], fault = pl[O.t_fault], flags = pl[O.t_flags];
            CHECK(le32(pl + O.t_tick) == (uint32_t)want, "TELEMETRY of tick %u, expected %u", le32(pl + O.t_tick),
                  (uint32_t)want);
            CHECK(known_code(STATES, NSTATES, state) && known_code(FAULTS, NFAULTS, fault),
                  "TELEMETRY with state %u fault %u", state, fault);
            CHECK(le16(pl + O.t_dac_code) <= DAC_MAX_CODE, "TELEMETRY dac_code %u", le16(pl + O.t_dac_code));
            CHECK(((flags >> HF_PARAMS_DEFAULTED) & 1u) == ((want >> 48) & 1u),
                  "TELEMETRY flags.params_defaulted %u, the docs say %u (no valid image at boot and no SAVE since)",
                  (flags >> HF_PARAMS_DEFAULTED) & 1u, (unsigned)((want >> 48) & 1u));
        }
        return;
    }
    CHECK(M.expect_head < M.expect.size(), "%s (seq %u) that answers nothing", m->name, seq);
    const Expect e = M.expect[M.expect_head++];
    CHECK(seq == e.seq, "reply %s has seq %u, the command had %u", m->name, seq, e.seq);
    if (type == K.m_nack) {
        M.nacks_seen++;
        CHECK(e.kind == R_NACK || e.kind == R_ANY, "NACK to 0x%02x, but nacks_sent did not count one", e.cmd);
        CHECK(pl[O.n_cmd] == e.cmd, "NACK names command 0x%02x, sent 0x%02x", pl[O.n_cmd], e.cmd);
        CHECK(pl[O.n_error] != K.e_ok && known_code(ERRS, NERRS, pl[O.n_error]), "NACK with error %u", pl[O.n_error]);
        if (e.want_error >= 0)
            CHECK(pl[O.n_error] == e.want_error, "NACK to 0x%02x with error %u, expected %d (detail %u)", e.cmd, pl[O.n_error],
                  e.want_error, pl[O.n_detail]);
        if (e.want_detail >= 0) CHECK(pl[O.n_detail] == e.want_detail, "NACK detail %u, expected %d", pl[O.n_detail], e.want_detail);
        CHECK(e.forbid_error < 0 || pl[O.n_error] != e.forbid_error, "NACK to 0x%02x with error %u, which the model rules out",
              e.cmd, pl[O.n_error]);
        return;
    }
    CHECK(e.kind != R_NACK, "%s to 0x%02x, but nacks_sent counted a NACK", m->name, e.cmd);
    CHECK(e.want_error < 0 || e.want_error == K.e_ok, "%s to 0x%02x, expected NACK error %d", m->name, e.cmd,
          e.want_error);
    if (type == K.m_ack) {
        CHECK(e.named < 0, "ACK to 0x%02x, which is answered by a named reply", e.cmd);
        CHECK(pl[O.a_cmd] == e.cmd, "ACK names command 0x%02x, sent 0x%02x", pl[O.a_cmd], e.cmd);
        return;
    }
    CHECK(type == e.named, "%s answers 0x%02x", m->name, e.cmd);
    if (type == K.m_param_value) {
        const int i = param_index(pl[O.v_id]);
        CHECK(i >= 0 && pl[O.v_id] == e.param_id, "PARAM_VALUE for id %u, asked %d", pl[O.v_id], e.param_id);
        CHECK(pl[O.v_type] == PARAMS[i].type, "PARAM_VALUE type %u for %s", pl[O.v_type], PARAMS[i].name);
        M.last_value_id = pl[O.v_id];
        M.last_value = le32(pl + O.v_raw);
        if (e.param_known)
            CHECK(le32(pl + O.v_raw) == e.param_raw, "%s reads 0x%08x, it was set to 0x%08x", PARAMS[i].name, le32(pl + O.v_raw),
                  e.param_raw);
    } else if (type == K.m_hello_info) {
        M.hello_seen = seq;
        CHECK(pl[O.h_protocol_version] == CORE_PROTOCOL_VERSION && pl[O.h_fw_major] == CORE_FW_VERSION_MAJOR && pl[O.h_fw_minor] == CORE_FW_VERSION_MINOR &&
                  pl[O.h_fw_patch] == CORE_FW_VERSION_PATCH,
              "HELLO_INFO versions");
        CHECK(le16(pl + O.h_param_table_hash) == core_param_table_hash() && pl[O.h_param_count] == N_PARAMS, "HELLO_INFO hash/count");
        CHECK(pl[O.h_state] == e.snap.state && pl[O.h_fault] == e.snap.fault, "HELLO_INFO state/fault %u/%u, snapshot %u/%u", pl[O.h_state],
              pl[O.h_fault], e.snap.state, e.snap.fault);
        if (e.boot_defaulted >= 0)
            CHECK(((pl[O.h_boot_flags] >> HB_PARAMS_DEFAULTED) & 1) == e.boot_defaulted, "HELLO_INFO boot_flags 0x%02x, defaulted %d",
                  pl[O.h_boot_flags], e.boot_defaulted);
    } else if (type == K.m_status) {
        const core_snapshot_t &s = e.snap, &a = e.snap0;
        CHECK(pl[O.s_state] == s.state && pl[O.s_fault] == s.fault && le16(pl + O.s_fault_mask) == s.fault_mask, "STATUS state/fault");
        CHECK(le32(pl + O.s_tick) == s.tick, "STATUS tick");
        /* counters: between the snapshots around the call (equal to the later one when the command was
         * the last thing taken) */
#define IN_RANGE(off, f) (le16(pl + (off)) >= a.f && le16(pl + (off)) <= s.f && (!e.snap_exact || le16(pl + (off)) == s.f))
        CHECK(IN_RANGE(O.s_rx_ok, rx_ok) && IN_RANGE(O.s_rx_crc_errors, rx_crc_errors) && IN_RANGE(O.s_rx_cobs_errors, rx_cobs_errors) &&
                  IN_RANGE(O.s_rx_overflows, rx_overflows) && IN_RANGE(O.s_rx_too_short, rx_too_short),
              "STATUS rx counters %u/%u/%u/%u/%u, snapshot %u/%u/%u/%u/%u", le16(pl + O.s_rx_ok), le16(pl + O.s_rx_crc_errors),
              le16(pl + O.s_rx_cobs_errors), le16(pl + O.s_rx_overflows), le16(pl + O.s_rx_too_short), s.rx_ok, s.rx_crc_errors, s.rx_cobs_errors,
              s.rx_overflows, s.rx_too_short);
        CHECK(IN_RANGE(O.s_nacks_sent, nacks_sent) && IN_RANGE(O.s_tx_dropped, tx_dropped) && IN_RANGE(O.s_quad_illegal, quad_illegal) &&
                  IN_RANGE(O.s_overruns, overruns),
              "STATUS counters");
#undef IN_RANGE
        CHECK((int32_t)le32(pl + O.s_quad_count) == s.quad_count, "STATUS quad_count");
        if (e.heartbeat_ms >= 0)
            CHECK(le16(pl + O.s_heartbeat_timeout_ms) == e.heartbeat_ms, "STATUS heartbeat_timeout_ms %u, the docs say %d", le16(pl + O.s_heartbeat_timeout_ms),
                  (int)e.heartbeat_ms);
        if (e.decimation >= 0)
            CHECK(pl[O.s_telemetry_decimation] == e.decimation, "STATUS telemetry_decimation %u, TELEMETRY_CFG set %d", pl[O.s_telemetry_decimation], e.decimation);
        if (e.flag_defaulted >= 0)
            CHECK(((pl[O.s_flags] >> HF_PARAMS_DEFAULTED) & 1) == e.flag_defaulted,
                  "STATUS flags.params_defaulted %d, the docs say %d (no valid image at boot and no SAVE_PARAMS since)",
                  (pl[O.s_flags] >> HF_PARAMS_DEFAULTED) & 1, e.flag_defaulted);
    }
}

static void tx_bytes(const uint8_t *b, size_t n) {
    for (size_t i = 0; i < n; i++) {
        if (b[i] != 0) {
            M.txbuf.push_back(b[i]);
            CHECK(M.txbuf.size() <= 69, "transmitted more than 69 bytes without a delimiter");
            continue;
        }
        CHECK(!M.txbuf.empty(), "empty frame (0x00 0x00) on the transmit side");
        static std::vector<uint8_t> raw;
        CHECK(ref_cobs_decode(M.txbuf.data(), M.txbuf.size(), &raw), "transmitted frame is not valid COBS");
        M.txbuf.clear();
        on_tx_frame(raw);
    }
}

/* ------------------------------------------------------------------ receive side */

static bool g_call_exact = true; /* the call that took the current frame took nothing after it */
static int32_t g_cut_budget = -1; /* a power cut is armed for this SAVE_PARAMS */
static uint32_t g_cut_writes0;

static bool busy_state(int st) { return st >= 0 && st < 32 && ((K.motion_states >> st) & 1u); }
/* states whose ticks the model predicts step by step (docs "Supervisor"); HOMING, EXCITE, FALL and BRAKING are
 * checked by their bounds and transitions */
static bool known_state(int st) { return st == K.idle || st == K.armed || st == K.running || st == K.fault; }

/* docs "Referenced": a change of x_invert, x_m_per_count or home_switch_x leaves the cart unreferenced. */
static bool reference_changed(const ParamSet &a, const ParamSet &b) {
    const uint8_t ids[] = {HP_x_invert, HP_x_m_per_count, HP_home_switch_x};
    for (uint8_t id : ids)
        if (param_index(id) >= 0 && value_f(a, id) != value_f(b, id)) return true; /* the value, not the bits */
    return false;
}

/* Predicts SET_PARAM's answer from the model: ERR code and detail. */
static void predict_set(const uint8_t *pl, size_t len, int state, int *err, int *detail, ParamSet *out) {
    *err = K.e_ok;
    *detail = 0;
    *out = M.params;
    const PayloadSpec &ps = SPECS[msg_by_id((uint8_t)K.m_set_param) - MSGS];
    if (!length_fits(ps, (int)len)) {
        *err = K.e_bad_length;
        return;
    }
    for (size_t off = 0; off + O.p_len <= len; off += O.p_len) {
        const uint8_t id = pl[off];
        const int i = param_index(id);
        *detail = id;
        if (i < 0) {
            *err = K.e_unknown_param;
            return;
        }
        const uint32_t raw = le32(pl + off + O.p_raw);
        const int c = check_raw(PARAMS[i], raw);
        if (c != K.e_ok) {
            *err = c;
            return;
        }
        if (busy_state(state) && !(PARAMS[i].flags & 1u)) {
            *err = K.e_busy;
            return;
        }
        (*out)[i] = raw;
    }
    const int r = failing_rule(*out);
    if (r >= 0) {
        *err = K.e_params_invalid;
        *detail = RULES[r].blame;
        return;
    }
    *detail = 0;
}

/* protocol.md "Identification experiments": EXCITE's payload checks, the first failure answering with its
 * field (1 signal, 2 amplitude, 3 duration_s, 4 f_start, 5 f_end): a float not finite (NOT_A_NUMBER, the
 * first in field order); signal <= 3; 0 < duration_s <= 30; a fall's amplitude 0, else 0 < |amplitude| <=
 * u_max; a chirp's 0 < f_start <= 10 (4), f_start <= f_end <= 10 (5); a PRBS's 0 < f_start <= 50 and
 * f_start >= 1 / duration_s (4). Returns the error (e_ok when the payload passes) and the field. `tie`: an
 * f_start duration_s of 1 within float rounding, which either answer may take. */
static float pf(int id); /* a parameter of the model's set, as float (below) */
static int predict_excite_payload(const uint8_t *pl, float u_max, int *field, bool *tie) {
    *field = 0;
    *tie = false;
    float v[4];
    for (int i = 0; i < 4; i++) {
        v[i] = bits_float(le32(pl + O.e_amplitude + 4 * i));
        if (!isfinite(v[i])) {
            *field = 2 + i;
            return K.e_nan;
        }
    }
    const int sig = pl[O.e_signal];
    const float amp = v[0], dur = v[1], f0 = v[2], f1 = v[3];
    *field = 1;
    if (sig > 3) return K.e_out_of_range;
    *field = 3;
    if (!(dur > 0.0f) || dur > 30.0f) return K.e_out_of_range;
    *field = 2;
    if (sig == 3 ? amp != 0.0f : (!(fabsf(amp) > 0.0f) || fabsf(amp) > u_max)) return K.e_out_of_range;
    if (sig == 1) {
        *field = 4;
        if (!(f0 > 0.0f) || f0 > 10.0f) return K.e_out_of_range;
        *field = 5;
        if (f1 < f0 || f1 > 10.0f) return K.e_out_of_range;
    } else if (sig == 2) {
        *field = 4;
        if (!(f0 > 0.0f) || f0 > 50.0f) return K.e_out_of_range;
        const double bits = (double)f0 * (double)dur;
        *tie = fabs(bits - 1.0) < 1e-5;
        if (bits < 1.0) return K.e_out_of_range;
    }
    *field = 0;
    return K.e_ok;
}

/* A valid frame the documented receiver delivered: check the core's handling of it. */
static void on_rx_frame(uint8_t type, uint8_t seq, const uint8_t *pl, size_t len, const core_snapshot_t &s0,
                        const core_snapshot_t &s1) {
    const MsgDef *m = msg_by_id(type);
    const bool command = m && m->dir == DIR_H2B;
    const int nacked = s1.nacks_sent - s0.nacks_sent;
    TRACE("  taken %s (0x%02x) seq %u len %zu: %s, state %u -> %u\n", m ? m->name : "?", type, seq, len,
          nacked ? "NACK" : "accepted", s0.state, s1.state);
    const bool saturated = s0.nacks_sent == 0xFFFF;
    if (!saturated) CHECK(nacked == 0 || nacked == 1, "one frame, %d NACKs", nacked);
    M.last_frame_tick = s1.tick;
    const bool accepted = saturated ? false : nacked == 0;
    const size_t mi = m ? (size_t)(m - MSGS) : 0;
    const bool length_ok = m ? length_fits(SPECS[mi], (int)len) : false;

    Expect e;
    memset(&e, 0, sizeof e);
    e.seq = seq;
    e.cmd = type;
    e.kind = saturated ? R_ANY : (accepted ? R_ACK : R_NACK);
    e.named = command ? ANSWERED_BY[mi] : -1;
    e.want_error = -1;
    e.forbid_error = -1;
    e.want_detail = -1;
    e.param_id = -1;
    e.flag_defaulted = e.boot_defaulted = -1;
    e.heartbeat_ms = -1;
    e.decimation = -1;
    if (command && accepted && type == K.m_get_status) {
        e.flag_defaulted = M.boot_defaulted && !M.saved;
        /* docs "HEARTBEAT": the timeout in whole ticks, rounded up; STATUS says ticks x 10 ms, at most 65535 */
        if (M.heartbeat_known) e.heartbeat_ms = M.heartbeat_ticks * 10 > 65535 ? 65535 : M.heartbeat_ticks * 10;
        e.decimation = M.decimation;
    }
    if (command && accepted && type == K.m_hello) e.boot_defaulted = M.boot_defaulted;
    e.snap0 = s0;
    e.snap = s1;
    e.snap_exact = g_call_exact;

    if (!command) {
        CHECK(saturated || !accepted, "type 0x%02x is no command, but it was not NACKed", type);
        e.want_error = K.e_unknown_message;
        e.want_detail = 0;
    } else if (!length_ok) {
        CHECK(saturated || !accepted, "%s with a %zu-byte payload was not NACKed", m->name, len);
        e.want_error = K.e_bad_length;
    }

    /* State: a change needs an accepted command, or is a fault latched with its reason. */
    const int st0 = s0.state, st1 = s1.state;
    if (st1 != st0 && st1 != K.fault) {
        CHECK(command && accepted, "state %u -> %u on a refused or unknown command 0x%02x", st0, st1, type);
    }
    CHECK(st1 != K.braking || st0 == K.braking, "BRAKING entered between ticks (%u -> %u)", st0, st1);
    if (command && length_ok) {
        const bool entered_motion = accepted && st1 != st0 && (st1 == K.armed || st1 == K.excite || st1 == K.fall);
        if (entered_motion)
            CHECK(M.ref != Model::REF_NO, "state %u entered with the cart unreferenced (docs: NOT_REFERENCED)", st1);
        if (type == K.m_stop) {
            if (st0 == K.braking) {
                /* a stop under way goes on; STOP is recorded and the stop ends in FAULT */
                CHECK(accepted && st1 == K.braking && s1.fault != K.f_none && (s1.fault_mask & (1u << (K.f_stop - 1))),
                      "STOP while BRAKING: state %u fault %u mask 0x%04x", st1, s1.fault, s1.fault_mask);
            } else {
                CHECK(accepted && st1 == K.fault && (s1.fault_mask & (1u << (K.f_stop - 1))),
                      "STOP: state %u mask 0x%04x", st1, s1.fault_mask);
                if (st0 != K.fault) CHECK(s1.fault == K.f_stop, "STOP latched reason %u", s1.fault);
            }
        } else if (type == K.m_arm) {
            if (accepted) CHECK(st0 == K.idle && st1 == K.armed, "ARM accepted: %u -> %u", st0, st1);
            else CHECK(st1 == st0, "ARM refused but state %u -> %u", st0, st1);
            /* the transition table: WRONG_STATE first (not IDLE), then NOT_REFERENCED; NOT_DESIGNED last, and only
             * with design_id 0 */
            if (st0 != K.idle) e.want_error = K.e_wrong_state;
            else if (M.ref == Model::REF_NO) e.want_error = K.e_not_referenced;
            else if (M.params_known && K.pid_design_id >= 0 && value_f(M.params, (uint8_t)K.pid_design_id) != 0.0f)
                e.forbid_error = K.e_not_designed;
        } else if (type == K.m_disarm) {
            if (accepted) CHECK(st0 != K.fault && st0 != K.braking && st1 == K.idle, "DISARM accepted: %u -> %u", st0, st1);
            if (st0 == K.fault || st0 == K.braking) {
                CHECK(!accepted && st1 == st0, "DISARM in FAULT or BRAKING");
                e.want_error = K.e_wrong_state;
            } else {
                CHECK(saturated || accepted, "DISARM refused in state %u", st0);
            }
        } else if (type == K.m_clear) {
            if (accepted) CHECK(st0 == K.fault && st1 == K.idle, "CLEAR_FAULT accepted: %u -> %u", st0, st1);
            else CHECK(st1 == st0, "CLEAR_FAULT refused but state %u -> %u", st0, st1);
            if (st0 != K.fault) {
                CHECK(!accepted, "CLEAR_FAULT accepted in state %u", st0);
                e.want_error = K.e_wrong_state;
            }
        } else if (type == K.m_home) {
            if (accepted) CHECK(st0 == K.idle && st1 == K.homing, "HOME accepted: %u -> %u", st0, st1);
            else CHECK(st1 == st0, "HOME refused but state %u -> %u", st0, st1);
            if (st0 != K.idle) e.want_error = K.e_wrong_state;
            if (accepted) M.ref = Model::REF_UNKNOWN;
        } else if (type == K.m_excite) {
            if (accepted) CHECK(st0 == K.idle && (st1 == K.excite || st1 == K.fall), "EXCITE accepted: %u -> %u", st0, st1);
            else CHECK(st1 == st0, "EXCITE refused but state %u -> %u", st0, st1);
            if (M.params_known && (int)len == O.e_len && !saturated) {
                /* the payload first (error and field), then the state's: WRONG_STATE, NOT_REFERENCED (detail 0),
                 * then SENSOR_INVALID, UNSAFE, PARAMS_INVALID, which this model does not predict */
                int field;
                bool tie;
                const int err = predict_excite_payload(pl, pf(HP_u_max), &field, &tie);
                if (!tie) {
                    if (err != K.e_ok) {
                        CHECK(!accepted, "EXCITE accepted, the docs refuse its payload (error %d, field %d)", err, field);
                        e.want_error = err;
                        e.want_detail = field;
                    } else if (st0 != K.idle) {
                        e.want_error = K.e_wrong_state;
                        e.want_detail = 0;
                    } else if (M.ref == Model::REF_NO) {
                        e.want_error = K.e_not_referenced;
                        e.want_detail = 0;
                    }
                    if (accepted) CHECK(st1 == (pl[O.e_signal] == 3 ? K.fall : K.excite), "EXCITE signal %u: state %u", pl[O.e_signal], st1);
                }
            }
        } else if (type == K.m_hello || type == K.m_get_param || type == K.m_set_param || type == K.m_save ||
                   type == K.m_restore || type == K.m_zero || type == K.m_heartbeat || type == K.m_telemetry_cfg ||
                   type == K.m_get_status) {
            CHECK(st1 == st0, "%s changed the state %u -> %u", m->name, st0, st1);
        }
        if (type == K.m_save && M.drive_on && !busy_state(st0)) {
            CHECK(!accepted, "SAVE_PARAMS accepted while a jog drives");
            e.want_error = K.e_busy;
        }
        if ((type == K.m_save || type == K.m_restore || type == K.m_zero) && busy_state(st0)) {
            CHECK(!accepted, "%s accepted in motion state %u", m->name, st0);
            e.want_error = K.e_busy;
        }
        if (type == K.m_arm && accepted) {
            /* sensors of the latest tick were valid and the set passes its rules, and the gains are a design */
            CHECK(M.params_known ? failing_rule(M.params) < 0 : true, "ARM accepted with a set breaking a RULE");
            CHECK(!M.params_known || K.pid_design_id < 0 || value_f(M.params, (uint8_t)K.pid_design_id) != 0.0f,
                  "ARM accepted with design_id 0 (docs: NOT_DESIGNED)");
            M.capture = 0;
            M.capture_known = true;
        }
        if (type == K.m_zero && accepted) {
            M.zero_request = true;
            M.zero_now = M.count;
            M.ref = Model::REF_YES; /* at once */
        }
        if (type == K.m_telemetry_cfg && accepted && (int)len == O.c_len) M.decimation = pl[O.c_decimation];
        if (type == K.m_heartbeat && accepted && (int)len == O.b_len) {
            const uint16_t ms = le16(pl + O.b_timeout_ms);
            M.heartbeat_ticks = (uint16_t)((ms + 9u) / 10u);
            M.heartbeat_known = true;
        }
    }

    /* Parameters: SET_PARAM is predicted exactly, all or none. */
    if (command && type == K.m_set_param && M.params_known && known_state(st0)) {
        int err, detail;
        ParamSet next;
        predict_set(pl, len, st0, &err, &detail, &next);
        if (!saturated) {
            CHECK(accepted == (err == K.e_ok), "SET_PARAM %s, the docs say %s (error %d, detail %d)",
                  accepted ? "accepted" : "refused", err == K.e_ok ? "accept" : "refuse", err, detail);
        }
        e.want_error = err;
        if (err != K.e_ok && err != K.e_bad_length && err != K.e_params_invalid) e.want_detail = detail;
        if (err == K.e_params_invalid) e.want_detail = detail; /* first failing RULE, table order */
        if (err == K.e_ok) {
            if (reference_changed(M.params, next)) M.ref = Model::REF_NO;
            M.params = next;
        }
    } else if (command && type == K.m_set_param) {
        if (accepted) {
            M.params_known = false;
            if (M.ref == Model::REF_YES) M.ref = Model::REF_UNKNOWN;
        }
    } else if (command && type == K.m_restore && accepted) {
        const ParamSet d = default_set();
        if (!M.params_known) {
            if (M.ref == Model::REF_YES) M.ref = Model::REF_UNKNOWN;
        } else if (reference_changed(M.params, d)) {
            M.ref = Model::REF_NO;
        }
        M.params = d;
        M.params_known = true;
    } else if (command && type == K.m_save && length_ok) {
        const bool power_lasted =
            g_cut_budget < 0 || hal_native_eeprom_writes() - g_cut_writes0 < (uint32_t)g_cut_budget;
        if (!busy_state(st0) && !M.drive_on && known_state(st0) && !saturated) {
            if (power_lasted) CHECK(accepted, "SAVE_PARAMS refused although the power lasted");
            else if (!accepted) e.want_error = K.e_eeprom_failed;
        }
        if (accepted) {
            M.saved = true; /* flags.params_defaulted clears at once (STATUS) and from the next tick (TELEMETRY) */
            M.persisted.clear();
            M.persisted_none = false;
            M.persisted_known = M.params_known;
            if (M.params_known) M.persisted.push_back(M.params);
        } else if (!busy_state(st0) && !M.drive_on) {
            /* the write failed part-way: a reboot may find the old image or the new one */
            if (M.params_known && M.persisted.size() < 16) M.persisted.push_back(M.params);
            else M.persisted_known = false;
        }
    } else if (command && accepted && (int)type != K.m_get_param && (int)type != K.m_hello &&
               (int)type != K.m_get_status && (int)type != K.m_arm && (int)type != K.m_disarm &&
               (int)type != K.m_stop && (int)type != K.m_clear && (int)type != K.m_zero &&
               (int)type != K.m_heartbeat && (int)type != K.m_telemetry_cfg && (int)type != K.m_home &&
               (int)type != K.m_excite) {
        M.params_known = false; /* a message this harness does not know: read the set back */
    }
    if (command && type == K.m_get_param && length_ok && (int)len == O.g_len) {
        e.param_id = pl[O.g_id];
        const int i = param_index(pl[O.g_id]);
        if (i < 0) {
            CHECK(saturated || !accepted, "GET_PARAM of unknown id %u accepted", pl[O.g_id]);
            e.want_error = K.e_unknown_param;
            e.want_detail = pl[O.g_id];
        } else if (M.params_known) {
            e.param_known = true;
            e.param_raw = M.params[i];
        }
    }
    M.expect.push_back(e);
}

/* The documented link layer: one byte into the receiver. True when it completed a valid frame. */
static bool recv_byte(uint8_t byte, std::vector<uint8_t> *raw) {
    if (byte == 0) {
        bool valid = false;
        if (M.discarding) {
            M.discarding = false;
        } else if (!M.rxbuf.empty()) {
            if (!ref_cobs_decode(M.rxbuf.data(), M.rxbuf.size(), raw)) sat_inc(&M.cobs);
            else if (raw->size() < 4) sat_inc(&M.short_);
            else if (ref_crc16(raw->data(), raw->size() - 2) != le16(&(*raw)[raw->size() - 2])) sat_inc(&M.crc);
            else {
                sat_inc(&M.ok);
                valid = true;
            }
        }
        M.rxbuf.clear();
        return valid;
    }
    if (M.discarding) return false;
    if (M.rxbuf.size() >= 69) {
        sat_inc(&M.ovf);
        M.discarding = true;
        M.rxbuf.clear();
        return false;
    }
    M.rxbuf.push_back(byte);
    return false;
}

/* docs "Frames are answered in order": a frame is taken only when the transmit buffer (256 bytes) has
 * room for the largest frame; until then the bytes that follow are held, up to 128, and bytes beyond
 * are lost, counted once per run in rx_overflows (a run ends when the board next takes a received byte).
 * The frame a loss cuts is discarded whole: its start held after the last held delimiter is dropped from
 * the hold, its rest on the line skipped up to its delimiter. The largest frame: COBS of 68 raw bytes (69)
 * and its delimiter = 70 bytes. */
static const size_t TX_BUFFER = 256, LARGEST_FRAME = 70, RX_HOLD = 128;

static bool hold_offer(uint8_t b, size_t tx_free, std::vector<uint8_t> *raw) {
    if (M.skip) {
        if (b == 0) M.skip = false;
        return false;
    }
    if (M.hold.empty() && (b != 0 || tx_free >= LARGEST_FRAME)) {
        M.losing = false;
        return recv_byte(b, raw);
    }
    if (M.hold.size() < RX_HOLD) {
        M.hold.push_back(b);
        return false;
    }
    if (!M.losing) {
        M.losing = true;
        sat_inc(&M.ovf);
    }
    while (!M.hold.empty() && M.hold.back() != 0) M.hold.pop_back();
    M.skip = b != 0;
    return false;
}

static void after_rx_call(const core_snapshot_t &s0, const core_snapshot_t &s1, int frames,
                          const std::vector<uint8_t> &raw) {
    check_monotone(s0, s1);
    check_snapshot(s1);
    CHECK(s1.tick == s0.tick, "receiving advanced the tick");
    CHECK(s1.tx_dropped == s0.tx_dropped, "a reply was dropped (tx_dropped %u -> %u)", s0.tx_dropped, s1.tx_dropped);
    if (frames == 1) {
        on_rx_frame(raw[0], raw[1], raw.data() + 2, raw.size() - 4, s0, s1);
    } else {
        CHECK(s1.state == s0.state || s1.state == K.fault, "state %u -> %u without a valid frame", s0.state, s1.state);
        CHECK(s1.nacks_sent == s0.nacks_sent, "a NACK to no valid frame");
    }
    M.snap = s1;
}

/* One core_rx call: bytes with at most one delimiter, at the end, so at most one frame is taken. */
static void rx_chunk(const uint8_t *b, size_t n) {
    const core_snapshot_t s0 = snapshot();
    const size_t tx_free = TX_BUFFER - core_tx_pending();
    core_rx(b, (uint16_t)n);
    const core_snapshot_t s1 = snapshot();
    static std::vector<uint8_t> raw;
    raw.clear();
    int frames = 0;
    for (size_t i = 0; i < n; i++)
        if (hold_offer(b[i], tx_free, &raw)) frames++;
    after_rx_call(s0, s1, frames, raw);
}

static void rx_bytes(const uint8_t *b, size_t n) {
    size_t start = 0;
    for (size_t i = 0; i < n; i++) {
        if (b[i] == 0) {
            rx_chunk(b + start, i + 1 - start);
            start = i + 1;
        }
    }
    if (start < n) rx_chunk(b + start, n - start);
}

static void send_frame(uint8_t type, uint8_t seq, const uint8_t *payload, size_t len) {
    const std::vector<uint8_t> f = make_frame(type, seq, payload, len);
    rx_bytes(f.data(), f.size());
}

/* One core_tx_read call. Reading frees room, so held frames are taken ("as the host reads"). */
static uint16_t tx_read_call(uint16_t max) {
    uint8_t buf[512];
    if (max > sizeof buf) max = (uint16_t)sizeof buf;
    const core_snapshot_t s0 = snapshot();
    const uint16_t before = core_tx_pending();
    const uint16_t n = core_tx_read(buf, max);
    const uint16_t after = core_tx_pending();
    const core_snapshot_t s1 = snapshot();
    CHECK(n <= max && n <= before, "core_tx_read gave %u bytes of %u pending (max %u)", n, before, max);
    CHECK(n == max || n == before, "core_tx_read gave %u bytes, %u pending, max %u", n, before, max);
    tx_bytes(buf, n); /* these were queued before anything this read lets in */
    size_t tx_free = TX_BUFFER - (before - n);
    static std::vector<uint8_t> raw, first;
    raw.clear();
    first.clear();
    int frames = 0;
    bool taken_after = false;
    /* "The board takes held bytes one frame per read": up to and including one delimiter */
    while (!M.hold.empty()) {
        const uint8_t b = M.hold.front();
        if (b == 0 && tx_free < LARGEST_FRAME) break;
        M.hold.pop_front();
        M.losing = false;
        if (frames > 0) taken_after = true;
        if (recv_byte(b, &raw)) {
            if (++frames == 1) first = raw;
            tx_free = TX_BUFFER - after; /* its reply is in the buffer now */
        }
        if (b == 0) break;
    }
    g_call_exact = !taken_after;
    CHECK(frames <= 1, "one read let %d frames in, with room for one reply", frames);
    if (frames == 0) CHECK(after == before - n, "tx_pending %u after reading %u of %u", after, n, before);
    else CHECK(after > before - n, "a frame taken on reading, but no reply queued");
    after_rx_call(s0, s1, frames, first);
    g_call_exact = true;
    return n;
}

/* Reads up to max bytes: in steps that let at most one held frame in, so each is checked alone. */
static void drain(uint16_t max) {
    uint16_t left = max;
    while (left > 0 && (core_tx_pending() > 0 || !M.hold.empty())) {
        const size_t tx_free = TX_BUFFER - core_tx_pending();
        uint16_t step = left;
        if (!M.hold.empty() && tx_free < LARGEST_FRAME) step = (uint16_t)std::min<size_t>(left, LARGEST_FRAME - tx_free);
        const size_t held = M.hold.size();
        const uint16_t n = tx_read_call(step);
        if (n == 0 && M.hold.size() == held) break; /* nothing read, nothing taken */
        left = (uint16_t)(left - n);
    }
}

static void drain_all() {
    /* like the sketch, which reads whenever the line has room: a read with nothing pending still lets a held
     * frame in */
    while (core_tx_pending() > 0 || !M.hold.empty()) {
        const size_t held = M.hold.size();
        const uint16_t pending = core_tx_pending();
        drain(512);
        if (core_tx_pending() == pending && M.hold.size() == held) break;
    }
    CHECK(M.hold.empty(), "%zu received bytes still held with the transmit buffer empty", M.hold.size());
    CHECK(M.txbuf.empty(), "the transmit buffer ended inside a frame");
    CHECK(M.expect_head == M.expect.size(), "%zu commands got no reply", M.expect.size() - M.expect_head);
    CHECK(M.telemetry_head == M.telemetry.size(), "%zu TELEMETRY frames due were neither sent nor dropped",
          M.telemetry.size() - M.telemetry_head);
    const core_snapshot_t s = snapshot();
    if (s.nacks_sent != 0xFFFF) CHECK(s.nacks_sent == M.nacks_seen, "nacks_sent %u, NACK frames sent %u", s.nacks_sent, M.nacks_seen);
    M.expect.clear();
    M.expect_head = 0;
    M.telemetry.clear();
    M.telemetry_head = 0;
}

/* Reads every parameter back (draining first so the replies fit) and checks the set. */
/* Every reply read, every held byte taken, and the receiver between frames (a delimiter sent only
 * once the hold is empty, so it is not lost). */
static void line_flush() {
    drain_all();
    const uint8_t delimiter = 0;
    rx_bytes(&delimiter, 1);
    drain_all();
}

static void read_back(const char *where) {
    line_flush();
    ParamSet got(N_PARAMS);
    for (size_t i = 0; i < N_PARAMS; i++) {
        const uint8_t id = PARAMS[i].id;
        M.last_value_id = -1;
        send_frame((uint8_t)K.m_get_param, (uint8_t)(0xA0 + i), &id, 1);
        drain_all();
        CHECK(M.last_value_id == id, "GET_PARAM %s: no PARAM_VALUE", PARAMS[i].name);
        got[i] = M.last_value;
    }
    check_set_valid(got, where);
    M.params = got;
    M.params_known = true;
}

/* ------------------------------------------------------------------ ticks and outputs */

static uint8_t gray_of(uint8_t code) { return (uint8_t)(code ^ (code >> 1)); }
static uint8_t binary_of(uint8_t g) {
    uint8_t b = 0;
    for (int bit = 7; bit >= 0; bit--) {
        const uint8_t above = (uint8_t)((b >> (bit + 1)) & 1u);
        b = (uint8_t)(b | ((((g >> bit) & 1u) ^ above) << bit));
    }
    return b;
}

static float pf(int id) { return value_f(M.params, (uint8_t)id); }
static bool in_set(uint32_t set, int st) { return st >= 0 && st < 32 && ((set >> st) & 1u); }

/* docs "Stopping": the braking deceleration, brake_decel, for a force drive at most 0.8 u_max / cart_mass (and
 * at least 0.01 m/s^2, so that u_max 0 still predicts a finite stop) */
static float brake_decel_model() {
    float a = pf(HP_brake_decel);
    if (pf(HP_drive_kind) == 0.0f) {
        const float by_force = 0.8f * pf(HP_u_max) / pf(HP_cart_mass);
        if (by_force < a) a = by_force;
        if (a < 0.01f) a = 0.01f;
    }
    return a;
}
static const float REST_SPEED = 0.01f; /* docs "Stopping": at rest, |xdot| <= 0.01 m/s */

/* What one tick sees, from the model's own counts and the docs' formulas. */
struct TickView {
    uint8_t code = 0;
    bool sensor_ok = false;
    float theta = 0, x = 0, v = 0, x_stop = 0;
    bool cart_out = false; /* |x| > cart_soft_limit */
    bool predictive = false; /* the predictive soft limit: |x| or the stopping point past the limit */
    bool silent = false;
    bool stop, lneg, lpos, jneg, jpos;
    uint8_t pressed, rail;
    bool edges_missed;
};

static TickView tick_view(const core_inputs_t &in, const core_snapshot_t &s1, bool edges_missed, uint8_t pressed) {
    TickView t;
    t.stop = in.switches & CORE_IN_BTN_STOP;
    t.lneg = in.switches & CORE_IN_LIMIT_NEG;
    t.lpos = in.switches & CORE_IN_LIMIT_POS;
    t.jneg = in.switches & CORE_IN_BTN_JOG_NEG;
    t.jpos = in.switches & CORE_IN_BTN_JOG_POS;
    t.rail = (uint8_t)(in.switches & (CORE_IN_LIMIT_NEG | CORE_IN_LIMIT_POS));
    t.pressed = pressed;
    t.edges_missed = edges_missed;
    if (!M.params_known) return t;
    t.code = binary_of(in.gray_port);
    t.sensor_ok = t.code >= pf(HP_gray_min_code) && t.code <= pf(HP_gray_max_code);
    t.theta = ((float)t.code - pf(HP_theta_zero_code)) * pf(HP_theta_rad_per_count);
    if (pf(HP_theta_invert) != 0.0f) t.theta = -t.theta;
    t.x = (float)(M.count - M.zero) * pf(HP_x_m_per_count);
    if (pf(HP_x_invert) != 0.0f) t.x = -t.x;
    /* xdot: the count's change over the tick, x_m_per_count / T with x_invert's sign */
    const float v_per_count = (pf(HP_x_invert) != 0.0f ? -pf(HP_x_m_per_count) : pf(HP_x_m_per_count)) * 100.0f;
    t.v = (float)(M.count - M.count_prev) * v_per_count;
    t.x_stop = t.x + t.v * fabsf(t.v) * (0.5f / brake_decel_model()) + t.v * 0.01f;
    const float limit = pf(HP_cart_soft_limit);
    t.cart_out = fabsf(t.x) > limit;
    t.predictive = t.cart_out || (t.v > REST_SPEED && t.x_stop > limit) || (t.v < -REST_SPEED && t.x_stop < -limit);
    t.silent = M.heartbeat_known && M.heartbeat_ticks != 0 && (uint32_t)(s1.tick - M.last_frame_tick) > M.heartbeat_ticks;
    return t;
}

struct Pred {
    int st, reason, capture;
    bool zero;
    int side; /* the jog's side, 0 none */
};

/* One tick of the documented supervisor from st0 (IDLE, ARMED, RUNNING or FAULT), before the braking
 * decision: panel press, stop, the motion faults in their order, the capture, the jog. `press` = the arm
 * button may act. */
static bool arm_press_arms(const TickView &t, int st0, bool press) {
    return press && (t.pressed & CORE_IN_BTN_ARM) && st0 == K.idle && M.ref != Model::REF_NO && t.sensor_ok && !t.lneg &&
           !t.lpos && !t.stop && !t.cart_out && failing_rule(M.params) < 0;
}

/* docs "Homing": DIRECTION when the measured speed changed against the drive's push by more than 0.05 m/s in
 * all, over the ticks it pushed. Checked in HOMING and in a jog that ran the previous tick. Returns the fault. */
static bool push_check(const TickView &t) {
    if (M.push_prev == 0) {
        M.push_dv = 0.0f;
        return false;
    }
    M.push_dv += (t.v - M.v_prev) * (float)M.push_prev;
    if (M.push_dv > 0.0f) M.push_dv = 0.0f;
    return M.push_dv < -0.05f;
}

/* The push of this tick's output: a force drive's u of at least 5 % of u_max, a speed drive's u - xdot beyond
 * 0.02 m/s; none with the drive off or code 0. */
static int push_of(const core_outputs_t &out, float u, float v) {
    if (!out.drive_enable || out.dac_code == 0) return 0;
    if (pf(HP_drive_kind) != 0.0f) {
        const float ask = u - v;
        return ask > 0.02f ? 1 : (ask < -0.02f ? -1 : 0);
    }
    if (fabsf(u) < 0.05f * pf(HP_u_max)) return 0;
    return u > 0.0f ? 1 : -1;
}

static Pred predict_tick(const TickView &t, int st0, bool press, bool in_overrun, bool direction) {
    Pred p{st0, K.f_none, M.capture, false, 0};
    int &st = p.st;
    if (arm_press_arms(t, st0, press)) {
        st = K.armed;
        p.capture = 0;
    } else if (press && (t.pressed & CORE_IN_BTN_ARM) && st == K.fault && t.sensor_ok && !t.lneg && !t.lpos && !t.stop) {
        st = K.idle;
    }
    p.zero = (t.pressed & CORE_IN_BTN_ZERO) && (st == K.idle || st == K.fault);
    if (direction && st == K.idle) {
        st = K.fault;
        p.reason = K.f_direction;
    }
    if (t.stop) {
        if (st != K.fault) p.reason = K.f_stop;
        st = K.fault;
    }
    if (st == K.armed || st == K.running) {
        int want = K.f_none;
        if (in_overrun) want = K.f_overrun;
        else if (t.lneg || t.lpos) want = K.f_limit;
        else if (!t.sensor_ok) want = K.f_sensor;
        else if (t.edges_missed && K.f_encoder >= 0) want = K.f_encoder;
        else if (t.predictive) want = K.f_cart;
        else if (st == K.running && fabsf(t.theta) > pf(HP_angle_limit)) want = K.f_angle;
        else if (t.silent) want = K.f_heartbeat;
        if (want != K.f_none) {
            st = K.fault;
            p.reason = want;
        }
    }
    if (st == K.armed) {
        /* with held_start the capture tests the held mean through the previous tick (docs "Estimators") */
        const bool held = st0 == K.armed && pf(HP_held_start) != 0.0f;
        if (held && !M.held_known) M.capture_known = false;
        const float angle = held && M.held_valid ? M.held_theta : t.theta;
        p.capture = fabsf(angle) <= pf(HP_capture_window) ? p.capture + 1 : 0;
        if (M.capture_known && p.capture >= (int)pf(HP_capture_ticks)) {
            st = K.running;
            p.capture = 0;
        }
    }
    /* the jog (docs "Jog"): IDLE, exactly one button; not towards a closed switch nor where x or the stopping
     * point passes the soft limit; the switch behind the cart closing during the jog latches LIMIT_SWITCH */
    if (st == K.idle && t.jneg != t.jpos) {
        const uint8_t began = M.jog_prev ? M.jog_switches : t.rail;
        const uint8_t closed_since = (uint8_t)(t.rail & ~began);
        const uint8_t ahead = t.jpos ? CORE_IN_LIMIT_POS : CORE_IN_LIMIT_NEG;
        const float limit = pf(HP_cart_soft_limit);
        if (closed_since & ~ahead) {
            st = K.fault;
            p.reason = K.f_limit;
        } else if (!(t.rail & ahead) && !(t.jpos ? (t.x >= limit || t.x_stop > limit) : (t.x <= -limit || t.x_stop < -limit))) {
            p.side = t.jpos ? 1 : -1;
        }
    }
    return p;
}

/* docs "Stopping": a motion or a jog that ended this tick with the cart moving brakes to rest, unless a
 * fault latched since the previous tick is of stop category 0. */
static bool braking_due(int st, int side, const TickView &t, const core_snapshot_t &s1) {
    if (!M.moving_prev || side != 0 || !(st == K.fault || st == K.idle) || !(fabsf(t.v) > REST_SPEED)) return false;
    const uint16_t fresh = (uint16_t)(s1.fault_mask & ~M.mask_prev);
    return (fresh & K.category0) == 0;
}

/* A state change on a tick the model did not predict step by step. */
static bool tick_transition_ok(int st0, int st1, const core_snapshot_t &s0, const TickView &t) {
    if (st1 == st0) return true;
    if (st1 == K.fault) return true; /* a fault with its reason (check_snapshot), or a fault's braking at rest */
    if (st1 == K.braking) return M.moving_prev && (!M.params_known || fabsf(t.v) > REST_SPEED);
    if (st0 == K.armed && st1 == K.running) return true;
    if (st0 == K.idle && (st1 == K.armed || st1 == K.running) && (t.pressed & CORE_IN_BTN_ARM)) return true;
    if (st0 == K.fault && st1 == K.idle && (t.pressed & CORE_IN_BTN_ARM)) return true;
    if ((st0 == K.homing || st0 == K.excite || st0 == K.fall) && st1 == K.idle) return true;
    if (st0 == K.braking && st1 == K.idle) return s0.fault == K.f_none; /* a DISARM's or a motion's end */
    return false;
}

/* The firmware's held mean after a tick that ended in st1 (est_restart_observer, est_hold): the observer runs in
 * ARMED and RUNNING with estimator 1, starts from this tick's sample, and while ARMED with held_start averages
 * theta (a running mean over capture_ticks samples, then an exponential average). */
static void follow_held_mean(const TickView &t, int st1, bool params_known) {
    if (st1 != K.armed && st1 != K.running) {
        M.held_valid = false;
        M.held_known = true;
        return;
    }
    if (!params_known) {
        M.held_known = false;
        return;
    }
    if (pf(HP_estimator) == 0.0f) {
        M.held_valid = false;
        return;
    }
    if (!M.held_valid) {
        M.held_valid = true;
        M.held_theta = t.theta;
        M.held_n = 0;
    }
    if (st1 == K.armed && pf(HP_held_start) != 0.0f) {
        if (M.held_n < (uint16_t)pf(HP_capture_ticks)) M.held_n++;
        M.held_theta += (t.theta - M.held_theta) / (float)M.held_n;
    }
}

/* The supervisor's step for a tick the model can predict: the state, the reason, the capture, the zero. */
static void check_predicted_tick(const core_inputs_t &in, const TickView &t, const core_snapshot_t &s0,
                                 const core_snapshot_t &s1, Pred *out_pred) {
    const int st0 = s0.state, st1 = s1.state;
    /* the push check runs on the state after the panel press: a jog of the previous tick still in IDLE */
    const bool arms = arm_press_arms(t, st0, true);
    bool direction = false;
    if (st0 == K.idle && M.jog_prev && !(arms && M.ref == Model::REF_UNKNOWN)) {
        direction = push_check(t) && !arms;
    }
    Pred p = predict_tick(t, st0, true, in.overrun, direction);
    if (braking_due(p.st, p.side, t, s1)) p.st = K.braking;
    if (st1 != p.st && (t.pressed & CORE_IN_BTN_ARM) && (st0 == K.idle || st0 == K.fault)) {
        /* The button may be refused for a precondition this model does not know (a reference HOME may have
         * set): refusing to arm or to clear is the safe side. Moving into ARMED or IDLE against the docs is not. */
        Pred alt = predict_tick(t, st0, false, in.overrun, direction);
        if (braking_due(alt.st, alt.side, t, s1)) alt.st = K.braking;
        if (st1 == alt.st) p = alt;
    }
    M.capture = p.capture;
    if (p.zero) {
        M.zero_request = true;
        M.zero_now = M.count;
    }
    const bool after_running = p.st == K.running || (p.st == K.braking && st0 == K.running) ||
                               (p.st == K.fault && st0 == K.running);
    if (after_running && (st1 == K.fault || st1 == K.braking) && s1.fault == K.f_estimator) {
        /* a diverged estimate latched ESTIMATOR: allowed, braked or cut like any fault */
    } else if ((st1 == K.fault || st1 == K.braking) && p.st != st1 && s1.fault != K.f_none &&
               !known_code(MODELLED_FAULTS, N_MODELLED, s1.fault)) {
        /* a fault reason this model does not predict (a jog's DIRECTION, a newer .def): only its reason is checked */
    } else if (st0 == K.armed && !M.capture_known) {
        CHECK(st1 == p.st || (p.st == K.armed && st1 == K.running), "ARMED -> %u, expected %d", st1, p.st);
    } else {
        CHECK(st1 == p.st, "tick: state %u -> %u, the documented supervisor says %d (switches 0x%02x, code %u, "
              "x %g, xdot %g, x_stop %g, theta %g)", st0, st1, p.st, in.switches, t.code, (double)t.x, (double)t.v,
              (double)t.x_stop, (double)t.theta);
        if (p.reason != K.f_none)
            CHECK(s1.fault == p.reason, "tick: fault %u latched, the documented order gives %d", s1.fault, p.reason);
        else if (st0 == K.fault && (st1 == K.fault || st1 == K.braking)) {
            /* the arm button clears a fault (as CLEAR_FAULT): a cart still moving is then braked, with no reason */
            const bool panel_cleared = (t.pressed & CORE_IN_BTN_ARM) && t.sensor_ok && !t.lneg && !t.lpos && !t.stop;
            if (panel_cleared)
                CHECK(st1 == K.braking && s1.fault == K.f_none, "a fault cleared by the arm button: state %u fault %u",
                      st1, s1.fault);
            else
                CHECK(s1.fault == s0.fault, "the first fault reason changed %u -> %u", s0.fault, s1.fault);
        }
    }
    if (st1 == K.running && st0 == K.armed) M.capture_known = true;
    *out_pred = p;
}

/* protocol.md "Actuator output": u_max's code, min(floor(u_max / u_full_scale * 4095 + 0.01), 4095). */
static uint16_t u_max_code() {
    const float scaled_max = pf(HP_u_max) / pf(HP_u_full_scale) * 4095.0f + 0.01f;
    return scaled_max >= 4095.0f ? 4095 : scaled_max > 0.0f ? (uint16_t)scaled_max : 0;
}

/* protocol.md "Actuator output", u_comp: RUNNING on a force drive adds c = min(round(u_comp / u_full_scale *
 * 4095), u_max's code) to the code n of u when n >= c / 8, else 8 n; nothing when n = 0; the sum clipped at
 * u_max's code; u (TELEMETRY) is the net force, (code - the part added) with u's sign. Given the code written
 * and u's net code, whether some n explains them (n itself is the control law's, which this model does not
 * compute). A rounding tie of c is taken either way (float vs the docs' real arithmetic). */
static bool compensated_code_ok(uint16_t code, uint16_t net, uint16_t cmax, uint16_t *c_out) {
    const double v = (double)pf(HP_u_comp) / (double)pf(HP_u_full_scale) * 4095.0;
    bool ok = false;
    for (int k = 0; k < 2; k++) {
        double r = floor(v + 0.5 + (k ? 1e-4 : -1e-4));
        uint16_t c = r >= (double)cmax ? cmax : (uint16_t)r;
        *c_out = c;
        if (c == 0 || code == 0) {
            ok = ok || code == net; /* nothing added: no compensation, or n = 0 */
            continue;
        }
        if (code < net || net > cmax) continue;
        const uint16_t part = (uint16_t)(code - net), ramp = (uint16_t)(c >> 3);
        if (code < cmax) /* not clipped: n is the net code */
            ok = ok || (net > 0 && part == (net >= ramp ? c : 8u * net));
        else /* clipped at u_max's code (or a sum exactly there): part(n) for some n >= net */
            ok = ok || part == c || (part % 8u == 0 && part / 8u < ramp && part / 8u >= net);
    }
    return ok;
}

/* The outputs of every tick: the drive only in its states, |u| <= u_max, u and the DAC code agree, lamps. */
static void check_outputs(const core_outputs_t &out, const core_snapshot_t &s1, const TickView &t, const Pred *pred) {
    const int st1 = s1.state;
    const bool drive_state = in_set(K.drive_states, st1);
    if (!drive_state && st1 != K.idle) {
        CHECK(out.drive_enable == 0 && out.dac_code == 0 && out.direction == 0, "state %u: drive %u code %u dir %u",
              st1, out.drive_enable, out.dac_code, out.direction);
        CHECK(s1.u == 0.0f, "u %g in state %u, where the drive is off", (double)s1.u, st1);
    }
    if (st1 == K.idle && !(t.jneg != t.jpos))
        CHECK(out.drive_enable == 0 && out.dac_code == 0 && out.direction == 0, "IDLE drive on, no jog");
    if (!out.drive_enable) CHECK(out.dac_code == 0 && s1.u == 0.0f, "drive off with code %u u %g", out.dac_code, (double)s1.u);
    if (M.params_known && out.drive_enable) {
        const float umax = pf(HP_u_max), ufs = pf(HP_u_full_scale);
        /* protocol.md "Actuator output": the code is at most floor(u_max / u_full_scale * 4095 + 0.01), so
         * |u| <= u_max + 0.01 of a step; doubled for the float rounding of u and of the bound */
        const float tol = ufs * (0.02f / 4095.0f);
        CHECK(isfinite(s1.u) && fabsf(s1.u) <= umax + tol, "state %u: |u| = %g > u_max %g (+ 0.01 LSB)", st1,
              (double)s1.u, (double)umax);
        /* u is the force of a whole code, the net code's */
        const uint16_t net = (uint16_t)lrintf(fabsf(s1.u) / ufs * 4095.0f);
        CHECK(fabsf(fabsf(s1.u) - (float)net * ufs / 4095.0f) <= 1e-4f * ufs, "u %g is no DAC code's force",
              (double)s1.u);
        const bool compensated = st1 == K.running && pf(HP_drive_kind) == 0.0f && pf(HP_u_comp) > 0.0f;
        if (!compensated) {
            CHECK(out.dac_code == net, "u %g but DAC code %u gives %g", (double)s1.u, out.dac_code,
                  (double)((float)out.dac_code * ufs / 4095.0f));
        } else {
            uint16_t c = 0;
            CHECK(compensated_code_ok(out.dac_code, net, u_max_code(), &c),
                  "u_comp %g (code %u): DAC code %u with a net force %g (code %u), u_max's code %u",
                  (double)pf(HP_u_comp), c, out.dac_code, (double)s1.u, net, u_max_code());
        }
        if (out.dac_code == 0) CHECK(out.direction == 0 && s1.u == 0.0f, "code 0 with direction/u");
        else if (net != 0) /* a clipped compensation can leave net 0 (u = +-0): the direction is the law's */
            CHECK(out.direction == (uint8_t)((s1.u > 0.0f ? 1 : 0) ^ (pf(HP_dir_invert) != 0.0f ? 1 : 0)),
                  "direction %u for u %g", out.direction, (double)s1.u);
    }
    if (M.params_known && st1 == K.running) CHECK(out.drive_enable == 1, "RUNNING with the drive off");
    if (M.params_known && st1 == K.braking) {
        /* docs "Stopping": braked through the usual output path; a speed drive is given u = 0, the enable held */
        CHECK(out.drive_enable == 1, "BRAKING with the drive off");
        if (pf(HP_drive_kind) != 0.0f) CHECK(s1.u == 0.0f && out.dac_code == 0, "speed drive braking with u %g", (double)s1.u);
    }
    if (pred && st1 == K.idle && M.x_known) {
        CHECK(out.drive_enable == (pred->side != 0 ? 1 : 0), "IDLE: drive %u, jog side %d (x %g, x_stop %g)",
              out.drive_enable, pred->side, (double)t.x, (double)t.x_stop);
        if (pred->side != 0) {
            /* docs "Jog": jog_dac_code, at most u_max's code, towards the button's side (through the dead band) */
            const float ufs = pf(HP_u_full_scale);
            const uint16_t code_max = u_max_code();
            const uint16_t jog = (uint16_t)pf(HP_jog_dac_code);
            uint16_t code = jog < code_max ? jog : code_max;
            /* a jog speed governor, where the table has one (jog_max_counts: no push in a tick after the cart
             * moved that many counts or more, either way) */
            for (size_t i = 0; i < N_PARAMS; i++) {
                if (strcmp(PARAMS[i].name, "jog_max_counts") != 0) continue;
                const int32_t moved = M.count - M.count_prev;
                if ((float)(uint32_t)(moved < 0 ? -moved : moved) >= value_f(M.params, PARAMS[i].id)) code = 0;
            }
            const float force = (float)code * ufs / 4095.0f, db = pf(HP_u_deadband);
            if (force > db * 1.0001f) CHECK(out.dac_code == code, "jog DAC code %u, expected %u", out.dac_code, code);
            else if (force < db * 0.9999f) CHECK(out.dac_code == 0, "jog DAC code %u inside the dead band", out.dac_code);
            if (out.dac_code != 0) {
                const uint8_t dir = (uint8_t)((pred->side > 0 ? 1 : 0) ^ (pf(HP_dir_invert) != 0.0f ? 1 : 0));
                CHECK(out.direction == dir, "jog direction %u", out.direction);
            }
        }
    }
    /* lamps: FAULT's for FAULT and a fault's braking; ARMED's for ARMED, HOMING, EXCITE, FALL and a braking
     * stop heading for IDLE; RUNNING's for RUNNING */
    const bool fault_lamp = st1 == K.fault || (st1 == K.braking && s1.fault != K.f_none);
    const bool armed_lamp = st1 == K.armed || st1 == K.homing || st1 == K.excite || st1 == K.fall ||
                            (st1 == K.braking && s1.fault == K.f_none);
    CHECK(((out.lamps & CORE_LAMP_FAULT) != 0) == fault_lamp, "FAULT lamp in state %u", st1);
    CHECK(((out.lamps & CORE_LAMP_RUNNING) != 0) == (st1 == K.running), "RUNNING lamp in state %u", st1);
    CHECK(((out.lamps & CORE_LAMP_ARMED) != 0) == armed_lamp, "ARMED lamp in state %u", st1);
}

/* Invariants of the braking stop (docs "Stopping"), every tick. */
static void check_braking(const core_snapshot_t &s0, const core_snapshot_t &s1, const TickView &t) {
    const int st0 = s0.state, st1 = s1.state;
    if (st1 == K.braking) {
        if (st0 != K.braking) M.brake_v0 = fabsf(t.v);
        M.braking_ticks++;
        if (M.params_known) {
            CHECK(M.braking_ticks <= (unsigned)pf(HP_brake_max_ticks), "BRAKING for %u ticks, brake_max_ticks %g",
                  M.braking_ticks, (double)pf(HP_brake_max_ticks));
            /* faster than at the start by 0.1 m/s plus two ramp steps: the drive pushes the wrong way: cut */
            const float bound = M.brake_v0 + 0.1f + 2.0f * (brake_decel_model() * 0.01f);
            if (st0 == K.braking) CHECK(!(fabsf(t.v) > bound * 1.001f), "BRAKING goes on at |xdot| %g > %g",
                                        (double)fabsf(t.v), (double)bound);
        }
        if (st0 == K.braking) CHECK(!t.edges_missed, "BRAKING goes on after a missed encoder edge (ENCODER cuts)");
    } else {
        M.braking_ticks = 0;
    }
    if (st0 == K.braking && st1 != K.braking) {
        /* a fault's braking ends in FAULT (drive off: check_outputs), a DISARM's or a motion's end in IDLE */
        if (s0.fault != K.f_none) CHECK(st1 == K.fault, "a fault's braking stop ended in state %u", st1);
        else CHECK(st1 == K.fault || st1 == K.idle, "a braking stop ended in state %u", st1);
        if (st1 == K.fault && t.edges_missed) CHECK(s1.fault_mask & (1u << (K.f_encoder - 1)), "ENCODER not recorded");
    }
    if (st1 == K.braking && st0 != K.braking) CHECK(M.moving_prev, "BRAKING entered, but the cart was not in motion");
    /* no motion state entered unreferenced (docs "Referenced"): ARMED, EXCITE and FALL need the reference */
    if (st1 != st0 && (st1 == K.armed || st1 == K.excite || st1 == K.fall))
        CHECK(M.ref != Model::REF_NO, "state %u entered on a tick with the cart unreferenced", st1);
    if (st1 == K.running && st0 != K.running) CHECK(st0 == K.armed || st0 == K.idle, "RUNNING entered from %u", st0);
}

/* docs "Homing", plausibility faults: the conditions this model can see from its own counts. OVERSPEED only
 * above 1.5 home_speed + 0.05 m/s; STALL only after 100 HOMING ticks without a count change. (HOMING's travel and
 * timeout bounds and DIRECTION need the phase and the push, which this model does not follow tick by tick.) */
static void check_homing_faults(const core_snapshot_t &s0, const core_snapshot_t &s1, const TickView &t) {
    if (s0.state == K.homing && M.count == M.count_prev) M.home_unmoved++;
    else M.home_unmoved = 0;
    if (s0.state != K.homing || s1.fault == s0.fault || !M.params_known) return;
    if (s1.fault == K.f_overspeed) {
        const float bound = pf(HP_home_speed) * 1.5f + 0.05f; /* the docs' formula in float: compared exactly */
        CHECK(fabsf(t.v) > bound, "HOMING: OVERSPEED at |xdot| %g, the bound is %g", (double)fabsf(t.v),
              (double)bound);
    }
    if (s1.fault == K.f_stall)
        CHECK(M.home_unmoved >= 100, "HOMING: STALL after %u ticks without a count change (docs: 100)", M.home_unmoved);
}

static void do_tick(const core_inputs_t &in) {
    const core_snapshot_t s0 = snapshot();
    core_outputs_t out;
    memset(&out, 0xA5, sizeof out);
    const uint16_t pending0 = core_tx_pending();
    core_tick(&in, &out);
    core_background(); /* as the sketch's loop: the work between ticks right after the step */
    const uint16_t pending1 = core_tx_pending();
    const core_snapshot_t s1 = snapshot();
    const bool edges_missed = M.edges_missed;
    M.edges_missed = false;
    check_monotone(s0, s1);
    check_snapshot(s1);
    CHECK(s1.tick == s0.tick + 1, "tick %u -> %u", s0.tick, s1.tick);
    CHECK(s1.step_us == in.last_step_us, "step_us");
    CHECK(s1.overruns == s0.overruns + (in.overrun && s0.overruns != 0xFFFF ? 1 : 0), "overruns");
    CHECK(s1.rx_ok == s0.rx_ok && s1.nacks_sent == s0.nacks_sent, "a tick answered a frame");
    {
        const bool due = M.decimation != 0 && s1.tick % M.decimation == 0;
        const int dropped = s1.tx_dropped - s0.tx_dropped;
        CHECK(dropped == 0 || (due && dropped == 1) || s0.tx_dropped == 0xFFFF, "a tick dropped %d frames", dropped);
        /* "Telemetry gives way": queued only when it leaves room for the largest reply */
        if (due && !dropped) {
            CHECK(pending1 > pending0, "TELEMETRY due, neither queued nor dropped");
            CHECK(TX_BUFFER - pending1 >= LARGEST_FRAME, "TELEMETRY queued leaving %zu bytes free",
                  TX_BUFFER - pending1);
        }
        if (dropped) CHECK(TX_BUFFER - pending0 < 2 * LARGEST_FRAME, "TELEMETRY dropped with %zu bytes free",
                           TX_BUFFER - pending0);
        if (!due) CHECK(pending1 == pending0, "a tick queued %u bytes with no TELEMETRY due", pending1 - pending0);
        if (due) {
            if (!dropped)
                M.telemetry.push_back((uint64_t)(M.boot_defaulted && !M.saved) << 48 |
                                      (uint64_t)M.telemetry_next << 32 | s1.tick);
            M.telemetry_next++;
        }
    }
    CHECK(s1.quad_count == M.count, "quad_count %d, model %d", s1.quad_count, M.count);
    CHECK(out.dac_code <= 4095 && out.dac_word == (0x3000 | out.dac_code), "DAC word 0x%04x code %u", out.dac_word,
          out.dac_code);
    CHECK(out.drive_enable <= 1 && out.direction <= 1, "output levels %u %u", out.drive_enable, out.direction);

    /* the reference: a missed edge clears it, then the zero due from the previous tick sets it */
    if (edges_missed) M.ref = M.zero_maybe ? Model::REF_UNKNOWN : Model::REF_NO; /* the zero comes after the edges */
    /* ... and after a SET_PARAM or RESTORE_DEFAULTS between the ticks that unreferenced the cart (a new scale,
     * sign or switch position): a zero the panel may have asked for on the last tick references it again now */
    else if (M.zero_maybe && M.ref == Model::REF_NO) M.ref = Model::REF_UNKNOWN;
    M.zero_maybe = false;
    /* the model's view of this tick's inputs. ZERO_CART / the zero button: "the current position
     * becomes x = 0" -- the count when asked, or the count this tick reads (the same unless edges came
     * in between); this tick's snapshot outside RUNNING tells which. */
    if (M.zero_request) {
        M.zero = M.zero_now;
        M.zero_b = M.count;
        M.zero_two = M.zero_b != M.zero;
        M.zero_request = false;
        M.x_known = true;
        M.ref = Model::REF_YES;
    }
    const int st0 = s0.state, st1 = s1.state;
    /* homing sets x itself (at the locate); every other state leaves the reference alone */
    if (st0 == K.homing || st1 == K.homing) M.x_known = false;
    if (M.zero_two && M.params_known) {
        auto x_of = [&](int32_t z) {
            const float x = (float)(M.count - z) * pf(HP_x_m_per_count);
            return pf(HP_x_invert) != 0.0f ? -x : x;
        };
        if (st1 != K.running && M.x_known) {
            const float xa = x_of(M.zero), xb = x_of(M.zero_b);
            CHECK(s1.x == xa || s1.x == xb, "x = %g after a zero: neither %g (count when asked) nor %g (this tick's)",
                  (double)s1.x, (double)xa, (double)xb);
            if (s1.x != xa) M.zero = M.zero_b;
        } else {
            M.x_known = false;
        }
        M.zero_two = false;
    }
    const uint8_t pressed = (uint8_t)(in.switches & ~M.switches_prev);
    M.switches_prev = in.switches;
    const TickView t = tick_view(in, s1, edges_missed, pressed);
    Pred pred;
    bool predicted = false;

    if (M.params_known) {
        if (M.x_known && st1 != K.running)
            CHECK(s1.x == t.x, "x = %g, the count says %g (state %u)", (double)s1.x, (double)t.x, st1);
        CHECK(s1.sensor_ok == t.sensor_ok, "sensor_ok %u for code %u", s1.sensor_ok, t.code);
        if (known_state(st0) && M.heartbeat_known && M.x_known) {
            predicted = true;
            check_predicted_tick(in, t, s0, s1, &pred);
        }
    }
    follow_held_mean(t, st1, M.params_known);
    if (!predicted) {
        if (st0 == K.armed) M.capture_known = false;
        /* the button acts on the state before this tick's supervisor step: certain only from IDLE or
         * FAULT with no arm press in the same tick; otherwise x is no longer known */
        if ((pressed & CORE_IN_BTN_ZERO) && (st0 == K.idle || st0 == K.fault) && !(pressed & CORE_IN_BTN_ARM)) {
            M.zero_request = true;
            M.zero_now = M.count;
        } else if (pressed & CORE_IN_BTN_ZERO) {
            M.x_known = false;
            M.zero_maybe = true;
            if (M.ref == Model::REF_NO) M.ref = Model::REF_UNKNOWN;
        }
        CHECK(tick_transition_ok(st0, st1, s0, t), "state %u -> %u on a tick (switches 0x%02x, pressed 0x%02x)",
              st0, st1, in.switches, pressed);
        /* keep the push check in step: HOMING checks it every tick; a jog's tick from IDLE unless it armed */
        if (M.params_known && (st0 == K.homing || (st0 == K.idle && M.jog_prev && !(pressed & CORE_IN_BTN_ARM))))
            (void)push_check(t);
        else if (st0 == K.idle && M.jog_prev)
            M.push_dv = 0.0f; /* unknown: restart (a jog ends at an arm press anyway) */
    }
    check_homing_faults(s0, s1, t);
    check_outputs(out, s1, t, predicted ? &pred : nullptr);
    check_braking(s0, s1, t);
    if (st1 == K.fault && st0 != K.fault && s1.fault == K.f_estimator)
        CHECK(st0 == K.running || st0 == K.armed || st0 == K.idle || st0 == K.braking, "ESTIMATOR latched from state %u", st0);
    /* the next tick's view of this one */
    if (st1 == K.idle && t.jneg != t.jpos && !M.jog_prev) M.jog_switches = t.rail;
    M.jog_prev = st1 == K.idle && out.drive_enable;
    M.push_prev = M.params_known && (st1 == K.homing || M.jog_prev) ? push_of(out, s1.u, t.v) : 0;
    M.v_prev = t.v;
    M.moving_prev = (busy_state(st1) && st1 != K.braking) || M.jog_prev;
    M.mask_prev = s1.fault_mask;
    M.count_prev = M.count;
    M.drive_on = out.drive_enable != 0;
    M.last_in = in;
    M.snap = s1;
}

/* ------------------------------------------------------------------ encoder */

static void quad_edge(uint8_t ab) {
    ab &= 3u;
    core_quad_edge(ab);
    static const int8_t table[16] = {0, +1, -1, 9, -1, 0, 9, +1, +1, 9, 0, -1, 9, -1, +1, 0};
    if (M.prev_ab < 0) {
        M.prev_ab = ab;
        return;
    }
    /* x4 decoding, forward (+x) = 00 -> 01 -> 11 -> 10 (docs/wiring.md); both bits at once = missed edge */
    const int8_t step = table[(M.prev_ab << 2) | ab];
    M.prev_ab = ab;
    if (step == 9) {
        sat_inc(&M.illegal);
        M.edges_missed = true;
    }
    else M.count += step;
}

/* ------------------------------------------------------------------ boot and power */

static void boot(uint8_t flags) {
    hal_native_eeprom_set_write_budget(-1);
    M.params_known = false;
    core_init(flags);
    /* tx buffer and partial frames are gone with the power */
    M.txbuf.clear();
    M.expect.clear();
    M.expect_head = 0;
    M.rxbuf.clear();
    M.discarding = false;
    M.hold.clear();
    M.losing = false;
    M.skip = false;
    M.drive_on = false;
    M.edges_missed = false;
    M.last_value_id = -1;
    M.ok = M.crc = M.cobs = M.ovf = M.short_ = 0;
    M.decimation = 0;
    M.telemetry_next = 0;
    M.telemetry.clear();
    M.telemetry_head = 0;
    M.nacks_seen = 0;
    M.prev_ab = -1;
    M.count = 0;
    M.count_prev = 0;
    M.ref = Model::REF_NO;
    M.moving_prev = M.jog_prev = false;
    M.jog_switches = 0;
    M.braking_ticks = 0;
    M.home_unmoved = 0;
    M.push_prev = 0;
    M.push_dv = M.v_prev = 0.0f;
    M.illegal = 0;
    M.zero = 0;
    M.zero_request = false;
    M.zero_maybe = false;
    M.zero_two = false;
    M.x_known = true;
    M.switches_prev = 0;
    M.heartbeat_ticks = 0;
    M.last_frame_tick = 0;
    M.heartbeat_known = true;
    M.capture = 0;
    M.capture_known = true;
    const core_snapshot_t s = snapshot();
    check_snapshot(s);
    M.mask_prev = s.fault_mask;
    CHECK(s.tick == 0 && s.quad_count == 0, "boot: tick %u count %d", s.tick, s.quad_count);
    CHECK(s.state == K.idle || s.state == K.fault, "boot state %u", s.state);
    if (flags & CORE_BOOT_WATCHDOG_RESET)
        CHECK(s.state == K.fault, "watchdog boot flag but state %u", s.state);
    M.snap = s;
    const bool defaulted = s.params_defaulted;
    if (defaulted) CHECK(s.state == K.fault, "defaults at boot but no FAULT");
    M.boot_defaulted = defaulted; /* checked against the images below, then in HELLO_INFO, STATUS, TELEMETRY */
    M.saved = false;
    if (defaulted) {
        M.params = default_set(); /* the next read-back compares */
        M.params_known = true;
    } else if (M.persisted_known && !M.persisted_none && M.persisted.size() == 1) {
        M.params = M.persisted[0]; /* the one image saved: the next read-back compares */
        M.params_known = true;
    } else {
        read_back("boot");
    }
    if (M.persisted_known) {
        bool match = defaulted ? M.persisted_none : false;
        for (const ParamSet &c : M.persisted)
            if (!defaulted && c == M.params) match = true;
        CHECK(match, "boot loaded %s, neither the old nor the new image (%zu candidates, none %d)",
              defaulted ? "defaults" : "a set", M.persisted.size(), M.persisted_none);
    }
    M.persisted.clear();
    M.persisted_known = true;
    M.persisted_none = defaulted;
    if (!defaulted) M.persisted.push_back(M.params);
    /* the gains accepted for this rig (design_id 1), as the simulated Table I board boots: otherwise every ARM
     * would end in NOT_DESIGNED; the gate itself is reached through RESTORE_DEFAULTS and SET_PARAM design_id 0 */
    if (K.pid_design_id >= 0 && M.params_known && value_f(M.params, (uint8_t)K.pid_design_id) == 0.0f) {
        const uint8_t accept[5] = {(uint8_t)K.pid_design_id, 1, 0, 0, 0};
        send_frame((uint8_t)K.m_set_param, 0xB0, accept, sizeof accept);
        drain_all();
    }
}

/* A SAVE_PARAMS whose power fails after `budget` EEPROM byte writes, then a reboot. */
static void power_cut_save(uint16_t budget) {
    line_flush();
    hal_native_eeprom_set_write_budget(budget);
    g_cut_budget = budget;
    g_cut_writes0 = hal_native_eeprom_writes();
    send_frame((uint8_t)K.m_save, 0x5A, nullptr, 0);
    g_cut_budget = -1;
    drain_all(); /* the reply, checked like any other */
    boot(0);     /* power comes back */
}

/* ------------------------------------------------------------------ input decoding */

struct Reader {
    const uint8_t *p;
    size_t n;
    uint8_t u8() {
        if (!n) return 0;
        n--;
        return *p++;
    }
    uint16_t u16() { return (uint16_t)(u8() | (u8() << 8)); }
    uint32_t u32() { return (uint32_t)u16() | ((uint32_t)u16() << 16); }
};

/* A value for parameter row i, chosen by the fuzzer: in range, on the edges, outside, raw. */
static uint32_t choose_value(Reader &r, int i) {
    const uint8_t mode = r.u8();
    if (i < 0) return r.u32();
    const ParamDef &d = PARAMS[i];
    float v;
    switch (mode % 8) {
    case 0: return r.u32();
    case 1: v = d.min + (d.max - d.min) * (float)r.u16() / 65535.0f; break;
    case 2: v = d.def; break;
    case 3: v = d.min; break;
    case 4: v = d.max; break;
    case 5: return mode & 0x80 ? 0x7F800000u : 0x7FC00000u; /* inf, NaN */
    case 6: v = (mode & 0x80) ? d.max + 1.0f : d.min - 1.0f; break;
    default: v = bits_float(float_bits(d.def) + (uint32_t)(int8_t)r.u8()); break; /* near the default */
    }
    if (d.type == HT_F32) return float_bits(v);
    if (!(v >= 0.0f)) return 0;
    return v >= 4294967040.0f ? 0xFFFFFFFFu : (uint32_t)lrintf(v);
}

static uint8_t choose_param_id(Reader &r, int *index) {
    const uint8_t b = r.u8();
    if (b >= 0xF0) {
        const uint8_t id = r.u8();
        *index = param_index(id);
        return id;
    }
    *index = (int)(b % N_PARAMS);
    return PARAMS[*index].id;
}

static size_t build_payload(Reader &r, const PayloadSpec &ps, uint8_t *out) {
    size_t len = 0;
    int reps = 1;
    if (ps.kind == PayloadSpec::REPEAT) {
        const uint8_t b = r.u8();
        reps = ps.rep_min + b % (ps.rep_max - ps.rep_min + 2); /* sometimes one too many */
    }
    for (int k = 0; k < reps && len + ps.size <= 250; k++) {
        int index = -1;
        for (int f = 0; f < ps.nfields; f++) {
            const Field &fd = ps.fields[f];
            if (!strcmp(fd.name, "id") && fd.size == 1) {
                out[len++] = choose_param_id(r, &index);
            } else if (!strcmp(fd.type, "raw4")) { /* a parameter value, for the id before it */
                const uint32_t v = choose_value(r, index);
                for (int b = 0; b < 4; b++) out[len++] = (uint8_t)(v >> (8 * b));
            } else if (fd.is_float) {
                /* a float field of a command (EXCITE's amplitude, duration, frequencies): mostly small
                 * numbers, so the command's own checks pass often enough to run it */
                const uint8_t mode = r.u8();
                uint32_t v;
                switch (mode % 4) {
                case 0: v = r.u32(); break;
                case 1: v = float_bits((float)(int8_t)r.u8() / 4.0f); break;
                case 2: v = float_bits((float)r.u8() / 16.0f); break;
                default: v = float_bits((float)(mode >> 2)); break;
                }
                for (int b = 0; b < 4; b++) out[len++] = (uint8_t)(v >> (8 * b));
            } else {
                for (int b = 0; b < fd.size; b++) out[len++] = r.u8();
            }
        }
    }
    return len;
}

static void op_frame(Reader &r) {
    const uint8_t sel = r.u8();
    uint8_t type;
    int mi;
    if (sel >= 0xF8) {
        type = r.u8();
        const MsgDef *m = msg_by_id(type);
        mi = m ? (int)(m - MSGS) : -1;
    } else {
        mi = H2B_INDEX[sel % N_H2B];
        type = MSGS[mi].id;
    }
    const uint8_t seq = r.u8();
    const uint8_t mode = r.u8();
    uint8_t payload[256];
    size_t len = 0;
    if (mode % 4 == 1 || mi < 0 || SPECS[mi].kind == PayloadSpec::UNKNOWN) {
        len = r.u8() % 66;
        for (size_t i = 0; i < len; i++) payload[i] = r.u8();
    } else {
        len = build_payload(r, SPECS[mi], payload);
    }
    if (len > 64) len = 64;
    std::vector<uint8_t> f = make_frame(type, seq, payload, len);
    if (mode % 4 == 3 && f.size() > 1) { /* one byte damaged on the line */
        const size_t at = r.u8() % (f.size() - 1);
        const uint8_t x = r.u8();
        f[at] ^= x ? x : 1;
    }
    rx_bytes(f.data(), f.size());
}

static void op_tick(Reader &r) {
    const uint8_t mode = r.u8();
    const uint8_t g = r.u8();
    const uint8_t sw = r.u8();
    const uint8_t us = r.u8();
    core_inputs_t in;
    memset(&in, 0, sizeof in);
    in.gray_port = (mode & 1) ? g : gray_of(g);
    in.switches = (uint8_t)(sw & 0x7F);
    in.overrun = (mode & 2) ? 1 : 0;
    in.last_step_us = (uint16_t)(us * 40u);
    const int repeat = 1 + (mode >> 2) % 64;
    for (int i = 0; i < repeat; i++) {
        do_tick(in);
        in.overrun = 0;
    }
}

static void op_quad(Reader &r) {
    const uint8_t mode = r.u8();
    const uint8_t nb = r.u8();
    static const uint8_t fwd[4] = {0, 1, 3, 2};
    switch (mode % 4) {
    case 0:
    case 1: {
        const int steps = (1 + nb) * ((mode & 0x80) ? 64 : 1);
        int phase = 0;
        for (int k = 0; k < 4; k++)
            if (M.prev_ab == fwd[k]) phase = k;
        for (int i = 0; i < steps; i++) {
            phase = (mode % 4 == 0) ? (phase + 1) & 3 : (phase + 3) & 3;
            quad_edge(fwd[phase]);
        }
        break;
    }
    default:
        for (int i = 0; i < 1 + nb % 32; i++) quad_edge(r.u8());
        break;
    }
    const core_snapshot_t s = snapshot();
    check_snapshot(s);
}

static void op_reboot(Reader &r) {
    const uint8_t flags = r.u8();
    const int k = flags % 8;
    uint8_t *ee = hal_native_eeprom();
    for (int i = 0; i < k; i++) {
        const uint16_t at = (uint16_t)(r.u16() % HAL_EEPROM_SIZE);
        ee[at] = r.u8();
        M.persisted_known = false; /* a damaged image: whatever loads must still be valid */
    }
    boot((flags & 0x80) ? CORE_BOOT_WATCHDOG_RESET : 0);
}

static void run_input(const uint8_t *data, size_t size) {
    init_specs();
    g_trace = getenv("FUZZ_TRACE") != nullptr;
    Reader r{data, size};
    g_op_index = 0;
    g_op_name = "prelude";
    hal_native_eeprom_set_write_budget(-1);
    memset(hal_native_eeprom(), 0xFF, HAL_EEPROM_SIZE);
    M = Model();
    M.persisted_none = true;
    M.persisted_known = true;
    const uint8_t prelude = r.u8();
    boot(0);
    if (prelude & 1) { /* a board that was saved once with its defaults */
        send_frame((uint8_t)K.m_save, 1, nullptr, 0);
        drain_all();
        boot(0);
    }
    if (prelude & 2) boot(CORE_BOOT_WATCHDOG_RESET);
    for (unsigned op = 0; op < 400 && r.n > 0; op++) {
        g_op_index = op + 1;
        const uint8_t o = r.u8();
        TRACE("op %u: opcode 0x%02x (%u), state %u\n", op + 1, o, o % 8, M.snap.state);
        switch (o % 8) {
        case 0: {
            g_op_name = "rx-bytes";
            const size_t n = r.u8() % 90;
            uint8_t b[90];
            for (size_t i = 0; i < n; i++) b[i] = r.u8();
            rx_bytes(b, n);
            break;
        }
        case 1:
        case 2:
            g_op_name = "frame";
            op_frame(r);
            break;
        case 3:
            g_op_name = "tick";
            op_tick(r);
            break;
        case 4:
            g_op_name = "quad";
            op_quad(r);
            break;
        case 5: {
            g_op_name = "tx-read";
            const uint8_t b = r.u8();
            if (b == 0) drain_all();
            else drain(b);
            break;
        }
        case 6:
            g_op_name = "reboot";
            op_reboot(r);
            break;
        default:
            g_op_name = (o & 0x80) ? "read-back" : "power-cut-save";
            if (o & 0x80) read_back("read-back");
            else power_cut_save((uint16_t)(r.u16() % 1200));
            break;
        }
        if (!M.params_known) read_back("after an unknown command");
    }
    g_op_name = "end";
    line_flush(); /* a frame left on the line without its delimiter is taken here */
    {
        /* issue 24: after any input, a 0x00 and a valid frame: that frame is answered (the receiver
         * resynchronises on the delimiter, whatever came before) */
        M.hello_seen = -1;
        const uint8_t delimiter = 0;
        rx_bytes(&delimiter, 1);
        send_frame((uint8_t)K.m_hello, 0xE7, nullptr, 0);
        drain_all();
        CHECK(M.hello_seen == 0xE7, "a HELLO after a delimiter got no HELLO_INFO (the receiver lost sync)");
    }
    if (!M.params_known) read_back("end, after a command this model does not know");
    const ParamSet expected = M.params;
    read_back("end");
    for (size_t i = 0; i < N_PARAMS; i++)
        CHECK(M.params[i] == expected[i], "%s reads back 0x%08x, it was set to 0x%08x", PARAMS[i].name, M.params[i],
              expected[i]);
}

/* ------------------------------------------------------------------ entry points */

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    g_input = data;
    g_input_size = size;
    run_input(data, size);
    return 0;
}

#ifdef FUZZ_STANDALONE
/* g++ fallback: runs the given corpus files, then N inputs mutated from them with a fixed seed.
 *   fuzz_core_standalone [-runs=N] [-seed=S] [-max_len=L] [-artifact_prefix=P] FILE_OR_DIR...  */
#include <dirent.h>
#include <algorithm>
#include <sys/stat.h>

#include <sanitizer/common_interface_defs.h>
#include <string>

static std::string g_artifact_prefix = "./";

extern "C" void fuzz_save_input(void) {
    static bool saved;
    if (saved || !g_input) return;
    saved = true;
    uint32_t h = 2166136261u;
    for (size_t i = 0; i < g_input_size; i++) h = (h ^ g_input[i]) * 16777619u;
    char name[64];
    snprintf(name, sizeof name, "crash-%08x", h);
    const std::string path = g_artifact_prefix + name;
    FILE *f = fopen(path.c_str(), "wb");
    if (f) {
        fwrite(g_input, 1, g_input_size, f);
        fclose(f);
    }
    fprintf(stderr, "Test unit written to %s\n", path.c_str());
}

static uint64_t rng_state;
static uint64_t rnd() {
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return rng_state;
}

static void add_path(const std::string &p, std::vector<std::vector<uint8_t>> *out) {
    struct stat st;
    if (stat(p.c_str(), &st) != 0) return;
    if (S_ISDIR(st.st_mode)) {
        DIR *d = opendir(p.c_str());
        if (!d) return;
        std::vector<std::string> names;
        while (struct dirent *e = readdir(d))
            if (e->d_name[0] != '.') names.push_back(p + "/" + e->d_name);
        closedir(d);
        std::sort(names.begin(), names.end());
        for (const auto &n : names) add_path(n, out);
        return;
    }
    FILE *f = fopen(p.c_str(), "rb");
    if (!f) return;
    std::vector<uint8_t> b;
    int c;
    while ((c = fgetc(f)) != EOF) b.push_back((uint8_t)c);
    fclose(f);
    out->push_back(b);
}

int main(int argc, char **argv) {
    long runs = 10000, max_len = 4096;
    uint64_t seed = 1;
    std::vector<std::vector<uint8_t>> corpus;
    for (int i = 1; i < argc; i++) {
        const std::string a = argv[i];
        if (a.rfind("-runs=", 0) == 0) runs = atol(a.c_str() + 6);
        else if (a.rfind("-seed=", 0) == 0) seed = strtoull(a.c_str() + 6, nullptr, 10);
        else if (a.rfind("-max_len=", 0) == 0) max_len = atol(a.c_str() + 9);
        else if (a.rfind("-artifact_prefix=", 0) == 0) g_artifact_prefix = a.substr(17);
        else if (a[0] == '-') continue; /* libFuzzer flags this driver does not have */
        else add_path(a, &corpus);
    }
    __sanitizer_set_death_callback(fuzz_save_input);
    rng_state = seed * 0x9E3779B97F4A7C15ull + 1;
    for (const auto &c : corpus) LLVMFuzzerTestOneInput(c.data(), c.size());
    fprintf(stderr, "standalone: %zu corpus inputs passed\n", corpus.size());
    std::vector<uint8_t> buf;
    for (long run = 0; run < runs; run++) {
        if (!corpus.empty() && rnd() % 4 != 0) {
            buf = corpus[rnd() % corpus.size()];
            const int edits = 1 + (int)(rnd() % 8);
            for (int e = 0; e < edits; e++) {
                const uint64_t k = rnd();
                const size_t at = buf.empty() ? 0 : (size_t)(rnd() % buf.size());
                switch (k % 4) {
                case 0: if (!buf.empty()) buf[at] = (uint8_t)rnd(); break;
                case 1: if (!buf.empty()) buf[at] ^= (uint8_t)(1u << (rnd() % 8)); break;
                case 2: if ((long)buf.size() < max_len) buf.insert(buf.begin() + (long)at, (uint8_t)rnd()); break;
                default: if (!buf.empty()) buf.erase(buf.begin() + (long)at); break;
                }
            }
        } else {
            buf.resize((size_t)(rnd() % (uint64_t)(max_len < 256 ? max_len : 256)));
            for (auto &b : buf) b = (uint8_t)rnd();
        }
        LLVMFuzzerTestOneInput(buf.data(), buf.size());
    }
    fprintf(stderr, "standalone: %ld random inputs passed (seed %llu)\n", runs, (unsigned long long)seed);
    return 0;
}
#endif
