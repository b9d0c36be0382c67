#include "protocol.h"

#include "crc16.h"

uint8_t msg_size(uint8_t type)
{
    switch (type) {
    case MSG_MEASUREMENT: return MSG_MEASUREMENT_SIZE;
    case MSG_SETPOINTS: return MSG_SETPOINTS_SIZE;
    case MSG_CONFIGURATION: return MSG_CONFIGURATION_SIZE;
    case MSG_ACK: return MSG_ACK_SIZE;
    default: return 0;
    }
}

static uint8_t *put16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    return p + 2;
}

static uint8_t *put32(uint8_t *p, uint32_t v)
{
    p = put16(p, (uint16_t)v);
    return put16(p, (uint16_t)(v >> 16));
}

static uint16_t get16(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }

static uint32_t get32(const uint8_t *p) { return get16(p) | ((uint32_t)get16(p + 2) << 16); }

uint8_t msg_encode_body(const msg_t *m, uint8_t *body)
{
    uint8_t *p = body;
    uint8_t n = msg_size(m->type);
    if (!n) return 0;
    *p++ = m->type;
    *p++ = m->seq;
    switch (m->type) {
    case MSG_MEASUREMENT:
        p = put32(p, m->u.m.timestamp_us);
        p = put16(p, (uint16_t)m->u.m.x);
        p = put16(p, (uint16_t)m->u.m.y);
        p = put16(p, m->u.m.pressure);
        *p++ = m->u.m.flags;
        break;
    case MSG_SETPOINTS:
        *p++ = m->u.s.reply_to;
        *p++ = m->u.s.flags;
        for (uint8_t i = 0; i < 6; i++) p = put16(p, (uint16_t)m->u.s.angles[i]);
        break;
    case MSG_CONFIGURATION:
        *p++ = m->u.c.version;
        *p++ = m->u.c.flags;
        p = put16(p, m->u.c.measurement_rate_hz);
        p = put16(p, m->u.c.servo_rate_hz);
        *p++ = m->u.c.film_oversampling;
        p = put16(p, m->u.c.film_contact_threshold);
        p = put16(p, m->u.c.film_settle_us);
        p = put16(p, m->u.c.watchdog_ms);
        break;
    default: /* MSG_ACK */
        *p++ = m->u.a.version;
        *p++ = m->u.a.acked_type;
        *p++ = m->u.a.acked_seq;
        *p++ = m->u.a.status;
        *p++ = m->u.a.flags;
        p = put16(p, m->u.a.rx_errors);
        p = put32(p, m->u.a.timestamp_us);
        break;
    }
    uint16_t crc = crc16_ccitt_false(body, (size_t)(p - body));
    *p++ = (uint8_t)(crc >> 8); /* the CRC is the one field sent high byte first */
    *p++ = (uint8_t)crc;
    return n;
}

uint8_t msg_encode_frame(const msg_t *m, uint8_t *out)
{
    uint8_t body[MSG_MAX_SIZE];
    uint8_t n = msg_encode_body(m, body);
    if (!n) return 0;
    return (uint8_t)slip_encode(body, n, out);
}

void msg_decoder_init(msg_decoder_t *d)
{
    slip_init(&d->slip, d->buf, MSG_MAX_SIZE);
    d->c.messages = d->c.crc_errors = d->c.unknown_type = d->c.bad_length = 0;
    d->c.bad_value = d->c.missing = d->c.seq_jumps = 0;
    d->have_seq = 0;
    d->last_seq = 0;
}

int msg_decode_frame(msg_decoder_t *d, const uint8_t *f, uint16_t n, msg_t *out)
{
    if (n < 4) {
        d->c.bad_length++;
        return 0;
    }
    if (crc16_ccitt_false(f, n) != 0) { /* data and its own high-byte-first CRC: 0 */
        d->c.crc_errors++;
        return 0;
    }
    uint8_t size = msg_size(f[0]);
    if (!size) {
        d->c.unknown_type++;
        return 0;
    }
    if (n != size) {
        d->c.bad_length++;
        return 0;
    }
    const uint8_t *p = f + 2;
    out->type = f[0];
    out->seq = f[1];
    uint8_t ok = 1;
    switch (f[0]) {
    case MSG_MEASUREMENT:
        out->u.m.timestamp_us = get32(p);
        out->u.m.x = (int16_t)get16(p + 4);
        out->u.m.y = (int16_t)get16(p + 6);
        out->u.m.pressure = get16(p + 8);
        out->u.m.flags = p[10];
        ok = (p[10] >> 2) == 0;
        break;
    case MSG_SETPOINTS:
        out->u.s.reply_to = p[0];
        out->u.s.flags = p[1];
        for (uint8_t i = 0; i < 6; i++) out->u.s.angles[i] = (int16_t)get16(p + 2 + 2 * i);
        ok = (p[1] >> 1) == 0;
        break;
    case MSG_CONFIGURATION:
        out->u.c.version = p[0];
        out->u.c.flags = p[1];
        out->u.c.measurement_rate_hz = get16(p + 2);
        out->u.c.servo_rate_hz = get16(p + 4);
        out->u.c.film_oversampling = p[6];
        out->u.c.film_contact_threshold = get16(p + 7);
        out->u.c.film_settle_us = get16(p + 9);
        out->u.c.watchdog_ms = get16(p + 11);
        ok = (p[1] >> 2) == 0;
        break;
    default: /* MSG_ACK */
        out->u.a.version = p[0];
        out->u.a.acked_type = p[1];
        out->u.a.acked_seq = p[2];
        out->u.a.status = p[3];
        out->u.a.flags = p[4];
        out->u.a.rx_errors = get16(p + 5);
        out->u.a.timestamp_us = get32(p + 7);
        ok = p[3] <= STATUS_FAULT && (p[4] >> 2) == 0;
        break;
    }
    if (!ok) {
        d->c.bad_value++;
        return 0;
    }
    d->c.messages++;
    if (d->have_seq) {
        uint8_t gap = (uint8_t)(out->seq - d->last_seq - 1u);
        if (gap >= 128u)
            d->c.seq_jumps++;
        else
            d->c.missing += gap;
    }
    d->have_seq = 1;
    d->last_seq = out->seq;
    return 1;
}

int msg_decoder_feed(msg_decoder_t *d, uint8_t byte, msg_t *out)
{
    uint16_t n = slip_feed(&d->slip, byte);
    if (!n) return 0;
    return msg_decode_frame(d, d->buf, n, out);
}

int msg_decoder_feed_block(msg_decoder_t *d, const uint8_t *p, uint16_t n, uint16_t *used,
                           msg_t *out)
{
    uint16_t k = 0;
    while (k < n) {
        uint16_t len;
        k = (uint16_t)(k + slip_feed_block(&d->slip, p + k, (uint16_t)(n - k), &len));
        if (len && msg_decode_frame(d, d->buf, len, out)) {
            *used = k;
            return 1;
        }
    }
    *used = k;
    return 0;
}

uint32_t msg_decoder_errors(const msg_decoder_t *d)
{
    return d->slip.c.dropped_bad_escape + d->slip.c.dropped_oversize + d->c.crc_errors +
           d->c.unknown_type + d->c.bad_length + d->c.bad_value;
}
