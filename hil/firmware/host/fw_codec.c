/* The core's codec on stdin/stdout, for the byte-identity tests against hil/protocol/.
 *
 * One command per line; every answer ends with a line ".":
 *   E M seq timestamp_us x y pressure flags             encode: "F <hex of the SLIP frame>"
 *   E S seq reply_to flags a1 a2 a3 a4 a5 a6
 *   E C seq version flags rate servo_rate oversampling threshold settle watchdog
 *   E A seq version acked_type acked_seq status flags rx_errors timestamp_us
 *   D <hex>        feed bytes to the decoder (state kept between lines): one line per valid
 *                  message, its type letter and fields in the order above
 *   K              counters: "K frames dropped_bad_escape dropped_oversize bytes_discarded
 *                  messages crc_errors unknown_type bad_length bad_value missing seq_jumps"
 *   R              a fresh decoder
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../core/protocol.h"

static msg_decoder_t dec;

static void print_msg(const msg_t *m)
{
    switch (m->type) {
    case MSG_MEASUREMENT:
        printf("M %u %lu %d %d %u %u\n", m->seq, (unsigned long)m->u.m.timestamp_us, m->u.m.x,
               m->u.m.y, m->u.m.pressure, m->u.m.flags);
        break;
    case MSG_SETPOINTS:
        printf("S %u %u %u", m->seq, m->u.s.reply_to, m->u.s.flags);
        for (int i = 0; i < 6; i++) printf(" %d", m->u.s.angles[i]);
        printf("\n");
        break;
    case MSG_CONFIGURATION:
        printf("C %u %u %u %u %u %u %u %u %u\n", m->seq, m->u.c.version, m->u.c.flags,
               m->u.c.measurement_rate_hz, m->u.c.servo_rate_hz, m->u.c.film_oversampling,
               m->u.c.film_contact_threshold, m->u.c.film_settle_us, m->u.c.watchdog_ms);
        break;
    default:
        printf("A %u %u %u %u %u %u %u %lu\n", m->seq, m->u.a.version, m->u.a.acked_type,
               m->u.a.acked_seq, m->u.a.status, m->u.a.flags, m->u.a.rx_errors,
               (unsigned long)m->u.a.timestamp_us);
        break;
    }
}

static int encode(char *args)
{
    long v[16];
    int n = 0;
    char type = 0;
    char *tok = strtok(args, " \t\n");
    if (!tok) return -1;
    type = tok[0];
    while ((tok = strtok(NULL, " \t\n")) && n < 16) v[n++] = strtol(tok, NULL, 10);
    msg_t m;
    memset(&m, 0, sizeof m);
    m.seq = (uint8_t)v[0];
    switch (type) {
    case 'M':
        if (n != 6) return -1;
        m.type = MSG_MEASUREMENT;
        m.u.m.timestamp_us = (uint32_t)v[1];
        m.u.m.x = (int16_t)v[2];
        m.u.m.y = (int16_t)v[3];
        m.u.m.pressure = (uint16_t)v[4];
        m.u.m.flags = (uint8_t)v[5];
        break;
    case 'S':
        if (n != 9) return -1;
        m.type = MSG_SETPOINTS;
        m.u.s.reply_to = (uint8_t)v[1];
        m.u.s.flags = (uint8_t)v[2];
        for (int i = 0; i < 6; i++) m.u.s.angles[i] = (int16_t)v[3 + i];
        break;
    case 'C':
        if (n != 9) return -1;
        m.type = MSG_CONFIGURATION;
        m.u.c.version = (uint8_t)v[1];
        m.u.c.flags = (uint8_t)v[2];
        m.u.c.measurement_rate_hz = (uint16_t)v[3];
        m.u.c.servo_rate_hz = (uint16_t)v[4];
        m.u.c.film_oversampling = (uint8_t)v[5];
        m.u.c.film_contact_threshold = (uint16_t)v[6];
        m.u.c.film_settle_us = (uint16_t)v[7];
        m.u.c.watchdog_ms = (uint16_t)v[8];
        break;
    case 'A':
        if (n != 8) return -1;
        m.type = MSG_ACK;
        m.u.a.version = (uint8_t)v[1];
        m.u.a.acked_type = (uint8_t)v[2];
        m.u.a.acked_seq = (uint8_t)v[3];
        m.u.a.status = (uint8_t)v[4];
        m.u.a.flags = (uint8_t)v[5];
        m.u.a.rx_errors = (uint16_t)v[6];
        m.u.a.timestamp_us = (uint32_t)v[7];
        break;
    default:
        return -1;
    }
    uint8_t frame[MSG_MAX_FRAME];
    uint8_t k = msg_encode_frame(&m, frame);
    printf("F ");
    for (uint8_t i = 0; i < k; i++) printf("%02x", frame[i]);
    printf("\n");
    return 0;
}

static int hexval(int c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

int main(void)
{
    static char line[1 << 16];
    msg_decoder_init(&dec);
    while (fgets(line, sizeof line, stdin)) {
        int bad = 0;
        if (line[0] == 'E') {
            bad = encode(line + 1) != 0;
        } else if (line[0] == 'D') {
            for (char *p = line + 1; *p && *p != '\n';) {
                if (*p == ' ') {
                    p++;
                    continue;
                }
                int hi = hexval(p[0]), lo = p[1] ? hexval(p[1]) : -1;
                if (hi < 0 || lo < 0) {
                    bad = 1;
                    break;
                }
                msg_t m;
                if (msg_decoder_feed(&dec, (uint8_t)(hi << 4 | lo), &m)) print_msg(&m);
                p += 2;
            }
        } else if (line[0] == 'K') {
            const slip_counters_t *s = &dec.slip.c;
            const proto_counters_t *c = &dec.c;
            printf("K %lu %lu %lu %lu %lu %lu %lu %lu %lu %lu %lu\n", (unsigned long)s->frames,
                   (unsigned long)s->dropped_bad_escape, (unsigned long)s->dropped_oversize,
                   (unsigned long)s->bytes_discarded, (unsigned long)c->messages,
                   (unsigned long)c->crc_errors, (unsigned long)c->unknown_type,
                   (unsigned long)c->bad_length, (unsigned long)c->bad_value,
                   (unsigned long)c->missing, (unsigned long)c->seq_jumps);
        } else if (line[0] == 'R') {
            msg_decoder_init(&dec);
        } else {
            bad = 1;
        }
        if (bad) printf("ERROR %s", line);
        printf(".\n");
        fflush(stdout);
    }
    return 0;
}
