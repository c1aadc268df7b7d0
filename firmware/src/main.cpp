/*
 * main.cpp - the Arduino Mega 2560 sketch: wires the portable core (core.h) to the board
 * (hal/hal_avr.h) and the serial port. Nothing here decides anything about control.
 *
 *   setup(): safe outputs first, reset cause, Serial, core_init, watchdog, 100 Hz timer,
 *            quadrature interrupts.
 *   loop():  on each timer tick (whose interrupt sampled the Gray port, the switches and the
 *            cart count at the tick instant): core_tick,
 *            DAC word over SPI, direction/enable/lamps, watchdog kick. Between ticks: serial
 *            bytes into core_rx (bounded per pass) and core_tx_read into Serial without
 *            blocking, then idle sleep until the next interrupt.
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
static const uint8_t RX_CHUNK = 32; /* bytes handed to core_rx per loop pass (bounded work between ticks) */
static const int TX_CHUNK = 32;     /* bytes moved from the core to Serial per loop pass */

static uint8_t last_tick;
static uint16_t last_step_us;

static void service_serial(void) {
    uint8_t buf[RX_CHUNK > TX_CHUNK ? RX_CHUNK : TX_CHUNK];

    uint8_t n = 0;
    while (n < RX_CHUNK) {
        const int c = Serial.read();
        if (c < 0) break;
        buf[n++] = (uint8_t)c;
    }
    if (n) core_rx(buf, n);

    const int room = Serial.availableForWrite();
    if (room > 0 && core_tx_pending()) {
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
    }

    service_serial();

    /* Sleep until the next interrupt (timer tick, serial byte, UART space, timer0, encoder)
     * unless there is work left: a tick that came meanwhile, received bytes, or bytes the
     * core wants to send that Serial has room for. */
    cli();
    if (avr_tick_count == last_tick && !Serial.available() &&
        !(core_tx_pending() && Serial.availableForWrite() > 0)) {
        avr_sleep_idle(); /* enables interrupts */
    }
    sei();
}

#endif /* ARDUINO */
