/* hal_native.cpp - hal.h for native builds: RAM-backed EEPROM with a power-cut knob. */
#ifndef __AVR__
#include "hal.h"

#include <string.h>

static uint8_t native_eeprom[HAL_EEPROM_SIZE];
static int32_t write_budget = -1;
static uint32_t write_count;
static bool erased;
static uint32_t drive_safe_calls, drive_safe_at_write, watchdog_kicks;

static void ensure_erased(void) {
    if (!erased) { /* a new AVR's EEPROM reads 0xFF */
        memset(native_eeprom, 0xFF, sizeof native_eeprom);
        erased = true;
    }
}

extern "C" {

uint8_t hal_eeprom_read(uint16_t addr) {
    ensure_erased();
    return addr < HAL_EEPROM_SIZE ? native_eeprom[addr] : 0xFF;
}

void hal_eeprom_write(uint16_t addr, uint8_t value) {
    ensure_erased();
    if (addr >= HAL_EEPROM_SIZE) return;
    if (write_budget == 0) return; /* power is gone */
    if (write_budget > 0) write_budget--;
    native_eeprom[addr] = value;
    write_count++;
}

void hal_drive_safe(void) {
    drive_safe_calls++;
    drive_safe_at_write = write_count;
}

void hal_watchdog_kick(void) { watchdog_kicks++; }

uint8_t hal_irq_save(void) { return 0; }
void hal_irq_restore(uint8_t) {}

uint8_t *hal_native_eeprom(void) {
    ensure_erased();
    return native_eeprom;
}

void hal_native_eeprom_set_write_budget(int32_t writes) { write_budget = writes; }
uint32_t hal_native_eeprom_writes(void) { return write_count; }
uint32_t hal_native_drive_safe_calls(void) { return drive_safe_calls; }
uint32_t hal_native_drive_safe_at_write(void) { return drive_safe_at_write; }
uint32_t hal_native_watchdog_kicks(void) { return watchdog_kicks; }
}
#endif
