/* SLIP framing: the encoder, and the decoder's rules of hil/PROTOCOL.md section 1 at their
 * edges (sync, empty frames, bad escapes, the length cap and its 2 x cap buffering limit,
 * what counts as discarded). tests/hil/firmware compares the counters with hil/slip.py on random
 * streams; these are the edges written out. */
#include "helpers.h"

#define CAP 18u

typedef struct {
    slip_decoder_t d;
    uint8_t buf[CAP];
    uint8_t frames[16][CAP];
    uint16_t lens[16];
    int n;
} rx_t;

static void rx_init(rx_t *r)
{
    memset(r, 0, sizeof *r);
    slip_init(&r->d, r->buf, CAP);
}

static void rx_feed(rx_t *r, const uint8_t *p, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        uint16_t len = slip_feed(&r->d, p[i]);
        if (len && r->n < 16) {
            memcpy(r->frames[r->n], r->buf, len);
            r->lens[r->n++] = len;
        }
    }
}

static void encoder_escapes_and_sizes(void **state)
{
    (void)state;
    uint8_t in[4] = {0x01, SLIP_END, SLIP_ESC, 0x02};
    uint8_t out[10];
    size_t n = slip_encode(in, 4, out);
    const uint8_t want[] = {0xC0, 0x01, 0xDB, 0xDC, 0xDB, 0xDD, 0x02, 0xC0};
    assert_int_equal(n, sizeof want);
    assert_memory_equal(out, want, sizeof want);
    /* every byte value survives the round trip */
    rx_t r;
    rx_init(&r);
    for (int v = 0; v < 256; v++) {
        uint8_t b = (uint8_t)v, frame[4];
        size_t k = slip_encode(&b, 1, frame);
        assert_int_equal(k, (v == 0xC0 || v == 0xDB) ? 4 : 3);
        rx_feed(&r, frame, k);
    }
    assert_int_equal(r.d.c.frames, 256);
}

static void bytes_before_the_first_end_are_discarded(void **state)
{
    (void)state;
    rx_t r;
    rx_init(&r);
    const uint8_t s[] = {0x41, 0x42, 0xDB, 0xC0, 0x01, 0x02, 0xC0};
    rx_feed(&r, s, sizeof s);
    assert_int_equal(r.d.c.bytes_discarded, 3);
    assert_int_equal(r.n, 1);
    assert_int_equal(r.lens[0], 2);
    assert_int_equal(r.d.c.dropped_bad_escape, 0); /* the ESC before sync is just noise */
}

static void empty_frames_are_ignored(void **state)
{
    (void)state;
    rx_t r;
    rx_init(&r);
    const uint8_t s[] = {0xC0, 0xC0, 0xC0, 0xC0, 0x05, 0xC0, 0xC0};
    rx_feed(&r, s, sizeof s);
    assert_int_equal(r.n, 1);
    assert_int_equal(r.d.c.frames, 1);
    assert_int_equal(r.d.c.bytes_discarded, 0);
}

static void bad_escapes_drop_the_frame_and_the_end_still_closes_it(void **state)
{
    (void)state;
    rx_t r;
    rx_init(&r);
    const uint8_t s[] = {0xC0, 0x01, 0xDB, 0x41, 0x02, 0xC0, /* ESC + other */
                         0x03, 0xDB, 0xC0,                   /* ESC right before END */
                         0xDB, 0xDB, 0xDC, 0xC0,             /* ESC ESC ESC_END */
                         0x07, 0xDB, 0xDD, 0xC0};            /* a good frame after them */
    rx_feed(&r, s, sizeof s);
    assert_int_equal(r.d.c.dropped_bad_escape, 3);
    assert_int_equal(r.d.c.bytes_discarded, 4 + 2 + 3);
    assert_int_equal(r.n, 1);
    assert_int_equal(r.lens[0], 2);
    assert_int_equal(r.frames[0][0], 0x07);
    assert_int_equal(r.frames[0][1], 0xDB);
}

static void the_cap_is_inclusive_and_longer_frames_are_dropped(void **state)
{
    (void)state;
    rx_t r;
    rx_init(&r);
    uint8_t payload[CAP + 1], frame[2 * CAP + 4];
    for (unsigned i = 0; i < sizeof payload; i++) payload[i] = (uint8_t)i;
    size_t k = slip_encode(payload, CAP, frame);
    rx_feed(&r, frame, k);
    assert_int_equal(r.n, 1);
    assert_int_equal(r.lens[0], CAP);
    k = slip_encode(payload, CAP + 1, frame);
    rx_feed(&r, frame, k);
    assert_int_equal(r.n, 1);
    assert_int_equal(r.d.c.dropped_oversize, 1);
    assert_int_equal(r.d.c.bytes_discarded, CAP + 1);
    /* all bytes escaped: 2 x CAP on the wire decodes to CAP, still accepted */
    memset(payload, SLIP_END, sizeof payload);
    k = slip_encode(payload, CAP, frame);
    assert_int_equal(k, 2 * CAP + 2);
    rx_feed(&r, frame, k);
    assert_int_equal(r.n, 2);
    assert_int_equal(r.lens[1], CAP);
}

static void buffering_stops_once_the_escaped_length_passes_twice_the_cap(void **state)
{
    (void)state;
    rx_t r;
    rx_init(&r);
    uint8_t end = SLIP_END, x = 0x55;
    rx_feed(&r, &end, 1);
    for (unsigned i = 0; i < 2 * CAP; i++) rx_feed(&r, &x, 1);
    assert_int_equal(r.d.c.dropped_oversize, 0); /* could still be escapes: keep it */
    rx_feed(&r, &x, 1);
    assert_int_equal(r.d.c.dropped_oversize, 1); /* counted at once, not at the END */
    assert_int_equal(r.d.c.bytes_discarded, 2 * CAP + 1);
    for (unsigned i = 0; i < 1000; i++) rx_feed(&r, &x, 1); /* memory stays bounded */
    assert_int_equal(r.d.c.bytes_discarded, 2 * CAP + 1001);
    const uint8_t s[] = {0xC0, 0x09, 0xC0};
    rx_feed(&r, s, sizeof s);
    assert_int_equal(r.d.c.dropped_oversize, 1);
    assert_int_equal(r.n, 1);
    assert_int_equal(r.frames[0][0], 0x09);
}

static void noise_between_frames_costs_no_frame(void **state)
{
    (void)state;
    rx_t r;
    rx_init(&r);
    const uint8_t s[] = {0xC0, 0x11, 0xC0, 0x99, 0xC0, 0x98, 0xDB, 0xC0, 0x12, 0xC0};
    rx_feed(&r, s, sizeof s);
    /* noise "99" and "98 DB" became junk frames of their own; both real frames survive */
    assert_int_equal(r.d.c.frames, 3); /* 11, 99 (a junk frame the message layer rejects), 12 */
    assert_int_equal(r.d.c.dropped_bad_escape, 1);
    assert_int_equal(r.frames[0][0], 0x11);
    assert_int_equal(r.frames[2][0], 0x12);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(encoder_escapes_and_sizes),
        cmocka_unit_test(bytes_before_the_first_end_are_discarded),
        cmocka_unit_test(empty_frames_are_ignored),
        cmocka_unit_test(bad_escapes_drop_the_frame_and_the_end_still_closes_it),
        cmocka_unit_test(the_cap_is_inclusive_and_longer_frames_are_dropped),
        cmocka_unit_test(buffering_stops_once_the_escaped_length_passes_twice_the_cap),
        cmocka_unit_test(noise_between_frames_costs_no_frame),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
