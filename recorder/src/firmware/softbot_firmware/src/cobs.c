#include "cobs.h"

uint16_t cobs_encode(const uint8_t *in, uint16_t len, uint8_t *out)
{
    uint16_t code_at = 0; /* where the current block's code byte goes */
    uint16_t o = 1;
    uint8_t code = 1;
    for (uint16_t i = 0; i < len; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
        } else {
            out[o++] = in[i];
            code++;
            if (code == 0xFF) {
                out[code_at] = code;
                code_at = o++;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    return o;
}

uint16_t cobs_decode(const uint8_t *in, uint16_t len, uint8_t *out)
{
    uint16_t i = 0;
    uint16_t o = 0;
    while (i < len) {
        uint8_t code = in[i++];
        if (code == 0 || (uint16_t)(i + code - 1) > len) {
            return 0;
        }
        for (uint8_t k = 1; k < code; k++) {
            uint8_t b = in[i++];
            if (b == 0) {
                return 0;
            }
            out[o++] = b;
        }
        if (code != 0xFF && i < len) {
            out[o++] = 0;
        }
    }
    return o;
}
