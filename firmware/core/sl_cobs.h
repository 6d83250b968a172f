/* Consistent Overhead Byte Stuffing (Cheshire and Baker, 1999), docs/protocol.md
 * section 3, for frames shorter than 254 bytes. */
#ifndef SL_COBS_H
#define SL_COBS_H
#include <stddef.h>
#include <stdint.h>

/* Encode n bytes of in into out (room for n + 1 bytes); returns the encoded length.
 * The output holds no 0x00; the caller appends the delimiter. */
size_t sl_cobs_encode(const uint8_t *in, size_t n, uint8_t *out);

/* Strict decode of n bytes (no delimiter) into out (room for n bytes). Returns the
 * decoded length, or -1 if a code byte is 0x00 or points past the end of the frame. */
int sl_cobs_decode(const uint8_t *in, size_t n, uint8_t *out);

#endif
