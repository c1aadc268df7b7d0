/*
 * core.h - the portable firmware core's whole surface, callable from C.
 *
 * The board (main.cpp + hal/hal_avr.cpp), the native unit tests and the
 * simulated board (host/sim_plant.py through ctypes) all drive the core
 * through these functions only:
 *
 *   core_init()            once at boot, after the platform put the drive in a safe state
 *   core_quad_edge(ab)     from the quadrature pin-change interrupt, with the new A/B levels
 *   core_sample_isr()      from the tick timer's interrupt: the cart count at the tick instant
 *   core_rx(bytes, n)      serial bytes as they arrive (main context, between ticks)
 *   core_tick(in, out)     every 10 ms, from main context when the timer flagged a tick
 *   core_background()      once after each core_tick, before anything else: the observer's prediction
 *                          for the next tick and the time-varying start's next gain (at most ~45 000
 *                          AVR cycles); without it the next core_tick predicts first (slower) and the
 *                          time-varying start keeps its latest gain
 *   core_tx_read(buf, n)   bytes to send on the serial line
 *
 * Persistent storage goes through hal/hal.h (EEPROM as a byte array).
 */
#ifndef CORE_H
#define CORE_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define CORE_FW_VERSION_MAJOR 0
#define CORE_FW_VERSION_MINOR 3
#define CORE_FW_VERSION_PATCH 0
#define CORE_PROTOCOL_VERSION 3
#define CORE_TICK_HZ          100
#define CORE_TICK_S           0.01f
/* A braking stop asks for at most this fraction of the deceleration u_max gives cart_mass (core.cpp's braking
 * law); the host's design writes brake_decel with the same fraction (host/gains.py reads it from here). */
#define CORE_BRAKE_FORCE_FRACTION 0.8f

/* core_inputs_t.switches: active-high after the platform's polarity fix-up. */
enum {
    CORE_IN_LIMIT_NEG = 1u << 0,   /* rail-end switch at the -x end */
    CORE_IN_LIMIT_POS = 1u << 1,   /* rail-end switch at the +x end */
    CORE_IN_BTN_JOG_NEG = 1u << 2, /* panel: jog cart towards -x while held (IDLE only) */
    CORE_IN_BTN_JOG_POS = 1u << 3, /* panel: jog cart towards +x while held (IDLE only) */
    CORE_IN_BTN_ZERO = 1u << 4,    /* panel: current cart position becomes x = 0 (referenced: the cart at the centre) */
    CORE_IN_BTN_ARM = 1u << 5,     /* panel: arm (IDLE), clear fault (FAULT) */
    CORE_IN_BTN_STOP = 1u << 6     /* panel: emergency stop */
};

/* core_outputs_t.lamps */
enum {
    CORE_LAMP_READY = 1u << 0,   /* IDLE with valid sensors and a referenced cart: may arm */
    CORE_LAMP_ARMED = 1u << 1,   /* ARMED: waiting for the pendulum to be upright; HOMING, EXCITE, FALL */
    CORE_LAMP_RUNNING = 1u << 2, /* RUNNING */
    CORE_LAMP_FAULT = 1u << 3    /* FAULT latched */
};

/* core_init() boot_flags, reported in HELLO_INFO */
enum {
    CORE_BOOT_WATCHDOG_RESET = 1u << 0 /* platform saw the watchdog reset flag */
};

typedef struct {
    uint8_t gray_port; /* one 8-bit snapshot of the absolute encoder's port (raw Gray code) */
    uint8_t switches;  /* CORE_IN_* bits */
    uint8_t overrun;   /* nonzero: at least one tick was missed since the previous core_tick */
    uint8_t reserved;
    uint16_t last_step_us; /* how long the previous core_tick took, measured by the platform */
} core_inputs_t;

typedef struct {
    uint16_t dac_word;    /* the 16-bit MCP4921 command word to shift out, MSB first */
    uint16_t dac_code;    /* its 12-bit code, 0..4095 */
    uint8_t direction;    /* level of the VFD direction input (after dir_invert) */
    uint8_t drive_enable; /* 1 = VFD run enabled */
    uint8_t lamps;        /* CORE_LAMP_* bits */
    uint8_t reserved;
} core_outputs_t;

/* What the core knows after a tick: for tests, the simulator and telemetry. */
typedef struct {
    uint32_t tick;
    float x, xdot, theta, thetadot; /* estimated state, SI units */
    float u;                        /* saturated command actually applied [N] */
    int32_t quad_count;             /* raw quadrature count */
    uint8_t gray_raw;               /* raw port value */
    uint8_t gray_code;              /* decoded binary code */
    uint8_t state;                  /* STATE_* of protocol_defs.def */
    uint8_t fault;                  /* first latched fault reason, FAULT_* */
    uint16_t fault_mask;            /* every fault seen since the last clear: bit (code - 1) */
    uint8_t sensor_ok;              /* Gray code inside its window */
    uint8_t params_defaulted;       /* boot found no valid EEPROM image */
    uint16_t step_us, step_us_max;
    uint16_t overruns;
    uint16_t quad_illegal;
    uint16_t rx_ok, rx_crc_errors, rx_cobs_errors, rx_overflows, rx_too_short;
    uint16_t nacks_sent, tx_dropped;
} core_snapshot_t;

void core_init(uint8_t boot_flags);
void core_safe_outputs(core_outputs_t *out);
void core_tick(const core_inputs_t *in, core_outputs_t *out);
void core_background(void);
void core_quad_edge(uint8_t ab); /* ab = (A << 1) | B, levels after the edge */
/* From the tick timer's interrupt, at the tick instant: records the quadrature count there, which the
 * next core_tick uses instead of the count at its own start (the platform snapshots the Gray port and
 * the switches in the same interrupt and passes them in core_inputs_t). Platforms that never call it
 * (native tests, the simulated board) get the count at core_tick. */
void core_sample_isr(void);
void core_rx(const uint8_t *bytes, uint16_t n);
uint16_t core_tx_pending(void);
uint16_t core_tx_read(uint8_t *buf, uint16_t max);
void core_get_snapshot(core_snapshot_t *snap);
uint16_t core_param_table_hash(void);

#ifdef __cplusplus
}
#endif

#endif
