/* The firmware core on the host: the same core/ as the board image, with a simulated
 * hardware layer, for firmware-in-the-loop runs.
 *
 *   fw_host --pty | --uart-fd N     the serial line (a pty it prints as "PTY <path>", or a
 *                                   socket from a harness)
 *           --plant-fd N            the ball physics (hostio.h: pulses out, contact point in)
 *           --ball U V | --no-ball  or a ball resting at fractions (U, V) of the film / none
 *           --seed S  --noise-lsb N --r-touch OHM    the simulated film and ADC
 *           --ticks N               stop after N ticks (default: SIGTERM / SIGINT)
 *           --report FILE           counters as JSON on exit (default: "REPORT {...}")
 *           --info                  the firmware's constants and servo table as JSON
 *
 * Timing is real: one tick every 5 ms on the monotonic clock. At each tick the film gets the
 * ball where the plant last put it, the pulses in effect for the coming period go to the
 * plant, the read sequence runs on the simulated film with the board's timing (settle times,
 * 56 us per ADC sample), and the core's tick runs when the board's sequence would have ended.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <inttypes.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "../core/config.h"
#include "../core/fw.h"
#include "hostio.h"
#include "sim_film.h"

static volatile sig_atomic_t stop_flag;
static void on_signal(int sig) { (void)sig; stop_flag = 1; }

typedef struct {
    int fd;
    uint64_t bytes_out, bytes_dropped, bytes_in;
} uart_t;

static uint8_t uart_tx(void *ctx, const uint8_t *p, uint8_t n)
{
    uart_t *u = ctx;
    size_t lost = hostio_write_or_drop(u->fd, p, n);
    u->bytes_out += n - lost;
    u->bytes_dropped += lost;
    return 1; /* the frame left the firmware; what the line did with it is the line's business */
}

static void print_info(void)
{
    const servo_table_t *t = &SERVO_TABLE;
    printf("{\"baud\": %lu, \"rate_hz\": %u, \"tick_us\": %u, \"protocol_version\": %u,\n",
           FW_BAUD, FW_RATE_HZ, FW_TICK_US, PROTOCOL_VERSION);
    printf(" \"film_half_counts\": [%d, %d], \"adc_sample_us\": %u, \"film_reserve_us\": %u,\n",
           FW_FILM_HALF_X, FW_FILM_HALF_Y, FW_ADC_SAMPLE_US, FW_FILM_RESERVE_US);
    printf(" \"ranges\": {\"servo_rate_hz\": [%u, %u], \"film_oversampling\": [%u, %u], "
           "\"film_contact_threshold_min\": %u, \"film_settle_us_max\": %u, "
           "\"watchdog_ms\": [%u, %u]},\n",
           FW_SERVO_RATE_MIN, FW_SERVO_RATE_MAX, FW_OVERSAMPLING_MIN, FW_OVERSAMPLING_MAX,
           FW_THRESHOLD_MIN, FW_SETTLE_MAX_US, FW_WATCHDOG_MIN_MS, FW_WATCHDOG_MAX_MS);
    printf(" \"defaults\": {\"servo_rate_hz\": %u, \"film_oversampling\": %u, "
           "\"film_contact_threshold\": %u, \"film_settle_us\": %u, \"watchdog_ms\": %u},\n",
           FW_DEFAULT_SERVO_RATE, FW_DEFAULT_OVERSAMPLING, FW_DEFAULT_THRESHOLD,
           FW_DEFAULT_SETTLE_US, FW_DEFAULT_WATCHDOG_MS);
    printf(" \"max_step_cdeg\": %d, \"pulse_half_us\": [%u, %u], \"safing_max_us\": %lu, "
           "\"safing_settle_ticks\": %u,\n",
           t->max_step_cdeg, t->pulse_min_half_us, t->pulse_max_half_us, FW_SAFING_MAX_US,
           FW_SAFING_SETTLE_TICKS);
    printf(" \"servos\": [");
    for (unsigned i = 0; i < SERVO_COUNT; i++) {
        const servo_channel_t *c = &t->ch[i];
        printf("%s{\"centre_half_us\": %u, \"per_cdeg_q16\": %ld, \"min_cdeg\": %d, "
               "\"max_cdeg\": %d, \"rest_cdeg\": %d, \"pulse_min\": %u, \"pulse_max\": %u}",
               i ? ", " : "", c->centre_half_us, (long)c->per_cdeg_q16, c->min_cdeg, c->max_cdeg,
               c->rest_cdeg, servo_pulse(t, (uint8_t)i, c->min_cdeg),
               servo_pulse(t, (uint8_t)i, c->max_cdeg));
    }
    printf("]}\n");
}

static void report(FILE *out, const fw_t *f, const uart_t *u, const sim_film_t *film,
                   uint64_t overruns, uint32_t plant_stale)
{
    const fw_stats_t *s = &f->stats;
    const slip_counters_t *sc = &f->dec.slip.c;
    const proto_counters_t *pc = &f->dec.c;
    fprintf(out,
            "{\"state\": %d, \"streaming\": %u, \"rx_errors\": %u, \"overruns\": %" PRIu64 ", "
            "\"plant_stale\": %u, "
            "\"bytes_in\": %" PRIu64 ", \"bytes_out\": %" PRIu64 ", \"bytes_dropped\": %" PRIu64
            ", \"film_violations\": %u, \"film_floating_reads\": %u, ",
            (int)f->state, f->streaming, fw_rx_errors(f), overruns, plant_stale, u->bytes_in,
            u->bytes_out,
            u->bytes_dropped, film->violations, film->floating_reads);
    fprintf(out,
            "\"stats\": {\"ticks\": %u, \"measurements\": %u, \"setpoints\": %u, "
            "\"setpoints_held\": %u, \"setpoints_ignored\": %u, \"setpoints_refused\": %u, "
            "\"configurations\": %u, \"configurations_refused\": %u, \"watchdog_trips\": %u, "
            "\"wrong_direction\": %u, \"tx_dropped\": %u, \"answered\": %u, "
            "\"unanswered\": %u, \"answer_max_us\": %u, \"answer_sum_us\": %u}, ",
            s->ticks, s->measurements, s->setpoints, s->setpoints_held, s->setpoints_ignored,
            s->setpoints_refused, s->configurations, s->configurations_refused,
            s->watchdog_trips, s->wrong_direction, s->tx_dropped, s->answered, s->unanswered,
            s->answer_max_us, s->answer_sum_us);
    fprintf(out,
            "\"decoder\": {\"frames\": %u, \"dropped_bad_escape\": %u, \"dropped_oversize\": %u, "
            "\"bytes_discarded\": %u, \"messages\": %u, \"crc_errors\": %u, "
            "\"unknown_type\": %u, \"bad_length\": %u, \"bad_value\": %u, \"missing\": %u, "
            "\"seq_jumps\": %u}}\n",
            sc->frames, sc->dropped_bad_escape, sc->dropped_oversize, sc->bytes_discarded,
            pc->messages, pc->crc_errors, pc->unknown_type, pc->bad_length, pc->bad_value,
            pc->missing, pc->seq_jumps);
}

static uint32_t to_us(uint64_t ns, uint64_t t0) { return (uint32_t)((ns - t0) / 1000u); }

int main(int argc, char **argv)
{
    int uart_fd = -1, plant_fd = -1, slave = -1, use_pty = 0, have_ball = 1;
    double ball_u = 0.5, ball_v = 0.5, noise = 0.5, r_touch = 300.0;
    unsigned long long seed = 1, max_ticks = 0;
    const char *report_path = NULL;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        int more = i + 1 < argc;
        if (!strcmp(a, "--pty")) use_pty = 1;
        else if (!strcmp(a, "--uart-fd") && more) uart_fd = atoi(argv[++i]);
        else if (!strcmp(a, "--plant-fd") && more) plant_fd = atoi(argv[++i]);
        else if (!strcmp(a, "--ball") && i + 2 < argc) {
            ball_u = atof(argv[++i]);
            ball_v = atof(argv[++i]);
        } else if (!strcmp(a, "--no-ball")) have_ball = 0;
        else if (!strcmp(a, "--seed") && more) seed = strtoull(argv[++i], NULL, 10);
        else if (!strcmp(a, "--noise-lsb") && more) noise = atof(argv[++i]);
        else if (!strcmp(a, "--r-touch") && more) r_touch = atof(argv[++i]);
        else if (!strcmp(a, "--ticks") && more) max_ticks = strtoull(argv[++i], NULL, 10);
        else if (!strcmp(a, "--report") && more) report_path = argv[++i];
        else if (!strcmp(a, "--info")) {
            print_info();
            return 0;
        } else {
            fprintf(stderr, "fw_host: unknown or incomplete option %s\n", a);
            return 2;
        }
    }
    if (use_pty) uart_fd = hostio_open_pty(&slave);
    if (uart_fd < 0) {
        fprintf(stderr, "fw_host: give --pty or --uart-fd N\n");
        return 2;
    }
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    static fw_t fw;
    uart_t uart = {uart_fd, 0, 0, 0};
    fw_init(&fw, &SERVO_TABLE, uart_tx, &uart);
    sim_film_t film;
    sim_film_init(&film, seed);
    film.noise_lsb = noise;
    film.r_touch_ohm = r_touch;
    film.u = ball_u;
    film.v = ball_v;
    film.contact = have_ball;
    plant_link_t plant = {plant_fd, {0}, 0, 0};

    const uint64_t tick_ns = FW_TICK_US * 1000ull;
    uint64_t t0 = hostio_now_ns();
    uint64_t next_tick = t0 + tick_ns, film_done = 0, overruns = 0;
    uint32_t tick = 0;
    int waiting_film = 0;
    film_seq_t seq;
    uint8_t rx[512];
    while (!stop_flag && (!max_ticks || tick < max_ticks)) {
        uint64_t now = hostio_now_ns();
        uint64_t deadline = waiting_film ? film_done : next_tick;
        if (now < deadline) {
            struct pollfd p = {uart_fd, POLLIN, 0};
            struct timespec ts = {(time_t)((deadline - now) / 1000000000ull),
                                  (long)((deadline - now) % 1000000000ull)};
            int r = ppoll(&p, 1, &ts, NULL);
            if (r > 0 && (p.revents & (POLLIN | POLLHUP | POLLERR))) {
                ssize_t n = read(uart_fd, rx, sizeof rx);
                if (n > 0) {
                    uint32_t us = to_us(hostio_now_ns(), t0);
                    uart.bytes_in += (uint64_t)n;
                    for (ssize_t k = 0; k < n; k++) fw_rx_byte(&fw, rx[k], us);
                } else if (n == 0 && !use_pty) {
                    break; /* the harness closed the line */
                } else if (n < 0 && errno != EAGAIN && errno != EINTR && errno != EIO) {
                    break;
                } else if (use_pty && (p.revents & POLLHUP)) {
                    struct timespec nap = {0, 1000000}; /* nobody on the pty: do not spin */
                    nanosleep(&nap, NULL);
                }
            }
            continue;
        }
        if (!waiting_film) {
            uint64_t start = next_tick;
            next_tick += tick_ns;
            if (now > next_tick) { /* a whole period late: count it and start afresh */
                overruns++;
                start = now;
                next_tick = now + tick_ns;
            }
            uint16_t pulses[SERVO_COUNT];
            int on = fw_servo_pulses(&fw, pulses);
            if (!on) memset(pulses, 0, sizeof pulses);
            if (plant_fd >= 0) { /* the ball now, then the pulses for the coming period */
                int contact = film.contact;
                if (plant_receive(&plant, tick == 0, &film.u, &film.v, &contact) < 0) break;
                film.contact = contact;
                if (plant_send(&plant, tick, on, pulses)) break;
            }
            /* the read sequence, with the board's timing */
            film_start(&seq, fw.oversampling);
            uint64_t t = start;
            for (;;) {
                const film_drive_t *d = film_drive(seq.phase);
                if (d->settle) t += fw.settle_us * 1000ull;
                film_next_t nx;
                do {
                    uint16_t adc = sim_film_adc(&film, d->high, d->low, d->sense);
                    nx = film_sample(&seq, adc, to_us(t, t0));
                    t += FW_ADC_SAMPLE_US * 1000ull;
                } while (nx == FILM_NEXT_SAMPLE);
                if (nx == FILM_NEXT_DONE) break;
            }
            film_done = t;
            waiting_film = 1;
        } else {
            fw_tick(&fw, &seq, to_us(now, t0));
            tick++;
            waiting_film = 0;
        }
    }
    if (report_path) {
        FILE *out = fopen(report_path, "w");
        if (out) {
            report(out, &fw, &uart, &film, overruns, plant.stale);
            fclose(out);
        }
    } else {
        printf("REPORT ");
        report(stdout, &fw, &uart, &film, overruns, plant.stale);
        fflush(stdout);
    }
    if (slave >= 0) close(slave);
    return 0;
}
