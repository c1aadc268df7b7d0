/*
 * main.cpp - the Arduino Mega 2560 sketch: wires the portable core (core.h) to the board
 * (hal/hal_avr.h) and the serial port. Nothing here decides anything about control.
 *
 *   setup(): safe outputs first, reset cause, Serial, core_init, watchdog, 100 Hz timer,
 *            quadrature interrupts.
 *   loop():  on each timer tick (whose interrupt sampled the Gray port, the switches and the
 *            cart count at the tick instant): core_tick,
 *            DAC word over SPI, direction/enable/lamps, watchdog kick. Between ticks: serial
 *            bytes into core_rx (at most one frame per pass, and a frame only when its handling
 *            ends before the next tick) and core_tx_read into Serial without blocking, then idle
 *            sleep until the next interrupt. So the step starts within a few hundred cycles of
 *            the tick whatever the host sends (issue 19).
 *
 * PIN_DEBUG_STEP is high from just before the sensor reads until core_tick returned: the
 * control step, without the SPI transfer (4 us on the board; a fixed 100 us per byte in
 * simavr, so leaving it out keeps processor-in-the-loop figures honest). The same interval,
 * measured with micros(), is reported to the core as last_step_us on the next tick.
 */
#ifdef ARDUINO
#include <Arduino.h>

#include "core.h"
#include "hal_avr.h"

static const uint32_t SERIAL_BAUD = 115200;
static const uint8_t RX_FIFO = 64;  /* received bytes waiting for core_rx (a power of two) */
static const uint8_t RX_CHUNK = 16; /* bytes handed to core_rx per pass, one per call */
static const uint8_t TX_CHUNK = 8;  /* bytes moved from the core to Serial per call */
/* The longest a frame's handling may take (decoding, the command, its reply), with a margin: a frame is
 * handed to the core only while this much of the tick is left, so no command delays the control step.
 * Measured on simavr (core_rx of the frame's delimiter, RUNNING, telemetry at 100 Hz): HOME 44 742 cycles,
 * SET_PARAM of 10 LIVE pairs 35 547, 12 pairs 31 992, GET_STATUS 7 836, HELLO 3 833, the rest below 3 000. */
static const uint32_t FRAME_BUDGET_CYCLES = 56000u;

static uint8_t last_tick;
static uint16_t last_step_us;
static uint8_t rx_fifo[RX_FIFO];
static uint8_t rx_head, rx_count;

static inline bool tick_pending(void) { return avr_tick_count != last_tick; }

/* Whether a frame handed to the core now (its delimiter: the command runs) is done before the tick. */
static bool frame_fits_before_tick(void) { return !tick_pending() && avr_cycles_to_tick() >= FRAME_BUDGET_CYCLES; }

/* Received bytes that core_rx may take now. */
static bool rx_work_now(void) { return rx_count && (rx_fifo[rx_head] != 0 || frame_fits_before_tick()); }

/* Bounded, cheap steps between ticks, each abandoned as soon as a tick is pending: received bytes into
 * rx_fifo; from it into core_rx one byte per call (a byte costs the receiver about 100 cycles: 16 handed
 * over in one call delayed the step by up to 2 700 cycles), the tick checked before each, up to one frame
 * delimiter, and the delimiter only when the frame's handling fits before the tick (else it waits, with the
 * bytes behind it, until after the next step); the core's output into Serial without blocking
 * (core_tx_read may hand the core a frame it held for want of reply room, so it too waits for a frame's
 * time). */
static void service_serial(void) {
    while (rx_count < RX_FIFO && !tick_pending()) {
        const int c = Serial.read();
        if (c < 0) break;
        rx_fifo[(uint8_t)(rx_head + rx_count) & (RX_FIFO - 1u)] = (uint8_t)c;
        rx_count++;
    }

    for (uint8_t n = 0; rx_count && n < RX_CHUNK && !tick_pending(); n++) {
        const uint8_t b = rx_fifo[rx_head];
        if (b == 0 && !frame_fits_before_tick()) break;
        rx_head = (uint8_t)((rx_head + 1u) & (RX_FIFO - 1u));
        rx_count--;
        core_rx(&b, 1);
        if (b == 0) break; /* at most one frame per pass */
    }

    const int room = Serial.availableForWrite();
    if (room > 0 && frame_fits_before_tick()) {
        uint8_t buf[TX_CHUNK];
        const uint16_t max = (uint16_t)(room < TX_CHUNK ? room : TX_CHUNK);
        const uint16_t got = core_tx_read(buf, max);
        if (got) Serial.write(buf, got); /* fits: never blocks */
    }
}

static void control_tick(uint8_t elapsed) {
    core_inputs_t in;
    core_outputs_t out;

    PinDebugStep::high();
    const uint32_t t0 = micros();
    /* sampled by the Timer1 interrupt at the tick instant: one snapshot of all 8 Gray bits, one
     * read of all switches (active low -> CORE_IN_*); the cart count likewise (core_sample_isr) */
    avr_tick_inputs(&in.gray_port, &in.switches);
    in.overrun = elapsed > 1u;
    in.reserved = 0;
    in.last_step_us = last_step_us;
    core_tick(&in, &out);
    const uint32_t dt = micros() - t0;
    PinDebugStep::low();
    last_step_us = dt > 0xFFFFu ? 0xFFFFu : (uint16_t)dt;

    avr_dac_write(out.dac_word);
    avr_write_pins(&out);
    avr_watchdog_kick();
}

void setup() {
    /* Drive off before anything else (the .init3 hook already pulled enable/direction low). */
    avr_board_safe();
    const uint8_t boot_flags = avr_boot_flags();

    Serial.begin(SERIAL_BAUD);
    core_init(boot_flags);

    core_outputs_t out;
    core_safe_outputs(&out);
    avr_dac_write(out.dac_word);
    avr_write_pins(&out);

    avr_quad_start();
    avr_tick_timer_start();
    last_tick = avr_tick_count;
    avr_watchdog_start();
}

void loop() {
    const uint8_t now = avr_tick_count; /* one byte: atomic */
    const uint8_t elapsed = (uint8_t)(now - last_tick);
    if (elapsed) {
        last_tick = now;
        control_tick(elapsed);
        core_background(); /* right after the step: it ends long before the next tick, so it never delays one */
    }

    service_serial();

    /* Sleep until the next interrupt (timer tick, serial byte, UART space, timer0, encoder)
     * unless there is work left: received bytes core_rx may take now, bytes the core wants to send
     * that Serial has room for, a tick that came meanwhile or a byte received. Only the last two are
     * set by an interrupt without one to follow (the UART's room grows one byte per UDRE interrupt,
     * each of which wakes the CPU; a frame waiting for its time waits for the tick), so only they are
     * checked with interrupts off, just before the sleep: no wake-up is lost, and interrupts are held
     * off for a few tens of cycles (the whole test there held them off for up to 292 cycles and, after
     * a 145-cycle UART interrupt, lost a quadrature edge at 64 k edges/s). */
    const bool work =
        rx_work_now() || (core_tx_pending() && Serial.availableForWrite() > 0 && frame_fits_before_tick());
    if (!work) {
        cli();
        if (avr_tick_count == last_tick && !Serial.available()) avr_sleep_idle(); /* enables interrupts */
        sei();
    }
}

#endif /* ARDUINO */
