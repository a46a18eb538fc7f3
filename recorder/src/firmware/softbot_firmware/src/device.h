/* The firmware's state machine: commands in, telemetry out, pulses, safety, sensors.
 * Portable: everything board-specific goes through hal.h, so the same code runs on the
 * Arduino Mega 2560 and, in the tests, on a PC behind a pseudo-terminal. */
#ifndef SOFTBOT_DEVICE_H
#define SOFTBOT_DEVICE_H
#include <stdint.h>
#ifdef __cplusplus
extern "C" {
#endif
void device_init(void);
/* One pass of the main loop; call as often as possible. */
void device_poll(void);
#ifdef __cplusplus
}
#endif
#endif
