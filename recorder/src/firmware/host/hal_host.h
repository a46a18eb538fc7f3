#ifndef SOFTBOT_HAL_HOST_H
#define SOFTBOT_HAL_HOST_H
#include <stddef.h>
#include <stdint.h>
void host_init(int serial_fd, uint8_t capabilities);
uint64_t host_boot_ns(void);
void host_world_input(const uint8_t *data, size_t len);
/* Advance the device clock towards the PC's (once per loop pass); 1 while it lags. */
int host_tick(void);
/* Write what the transmit buffer holds to the pseudo-terminal, as far as it takes it. */
void host_flush(void);
#endif
