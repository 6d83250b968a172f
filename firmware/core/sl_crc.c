#include "sl_crc.h"

/* Bitwise: no 512-byte table in the AVR's 8 KB of RAM (or flash: 8 shifts a byte is
 * about 100 cycles at 16 MHz, 3 us for a 30-byte frame). */
uint16_t sl_crc16(const uint8_t *data, size_t n)
{
    uint16_t crc = 0xFFFFu;
    size_t i;
    for (i = 0; i < n; i++) {
        uint8_t bit;
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (bit = 0; bit < 8; bit++)
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}
