#define _GNU_SOURCE
#include "hostio.h"

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

int hostio_open_pty(int *slave_fd)
{
    int m = posix_openpt(O_RDWR | O_NOCTTY);
    if (m < 0 || grantpt(m) || unlockpt(m)) return -1;
    const char *name = ptsname(m);
    if (!name) return -1;
    int s = open(name, O_RDWR | O_NOCTTY);
    if (s < 0) return -1;
    struct termios t;
    if (tcgetattr(s, &t) == 0) {
        cfmakeraw(&t);
        tcsetattr(s, TCSANOW, &t);
    }
    if (tcgetattr(m, &t) == 0) {
        cfmakeraw(&t);
        tcsetattr(m, TCSANOW, &t);
    }
    fcntl(m, F_SETFL, fcntl(m, F_GETFL) | O_NONBLOCK);
    *slave_fd = s;
    printf("PTY %s\n", name);
    fflush(stdout);
    return m;
}

size_t hostio_write_or_drop(int fd, const uint8_t *p, size_t n)
{
    while (n) {
        ssize_t k = write(fd, p, n);
        if (k < 0) {
            if (errno == EINTR) continue;
            return n; /* EAGAIN (nobody reads), EIO (no reader): the bytes are lost */
        }
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

int plant_send(plant_link_t *p, uint32_t tick, int on, const uint16_t pulses[6])
{
    char out[128];
    int n = snprintf(out, sizeof out, "T %u %d %u %u %u %u %u %u\n", (unsigned)tick, on,
                     pulses[0], pulses[1], pulses[2], pulses[3], pulses[4], pulses[5]);
    for (int k = 0; k < n;) {
        ssize_t w = write(p->fd, out + k, (size_t)(n - k));
        if (w < 0 && (errno == EINTR || errno == EAGAIN)) continue;
        if (w <= 0) return -1;
        k += (int)w;
    }
    return 0;
}

int plant_receive(plant_link_t *p, int wait, double *u, double *v, int *contact)
{
    int got = 0;
    for (;;) {
        char *nl;
        while ((nl = memchr(p->buf, '\n', p->len))) {
            *nl = 0;
            if (sscanf(p->buf, "B %lf %lf %d", u, v, contact) != 3) return -1;
            got++;
            size_t used = (size_t)(nl - p->buf) + 1;
            memmove(p->buf, nl + 1, p->len - used);
            p->len -= used;
        }
        if (p->len >= sizeof p->buf) return -1;
        struct pollfd pf = {p->fd, POLLIN, 0};
        int ready = poll(&pf, 1, (wait && !got) ? -1 : 0);
        if (ready < 0 && errno == EINTR) continue;
        if (ready <= 0) break;
        ssize_t r = read(p->fd, p->buf + p->len, sizeof p->buf - p->len);
        if (r < 0 && errno == EINTR) continue;
        if (r <= 0) return -1;
        p->len += (size_t)r;
    }
    if (!got) p->stale++;
    return got;
}

uint64_t hostio_now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}
