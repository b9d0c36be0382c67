/* Shared by the host firmware (fw_host) and the simavr harness (mega_sim): the serial line on
 * a pseudo-terminal or a given file descriptor, the plant channel, the clock, JSON output. */
#ifndef HOSTIO_H
#define HOSTIO_H

#include <stddef.h>
#include <stdint.h>

/* Open a raw pseudo-terminal; returns the master fd (non-blocking), keeps a slave fd open
 * (so that the PC may close and reopen the path) and prints "PTY <path>" on stdout. */
int hostio_open_pty(int *slave_fd);

/* Write all of n bytes to a non-blocking fd; bytes the fd cannot take now are dropped (as a
 * UART's bytes are on a line nobody reads). Returns the bytes dropped. */
size_t hostio_write_or_drop(int fd, const uint8_t *p, size_t n);

/* The plant channel (a socket to the harness that owns the ball physics), one exchange per
 * 5 ms: "T <tick> <on> <p1> .. <p6>\n" out (pulses in 0.5 us counts, 0 = no pulses), then
 * "B <u> <v> <contact>\n" back: the ball's contact point as fractions of the film from X- to
 * X+ and Y- to Y+. Returns 0 on success, -1 if the channel is gone. */
typedef struct {
    int fd;
    char buf[256];
    size_t len;
} plant_link_t;

int plant_exchange(plant_link_t *p, uint32_t tick, int on, const uint16_t pulses[6], double *u,
                   double *v, int *contact);

/* Monotonic clock [ns]. */
uint64_t hostio_now_ns(void);

#endif
