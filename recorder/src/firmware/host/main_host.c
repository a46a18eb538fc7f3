/* The firmware on a PC: the device core on a pseudo-terminal.
 *
 *   softbot-firmware-host [--caps BITS]
 *
 * Prints "PTY /dev/pts/N" and "CLOCK <CLOCK_MONOTONIC ns at device boot>" on stdout,
 * then serves until stdin (the world's sample feed) closes. --caps sets the sensors it
 * reports (1 pressure, 2 force; default 3). */
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "device.h"
#include "hal_host.h"

static int open_pty(char *name, size_t size, int *slave_out)
{
    int master = posix_openpt(O_RDWR | O_NOCTTY);
    if (master < 0 || grantpt(master) != 0 || unlockpt(master) != 0) {
        return -1;
    }
    const char *path = ptsname(master);
    if (path == NULL) {
        return -1;
    }
    snprintf(name, size, "%s", path);
    /* Hold the slave open: the master then never reads EIO between clients, and the
     * line stays raw (no echo, no line editing) whoever opens it next. */
    int slave = open(path, O_RDWR | O_NOCTTY);
    if (slave < 0) {
        return -1;
    }
    struct termios tio;
    if (tcgetattr(slave, &tio) == 0) {
        cfmakeraw(&tio);
        tcsetattr(slave, TCSANOW, &tio);
    }
    fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
    *slave_out = slave;
    return master;
}

int main(int argc, char **argv)
{
    int caps = 3;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--caps") == 0 && i + 1 < argc) {
            caps = atoi(argv[++i]) & 3;
        } else {
            fprintf(stderr, "usage: %s [--caps BITS]\n", argv[0]);
            return 2;
        }
    }
    char name[128];
    int slave = -1;
    int master = open_pty(name, sizeof name, &slave);
    if (master < 0) {
        fprintf(stderr, "error: cannot open a pseudo-terminal: %s\n", strerror(errno));
        return 1;
    }
    host_init(master, (uint8_t)caps);
    printf("PTY %s\nCLOCK %llu\n", name, (unsigned long long)host_boot_ns());
    fflush(stdout);
    device_init();
    fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK);
    struct pollfd fds[2] = {{.fd = master, .events = POLLIN}, {.fd = 0, .events = POLLIN}};
    const struct timespec tick = {.tv_sec = 0, .tv_nsec = 50000}; /* 50 us */
    const struct timespec now = {.tv_sec = 0, .tv_nsec = 0};
    uint8_t buf[4096];
    int behind = 0;
    for (;;) {
        /* while the device clock catches up after a stall, do not sleep */
        ppoll(fds, 2, behind ? &now : &tick, NULL);
        if (fds[1].revents & (POLLIN | POLLHUP)) {
            ssize_t n = read(0, buf, sizeof buf);
            if (n == 0 || (n < 0 && errno != EAGAIN && errno != EINTR)) {
                break; /* the world stopped: so does the device */
            }
            if (n > 0) {
                host_world_input(buf, (size_t)n);
            }
        }
        behind = host_tick();
        device_poll();
        host_flush();
    }
    close(slave);
    close(master);
    return 0;
}
