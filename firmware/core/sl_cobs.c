#include "sl_cobs.h"

size_t sl_cobs_encode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t code_at = 0, len = 1, i;
    uint8_t code = 1;
    for (i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = len++;
            code = 1;
        } else {
            out[len++] = in[i];
            code++;
            if (code == 0xFF) { /* cannot happen for frames this short; kept for n >= 254 */
                out[code_at] = code;
                code_at = len++;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    return len;
}

int sl_cobs_decode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t i = 0, len = 0, j;
    while (i < n) {
        uint8_t code = in[i];
        if (code == 0 || i + code > n)
            return -1;
        for (j = i + 1; j < i + code; j++) {
            if (in[j] == 0)
                return -1;
            out[len++] = in[j];
        }
        i += code;
        if (i < n && code != 0xFF)
            out[len++] = 0;
    }
    return (int)len;
}
