/* rom.h - constant tables in flash on AVR (PROGMEM), plain memory elsewhere.
 * The parameter table would otherwise cost about 1.5 KiB of the Mega's 8 KiB of RAM. */
#ifndef ROM_H
#define ROM_H

#include <stdint.h>
#include <string.h>

#ifdef __AVR__
#include <avr/pgmspace.h>
#define ROM                   PROGMEM
#define rom_read_byte(p)      pgm_read_byte(p)
#define rom_copy(dst, src, n) memcpy_P((dst), (src), (n))
#else
#define ROM
#define rom_read_byte(p)      (*(const uint8_t *)(p))
#define rom_copy(dst, src, n) memcpy((dst), (src), (n))
#endif

#endif
