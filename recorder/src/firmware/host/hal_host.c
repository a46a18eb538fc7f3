/* The hardware layer on a PC (hal.h), for the emulator and the tests.
 *
 * Serial: the master side of a pseudo-terminal; a host program opens the slave
 * (/dev/pts/N) exactly as it would open /dev/ttyACM0.
 * Sensors: the "world" (the simulator, punctures.recorder.serial.emulator) writes
 * time-stamped samples to this process's stdin, ahead of time; a sample is handed to
 * the core once the device clock reaches its time stamp, as a real sensor's data-ready
 * would be. Valves, pulses, episodes and conditions are reported to the world on
 * stdout as text lines, so the physics responds to what the firmware executes. */
#include "hal_host.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "hal.h"
#include "protocol.h"

#define IMU_QUEUE 8192u
#define PRESSURE_QUEUE 4096u
#define FORCE_QUEUE 1024u

static int serial_fd = -1;
static uint64_t boot_ns;
static uint8_t caps = CAP_PRESSURE | CAP_FORCE;
static imu_sample imu_q[IMU_QUEUE];
static uint32_t imu_head, imu_tail;
static pressure_sample pressure_q[PRESSURE_QUEUE];
static uint32_t pressure_head, pressure_tail;
static force_sample force_q[FORCE_QUEUE];
static uint32_t force_head, force_tail;
static uint8_t imu_on, pressure_mask, force_on;
static uint16_t pressure_last[N_CHAMBERS];
/* Larger than one read of the feed (main_host.c reads at most 4096 bytes) plus the
 * partial record a read may leave: a record is never cut, so none is ever misparsed. */
static uint8_t world_buf[8192];
static size_t world_len;

static uint64_t monotonic_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ULL + (uint64_t)ts.tv_nsec;
}

void host_init(int fd, uint8_t capabilities)
{
    serial_fd = fd;
    caps = capabilities;
    boot_ns = monotonic_ns();
    for (uint8_t c = 0; c < N_CHAMBERS; c++) {
        pressure_last[c] = 0xFFFFu;
    }
}

uint64_t host_boot_ns(void) { return boot_ns; }

static uint64_t le64(const uint8_t *p)
{
    uint64_t v = 0;
    for (int i = 7; i >= 0; i--) {
        v = (v << 8) | p[i];
    }
    return v;
}

static uint16_t le16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }

/* Drop queued samples at or after t_us (the world learnt of an episode window after it
 * had already sent rest samples for that time; their replacements follow). */
static void discard_from(uint64_t t_us)
{
    while (imu_head != imu_tail && imu_q[(imu_head - 1u) % IMU_QUEUE].t_us >= t_us) {
        imu_head--;
    }
    while (pressure_head != pressure_tail &&
           pressure_q[(pressure_head - 1u) % PRESSURE_QUEUE].t_us >= t_us) {
        pressure_head--;
    }
    while (force_head != force_tail && force_q[(force_head - 1u) % FORCE_QUEUE].t_us >= t_us) {
        force_head--;
    }
}

/* Records: 'I' t:u64 6 x i16 | 'P' t:u64 7 x u16 | 'F' t:u64 i32 | 'D' t:u64 (discard). */
void host_world_input(const uint8_t *data, size_t len)
{
    if (world_len + len > sizeof world_buf) {
        len = sizeof world_buf - world_len;
    }
    memcpy(world_buf + world_len, data, len);
    world_len += len;
    size_t i = 0;
    for (;;) {
        if (i >= world_len) {
            break;
        }
        uint8_t tag = world_buf[i];
        size_t need = tag == 'I' ? 21 : tag == 'P' ? 23 : tag == 'F' ? 13 : tag == 'D' ? 9 : 1;
        if (i + need > world_len) {
            break;
        }
        const uint8_t *r = world_buf + i + 1;
        if (tag == 'D') {
            discard_from(le64(r));
        } else if (tag == 'I' && imu_head - imu_tail < IMU_QUEUE) {
            imu_sample *s = &imu_q[imu_head++ % IMU_QUEUE];
            s->t_us = le64(r);
            s->missed = 0;
            for (int k = 0; k < 6; k++) {
                s->v[k] = (int16_t)le16(r + 8 + 2 * k);
            }
        } else if (tag == 'P' && pressure_head - pressure_tail < PRESSURE_QUEUE) {
            pressure_sample *s = &pressure_q[pressure_head++ % PRESSURE_QUEUE];
            s->t_us = le64(r);
            for (int k = 0; k < 7; k++) {
                s->counts[k] = le16(r + 8 + 2 * k);
            }
        } else if (tag == 'F' && force_head - force_tail < FORCE_QUEUE) {
            force_sample *s = &force_q[force_head++ % FORCE_QUEUE];
            s->t_us = le64(r);
            s->counts = (int32_t)((uint32_t)r[8] | ((uint32_t)r[9] << 8) | ((uint32_t)r[10] << 16) |
                                  ((uint32_t)r[11] << 24));
        }
        i += need;
    }
    memmove(world_buf, world_buf + i, world_len - i);
    world_len -= i;
}

/* The device clock. A microcontroller runs its loop every few microseconds, always; a
 * process on a busy PC can be descheduled for milliseconds, and a clock read straight
 * from the PC would then switch a valve late. So the device clock follows the PC's but
 * advances at most HOST_STEP_US per loop pass: after a stall it lags, and catches up in
 * steps, every pulse and sample handled at its own device time (to HOST_STEP_US), as
 * on the board. Within one loop pass the device time does not change. */
#define HOST_STEP_US 50u
static uint64_t device_us;

int host_tick(void)
{
    uint64_t real = (monotonic_ns() - boot_ns) / 1000ULL;
    if (real > device_us + HOST_STEP_US) {
        device_us += HOST_STEP_US;
        return 1;
    }
    if (real > device_us) {
        device_us = real;
    }
    return 0;
}

uint64_t hal_micros(void) { return device_us; }

void hal_valve(uint8_t index, uint8_t open)
{
    printf("VALVE %u %u %llu\n", index, open, (unsigned long long)hal_micros());
    fflush(stdout);
}

void hal_pump(uint8_t on)
{
    printf("PUMP %u\n", on);
    fflush(stdout);
}

uint8_t hal_capabilities(void) { return (uint8_t)(caps | CAP_EMULATOR); }

uint8_t hal_imu_configure(const imu_config *cfg)
{
    imu_on = 1;
    printf("CONFIG %u %u %u %u\n", cfg->smplrt_div, cfg->dlpf_cfg, cfg->accel_fs_sel,
           cfg->gyro_fs_sel);
    fflush(stdout);
    return 0;
}

/* Samples are handed over in time order; one not after the last handed over (a late
 * replacement of a rest sample already sent) is skipped. */
static uint64_t imu_last = 0, pressure_last_t = 0, force_last = 0;

uint8_t hal_imu_poll(imu_sample *out)
{
    for (;;) {
        if (imu_head == imu_tail || imu_q[imu_tail % IMU_QUEUE].t_us > hal_micros()) {
            return 0;
        }
        *out = imu_q[imu_tail++ % IMU_QUEUE];
        if (out->t_us > imu_last || imu_last == 0) {
            imu_last = out->t_us;
            return imu_on;
        }
    }
}

void hal_pressure_configure(uint8_t mask, uint8_t period_ms)
{
    pressure_mask = mask;
    printf("PRESSURE %u %u\n", mask, period_ms);
    fflush(stdout);
}

uint8_t hal_pressure_poll(pressure_sample *out)
{
    for (;;) {
        if (pressure_head == pressure_tail ||
            pressure_q[pressure_tail % PRESSURE_QUEUE].t_us > hal_micros()) {
            return 0;
        }
        *out = pressure_q[pressure_tail++ % PRESSURE_QUEUE];
        if (out->t_us > pressure_last_t || pressure_last_t == 0) {
            pressure_last_t = out->t_us;
            break;
        }
    }
    for (uint8_t c = 0; c < N_CHAMBERS; c++) {
        if (pressure_mask & (1u << c)) {
            pressure_last[c] = out->counts[c];
        } else {
            out->counts[c] = 0;
        }
    }
    return pressure_mask != 0;
}

uint16_t hal_pressure_latest(uint8_t chamber)
{
    if (chamber < 1 || chamber > N_CHAMBERS || !(pressure_mask & (1u << (chamber - 1u)))) {
        return 0xFFFFu;
    }
    return pressure_last[chamber - 1u];
}

void hal_force_configure(uint8_t enable)
{
    force_on = enable;
    printf("FORCE %u\n", enable);
    fflush(stdout);
}

uint8_t hal_force_poll(force_sample *out)
{
    for (;;) {
        if (force_head == force_tail || force_q[force_tail % FORCE_QUEUE].t_us > hal_micros()) {
            return 0;
        }
        *out = force_q[force_tail++ % FORCE_QUEUE];
        if (out->t_us > force_last || force_last == 0) {
            force_last = out->t_us;
            return force_on;
        }
    }
}

uint16_t hal_serial_read(uint8_t *buf, uint16_t max)
{
    ssize_t n = read(serial_fd, buf, max);
    return n > 0 ? (uint16_t)n : 0;
}

/* Transmit buffer: what a USB serial link buffers between the board and the reading
 * program (the driver's and the OS's buffers). The pseudo-terminal itself holds only a
 * few kilobytes, so a reader that pauses would otherwise lose bytes in the middle of
 * frames; here, as on the board, a sample frame that does not fit is dropped whole
 * (its sequence number still advances: the host sees the gap) and the rest waits. */
#define TX_BUF 65536u
#define TX_RESERVE 1024u /* kept for replies, valve events and marks, which are never dropped */
static uint8_t tx_buf[TX_BUF];
static uint32_t tx_head, tx_tail; /* free-running, index = value % TX_BUF */

void host_flush(void)
{
    while (tx_head != tx_tail) {
        uint32_t at = tx_tail % TX_BUF;
        uint32_t n = tx_head - tx_tail;
        if (n > TX_BUF - at) {
            n = TX_BUF - at;
        }
        ssize_t w = write(serial_fd, tx_buf + at, n);
        if (w <= 0) {
            return; /* the pseudo-terminal is full (or nobody has it open): later */
        }
        tx_tail += (uint32_t)w;
    }
}

uint16_t hal_serial_space(void)
{
    uint32_t used = tx_head - tx_tail;
    uint32_t free_bytes = used + TX_RESERVE >= TX_BUF ? 0 : TX_BUF - TX_RESERVE - used;
    return free_bytes > 0xFFFFu ? 0xFFFFu : (uint16_t)free_bytes;
}

void hal_serial_write(const uint8_t *buf, uint16_t len)
{
    for (uint16_t i = 0; i < len && tx_head - tx_tail < TX_BUF; i++) {
        tx_buf[tx_head++ % TX_BUF] = buf[i];
    }
    host_flush();
}

void hal_note_pulse(uint8_t chamber, uint8_t valve, uint64_t at_us, uint32_t duration_us)
{
    printf("PULSE %u %u %llu %lu\n", chamber, valve, (unsigned long long)at_us,
           (unsigned long)duration_us);
    fflush(stdout);
}

void hal_note_episode(uint8_t chamber, uint64_t at_us, uint32_t duration_us)
{
    printf("EPISODE %u %llu %lu\n", chamber, (unsigned long long)at_us, (unsigned long)duration_us);
    fflush(stdout);
}

void hal_note_condition(const uint8_t *body, uint8_t len)
{
    printf("CONDITION %u", body[0]);
    for (uint8_t i = 0; i < body[1] && 2u + 3u * i + 2u < len; i++) {
        const uint8_t *e = body + 2 + 3 * i;
        printf(" %u:%u", e[0], (unsigned)le16(e + 1));
    }
    printf("\n");
    fflush(stdout);
}

void hal_note_fault(uint8_t code, uint64_t t_us)
{
    printf("FAULT %u %llu\n", code, (unsigned long long)t_us);
    fflush(stdout);
}

void hal_note_cleared(uint64_t t_us)
{
    printf("CLEARED %llu\n", (unsigned long long)t_us);
    fflush(stdout);
}
