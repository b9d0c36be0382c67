/* The one place where the portable core meets a compiler: constant tables in program memory.
 *
 * On the AVR, a const table lives in RAM unless it is put in flash (PROGMEM) and read with
 * pgm_read_*; everywhere else it is an ordinary const array. Nothing else in core/ depends on
 * the target: no registers, no interrupts, no floating point, no heap.
 */
#ifndef FW_PORT_H
#define FW_PORT_H

#if defined(__AVR__)
#include <avr/pgmspace.h>
#define FW_ROM PROGMEM
#define FW_ROM_U16(addr) pgm_read_word(addr)
#define FW_ROM_U8(addr) pgm_read_byte(addr)
#define FW_ROM_U32(addr) pgm_read_dword(addr)
#else
#define FW_ROM
#define FW_ROM_U16(addr) (*(addr))
#define FW_ROM_U8(addr) (*(addr))
#define FW_ROM_U32(addr) (*(addr))
#endif

#endif
