/* Consistent Overhead Byte Stuffing: a frame never contains 0x00, so 0x00 delimits
 * frames and a receiver resynchronises on the next 0x00 after any corruption. */
#ifndef SOFTBOT_COBS_H
#define SOFTBOT_COBS_H
#include <stdint.h>
#ifdef __cplusplus
extern "C" {
#endif
/* Encode len bytes into out (room for len + len/254 + 1); returns the encoded length. */
uint16_t cobs_encode(const uint8_t *in, uint16_t len, uint8_t *out);
/* Decode len bytes (without the 0x00 delimiter) into out; returns the decoded length,
 * or 0 when the input is not valid COBS (a zero byte, or a code that overruns). */
uint16_t cobs_decode(const uint8_t *in, uint16_t len, uint8_t *out);
#ifdef __cplusplus
}
#endif
#endif
