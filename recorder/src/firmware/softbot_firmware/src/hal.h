/* What the portable core needs from a board. hal_avr.cpp implements it on the
 * Arduino Mega 2560; host/hal_host.c on a PC, behind a pseudo-terminal, with sensor
 * samples from the simulator. The core never touches a pin or a register itself. */
#ifndef SOFTBOT_HAL_H
#define SOFTBOT_HAL_H
#include <stdint.h>
#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    uint8_t smplrt_div;   /* output rate = 1 kHz / (1 + div) */
    uint8_t dlpf_cfg;     /* 1..6 */
    uint8_t accel_fs_sel; /* 0..3: 2, 4, 8, 16 g */
    uint8_t gyro_fs_sel;  /* 0..3: 250 .. 2000 deg/s */
} imu_config;

typedef struct {
    uint64_t t_us;     /* device time of the sample */
    uint16_t missed;   /* samples the board lost before this one */
    int16_t v[6];      /* ax ay az gx gy gz counts */
} imu_sample;

typedef struct {
    uint64_t t_us;
    uint16_t counts[7];
} pressure_sample;

typedef struct {
    uint64_t t_us;
    int32_t counts;
} force_sample;

uint64_t hal_micros(void);
void hal_valve(uint8_t index, uint8_t open); /* index 0..13 */
void hal_pump(uint8_t on);
uint8_t hal_capabilities(void);
/* 0 when the IMU answered and took the configuration, else an error code. */
uint8_t hal_imu_configure(const imu_config *cfg);
uint8_t hal_imu_poll(imu_sample *out);
void hal_pressure_configure(uint8_t mask, uint8_t period_ms);
uint8_t hal_pressure_poll(pressure_sample *out);
void hal_force_configure(uint8_t enable);
uint8_t hal_force_poll(force_sample *out);
/* Latest pressure of a chamber (1..7) in ADC counts, 0xFFFF when not sensed. */
uint16_t hal_pressure_latest(uint8_t chamber);
uint16_t hal_serial_read(uint8_t *buf, uint16_t max);
uint16_t hal_serial_space(void);
void hal_serial_write(const uint8_t *buf, uint16_t len);
/* Notes for the emulator's physics (no-ops on the board). */
void hal_note_pulse(uint8_t chamber, uint8_t valve, uint64_t at_us, uint32_t duration_us);
void hal_note_episode(uint8_t chamber, uint64_t at_us, uint32_t duration_us);
void hal_note_condition(const uint8_t *body, uint8_t len);
void hal_note_fault(uint8_t code, uint64_t t_us);
void hal_note_cleared(uint64_t t_us); /* the schedule was emptied (ALL_OFF, watchdog) */

#ifdef __cplusplus
}
#endif
#endif
