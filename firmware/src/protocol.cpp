/* protocol.cpp - command dispatch and the board's frames (docs/protocol.md). Every payload's layout is
 * protocol_defs.def's (LAYOUT/FIELD lines): the replies fill a payload_NAME_t by field name and pack_NAME writes
 * it (protocol_layout.h); the commands' lengths are PAYLOAD_NAME. No length or offset is written here. */
#include <math.h>
#include <string.h>

#include "bytes.h"
#include "core_internal.h"
#include "encoder.h"
#include "hal.h"
#include "param_store.h"
#include "protocol_codes.h"
#include "protocol_layout.h"

#define SET_PARAM_PAIR      PAYLOAD_SET_PARAM
#define SET_PARAM_MAX_PAIRS PAYLOAD_SET_PARAM_MAX

uint8_t proto_tx_frame(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len) {
    uint8_t encoded[FRAME_MAX_ENCODED];
    const uint16_t n = frame_encode(type, seq, payload, len, encoded);
    core_ctx_t *c = &core_ctx;
    /* Telemetry leaves room for a reply, so it is the frame that gives way under load. */
    const uint16_t need = (uint16_t)(n + (type == MSG_TELEMETRY ? CORE_TX_REPLY_RESERVE : 0u));
    if (n == 0 || (uint16_t)(CORE_TX_BUFFER - c->tx_count) < need) {
        count_saturating(&c->tx_dropped); /* whole frames or nothing: never a truncated one */
        return 0;
    }
    for (uint16_t i = 0; i < n; i++) {
        c->tx[(uint16_t)(c->tx_head + c->tx_count) % CORE_TX_BUFFER] = encoded[i];
        c->tx_count++;
    }
    return 1;
}

static void send_ack(uint8_t seq, uint8_t cmd) {
    payload_ACK_t v;
    v.cmd = cmd;
    uint8_t payload[PAYLOAD_ACK];
    proto_tx_frame(MSG_ACK, seq, payload, pack_ACK(&v, payload));
}

static void send_nack(uint8_t seq, uint8_t cmd, uint8_t error, uint8_t detail) {
    payload_NACK_t v;
    v.cmd = cmd;
    v.error = error;
    v.detail = detail;
    uint8_t payload[PAYLOAD_NACK];
    if (proto_tx_frame(MSG_NACK, seq, payload, pack_NACK(&v, payload))) count_saturating(&core_ctx.nacks_sent);
}

static void reply(uint8_t seq, uint8_t cmd, uint8_t error) {
    if (error == ERR_OK) {
        send_ack(seq, cmd);
    } else {
        send_nack(seq, cmd, error, 0);
    }
}

static uint8_t busy(void) { return sup_motion_state(core_ctx.sup.state); }

/* SAVE_PARAMS blocks the main loop for the EEPROM writes (~3.4 ms per changed byte on the chip,
 * up to about a second): no tick runs, so nothing could stop a moving cart. Refused whenever the
 * drive may be on: a motion state (sup_motion_state), or the latest tick's output enabled it (a panel jog). */
static uint8_t drive_may_move(void) { return busy() || (core_ctx.flags & TLM_FLAG_DRIVE_ENABLED) != 0; }

static void send_hello(uint8_t seq) {
    const core_ctx_t *c = &core_ctx;
    payload_HELLO_INFO_t v;
    v.protocol_version = CORE_PROTOCOL_VERSION;
    v.fw_major = CORE_FW_VERSION_MAJOR;
    v.fw_minor = CORE_FW_VERSION_MINOR;
    v.fw_patch = CORE_FW_VERSION_PATCH;
    v.param_table_hash = params_table_hash();
    v.param_count = params_count();
    v.boot_flags = c->boot_flags;
    v.state = c->sup.state;
    v.fault = c->sup.fault;
    v.kept = c->params_report.kept;
    v.dropped = c->params_report.dropped;
    v.defaulted = c->params_report.defaulted;
    uint8_t payload[PAYLOAD_HELLO_INFO];
    proto_tx_frame(MSG_HELLO_INFO, seq, payload, pack_HELLO_INFO(&v, payload));
}

static void send_param(uint8_t seq, const uint8_t *payload, uint8_t len) {
    if (len != PAYLOAD_GET_PARAM) {
        send_nack(seq, MSG_GET_PARAM, ERR_BAD_LENGTH, 0);
        return;
    }
    payload_GET_PARAM_t q;
    unpack_GET_PARAM(payload, &q);
    const param_desc_t *d = params_find(q.id);
    if (!d) {
        send_nack(seq, MSG_GET_PARAM, ERR_UNKNOWN_PARAM, q.id);
        return;
    }
    payload_PARAM_VALUE_t v;
    v.id = d->id;
    v.type = d->type;
    v.raw = params_get_raw(&core_ctx.params, d);
    uint8_t out[PAYLOAD_PARAM_VALUE];
    proto_tx_frame(MSG_PARAM_VALUE, seq, out, pack_PARAM_VALUE(&v, out));
}

/* The live set becomes *next (SET_PARAM, RESTORE_DEFAULTS). x = 0 was set with the old scale, sign or switch
 * position: a new one leaves the cart unreferenced (ARM then NACKs NOT_REFERENCED until HOME or ZERO_CART). */
static void params_replace(const params_t *next) {
    const params_t *old = &core_ctx.params;
    if (next->x_m_per_count != old->x_m_per_count || next->x_invert != old->x_invert ||
        next->home_switch_x != old->home_switch_x) {
        core_ctx.referenced = 0;
        core_ctx.last_inputs.referenced = 0;
    }
    core_ctx.params = *next;
    core_params_changed();
}

static void set_params(uint8_t seq, const uint8_t *payload, uint8_t len) {
    if (len == 0 || len % SET_PARAM_PAIR != 0 || len / SET_PARAM_PAIR > SET_PARAM_MAX_PAIRS) {
        send_nack(seq, MSG_SET_PARAM, ERR_BAD_LENGTH, 0);
        return;
    }
    /* Check every pair against a scratch copy; the live set changes only if all pass. */
    params_t candidate = core_ctx.params;
    for (uint8_t off = 0; off < len; off = (uint8_t)(off + SET_PARAM_PAIR)) {
        payload_SET_PARAM_t pair;
        unpack_SET_PARAM(payload + off, &pair);
        const uint8_t id = pair.id;
        const uint32_t raw = pair.raw;
        const param_desc_t *d = params_find(id);
        if (!d) {
            send_nack(seq, MSG_SET_PARAM, ERR_UNKNOWN_PARAM, id);
            return;
        }
        const uint8_t check = params_check_raw(d, raw);
        if (check != ERR_OK) {
            send_nack(seq, MSG_SET_PARAM, check, id);
            return;
        }
        if (busy() && !(d->flags & PF_LIVE)) {
            send_nack(seq, MSG_SET_PARAM, ERR_BUSY, id);
            return;
        }
        params_put_raw(&candidate, d, raw);
    }
    /* Every value is in range: the pairs were checked above, the rest is the live set (which only ever holds
     * checked values), so only the rules are left; re-checking all ranges cost ~35 000 cycles on the AVR. */
    uint8_t bad_id = 0, lhs, plus, rhs;
    if (params_broken_rule(&candidate, &lhs, &plus, &rhs, &bad_id)) {
        send_nack(seq, MSG_SET_PARAM, ERR_PARAMS_INVALID, bad_id);
        return;
    }
    params_replace(&candidate);
    send_ack(seq, MSG_SET_PARAM);
}

static void send_status(uint8_t seq) {
    const core_ctx_t *c = &core_ctx;
    payload_STATUS_t v;
    v.state = c->sup.state;
    v.fault = c->sup.fault;
    v.fault_mask = c->sup.fault_mask;
    v.flags = c->flags;
    v.tick = c->tick;
    const uint32_t heartbeat_ms = (uint32_t)c->heartbeat_ticks * (1000u / CORE_TICK_HZ);
    v.heartbeat_timeout_ms = heartbeat_ms > 0xFFFFu ? 0xFFFFu : (uint16_t)heartbeat_ms;
    v.telemetry_decimation = c->telemetry_decimation;
    v.rx_ok = c->rx.ok;
    v.rx_crc_errors = c->rx.crc_errors;
    v.rx_cobs_errors = c->rx.cobs_errors;
    v.rx_overflows = c->rx.overflows;
    v.rx_too_short = c->rx.too_short;
    v.nacks_sent = c->nacks_sent;
    v.tx_dropped = c->tx_dropped;
    v.quad_illegal = enc_illegal_count();
    v.overruns = c->overruns;
    v.step_us = c->step_us;
    v.step_us_max = c->step_us_max;
    v.quad_count = c->quad_count;
    uint8_t payload[PAYLOAD_STATUS];
    proto_tx_frame(MSG_STATUS, seq, payload, pack_STATUS(&v, payload));
}

static uint16_t rx_error_total(void) {
    const frame_rx_t *rx = &core_ctx.rx;
    const uint32_t sum = (uint32_t)rx->crc_errors + rx->cobs_errors + rx->overflows + rx->too_short;
    return sum > 0xFFFFu ? 0xFFFFu : (uint16_t)sum;
}

void proto_send_telemetry(void) {
    core_ctx_t *c = &core_ctx;
    payload_TELEMETRY_t v;
    v.tick = c->tick;
    v.gray_raw = c->gray_raw;
    v.quad_count = c->quad_count;
    v.x = c->xhat[0];
    v.xdot = c->xhat[1];
    v.theta = c->xhat[2];
    v.thetadot = c->xhat[3];
    v.u = c->u;
    v.dac_code = c->dac_code;
    v.state = c->sup.state;
    v.fault = c->sup.fault;
    v.flags = c->flags;
    v.step_us = c->step_us;
    v.overruns = c->overruns;
    v.quad_illegal = enc_illegal_count();
    v.rx_errors = rx_error_total();
    uint8_t payload[PAYLOAD_TELEMETRY];
    proto_tx_frame(MSG_TELEMETRY, c->telemetry_seq++, payload, pack_TELEMETRY(&v, payload));
}

static uint8_t expect_length(uint8_t seq, uint8_t type, uint8_t len, uint8_t wanted) {
    if (len == wanted) return 1;
    send_nack(seq, type, ERR_BAD_LENGTH, 0);
    return 0;
}

void proto_on_frame(void *, uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len) {
    core_ctx_t *c = &core_ctx;
    c->last_frame_tick = c->tick; /* any valid frame proves the host is alive */
    switch (type) {
    case MSG_HELLO:
        if (expect_length(seq, type, len, PAYLOAD_HELLO)) send_hello(seq);
        break;
    case MSG_GET_PARAM: send_param(seq, payload, len); break;
    case MSG_SET_PARAM: set_params(seq, payload, len); break;
    case MSG_SAVE_PARAMS:
        if (!expect_length(seq, type, len, PAYLOAD_SAVE_PARAMS)) break;
        if (drive_may_move()) {
            send_nack(seq, type, ERR_BUSY, 0);
        } else {
            hal_drive_safe(); /* the outputs stay safe while the loop is blocked */
            const uint8_t saved = store_save(&c->params);
            if (saved) {
                c->params_saved = 1; /* the set in use is in EEPROM now: no longer "running on defaults" */
                c->flags &= (uint8_t)~TLM_FLAG_PARAMS_DEFAULTED; /* at once: a STATUS before the next tick says so */
            }
            reply(seq, type, saved ? ERR_OK : ERR_EEPROM_FAILED);
        }
        break;
    case MSG_RESTORE_DEFAULTS:
        if (!expect_length(seq, type, len, PAYLOAD_RESTORE_DEFAULTS)) break;
        if (busy()) {
            send_nack(seq, type, ERR_BUSY, 0);
        } else {
            params_t defaults;
            params_defaults(&defaults);
            params_replace(&defaults);
            send_ack(seq, type);
        }
        break;
    case MSG_ARM:
        if (expect_length(seq, type, len, PAYLOAD_ARM)) reply(seq, type, sup_arm(&c->sup, &c->last_inputs, &c->params));
        break;
    case MSG_DISARM:
        if (expect_length(seq, type, len, PAYLOAD_DISARM)) reply(seq, type, sup_disarm(&c->sup));
        break;
    case MSG_STOP:
        if (!expect_length(seq, type, len, PAYLOAD_STOP)) break;
        sup_stop(&c->sup);
        send_ack(seq, type);
        break;
    case MSG_CLEAR_FAULT:
        if (expect_length(seq, type, len, PAYLOAD_CLEAR_FAULT)) reply(seq, type, sup_clear(&c->sup, &c->last_inputs));
        break;
    case MSG_ZERO_CART:
        if (!expect_length(seq, type, len, PAYLOAD_ZERO_CART)) break;
        if (busy()) {
            send_nack(seq, type, ERR_BUSY, 0);
        } else {
            core_zero_now(); /* at once: a following ARM already sees a referenced cart at x = 0 */
            send_ack(seq, type);
        }
        break;
    case MSG_HEARTBEAT:
        if (!expect_length(seq, type, len, PAYLOAD_HEARTBEAT)) break;
        {
            /* Rounded up to whole ticks in 32 bits: in the AVR's 16-bit int, ms + 9 wrapped for 65527..65535 ms
             * and turned the heartbeat off. Every u16 gives a working timeout (65535 ms: 6554 ticks). */
            payload_HEARTBEAT_t q;
            unpack_HEARTBEAT(payload, &q);
            const uint32_t ms = q.timeout_ms;
            const uint32_t tick_ms = 1000u / CORE_TICK_HZ;
            c->heartbeat_ticks = (uint16_t)((ms + tick_ms - 1u) / tick_ms);
        }
        send_ack(seq, type);
        break;
    case MSG_TELEMETRY_CFG:
        if (!expect_length(seq, type, len, PAYLOAD_TELEMETRY_CFG)) break;
        {
            payload_TELEMETRY_CFG_t q;
            unpack_TELEMETRY_CFG(payload, &q);
            c->telemetry_decimation = q.decimation;
        }
        send_ack(seq, type);
        break;
    case MSG_HOME:
        if (!expect_length(seq, type, len, PAYLOAD_HOME)) break;
        {
            const uint8_t err = sup_home(&c->sup, &c->last_inputs, &c->params);
            if (err == ERR_OK) {
                c->home_phase = HOME_SEEK;
                c->home_ticks = 0;
                c->home_still = 0;
                c->home_unmoved = 0;
                c->home_phase_count = c->quad_count;
            }
            reply(seq, type, err);
        }
        break;
    case MSG_EXCITE: {
        /* the payload first (BAD_LENGTH, OUT_OF_RANGE / NOT_A_NUMBER with the field), then the supervisor */
        excite_t e;
        uint8_t field;
        uint8_t err = excite_parse(payload, len, c->params.u_max, CORE_TICK_S, &e, &field);
        if (err != ERR_OK) {
            send_nack(seq, type, err, field);
            break;
        }
        err = sup_excite(&c->sup, &c->last_inputs, &c->params, e.signal == EXCITE_FALL);
        if (err == ERR_OK) c->excite = e;
        reply(seq, type, err);
        break;
    }
    case MSG_GET_STATUS:
        if (expect_length(seq, type, len, PAYLOAD_GET_STATUS)) send_status(seq);
        break;
    default: send_nack(seq, type, ERR_UNKNOWN_MESSAGE, 0); break;
    }
}
