/* Messages: hil/PROTOCOL.md's example frames byte for byte, and every rejection path of the
 * decoder with its own counter, in the PC's order. */
#include <stdio.h>

#include "helpers.h"

static void hex(const char *s, uint8_t *out, size_t *n)
{
    *n = 0;
    for (; *s; s++) {
        if (*s == ' ') continue;
        unsigned v;
        sscanf(s, "%2x", &v);
        out[(*n)++] = (uint8_t)v;
        s++;
    }
}

static void check_frame(const msg_t *m, const char *want_hex)
{
    uint8_t want[64], got[MSG_MAX_FRAME];
    size_t n;
    hex(want_hex, want, &n);
    uint8_t k = msg_encode_frame(m, got);
    assert_int_equal(k, n);
    assert_memory_equal(got, want, n);
    msg_decoder_t d;
    msg_decoder_init(&d);
    msg_t back;
    int ok = 0;
    for (size_t i = 0; i < n; i++) ok += msg_decoder_feed(&d, want[i], &back);
    assert_int_equal(ok, 1);
    uint8_t again[MSG_MAX_FRAME];
    assert_int_equal(msg_encode_frame(&back, again), n);
    assert_memory_equal(again, want, n);
}

static void the_example_frames_of_protocol_md(void **state)
{
    (void)state;
    msg_t m;
    memset(&m, 0, sizeof m);
    m.type = MSG_MEASUREMENT;
    m.seq = 7;
    m.u.m.timestamp_us = 123456;
    m.u.m.x = 1234;
    m.u.m.y = -5000;
    m.u.m.pressure = 900;
    m.u.m.flags = MEAS_CONTACT;
    check_frame(&m, "c0 4d 07 40 e2 01 00 d2 04 78 ec 84 03 01 be eb c0");
    m = setpoint_msg(8, 3000, -3000, 0, 0, 7000, -7000);
    m.u.s.reply_to = 7;
    m.u.s.flags = SETP_REPLY;
    check_frame(&m, "c0 53 08 07 01 b8 0b 48 f4 00 00 00 00 58 1b a8 e4 d7 08 c0");
    m = config_msg(0, CFG_SERVOS_ENABLED | CFG_STREAMING);
    check_frame(&m, "c0 43 00 02 03 c8 00 c8 00 04 c8 00 c8 00 fa 00 16 0a c0");
    memset(&m, 0, sizeof m);
    m.type = MSG_ACK;
    m.u.a.version = 2;
    m.u.a.acked_type = 0x43;
    m.u.a.flags = ACK_SERVOS_ENABLED | ACK_STREAMING;
    m.u.a.timestamp_us = 1000;
    check_frame(&m, "c0 41 00 02 43 00 00 03 00 00 e8 03 00 00 d4 22 c0");
}

/* A body with a correct CRC over whatever bytes are given. */
static uint16_t with_crc(uint8_t *b, uint16_t n)
{
    uint16_t crc = crc16_ccitt_false(b, n);
    b[n] = (uint8_t)(crc >> 8);
    b[n + 1] = (uint8_t)crc;
    return (uint16_t)(n + 2);
}

static void every_rejection_has_its_counter(void **state)
{
    (void)state;
    msg_decoder_t d;
    msg_decoder_init(&d);
    msg_t m;
    uint8_t b[40];
    /* too short for header and CRC */
    memset(b, 0, sizeof b);
    assert_int_equal(msg_decode_frame(&d, b, 3, &m), 0);
    assert_int_equal(d.c.bad_length, 1);
    /* a CRC error comes before the type check */
    b[0] = 0x99;
    assert_int_equal(msg_decode_frame(&d, b, 10, &m), 0);
    assert_int_equal(d.c.crc_errors, 1);
    assert_int_equal(d.c.unknown_type, 0);
    /* valid CRC, unknown type */
    uint16_t n = with_crc(b, 8);
    assert_int_equal(msg_decode_frame(&d, b, n, &m), 0);
    assert_int_equal(d.c.unknown_type, 1);
    /* valid CRC, known type, wrong length */
    b[0] = MSG_SETPOINTS;
    n = with_crc(b, 10);
    assert_int_equal(msg_decode_frame(&d, b, n, &m), 0);
    assert_int_equal(d.c.bad_length, 2);
    /* reserved flag bits, type by type, and an unknown status */
    const struct { uint8_t type, offset, value; } bad[] = {
        {MSG_MEASUREMENT, 12, 0x04}, {MSG_SETPOINTS, 3, 0x02}, {MSG_CONFIGURATION, 3, 0x04},
        {MSG_ACK, 6, 0x04}, {MSG_ACK, 5, 5}, {MSG_ACK, 5, 0xFF},
    };
    for (unsigned i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        memset(b, 0, sizeof b);
        b[0] = bad[i].type;
        b[bad[i].offset] = bad[i].value;
        n = with_crc(b, (uint16_t)(msg_size(bad[i].type) - 2));
        assert_int_equal(msg_decode_frame(&d, b, n, &m), 0);
        assert_int_equal(d.c.bad_value, i + 1);
        b[bad[i].offset] = (bad[i].type == MSG_ACK && bad[i].offset == 5) ? 4 : 0x01;
        n = with_crc(b, (uint16_t)(msg_size(bad[i].type) - 2));
        assert_int_equal(msg_decode_frame(&d, b, n, &m), 1); /* the bit that is defined: fine */
    }
    assert_int_equal(d.c.messages, 6);
    assert_int_equal(msg_decoder_errors(&d), 2 + 1 + 1 + 6);
}

static void sequence_gaps_and_jumps(void **state)
{
    (void)state;
    msg_decoder_t d;
    msg_decoder_init(&d);
    const uint8_t seqs[] = {250, 251, 254, 0, 0, 100, 101};
    for (unsigned i = 0; i < sizeof seqs; i++) {
        msg_t m = setpoint_msg(seqs[i], 0, 0, 0, 0, 0, 0), out;
        uint8_t frame[MSG_MAX_FRAME];
        uint8_t k = msg_encode_frame(&m, frame);
        for (uint8_t j = 0; j < k; j++) msg_decoder_feed(&d, frame[j], &out);
    }
    /* 251 -> 254: 2 missing; 254 -> 0 wraps: 1 missing; 0 -> 0: a duplicate (a jump of 255);
       0 -> 100: 99 missing */
    assert_int_equal(d.c.missing, 2 + 1 + 99);
    assert_int_equal(d.c.seq_jumps, 1);
    assert_int_equal(d.c.messages, 7);
}

/* A random line of valid frames of all four types, with damage: flipped bits, dropped and
 * inserted bytes (ENDs and ESCs among them), runs of noise longer than twice the cap. */
static size_t damaged_stream(uint32_t *seed, uint8_t *out, size_t cap)
{
    size_t n = 0;
    while (n + 64 < cap) {
        *seed = *seed * 1103515245u + 12345u;
        uint32_t r = *seed >> 8;
        msg_t m;
        if (r % 4 == 0) {
            m = config_msg((uint8_t)r, (uint8_t)(r >> 8) & 3u);
        } else if (r % 4 == 1) {
            memset(&m, 0, sizeof m);
            m.type = MSG_ACK;
            m.seq = (uint8_t)(r >> 3);
            m.u.a.timestamp_us = r * 2654435761u;
        } else {
            m = setpoint_msg((uint8_t)(r >> 2), (int16_t)r, -0x3FC0, 0x3FDB, (int16_t)(r >> 4),
                             (int16_t)0xC0DB, (int16_t)(r >> 12));
        }
        uint8_t frame[MSG_MAX_FRAME];
        uint8_t k = msg_encode_frame(&m, frame);
        for (uint8_t j = 0; j < k; j++) {
            *seed = *seed * 1103515245u + 12345u;
            uint32_t d = (*seed >> 16) % 200u;
            if (d == 0) continue;                      /* dropped */
            uint8_t b = frame[j];
            if (d == 1) b ^= (uint8_t)(1u << (*seed >> 28 & 7u)); /* flipped */
            out[n++] = b;
            if (d == 2) out[n++] = SLIP_ESC;           /* inserted */
            if (d == 3) out[n++] = SLIP_END;
        }
        if (r % 37 == 0) /* noise */
            for (uint32_t j = 0; j < 40u + r % 20u; j++) out[n++] = (uint8_t)(r >> (j & 7u)) | 1u;
    }
    return n;
}

static void blocks_decode_as_bytes_do(void **state)
{
    (void)state;
    static uint8_t line[20000];
    for (uint32_t trial = 0; trial < 40; trial++) {
        uint32_t seed = 7u + trial;
        size_t n = damaged_stream(&seed, line, sizeof line);
        msg_decoder_t a, b;
        msg_decoder_init(&a);
        msg_decoder_init(&b);
        static msg_t got_a[2000], got_b[2000];
        unsigned na = 0, nb = 0;
        for (size_t i = 0; i < n; i++) {
            msg_t m;
            memset(&m, 0, sizeof m); /* the union's padding too: compared below */
            if (msg_decoder_feed(&a, line[i], &m) && na < 2000) got_a[na++] = m;
        }
        /* the same line in blocks of random length (as a ring buffer delivers it) */
        size_t i = 0;
        while (i < n) {
            seed = seed * 1103515245u + 12345u;
            uint16_t len = (uint16_t)(1u + (seed >> 16) % 130u);
            if (len > n - i) len = (uint16_t)(n - i);
            uint16_t k = 0;
            while (k < len) {
                uint16_t used;
                msg_t m;
                memset(&m, 0, sizeof m);
                int ok = msg_decoder_feed_block(&b, line + i + k, (uint16_t)(len - k), &used, &m);
                assert_true(used >= 1 && used <= len - k);
                k = (uint16_t)(k + used);
                if (ok && nb < 2000) got_b[nb++] = m;
                if (!ok) assert_int_equal(k, len);
            }
            i += len;
        }
        assert_true(na > 100);
        assert_int_equal(na, nb);
        for (unsigned j = 0; j < na; j++) {
            assert_int_equal(got_a[j].type, got_b[j].type);
            assert_int_equal(got_a[j].seq, got_b[j].seq);
            assert_memory_equal(&got_a[j].u, &got_b[j].u, sizeof got_a[j].u);
        }
        assert_memory_equal(&a.c, &b.c, sizeof a.c);
        assert_memory_equal(&a.slip.c, &b.slip.c, sizeof a.slip.c);
        assert_true(a.c.crc_errors > 0 && a.slip.c.dropped_bad_escape > 0);
        assert_true(a.slip.c.dropped_oversize > 0);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(the_example_frames_of_protocol_md),
        cmocka_unit_test(every_rejection_has_its_counter),
        cmocka_unit_test(sequence_gaps_and_jumps),
        cmocka_unit_test(blocks_decode_as_bytes_do),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
