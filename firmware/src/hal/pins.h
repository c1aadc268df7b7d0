/* pins.h - the Arduino Mega 2560 pin map: the one home of every pin assignment.
 * docs/wiring.md explains the wiring; the AVR layer (hal_avr.cpp, main.cpp) and the
 * processor-in-the-loop harness use these names only. */
#ifndef PINS_H
#define PINS_H

/* Absolute angle encoder, 8 Gray-code bits on PORTA (digital 22..29, PA0..PA7):
 * one PINA read is one consistent snapshot. Bit 0 (LSB) = pin 22. */
#define PIN_GRAY_PORT_NAME A
#define PIN_GRAY_FIRST     22

/* Quadrature cart encoder: A on digital 2 (INT4, PE4), B on digital 3 (INT5, PE5),
 * both interrupts on any edge. */
#define PIN_QUAD_A 2
#define PIN_QUAD_B 3

/* Panel and rail switches on PORTC (digital 37..30 = PC0..PC7), active low with pull-ups;
 * bit n of PINC is CORE_IN_* bit n after inversion, so one read gives all switches. */
#define PIN_LIMIT_NEG   37 /* PC0  CORE_IN_LIMIT_NEG */
#define PIN_LIMIT_POS   36 /* PC1  CORE_IN_LIMIT_POS */
#define PIN_BTN_JOG_NEG 35 /* PC2  CORE_IN_BTN_JOG_NEG */
#define PIN_BTN_JOG_POS 34 /* PC3  CORE_IN_BTN_JOG_POS */
#define PIN_BTN_ZERO    33 /* PC4  CORE_IN_BTN_ZERO */
#define PIN_BTN_ARM     32 /* PC5  CORE_IN_BTN_ARM */
#define PIN_BTN_STOP    31 /* PC6  CORE_IN_BTN_STOP */

/* SPI DAC (MCP4921): hardware SPI MOSI 51, SCK 52, chip select 53 (the SPI SS pin); LDAC tied low. */
#define PIN_DAC_CS 53

/* VFD: direction input through a MOSFET, run-enable relay. */
#define PIN_VFD_DIRECTION 8
#define PIN_VFD_ENABLE    9

/* Panel lamps through 5 V -> 24 V drivers. Not pin 13 (PB7, the board's "L" LED): the stk500v2
 * bootloader blinks it at every reset, which would flash a lamp on its driver. */
#define PIN_LAMP_READY   10
#define PIN_LAMP_ARMED   11
#define PIN_LAMP_RUNNING 12
#define PIN_LAMP_FAULT   6 /* PH3 */

/* High while the control step runs (scope / processor-in-the-loop timing). */
#define PIN_DEBUG_STEP 7

#endif
