/* The firmware's own protection of the actuator, independent of the host: a stuck
 * inlet valve bursts a silicone chamber, so
 *  - no heartbeat for heartbeat_timeout: every valve closes and the pump stops;
 *  - an inlet valve open longer than max_inflate closes;
 *  - a chamber whose sensed pressure exceeds the limit has its inlet closed.
 * Pulse durations are bounded where pulses are accepted (device.c). */
#ifndef SOFTBOT_SAFETY_H
#define SOFTBOT_SAFETY_H
#include <stdint.h>

#include "protocol.h"
#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    uint32_t heartbeat_timeout_us;
    uint32_t max_inflate_us;
    uint16_t pressure_limit_counts; /* 0: no limit */
    uint64_t last_heartbeat_us;
    uint8_t armed;   /* a host has spoken: the heartbeat watchdog runs */
    uint8_t tripped; /* the watchdog fired; cleared by the next heartbeat */
    uint8_t inlet_open[N_CHAMBERS];
    uint64_t inlet_since_us[N_CHAMBERS];
} safety;

void safety_init(safety *s);
void safety_heartbeat(safety *s, uint64_t now_us);
void safety_valve_changed(safety *s, uint8_t valve, uint8_t open, uint64_t now_us);
/* One check: returns a FAULT_* code and the chamber it concerns (0: all), or 0.
 * `pressure(chamber)` gives the latest counts or 0xFFFF when not sensed. */
uint8_t safety_check(safety *s, uint64_t now_us, uint16_t (*pressure)(uint8_t), uint8_t *chamber);

#ifdef __cplusplus
}
#endif
#endif
