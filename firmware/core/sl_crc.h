/* CRC-16/CCITT-FALSE (docs/protocol.md section 3): poly 0x1021, init 0xFFFF, no
 * reflection, no final XOR. Check value: sl_crc16("123456789", 9) == 0x29B1. */
#ifndef SL_CRC_H
#define SL_CRC_H
#include <stddef.h>
#include <stdint.h>

uint16_t sl_crc16(const uint8_t *data, size_t n);

#endif
