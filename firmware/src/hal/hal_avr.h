/*
 * hal_avr.h - the ATmega2560 board layer used by main.cpp: pins, SPI DAC, the 100 Hz
 * tick timer, the quadrature interrupts, the watchdog and idle sleep.
 *
 * Every pin comes from pins.h; the port register and bit of a pin are derived here at
 * compile time from the Arduino Mega 2560 variant's pin table (variants/mega/pins_arduino.h),
 * so a pin access is one sbi/cbi (ports A..G) or one lds/ori/sts (ports H..L) and the
 * assumptions the code makes about the pin map (Gray bits on one port, switches on PORTC in
 * CORE_IN_* order, quadrature on INT4/INT5) are checked by static_assert.
 *
 * AVR only; C++ (main.cpp and hal_avr.cpp).
 */
#ifndef HAL_AVR_H
#define HAL_AVR_H
#ifdef __AVR__

#include <avr/io.h>
#include <stdint.h>

#include "core.h"
#include "pins.h"

/* Port index: A=0 ... L=10 (the ATmega2560 has no port I). */
enum {
    MEGA_PORT_A,
    MEGA_PORT_B,
    MEGA_PORT_C,
    MEGA_PORT_D,
    MEGA_PORT_E,
    MEGA_PORT_F,
    MEGA_PORT_G,
    MEGA_PORT_H,
    MEGA_PORT_J,
    MEGA_PORT_K,
    MEGA_PORT_L
};

/* Data-space address of PINx; DDRx is +1 and PORTx is +2 on every port. */
static constexpr uint16_t mega_port_pin_addr[11] = {0x20, 0x23,  0x26,  0x29,  0x2C, 0x2F,
                                                    0x32, 0x100, 0x103, 0x106, 0x109};

/* Arduino digital pin -> (port index << 3) | bit, transcribed from the Mega variant. */
#define MEGA_PIN(port, bit) (uint8_t)((MEGA_PORT_##port << 3) | (bit))
static constexpr uint8_t mega_pin_code[70] = {
    MEGA_PIN(E, 0), MEGA_PIN(E, 1), MEGA_PIN(E, 4), MEGA_PIN(E, 5), MEGA_PIN(G, 5), MEGA_PIN(E, 3),
    MEGA_PIN(H, 3), MEGA_PIN(H, 4), /* 0..7 */
    MEGA_PIN(H, 5), MEGA_PIN(H, 6), MEGA_PIN(B, 4), MEGA_PIN(B, 5), MEGA_PIN(B, 6), MEGA_PIN(B, 7),
    MEGA_PIN(J, 1), MEGA_PIN(J, 0), /* 8..15 */
    MEGA_PIN(H, 1), MEGA_PIN(H, 0), MEGA_PIN(D, 3), MEGA_PIN(D, 2), MEGA_PIN(D, 1), MEGA_PIN(D, 0),
    MEGA_PIN(A, 0), MEGA_PIN(A, 1), /* 16..23 */
    MEGA_PIN(A, 2), MEGA_PIN(A, 3), MEGA_PIN(A, 4), MEGA_PIN(A, 5), MEGA_PIN(A, 6), MEGA_PIN(A, 7),
    MEGA_PIN(C, 7), MEGA_PIN(C, 6), /* 24..31 */
    MEGA_PIN(C, 5), MEGA_PIN(C, 4), MEGA_PIN(C, 3), MEGA_PIN(C, 2), MEGA_PIN(C, 1), MEGA_PIN(C, 0),
    MEGA_PIN(D, 7), MEGA_PIN(G, 2), /* 32..39 */
    MEGA_PIN(G, 1), MEGA_PIN(G, 0), MEGA_PIN(L, 7), MEGA_PIN(L, 6), MEGA_PIN(L, 5), MEGA_PIN(L, 4),
    MEGA_PIN(L, 3), MEGA_PIN(L, 2), /* 40..47 */
    MEGA_PIN(L, 1), MEGA_PIN(L, 0), MEGA_PIN(B, 3), MEGA_PIN(B, 2), MEGA_PIN(B, 1), MEGA_PIN(B, 0),
    MEGA_PIN(F, 0), MEGA_PIN(F, 1), /* 48..55 */
    MEGA_PIN(F, 2), MEGA_PIN(F, 3), MEGA_PIN(F, 4), MEGA_PIN(F, 5), MEGA_PIN(F, 6), MEGA_PIN(F, 7),
    MEGA_PIN(K, 0), MEGA_PIN(K, 1),                                                                 /* 56..63 */
    MEGA_PIN(K, 2), MEGA_PIN(K, 3), MEGA_PIN(K, 4), MEGA_PIN(K, 5), MEGA_PIN(K, 6), MEGA_PIN(K, 7), /* 64..69 */
};
#undef MEGA_PIN

static constexpr uint8_t mega_port_of(uint8_t pin) { return (uint8_t)(mega_pin_code[pin] >> 3); }
static constexpr uint8_t mega_bit_of(uint8_t pin) { return (uint8_t)(mega_pin_code[pin] & 7u); }
static constexpr uint8_t mega_mask_of(uint8_t pin) { return (uint8_t)(1u << mega_bit_of(pin)); }

#define HAL_AVR_INLINE __attribute__((always_inline)) inline

/* One output or input pin, everything resolved at compile time. */
template <uint8_t PIN>
struct MegaPin {
    static_assert(PIN < 70, "not an Arduino Mega 2560 digital pin");
    enum : uint16_t { pin_addr = mega_port_pin_addr[mega_port_of(PIN)] };
    enum : uint8_t { mask = mega_mask_of(PIN) };
    HAL_AVR_INLINE static void high() { _SFR_MEM8(pin_addr + 2) |= mask; }
    HAL_AVR_INLINE static void low() { _SFR_MEM8(pin_addr + 2) &= (uint8_t)~mask; }
    HAL_AVR_INLINE static void set(uint8_t on) {
        if (on)
            high();
        else
            low();
    }
    HAL_AVR_INLINE static void output_low() {
        low();
        _SFR_MEM8(pin_addr + 1) |= mask;
    }
    HAL_AVR_INLINE static void output_high() {
        high();
        _SFR_MEM8(pin_addr + 1) |= mask;
    }
    HAL_AVR_INLINE static void input_pullup() {
        _SFR_MEM8(pin_addr + 1) &= (uint8_t)~mask;
        high();
    }
    HAL_AVR_INLINE static void input() {
        _SFR_MEM8(pin_addr + 1) &= (uint8_t)~mask;
        low();
    }
    HAL_AVR_INLINE static uint8_t read() { return (uint8_t)(_SFR_MEM8(pin_addr) & mask); }
};

/* ---- pin-map assumptions the fast paths rely on -------------------------------------- */

#define HAL_AVR_CAT_(a, b) a##b
#define HAL_AVR_CAT(a, b)  HAL_AVR_CAT_(a, b)

/* Gray code: 8 consecutive Arduino pins = bits 0..7 of one port, so one PINx read is the code. */
#define HAL_GRAY_PINREG  HAL_AVR_CAT(PIN, PIN_GRAY_PORT_NAME) /* PINA */
#define HAL_GRAY_DDRREG  HAL_AVR_CAT(DDR, PIN_GRAY_PORT_NAME)
#define HAL_GRAY_PORTREG HAL_AVR_CAT(PORT, PIN_GRAY_PORT_NAME)
static constexpr bool gray_pins_ok(uint8_t i) {
    return i == 8 || (mega_port_of((uint8_t)(PIN_GRAY_FIRST + i)) == HAL_AVR_CAT(MEGA_PORT_, PIN_GRAY_PORT_NAME) &&
                      mega_bit_of((uint8_t)(PIN_GRAY_FIRST + i)) == i && gray_pins_ok((uint8_t)(i + 1)));
}
static_assert(PIN_GRAY_FIRST + 7 < 70 && gray_pins_ok(0),
              "pins.h: Gray pins PIN_GRAY_FIRST.. must be bits 0..7 of port PIN_GRAY_PORT_NAME");

/* Switches: each CORE_IN_* bit n is bit n of PORTC, so ~PINC & mask is the switches byte. */
#define HAL_SW_ON_PORTC(pin, flag) (mega_port_of(pin) == MEGA_PORT_C && mega_mask_of(pin) == (flag))
static_assert(HAL_SW_ON_PORTC(PIN_LIMIT_NEG, CORE_IN_LIMIT_NEG) && HAL_SW_ON_PORTC(PIN_LIMIT_POS, CORE_IN_LIMIT_POS) &&
                  HAL_SW_ON_PORTC(PIN_BTN_JOG_NEG, CORE_IN_BTN_JOG_NEG) &&
                  HAL_SW_ON_PORTC(PIN_BTN_JOG_POS, CORE_IN_BTN_JOG_POS) &&
                  HAL_SW_ON_PORTC(PIN_BTN_ZERO, CORE_IN_BTN_ZERO) && HAL_SW_ON_PORTC(PIN_BTN_ARM, CORE_IN_BTN_ARM) &&
                  HAL_SW_ON_PORTC(PIN_BTN_STOP, CORE_IN_BTN_STOP),
              "pins.h: switch n must be on PCn to match CORE_IN_* bit n");
#define HAL_SWITCH_MASK                                                                                              \
    (uint8_t)(CORE_IN_LIMIT_NEG | CORE_IN_LIMIT_POS | CORE_IN_BTN_JOG_NEG | CORE_IN_BTN_JOG_POS | CORE_IN_BTN_ZERO | \
              CORE_IN_BTN_ARM | CORE_IN_BTN_STOP)

/* Quadrature: A and B on PE4/PE5 = INT4/INT5, so one PINE read gives both levels. */
static_assert(mega_port_of(PIN_QUAD_A) == MEGA_PORT_E && mega_bit_of(PIN_QUAD_A) == 4 &&
                  mega_port_of(PIN_QUAD_B) == MEGA_PORT_E && mega_bit_of(PIN_QUAD_B) == 5,
              "pins.h: quadrature A/B must be digital 2/3 (PE4/INT4, PE5/INT5)");

/* Hardware SPI on the Mega is fixed by the silicon: SS PB0 (53), SCK PB1 (52), MOSI PB2 (51),
 * MISO PB3 (50). The DAC chip select may be any pin, but SS must be an output in master mode. */
enum { HAL_SPI_SS = 53, HAL_SPI_SCK = 52, HAL_SPI_MOSI = 51 };

typedef MegaPin<PIN_DAC_CS> PinDacCs;
typedef MegaPin<PIN_VFD_DIRECTION> PinDirection;
typedef MegaPin<PIN_VFD_ENABLE> PinEnable;
typedef MegaPin<PIN_LAMP_READY> PinLampReady;
typedef MegaPin<PIN_LAMP_ARMED> PinLampArmed;
typedef MegaPin<PIN_LAMP_RUNNING> PinLampRunning;
typedef MegaPin<PIN_LAMP_FAULT> PinLampFault;
typedef MegaPin<PIN_DEBUG_STEP> PinDebugStep;

/* ---- board functions (hal_avr.cpp) ----------------------------------------------------- */

/* All outputs to their safe level and direction (VFD enable low, direction low, lamps off,
 * debug low, DAC CS high), SPI master mode 0 at F_CPU/4, then DAC code 0 written.
 * Inputs: Gray port plain inputs, switches with pull-ups, quadrature plain inputs. */
void avr_board_safe(void);

/* CORE_BOOT_* flags from the reset cause saved at .init3 (watchdog reset). */
uint8_t avr_boot_flags(void);

/* Watchdog in interrupt-and-reset mode, 32 ms + 32 ms: the first time-out runs an ISR that
 * switches the VFD off and leaves a marker for the next boot, the second one resets. */
void avr_watchdog_start(void);
HAL_AVR_INLINE static void avr_watchdog_kick(void) { __asm__ __volatile__("wdr"); }

/* Timer1 CTC, 16 MHz / 64 / 2500 = 100 Hz. Its ISR samples the inputs at the tick instant (one
 * PINA read for the Gray code, one PINC read for the switches, the quadrature count through
 * core_sample_isr), then increments the tick counter. */
void avr_tick_timer_start(void);
extern volatile uint8_t avr_tick_count;
/* The Gray port and the switches (CORE_IN_*) as sampled by the latest tick interrupt, read together. */
void avr_tick_inputs(uint8_t *gray, uint8_t *switches);
/* Cycles until the next tick interrupt (Timer1's count to its compare value, 64 cycles per count); 0 when
 * the compare has matched and its interrupt is still pending. */
uint32_t avr_cycles_to_tick(void);

/* Tells the core the current A/B levels, then INT4/INT5 on any edge; the ISR calls core_quad_edge((A << 1) | B) from one PINE read. */
void avr_quad_start(void);
uint8_t avr_quad_levels(void); /* (A << 1) | B now */

static inline uint8_t avr_read_gray(void) { return HAL_GRAY_PINREG; }
static inline uint8_t avr_read_switches(void) { return (uint8_t)(~PINC & HAL_SWITCH_MASK); }

/* The 16-bit MCP4921 command word, MSB first, CS low around it. */
void avr_dac_write(uint16_t word);

/* Direction, enable and lamps from the core's outputs (not the DAC). */
void avr_write_pins(const core_outputs_t *out);

/* Idle sleep until any interrupt; call with interrupts disabled (it enables them). */
void avr_sleep_idle(void);

#endif /* __AVR__ */
#endif
