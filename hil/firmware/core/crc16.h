/* CRC-16/CCITT-FALSE (hil/PROTOCOL.md, section 3): polynomial 0x1021, initial value 0xFFFF,
 * no reflection, no final XOR, check value 0x29B1 for "123456789". Table-driven (the table
 * in program memory), one byte per step. */
#ifndef FW_CRC16_H
#define FW_CRC16_H

#include <stddef.h>
#include <stdint.h>

#include "fw_port.h"

#define CRC16_INIT 0xFFFFu
#define CRC16_CHECK 0x29B1u

/* CRC16_TABLE[i]: the register for i << 8 after 8 shifts. */
extern const uint16_t CRC16_TABLE[256] FW_ROM;

/* CRC register after one more byte (inline: the receiver's inner loop runs it per byte). */
static inline uint16_t crc16_update(uint16_t crc, uint8_t byte)
{
    return (uint16_t)(crc << 8) ^ FW_ROM_U16(&CRC16_TABLE[(uint8_t)(crc >> 8) ^ byte]);
}

/* CRC of n bytes from the initial value. Over a whole message with its CRC appended high
 * byte first, the result is 0 (how a receiver checks it). */
uint16_t crc16_ccitt_false(const uint8_t *p, size_t n);

/* Entry i of the 256-entry table (for tests). */
uint16_t crc16_table_entry(uint8_t i);

#endif
