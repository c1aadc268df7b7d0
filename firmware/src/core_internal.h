/* core_internal.h - the core's state, shared by core.cpp (the tick) and protocol.cpp (commands). */
#ifndef CORE_INTERNAL_H
#define CORE_INTERNAL_H

#include <stdint.h>

#include "control.h"
#include "core.h"
#include "dac_word.h"
#include "estimator.h"
#include "excite.h"
#include "frame.h"
#include "kalman_start.h"
#include "param_store.h"
#include "params.h"
#include "protocol_codes.h"
#include "supervisor.h"

#define CORE_TX_BUFFER 256u
/* Room a reply may need: a whole frame of the largest payload. Telemetry is queued only when it
 * leaves this much free, and a received frame is taken only when this much is free. */
#define CORE_TX_REPLY_RESERVE FRAME_MAX_ENCODED
/* Received bytes held back while the transmit buffer lacks room for a reply (frames wait, in order). */
#define CORE_RX_HOLD 128u

typedef struct {
    params_t params; /* written only with core_params_changed() after it */
    dac_scale_t dac; /* the actuator's scaling from params (u_max, u_full_scale, u_deadband, dir_invert) */
    sup_t sup;
    est_t est;
    ctl_t ctl; /* the control law's state: the catch, the cart's target */
    frame_rx_t rx;
    sup_inputs_t last_inputs; /* the latest tick's view, for commands between ticks */

    uint8_t tx[CORE_TX_BUFFER];
    uint16_t tx_head, tx_count;
    uint8_t rx_hold[CORE_RX_HOLD];
    uint16_t rx_hold_head, rx_hold_count;
    uint8_t rx_hold_losing; /* the hold was full and bytes were dropped (one rx_overflows per run) */
    uint8_t rx_hold_skip;   /* the rest of a frame cut by such a loss is being dropped, up to its delimiter */

    uint32_t tick;
    float xhat[4];
    float u;
    int32_t quad_count;
    int32_t quad_zero; /* count at x = 0 */
    uint8_t gray_raw, gray_code;
    float theta_last_valid;
    uint16_t dac_code;
    uint8_t flags; /* TLM_FLAG_* (protocol_codes.h) of the latest tick */
    uint8_t switches_prev;
    uint8_t boot_flags;           /* BOOT_FLAG_* (protocol_codes.h): what boot found, as HELLO_INFO reports it */
    uint8_t params_saved;         /* a SAVE_PARAMS succeeded since boot (STATUS's params_defaulted clears) */
    store_report_t params_report; /* what store_load found at boot (HELLO_INFO) */
    uint8_t zero_request;
    uint8_t referenced; /* x referenced since boot: ZERO_CART / zero button, or HOME past the switch */
    uint8_t home_phase; /* HOME_* while HOMING */
    uint16_t home_ticks, home_still;
    int32_t home_phase_count; /* the count where the phase began (travel without the switch, pull-off) */
    uint16_t home_unmoved;    /* ticks commanded without a count change (FAULT STALL) */

    /* Derived from the parameters (core_params_changed): the braking stop and the measured speed. */
    float brake_half_inv_decel; /* 1 / (2 a), a the braking deceleration (core_params_changed) [s^2/m] */
    float brake_dv;             /* a T: the braking ramp's step per tick [m/s] */
    float brake_gain;           /* a force drive's braking speed loop gain, BRAKE_LOOP_FRACTION cart_mass / T [N s/m] */
    float v_per_count;          /* x_m_per_count / T, signed by x_invert [m/s per count per tick] */

    int32_t v_count_prev; /* the count one tick ago: xdot measured */
    float v_meas;         /* xdot measured this tick */
    float push_wrong_dv;  /* speed change against the drive's push, accumulated (<= 0): FAULT DIRECTION */
    int8_t push_prev;     /* the way the previous tick's output pushed the cart: +1, -1, 0 */
    uint8_t moving_prev;  /* the previous tick ended in a motion state other than BRAKING, or jogging */
    uint16_t fault_mask_prev;
    float brake_v_ref;   /* BRAKING: the speed ramp's value [m/s] */
    float brake_v_bound; /* BRAKING: |xdot| above this means the braking pushes the wrong way */
    uint16_t brake_ticks;
    uint8_t brake_rest_ticks;
    int8_t jog_side;      /* the jog driving last tick: +1, -1, 0 */
    uint8_t jog_switches; /* the rail switches closed when the jog began */
    excite_t excite;      /* the identification experiment while EXCITE or FALL */

    uint16_t heartbeat_ticks; /* 0 = not required */
    uint32_t last_frame_tick;
    uint8_t telemetry_decimation;
    uint8_t telemetry_seq;

    uint16_t step_us, step_us_max, overruns;
    uint16_t nacks_sent, tx_dropped;
    /* the observer's time-varying start: its gains, computed between ticks (core_background); last, so that the
     * step's own fields keep their short addresses */
    kfs_t kfs;
} core_ctx_t;

enum { HOME_SEEK = 0, HOME_BACKOFF = 1, HOME_CENTRE = 2 };

extern core_ctx_t core_ctx;

/* core.cpp: to be called after every change of core_ctx.params; refreshes what is derived from them
 * (dac: u_max's code, 1 / u_full_scale), which would otherwise be stale */
void core_params_changed(void);
/* core.cpp: ZERO_CART: x := 0 at the count now, and the cart is referenced */
void core_zero_now(void);

/* protocol.cpp */
void proto_on_frame(void *ctx, uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len);
void proto_send_telemetry(void);
uint8_t proto_tx_frame(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len);

static inline void count_saturating(uint16_t *counter) {
    if (*counter != 0xFFFFu) (*counter)++;
}

#endif
