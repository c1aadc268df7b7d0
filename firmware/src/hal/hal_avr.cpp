/*
 * hal_avr.cpp - hal.h and the board layer (hal_avr.h) on the ATmega2560.
 * The only file besides main.cpp that touches AVR registers.
 */
#ifdef __AVR__
#include "hal_avr.h"

#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>

#include "dac_word.h"
#include "hal.h"

/* ---- reset cause ----------------------------------------------------------------------
 * The Mega's stk500v2 bootloader reads and clears MCUSR itself, so after a watchdog reset
 * the application normally sees MCUSR = 0. Two ways still tell a watchdog reset:
 *  - the watchdog runs in interrupt-and-reset mode; its ISR leaves this marker in RAM that the
 *    C runtime does not initialise (.noinit). A hang with interrupts disabled never runs it;
 *  - the bootloader itself: after a watchdog reset it jumps to the application at once
 *    (stk500boot.c, "_FIX_ISSUE_181_"), before it configures UART0; after any other reset it
 *    waits for a programmer with UART0 on (RXEN0 | TXEN0) and leaves it so. So MCUSR = 0 with
 *    UCSR0B still at its reset value 0 at .init3 is the bootloader's watchdog path, hang with
 *    interrupts disabled included. (Without a bootloader MCUSR is intact and WDRF says it.) */
#define WDT_MARKER_MAGIC 0x57D06A11UL
static uint32_t wdt_marker __attribute__((section(".noinit")));
static uint8_t reset_cause __attribute__((section(".noinit")));
static uint8_t uart_at_reset __attribute__((section(".noinit")));

/* Runs in .init3: stack and r1 are set up, .data/.bss are not yet. Earliest point of the
 * program: stop a watchdog left running by a watchdog reset (after one, WDE stays set with
 * the shortest period) and pull the VFD enable and direction low before the C runtime,
 * static constructors and the Arduino core's init() run. */
extern "C" void avr_early_init(void) __attribute__((naked, used, section(".init3")));
extern "C" void avr_early_init(void) {
    reset_cause = MCUSR;
    uart_at_reset = UCSR0B;
    MCUSR = 0;
    wdt_disable();
    PinEnable::output_low();
    PinDirection::output_low();
}

uint8_t avr_boot_flags(void) {
    uint8_t flags = 0;
    const bool power_on = (reset_cause & (_BV(PORF) | _BV(BORF))) != 0; /* RAM content is random */
    const bool bootloader_watchdog_path = reset_cause == 0 && uart_at_reset == 0;
    if ((reset_cause & _BV(WDRF)) || bootloader_watchdog_path || (!power_on && wdt_marker == WDT_MARKER_MAGIC))
        flags |= CORE_BOOT_WATCHDOG_RESET;
    wdt_marker = 0;
    return flags;
}

/* ---- outputs and SPI ------------------------------------------------------------------- */

static inline void spi_byte(uint8_t b) {
    SPDR = b;
    while (!(SPSR & _BV(SPIF))) {}
}

void avr_dac_write(uint16_t word) {
    PinDacCs::low();
    spi_byte((uint8_t)(word >> 8));
    spi_byte((uint8_t)word);
    PinDacCs::high(); /* rising CS latches the word (LDAC tied low) */
}

void avr_board_safe(void) {
    /* The drive first: VFD run relay off, direction low. */
    PinEnable::output_low();
    PinDirection::output_low();
    PinLampReady::output_low();
    PinLampArmed::output_low();
    PinLampRunning::output_low();
    PinLampFault::output_low();
    PinDebugStep::output_low();

    /* SPI master, mode 0 (CPOL 0, CPHA 0), MSB first, F_CPU / 4 = 4 MHz (MCP4921: <= 20 MHz). */
    PinDacCs::output_high();
    MegaPin<HAL_SPI_SS>::output_high(); /* SS must be an output in master mode (53 is the DAC CS) */
    MegaPin<HAL_SPI_SCK>::output_low();
    MegaPin<HAL_SPI_MOSI>::output_low();
    SPCR = _BV(SPE) | _BV(MSTR);
    SPSR = 0;
    avr_dac_write((uint16_t)(DAC_CMD_BITS | 0u)); /* DAC code 0 */

    /* Inputs: Gray port driven by the encoder (no pull-ups), switches active low with
     * pull-ups, quadrature from push-pull Schmitt inverters. */
    HAL_GRAY_DDRREG = 0x00;
    HAL_GRAY_PORTREG = 0x00;
    DDRC &= (uint8_t)~HAL_SWITCH_MASK;
    PORTC |= HAL_SWITCH_MASK;
    MegaPin<PIN_QUAD_A>::input();
    MegaPin<PIN_QUAD_B>::input();
}

void avr_write_pins(const core_outputs_t *out) {
    PinDirection::set(out->direction);
    PinEnable::set(out->drive_enable);
    const uint8_t l = out->lamps;
    PinLampReady::set(l & CORE_LAMP_READY);
    PinLampArmed::set(l & CORE_LAMP_ARMED);
    PinLampRunning::set(l & CORE_LAMP_RUNNING);
    PinLampFault::set(l & CORE_LAMP_FAULT);
}

/* ---- watchdog -------------------------------------------------------------------------- */

void avr_watchdog_start(void) {
    const uint8_t s = SREG;
    cli();
    wdt_reset();
    WDTCSR = _BV(WDCE) | _BV(WDE);             /* timed sequence: 4 cycles */
    WDTCSR = _BV(WDIE) | _BV(WDE) | _BV(WDP0); /* 32 ms: interrupt, then reset */
    SREG = s;
}

/* First watchdog time-out: the main loop has not ticked for 32 ms. Switch the drive off,
 * leave the marker, and wait for the second time-out to reset the chip. */
ISR(WDT_vect) {
    PinEnable::low();
    wdt_marker = WDT_MARKER_MAGIC;
    for (;;) {}
}

/* ---- 100 Hz tick ------------------------------------------------------------------------ */

volatile uint8_t avr_tick_count;

void avr_tick_timer_start(void) {
    const uint8_t s = SREG;
    cli();
    TCCR1B = 0; /* stop; the Arduino core's init() had set it up for PWM */
    TCCR1A = 0;
    TCCR1C = 0;
    TCNT1 = 0;
    OCR1A = (uint16_t)(F_CPU / 64u / CORE_TICK_HZ - 1u); /* 2499 */
    TIFR1 = _BV(OCF1A);
    TIMSK1 = _BV(OCIE1A);
    TCCR1B = _BV(WGM12) | _BV(CS11) | _BV(CS10); /* CTC on OCR1A, clk / 64 */
    SREG = s;
}
static_assert(F_CPU / 64u % CORE_TICK_HZ == 0, "tick period must be a whole number of timer counts");

static volatile uint8_t tick_gray, tick_switches;

/* The tick instant: everything the step uses is sampled here, so a frame being handled in the main
 * loop (or a slow previous step) delays the step but not the samples. */
ISR(TIMER1_COMPA_vect) {
    tick_gray = avr_read_gray();
    tick_switches = avr_read_switches();
    core_sample_isr();
    avr_tick_count++;
}

uint32_t avr_cycles_to_tick(void) {
    const uint8_t s = SREG;
    cli();
    const uint16_t t = TCNT1; /* 16-bit read through TEMP: not interleaved with an ISR's */
    const uint8_t pending = TIFR1 & _BV(OCF1A);
    SREG = s;
    /* A count just past 0 with the tick not yet seen is the match itself (seen on simavr: a count of 0 read
     * just before the compare interrupt): no time left either. */
    if (pending || t > OCR1A || t < 4u) return 0;
    return (uint32_t)(OCR1A - t) * 64u;
}

void avr_tick_inputs(uint8_t *gray, uint8_t *switches) {
    const uint8_t s = SREG;
    cli();
    *gray = tick_gray;
    *switches = tick_switches;
    SREG = s;
}

/* ---- quadrature ------------------------------------------------------------------------ */

static inline uint8_t quad_ab(uint8_t pine) {
    return (uint8_t)(((pine & MegaPin<PIN_QUAD_A>::mask) ? 2u : 0u) | ((pine & MegaPin<PIN_QUAD_B>::mask) ? 1u : 0u));
}

uint8_t avr_quad_levels(void) { return quad_ab(PINE); }

void avr_quad_start(void) {
    const uint8_t s = SREG;
    cli();
    EICRB = (uint8_t)((EICRB & ~(_BV(ISC41) | _BV(ISC40) | _BV(ISC51) | _BV(ISC50))) | _BV(ISC40) | _BV(ISC50));
    EIFR = _BV(INTF4) | _BV(INTF5);
    core_quad_edge(quad_ab(PINE)); /* core_init left the levels unknown: record them */
    EIMSK |= _BV(INT4) | _BV(INT5);
    SREG = s;
}

/* Both edges of both channels: one PINE read, the core's transition table does the rest. */
ISR(INT4_vect) { core_quad_edge(quad_ab(PINE)); }
ISR(INT5_vect, ISR_ALIASOF(INT4_vect));

/* ---- sleep ------------------------------------------------------------------------------ */

void avr_sleep_idle(void) {
    set_sleep_mode(SLEEP_MODE_IDLE);
    sleep_enable();
    sei(); /* the instruction after sei runs before any interrupt: no lost wake-up */
    sleep_cpu();
    sleep_disable();
}

/* ---- hal.h ------------------------------------------------------------------------------- */

extern "C" {

uint8_t hal_eeprom_read(uint16_t addr) {
    if (addr >= HAL_EEPROM_SIZE) return 0xFF;
    return eeprom_read_byte((const uint8_t *)addr);
}

void hal_eeprom_write(uint16_t addr, uint8_t value) {
    if (addr >= HAL_EEPROM_SIZE) return;
    wdt_reset();
    eeprom_update_byte((uint8_t *)addr, value); /* skips the write when the byte is unchanged */
    eeprom_busy_wait();                         /* hal.h: returns after the byte is stored */
    wdt_reset();
}

void hal_watchdog_kick(void) { wdt_reset(); }

void hal_drive_safe(void) {
    PinEnable::low(); /* the run relay first */
    PinDirection::low();
    avr_dac_write((uint16_t)(DAC_CMD_BITS | 0u));
}

uint8_t hal_irq_save(void) {
    const uint8_t s = SREG;
    cli();
    return s;
}

void hal_irq_restore(uint8_t saved) { SREG = saved; }

} /* extern "C" */

#endif /* __AVR__ */
