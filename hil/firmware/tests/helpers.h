/* Shared by the core's unit tests (cmocka): capturing what the core sends, building frames. */
#ifndef TEST_HELPERS_H
#define TEST_HELPERS_H

#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "../core/config.h"
#include "../core/crc16.h"
#include "../core/film.h"
#include "../core/fw.h"
#include "../core/protocol.h"
#include "../core/servo.h"
#include "../core/slip.h"
#include "../host/sim_film.h"

/* The frames the core sent, decoded by an independent decoder instance. */
typedef struct {
    msg_decoder_t dec;
    msg_t msgs[512];
    int n;
    int refuse; /* the line takes nothing */
    uint32_t bytes;
} capture_t;

static uint8_t capture_tx(void *ctx, const uint8_t *p, uint8_t k)
{
    capture_t *c = ctx;
    if (c->refuse) return 0;
    c->bytes += k;
    for (uint8_t i = 0; i < k; i++) {
        msg_t m;
        if (msg_decoder_feed(&c->dec, p[i], &m) && c->n < 512) c->msgs[c->n++] = m;
    }
    return 1;
}

static void capture_init(capture_t *c)
{
    memset(c, 0, sizeof *c);
    msg_decoder_init(&c->dec);
}

static void feed_frame(fw_t *f, const uint8_t *frame, size_t n, uint32_t now_us)
{
    for (size_t i = 0; i < n; i++) fw_rx_byte(f, frame[i], now_us);
}

static void feed_msg(fw_t *f, const msg_t *m, uint32_t now_us)
{
    uint8_t frame[MSG_MAX_FRAME];
    uint8_t n = msg_encode_frame(m, frame);
    feed_frame(f, frame, n, now_us);
}

/* The PC's default Configuration (hil.protocol.Configuration) with the given flags. */
static msg_t config_msg(uint8_t seq, uint8_t flags)
{
    msg_t m;
    memset(&m, 0, sizeof m);
    m.type = MSG_CONFIGURATION;
    m.seq = seq;
    m.u.c.version = PROTOCOL_VERSION;
    m.u.c.flags = flags;
    m.u.c.measurement_rate_hz = 200;
    m.u.c.servo_rate_hz = 200;
    m.u.c.film_oversampling = 4;
    m.u.c.film_contact_threshold = 200;
    m.u.c.film_settle_us = 200;
    m.u.c.watchdog_ms = 250;
    return m;
}

static msg_t setpoint_msg(uint8_t seq, int16_t a0, int16_t a1, int16_t a2, int16_t a3, int16_t a4,
                          int16_t a5)
{
    msg_t m;
    memset(&m, 0, sizeof m);
    m.type = MSG_SETPOINTS;
    m.seq = seq;
    int16_t a[6] = {a0, a1, a2, a3, a4, a5};
    memcpy(m.u.s.angles, a, sizeof a);
    return m;
}

/* A completed film reading of a ball at the film's centre, pressed. */
static film_seq_t centre_reading(uint8_t n)
{
    film_seq_t s;
    film_start(&s, n);
    uint16_t values[4] = {512, 512, 400, 600};
    while (s.phase != FILM_DONE) film_sample(&s, values[s.phase], 0);
    return s;
}

#endif
