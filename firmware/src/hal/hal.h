/*
 * hal.h - the little the portable core needs from a platform.
 * Implemented by hal_avr.cpp on the board and hal_native.cpp for native
 * tests and the simulated board. Nothing else in src/ may touch hardware.
 */
#ifndef HAL_H
#define HAL_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define HAL_EEPROM_SIZE 4096u /* ATmega2560 */

uint8_t hal_eeprom_read(uint16_t addr);
/* Writes one byte; returns after the byte is stored (may take ~3.4 ms on AVR). */
void hal_eeprom_write(uint16_t addr, uint8_t value);

/* Resets the watchdog. Only for work that is bounded but may outlast the watchdog's 32 ms when done in one
 * go between two ticks (the store reading its EEPROM slots); the main loop kicks it once per tick. */
void hal_watchdog_kick(void);

/* Puts the drive in its safe state at once (VFD enable and direction low, DAC code 0), before
 * the core blocks the main loop (an EEPROM save): no tick writes the outputs meanwhile. The next
 * tick's outputs replace these as usual. */
void hal_drive_safe(void);

/* Interrupts off/on around multi-byte reads of data an ISR writes. */
uint8_t hal_irq_save(void);
void hal_irq_restore(uint8_t saved);

#ifndef __AVR__
/* Native only: the EEPROM byte array, and a write budget to simulate a power
 * cut (after budget more writes, further writes are silently lost; -1 = none). */
uint8_t *hal_native_eeprom(void);
void hal_native_eeprom_set_write_budget(int32_t writes);
uint32_t hal_native_eeprom_writes(void);
/* Native only: how often hal_drive_safe() ran, and hal_native_eeprom_writes() at its last call. */
uint32_t hal_native_drive_safe_calls(void);
uint32_t hal_native_drive_safe_at_write(void);
/* Native only: how often hal_watchdog_kick() ran. */
uint32_t hal_native_watchdog_kicks(void);
#endif

#ifdef __cplusplus
}
#endif

#endif
