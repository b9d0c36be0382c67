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

/* The plant channel: a socket to the harness that owns the ball physics. Every 5 ms the
 * firmware side reads the harness's latest answer, "B <u> <v> <contact>\n" (where the ball
 * presses the film, as fractions from X- to X+ and Y- to Y+), and then reports the servo
 * pulses in effect for the coming period, "T <tick> <on> <p1> .. <p6>\n" (0.5 us counts,
 * on = 0: no pulses); the harness steps its physics over that period and answers. The
 * firmware never waits for the physics (but for its very first answer, the ball's start): a
 * late answer leaves the film with the ball where it was one period earlier (counted). */
typedef struct {
    int fd;
    char buf[512];
    size_t len;
    uint32_t stale; /* periods without a fresh answer */
} plant_link_t;

/* The answers that arrived (all of them: the last one counts); wait: block for at least one.
 * Returns the number of answers read, or -1 if the channel is gone. */
int plant_receive(plant_link_t *p, int wait, double *u, double *v, int *contact);
int plant_send(plant_link_t *p, uint32_t tick, int on, const uint16_t pulses[6]);

/* Monotonic clock [ns]. */
uint64_t hostio_now_ns(void);

#endif
