/* protocol.cpp - command dispatch and the board's frames (docs/protocol.md). */
#include <math.h>
#include <string.h>

#include "bytes.h"
#include "core_internal.h"
#include "encoder.h"
#include "hal.h"
#include "param_store.h"
#include "protocol_codes.h"

#define SET_PARAM_PAIR 5u
#define SET_PARAM_MAX_PAIRS 12u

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

static void send_ack(uint8_t seq, uint8_t cmd) { proto_tx_frame(MSG_ACK, seq, &cmd, 1); }

static void send_nack(uint8_t seq, uint8_t cmd, uint8_t error, uint8_t detail) {
    const uint8_t payload[3] = {cmd, error, detail};
    if (proto_tx_frame(MSG_NACK, seq, payload, sizeof payload)) count_saturating(&core_ctx.nacks_sent);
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
static uint8_t drive_may_move(void) {
    return busy() || (core_ctx.flags & TLM_FLAG_DRIVE_ENABLED) != 0;
}

static void send_hello(uint8_t seq) {
    const core_ctx_t *c = &core_ctx;
    uint8_t payload[13];
    uint8_t *p = payload;
    p = put_u8(p, CORE_PROTOCOL_VERSION);
    p = put_u8(p, CORE_FW_VERSION_MAJOR);
    p = put_u8(p, CORE_FW_VERSION_MINOR);
    p = put_u8(p, CORE_FW_VERSION_PATCH);
    p = put_u16(p, params_table_hash());
    p = put_u8(p, params_count());
    p = put_u8(p, c->boot_flags);
    p = put_u8(p, c->sup.state);
    p = put_u8(p, c->sup.fault);
    p = put_u8(p, c->params_report.kept);
    p = put_u8(p, c->params_report.dropped);
    p = put_u8(p, c->params_report.defaulted);
    proto_tx_frame(MSG_HELLO_INFO, seq, payload, (uint8_t)(p - payload));
}

static void send_param(uint8_t seq, const uint8_t *payload, uint8_t len) {
    if (len != 1) {
        send_nack(seq, MSG_GET_PARAM, ERR_BAD_LENGTH, 0);
        return;
    }
    const param_desc_t *d = params_find(payload[0]);
    if (!d) {
        send_nack(seq, MSG_GET_PARAM, ERR_UNKNOWN_PARAM, payload[0]);
        return;
    }
    uint8_t out[6];
    uint8_t *p = out;
    p = put_u8(p, d->id);
    p = put_u8(p, d->type);
    p = put_u32(p, params_get_raw(&core_ctx.params, d));
    proto_tx_frame(MSG_PARAM_VALUE, seq, out, (uint8_t)(p - out));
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
        const uint8_t id = payload[off];
        const uint32_t raw = get_u32(payload + off + 1);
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
    uint8_t payload[38];
    uint8_t *p = payload;
    p = put_u8(p, c->sup.state);
    p = put_u8(p, c->sup.fault);
    p = put_u16(p, c->sup.fault_mask);
    p = put_u8(p, c->flags);
    p = put_u32(p, c->tick);
    const uint32_t heartbeat_ms = (uint32_t)c->heartbeat_ticks * (1000u / CORE_TICK_HZ);
    p = put_u16(p, heartbeat_ms > 0xFFFFu ? 0xFFFFu : (uint16_t)heartbeat_ms);
    p = put_u8(p, c->telemetry_decimation);
    p = put_u16(p, c->rx.ok);
    p = put_u16(p, c->rx.crc_errors);
    p = put_u16(p, c->rx.cobs_errors);
    p = put_u16(p, c->rx.overflows);
    p = put_u16(p, c->rx.too_short);
    p = put_u16(p, c->nacks_sent);
    p = put_u16(p, c->tx_dropped);
    p = put_u16(p, enc_illegal_count());
    p = put_u16(p, c->overruns);
    p = put_u16(p, c->step_us);
    p = put_u16(p, c->step_us_max);
    p = put_u32(p, (uint32_t)c->quad_count);
    proto_tx_frame(MSG_STATUS, seq, payload, (uint8_t)(p - payload));
}

static uint16_t rx_error_total(void) {
    const frame_rx_t *rx = &core_ctx.rx;
    const uint32_t sum = (uint32_t)rx->crc_errors + rx->cobs_errors + rx->overflows + rx->too_short;
    return sum > 0xFFFFu ? 0xFFFFu : (uint16_t)sum;
}

void proto_send_telemetry(void) {
    core_ctx_t *c = &core_ctx;
    uint8_t payload[42];
    uint8_t *p = payload;
    p = put_u32(p, c->tick);
    p = put_u8(p, c->gray_raw);
    p = put_u32(p, (uint32_t)c->quad_count);
    for (uint8_t i = 0; i < 4; i++) p = put_f32(p, c->xhat[i]);
    p = put_f32(p, c->u);
    p = put_u16(p, c->dac_code);
    p = put_u8(p, c->sup.state);
    p = put_u8(p, c->sup.fault);
    p = put_u8(p, c->flags);
    p = put_u16(p, c->step_us);
    p = put_u16(p, c->overruns);
    p = put_u16(p, enc_illegal_count());
    p = put_u16(p, rx_error_total());
    proto_tx_frame(MSG_TELEMETRY, c->telemetry_seq++, payload, (uint8_t)(p - payload));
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
        if (expect_length(seq, type, len, 0)) send_hello(seq);
        break;
    case MSG_GET_PARAM: send_param(seq, payload, len); break;
    case MSG_SET_PARAM: set_params(seq, payload, len); break;
    case MSG_SAVE_PARAMS:
        if (!expect_length(seq, type, len, 0)) break;
        if (drive_may_move()) {
            send_nack(seq, type, ERR_BUSY, 0);
        } else {
            hal_drive_safe(); /* the outputs stay safe while the loop is blocked */
            const uint8_t saved = store_save(&c->params);
            if (saved) c->params_saved = 1; /* the set in use is in EEPROM now: no longer "running on defaults" */
            reply(seq, type, saved ? ERR_OK : ERR_EEPROM_FAILED);
        }
        break;
    case MSG_RESTORE_DEFAULTS:
        if (!expect_length(seq, type, len, 0)) break;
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
        if (expect_length(seq, type, len, 0)) reply(seq, type, sup_arm(&c->sup, &c->last_inputs, &c->params));
        break;
    case MSG_DISARM:
        if (expect_length(seq, type, len, 0)) reply(seq, type, sup_disarm(&c->sup));
        break;
    case MSG_STOP:
        if (!expect_length(seq, type, len, 0)) break;
        sup_stop(&c->sup);
        send_ack(seq, type);
        break;
    case MSG_CLEAR_FAULT:
        if (expect_length(seq, type, len, 0)) reply(seq, type, sup_clear(&c->sup, &c->last_inputs));
        break;
    case MSG_ZERO_CART:
        if (!expect_length(seq, type, len, 0)) break;
        if (busy()) {
            send_nack(seq, type, ERR_BUSY, 0);
        } else {
            core_zero_now(); /* at once: a following ARM already sees a referenced cart at x = 0 */
            send_ack(seq, type);
        }
        break;
    case MSG_HEARTBEAT:
        if (!expect_length(seq, type, len, 2)) break;
        {
            /* Rounded up to whole ticks in 32 bits: in the AVR's 16-bit int, ms + 9 wrapped for 65527..65535 ms
             * and turned the heartbeat off. Every u16 gives a working timeout (65535 ms: 6554 ticks). */
            const uint32_t ms = get_u16(payload);
            const uint32_t tick_ms = 1000u / CORE_TICK_HZ;
            c->heartbeat_ticks = (uint16_t)((ms + tick_ms - 1u) / tick_ms);
        }
        send_ack(seq, type);
        break;
    case MSG_TELEMETRY_CFG:
        if (!expect_length(seq, type, len, 1)) break;
        c->telemetry_decimation = payload[0];
        send_ack(seq, type);
        break;
    case MSG_HOME:
        if (!expect_length(seq, type, len, 0)) break;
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
        if (expect_length(seq, type, len, 0)) send_status(seq);
        break;
    default: send_nack(seq, type, ERR_UNKNOWN_MESSAGE, 0); break;
    }
}
