/* Little-endian field access and frame building shared by every message. */
#ifndef SOFTBOT_WIRE_H
#define SOFTBOT_WIRE_H
#include <stdint.h>
#ifdef __cplusplus
extern "C" {
#endif
void put_u16(uint8_t *p, uint16_t v);
void put_u32(uint8_t *p, uint32_t v);
void put_u64(uint8_t *p, uint64_t v);
uint16_t get_u16(const uint8_t *p);
uint32_t get_u32(const uint8_t *p);
uint64_t get_u64(const uint8_t *p);
/* Build the encoded frame (COBS + trailing 0x00) into out; returns its length. */
uint16_t frame_build(uint8_t type, uint16_t seq, const uint8_t *body, uint8_t body_len,
                     uint8_t *out);
/* Decode one received frame (delimiter stripped) into payload; returns the payload
 * length without the CRC, or 0 when the frame is malformed or its CRC is wrong. */
uint16_t frame_parse(const uint8_t *in, uint16_t len, uint8_t *payload);
#ifdef __cplusplus
}
#endif
#endif
