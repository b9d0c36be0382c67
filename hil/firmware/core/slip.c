#include "slip.h"

static void start_frame(slip_decoder_t *d)
{
    d->len = 0;
    d->raw_len = 0;
    d->esc = 0;
    d->bad = 0;
}

void slip_init(slip_decoder_t *d, uint8_t *buf, uint16_t cap)
{
    d->buf = buf;
    d->cap = cap;
    d->synced = 0;
    d->overflow = 0;
    d->c.frames = 0;
    d->c.dropped_bad_escape = 0;
    d->c.dropped_oversize = 0;
    d->c.bytes_discarded = 0;
    start_frame(d);
}

static void put(slip_decoder_t *d, uint8_t b)
{
    if (d->len < d->cap) d->buf[d->len] = b;
    if (d->len < 0xFFFFu) d->len++;
}

uint16_t slip_feed(slip_decoder_t *d, uint8_t byte)
{
    if (!d->synced) {
        if (byte == SLIP_END) {
            d->synced = 1;
            start_frame(d);
        } else {
            d->c.bytes_discarded++;
        }
        return 0;
    }
    if (d->overflow) {
        if (byte == SLIP_END) {
            d->overflow = 0;
            start_frame(d);
        } else {
            d->c.bytes_discarded++;
        }
        return 0;
    }
    if (byte == SLIP_END) {
        uint16_t raw = d->raw_len, len = d->len;
        uint8_t bad = d->bad || d->esc;
        start_frame(d);
        if (raw == 0) return 0; /* empty frame: two ENDs in a row */
        if (bad) {
            d->c.dropped_bad_escape++;
            d->c.bytes_discarded += raw;
            return 0;
        }
        if (len > d->cap) {
            d->c.dropped_oversize++;
            d->c.bytes_discarded += raw;
            return 0;
        }
        d->c.frames++;
        return len;
    }
    d->raw_len++;
    if (d->raw_len > 2u * d->cap) {
        /* Nothing this long can decode within the cap: stop buffering, count it now. */
        d->c.dropped_oversize++;
        d->c.bytes_discarded += d->raw_len;
        d->overflow = 1;
        start_frame(d);
        return 0;
    }
    if (d->esc) {
        d->esc = 0;
        if (byte == SLIP_ESC_END) {
            put(d, SLIP_END);
        } else if (byte == SLIP_ESC_ESC) {
            put(d, SLIP_ESC);
        } else {
            d->bad = 1;
        }
    } else if (byte == SLIP_ESC) {
        d->esc = 1;
    } else {
        put(d, byte);
    }
    return 0;
}

uint16_t slip_feed_block(slip_decoder_t *d, const uint8_t *p, uint16_t n, uint16_t *frame)
{
    const uint8_t *const start = p, *const end = p + n;
    *frame = 0;
    while (p < end) {
        if (d->synced && !d->overflow && !d->esc) {
            /* the common case: data bytes that fit, neither END nor ESC; slip_feed() would
             * count and store each one the same way (none passes 2 x cap raw bytes) */
            uint8_t *const buf = d->buf;
            const uint16_t cap = d->cap;
            uint16_t len = d->len, raw = d->raw_len;
            while (p < end && len < cap && raw < 2u * cap) {
                uint8_t b = *p;
                if (b == SLIP_END || b == SLIP_ESC) break;
                buf[len++] = b;
                raw++;
                p++;
            }
            d->len = len;
            d->raw_len = raw;
            if (p == end) break;
        }
        uint16_t got = slip_feed(d, *p++);
        if (got) {
            *frame = got;
            break;
        }
    }
    return (uint16_t)(p - start);
}

size_t slip_encode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t k = 0;
    out[k++] = SLIP_END;
    for (size_t i = 0; i < n; i++) {
        uint8_t b = in[i];
        if (b == SLIP_END) {
            out[k++] = SLIP_ESC;
            out[k++] = SLIP_ESC_END;
        } else if (b == SLIP_ESC) {
            out[k++] = SLIP_ESC;
            out[k++] = SLIP_ESC_ESC;
        } else {
            out[k++] = b;
        }
    }
    out[k++] = SLIP_END;
    return k;
}
