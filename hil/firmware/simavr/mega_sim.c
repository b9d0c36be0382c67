/* The board image (build/mega2560/firmware.elf) on a simulated ATmega2560 (simavr), wired
 * like the real board: USART0 on a pty or a harness's socket, the film's four pins on a
 * simulated resistive film fed into the ADC, the six servo pulses measured from the timers'
 * output-compare pins, and the same plant channel as fw_host (host/hostio.h), so the same
 * harness can run the real binary.
 *
 *   mega_sim FIRMWARE.elf  --pty | --uart-fd N   [--plant-fd N | --ball U V | --no-ball]
 *            [--seed S] [--duration-ms T] [--stall-after-ms T] [--report FILE]
 *            [--tick-log FILE]    one line per tick: busy cycles, bytes in, bytes out
 *            [--profile FILE]     per instruction address: the awake cycles spent there
 *                                 ("byte-address cycles" lines; avr-addr2line names them)
 *
 * It measures the firmware's work: per 5 ms window of simulated time and per tick, the
 * cycles the CPU was awake (not in the idle sleep it enters whenever the main loop has
 * nothing to do), interrupts included; the deepest stack (the RAM above the static data is
 * painted before boot and scanned at the end); watchdog resets (MCUSR's WDRF at boot).
 * --stall-after-ms T stops Timer5, the tick source, through its register (a hung peripheral
 * or a runaway write) T ms of simulated time after the servos were first switched on: no
 * tick runs, the main loop stops feeding the watchdog, and the chip must reset itself.
 *
 * Simulated time follows the wall clock while the firmware sleeps (sleep_hook), so the line
 * runs at the firmware's real rate; byte timing on USART0 follows the baud register (simavr
 * counts 11 bits per byte: 22 us at 500000 baud instead of 20).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_extint.h"
#include "avr_ioport.h"
#include "avr_timer.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"

#include "../host/hostio.h"
#include "../host/sim_film.h"

#define F_CPU 16000000u
#define WINDOW_CYCLES 80000u  /* 5 ms */
#define SERVICE_CYCLES 1600u  /* the pty is serviced every 100 us */
#define ADDR_MCUSR 0x54       /* ATmega2560 data addresses (datasheet, register summary) */
#define ADDR_TCCR5B 0x121
#define WDRF_BIT 0x08
#define VECTOR_TICK 47 /* TIMER5_COMPA: the firmware's tick */
#define RAM_START 0x200
#define RAM_END 0x21FF
#define PAINT 0xA5

static volatile sig_atomic_t stop_flag;
static void on_signal(int sig) { (void)sig; stop_flag = 1; }

static avr_t *avr;
static uint64_t tick_bytes_in, tick_bytes_out; /* bytes into / out of the UART this tick */

/* ---- the line ------------------------------------------------------------------------------- */
static int uart_fd = -1, uart_is_pty;
static uint8_t in_buf[8192], out_buf[8192];
static size_t in_len, in_pos, out_len;
static int xon;
static uint64_t bytes_in, bytes_out, bytes_dropped;
static avr_irq_t *uart_input;

static void uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    tick_bytes_out++;
    if (out_len < sizeof out_buf)
        out_buf[out_len++] = (uint8_t)value;
    else
        bytes_dropped++;
}

static void uart_xon(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (value) xon = 1;
}

static void uart_xoff(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (value) xon = 0;
}

static int line_gone;

static avr_cycle_count_t service(struct avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)a;
    (void)param;
    if (out_len) {
        bytes_dropped += hostio_write_or_drop(uart_fd, out_buf, out_len);
        bytes_out += out_len;
        out_len = 0;
    }
    if (in_pos == in_len) {
        in_pos = in_len = 0;
        ssize_t n = read(uart_fd, in_buf, sizeof in_buf);
        if (n > 0) {
            in_len = (size_t)n;
            bytes_in += (uint64_t)n;
        } else if (n == 0 && !uart_is_pty) {
            line_gone = 1;
        }
    }
    while (xon && in_pos < in_len) {
        avr_raise_irq(uart_input, in_buf[in_pos++]);
        tick_bytes_in++;
    }
    return when + SERVICE_CYCLES;
}

/* ---- the film ------------------------------------------------------------------------------- */
static sim_film_t film;
static avr_irq_t *adc_in[16];
static uint64_t adc_conversions;

static uint8_t film_bits(uint8_t port_bits)
{
    /* PF0 X+, PF1 Y+, PF2 X-, PF3 Y- (the board's wiring) -> core/film.h's bits */
    return (uint8_t)(((port_bits & 1) ? 0x01 : 0) | ((port_bits & 2) ? 0x04 : 0) |
                     ((port_bits & 4) ? 0x02 : 0) | ((port_bits & 8) ? 0x08 : 0));
}

static void adc_trigger(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    union {
        avr_adc_mux_t mux;
        uint32_t v;
    } e = {.v = value};
    if (e.mux.kind != ADC_MUX_SINGLE || e.mux.src > 3) return;
    avr_ioport_state_t st;
    if (avr_ioctl(avr, AVR_IOCTL_IOPORT_GETSTATE('F'), &st)) return;
    uint8_t high = film_bits((uint8_t)(st.ddr & st.port)), low = film_bits((uint8_t)(st.ddr & ~st.port));
    uint8_t pin = film_bits((uint8_t)(1u << e.mux.src));
    uint16_t code = sim_film_adc(&film, high, low, pin);
    /* simavr turns millivolts into codes as mV * 1023 / 5000: the smallest mV for `code` */
    uint32_t mv = (uint32_t)((code * 5000u + 1022u) / 1023u);
    adc_conversions++;
    avr_raise_irq(adc_in[e.mux.src], mv);
}

/* ---- the servo pulses ----------------------------------------------------------------------- */
typedef struct {
    avr_cycle_count_t rise, last_edge;
    uint32_t width, period;
    uint64_t pulses;
} channel_t;
static channel_t ch[6];

static void pwm_edge(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    channel_t *c = param;
    if (value & 1) {
        if (c->rise) c->period = (uint32_t)(avr->cycle - c->rise);
        c->rise = avr->cycle;
    } else if (c->rise) {
        c->width = (uint32_t)(avr->cycle - c->rise);
        c->pulses++;
    }
    c->last_edge = avr->cycle;
}

static int pulses_on(void)
{
    for (int i = 0; i < 6; i++)
        if (!ch[i].pulses || avr->cycle - ch[i].last_edge > 2u * 20u * 16000u) return 0;
    return 1;
}

/* ---- CPU accounting ------------------------------------------------------------------------- */
static avr_cycle_count_t slept, window_start, slept_at_window;
static uint64_t windows, busy_sum, busy_max, busy_hist[101];

/* While the firmware sleeps, simulated time follows the wall clock: a few milliseconds of
 * lag (a sleep that overshot) are caught up; a longer one (the harness was descheduled) is
 * given up: catching it up would run the simulated clock fast, and the firmware would see a
 * quiet line that was never quiet (its watchdog would fire on the host's hiccup). */
static uint64_t wall_base_ns;
static uint64_t given_up_ns;

static void sleep_hook(avr_t *a, avr_cycle_count_t how_long)
{
    slept += how_long + 1; /* the core adds 1 + how_long to the cycle count */
    uint64_t due = wall_base_ns + (a->cycle + how_long) * 1000000000ull / F_CPU;
    uint64_t now = hostio_now_ns();
    if (now > due + 20000000ull) {
        given_up_ns += now - due;
        wall_base_ns += now - due;
    } else if (due > now + 1000000ull) { /* run up to 1 ms ahead, then sleep: short sleeps
                                             overshoot on a busy host */
        struct timespec ts = {(time_t)((due - now) / 1000000000ull),
                              (long)((due - now) % 1000000000ull)};
        nanosleep(&ts, NULL);
    }
}

/* ---- the firmware's ticks: the work from one Timer5 compare A (the tick interrupt's flag)
 * to the next, interrupts included ---------------------------------------------------------- */
static avr_cycle_count_t tick_start, slept_at_tick;
static uint64_t ticks_seen, tick_busy_sum, tick_busy_max, tick_hist[101];
static FILE *tick_log;

/* The profile: awake cycles per flash word address (sleep excluded), a flat histogram. */
#define FLASH_WORDS (256u * 1024u / 2u)
static uint64_t *profile;

static void profile_write(const char *path)
{
    FILE *f = fopen(path, "w");
    if (!f) return;
    for (uint32_t w = 0; w < FLASH_WORDS; w++)
        if (profile[w]) fprintf(f, "0x%05x %" PRIu64 "\n", (unsigned)(2u * w), profile[w]);
    fclose(f);
}

static void tick_flag(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (!value) return;
    if (tick_start) {
        uint64_t busy = (avr->cycle - tick_start) - (slept - slept_at_tick);
        if (tick_log)
            fprintf(tick_log, "%" PRIu64 " %" PRIu64 " %" PRIu64 "\n", busy, tick_bytes_in,
                    tick_bytes_out);
        if (ticks_seen > 2) { /* the first ticks hold the boot and the C runtime */
            tick_busy_sum += busy;
            if (busy > tick_busy_max) tick_busy_max = busy;
            uint64_t pct = busy * 100u / WINDOW_CYCLES;
            tick_hist[pct > 100 ? 100 : pct]++;
        }
        ticks_seen++;
    }
    tick_start = avr->cycle;
    slept_at_tick = slept;
    tick_bytes_in = tick_bytes_out = 0;
}


/* ---- the 5 ms window: accounting and the plant -------------------------------------------- */
static plant_link_t plant = {-1, {0}, 0, 0};
static uint32_t plant_ticks;
static int plant_failed;
static uint64_t stall_after_cycles, servos_on_since, duration_cycles;
static int stalled;

static avr_cycle_count_t window(struct avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)param;
    uint64_t busy = (a->cycle - window_start) - (slept - slept_at_window);
    if (windows) { /* the first window holds the C runtime's start-up */
        busy_sum += busy;
        if (busy > busy_max) busy_max = busy;
        uint64_t pct = busy * 100u / WINDOW_CYCLES;
        busy_hist[pct > 100 ? 100 : pct]++;
    }
    windows++;
    window_start = a->cycle;
    slept_at_window = slept;
    if (plant.fd >= 0 && !plant_failed) {
        uint16_t p[6] = {0};
        int on = pulses_on();
        for (int i = 0; i < 6 && on; i++) p[i] = (uint16_t)((ch[i].width + 4u) / 8u); /* 0.5 us */
        int contact = film.contact; /* the ball now, then the pulses for the coming period */
        if (plant_receive(&plant, plant_ticks == 0, &film.u, &film.v, &contact) < 0 ||
            plant_send(&plant, plant_ticks, on, p))
            plant_failed = 1;
        film.contact = contact;
        plant_ticks++;
    }
    if (!servos_on_since && pulses_on()) servos_on_since = a->cycle;
    if (stall_after_cycles && servos_on_since && !stalled &&
        a->cycle >= servos_on_since + stall_after_cycles) {
        stalled = 1;
        a->io[AVR_DATA_TO_IO(ADDR_TCCR5B)].w.c(a, ADDR_TCCR5B, 0,
                                             a->io[AVR_DATA_TO_IO(ADDR_TCCR5B)].w.param);
    }
    return when + WINDOW_CYCLES;
}

/* ---- resets --------------------------------------------------------------------------------- */
static unsigned boots, wdt_resets;

static void mcusr_write(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
    (void)param;
    if (v == 0) { /* the firmware's boot code reads the reset cause and clears it */
        boots++;
        if (a->data[addr] & WDRF_BIT) wdt_resets++;
        /* A reset tri-states the servo pins: the pulse record starts again with each boot,
         * so that "pulses on" never counts the pulses of the run before the reset (the
         * 40 ms look-back of pulses_on() would otherwise still see them just after it). */
        memset(ch, 0, sizeof ch);
    }
    avr_core_watch_write(a, addr, v);
}

static void start_timers(void)
{
    /* The servo pins PE4 and PE5 are also INT4 and INT5. With their interrupts disabled (the
     * firmware never enables them) the chip ignores their level; simavr's model of the
     * level-triggered mode polls a low pin every cycle regardless, which costs the host, not
     * the simulated CPU. Its edge-like mode is what the chip does with EIMSK = 0. */
    for (uint8_t k = 0; k < 8; k++) avr_extint_set_strict_lvl_trig(avr, k, 0);
    avr_cycle_timer_register(avr, SERVICE_CYCLES, service, NULL);
    window_start = avr->cycle;
    slept_at_window = slept;
    avr_cycle_timer_register(avr, WINDOW_CYCLES, window, NULL);
}

static uint64_t p99_percent(const uint64_t hist[101], uint64_t n)
{
    uint64_t seen = 0;
    for (int k = 0; k <= 100; k++) {
        seen += hist[k];
        if (seen * 100 >= 99 * n) return (uint64_t)k;
    }
    return 100;
}

static void report(FILE *out)
{
    uint64_t nw = windows > 1 ? windows - 1 : 1;
    uint64_t nt = ticks_seen > 3 ? ticks_seen - 3 : 1;
    unsigned stack = 0;
    for (int addr = RAM_START; addr <= RAM_END - 16; addr++) {
        int painted = 1;
        for (int k = 0; k < 16; k++) painted &= avr->data[addr + k] == PAINT;
        if (painted) {
            int top = addr; /* the lowest unpainted byte above the last painted run */
            while (top <= RAM_END && avr->data[top] == PAINT) top++;
            stack = (unsigned)(RAM_END - top + 1);
        }
    }
    fprintf(out,
            "{\"cycles\": %" PRIu64 ", \"f_cpu\": %u, "
            "\"tick\": {\"count\": %" PRIu64 ", \"busy_mean_cycles\": %.1f, "
            "\"busy_max_cycles\": %" PRIu64 ", \"busy_p99_percent\": %" PRIu64 "}, "
            "\"window\": {\"count\": %" PRIu64 ", \"cycles\": %u, \"busy_mean_cycles\": %.1f, "
            "\"busy_max_cycles\": %" PRIu64 ", \"busy_p99_percent\": %" PRIu64 "}, "
            "\"stack_bytes\": %u, \"boots\": %u, \"wdt_resets\": %u, "
            "\"bytes_in\": %" PRIu64 ", \"bytes_out\": %" PRIu64 ", \"bytes_dropped\": %" PRIu64
            ", \"adc_conversions\": %" PRIu64 ", \"film_violations\": %u, \"plant_ticks\": %u, "
            "\"stalled\": %d, \"pulses_on\": %d, \"plant_stale\": %u, "
            "\"wall_time_given_up_ms\": %.1f, "
            "\"pulses\": [",
            (uint64_t)avr->cycle, F_CPU, ticks_seen > 3 ? ticks_seen - 3 : 0,
            (double)tick_busy_sum / (double)nt, tick_busy_max, p99_percent(tick_hist, nt),
            windows, WINDOW_CYCLES, (double)busy_sum / (double)nw, busy_max,
            p99_percent(busy_hist, nw), stack, boots, wdt_resets, bytes_in, bytes_out,
            bytes_dropped, adc_conversions, film.violations, plant_ticks, stalled, pulses_on(),
            plant.stale,
            (double)given_up_ns * 1e-6);
    for (int i = 0; i < 6; i++)
        fprintf(out, "%s{\"width_us\": %.3f, \"period_us\": %.3f, \"count\": %" PRIu64 "}",
                i ? ", " : "", ch[i].width / 16.0, ch[i].period / 16.0, ch[i].pulses);
    fprintf(out, "]}\n");
}

int main(int argc, char **argv)
{
    const char *elf = NULL, *report_path = NULL, *profile_path = NULL;
    int slave = -1, use_pty = 0, plant_fd = -1;
    double stall_ms = 0, duration_ms = 0;
    unsigned long long seed = 1;
    sim_film_init(&film, 1);
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        int more = i + 1 < argc;
        if (!strcmp(a, "--pty")) use_pty = 1;
        else if (!strcmp(a, "--uart-fd") && more) uart_fd = atoi(argv[++i]);
        else if (!strcmp(a, "--plant-fd") && more) plant_fd = atoi(argv[++i]);
        else if (!strcmp(a, "--ball") && i + 2 < argc) {
            film.u = atof(argv[++i]);
            film.v = atof(argv[++i]);
        } else if (!strcmp(a, "--no-ball")) film.contact = 0;
        else if (!strcmp(a, "--seed") && more) seed = strtoull(argv[++i], NULL, 10);
        else if (!strcmp(a, "--stall-after-ms") && more) stall_ms = atof(argv[++i]);
        else if (!strcmp(a, "--duration-ms") && more) duration_ms = atof(argv[++i]);
        else if (!strcmp(a, "--report") && more) report_path = argv[++i];
        else if (!strcmp(a, "--tick-log") && more) tick_log = fopen(argv[++i], "w");
        else if (!strcmp(a, "--profile") && more) profile_path = argv[++i];
        else if (a[0] != '-' && !elf) elf = a;
        else {
            fprintf(stderr, "mega_sim: unknown or incomplete option %s\n", a);
            return 2;
        }
    }
    double u = film.u, v = film.v;
    int contact = film.contact;
    sim_film_init(&film, seed);
    film.u = u;
    film.v = v;
    film.contact = contact;
    if (!elf) {
        fprintf(stderr, "mega_sim: give the firmware's ELF file\n");
        return 2;
    }
    if (use_pty) {
        uart_fd = hostio_open_pty(&slave);
        uart_is_pty = 1;
    }
    if (uart_fd < 0) {
        fprintf(stderr, "mega_sim: give --pty or --uart-fd N\n");
        return 2;
    }
    fcntl(uart_fd, F_SETFL, fcntl(uart_fd, F_GETFL) | O_NONBLOCK);
    plant.fd = plant_fd;
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw)) {
        fprintf(stderr, "mega_sim: cannot read %s\n", elf);
        return 1;
    }
    avr = avr_make_mcu_by_name("atmega2560");
    if (!avr) return 1;
    avr_init(avr);
    avr->log = LOG_ERROR;
    avr_load_firmware(avr, &fw);
    avr->frequency = F_CPU;
    avr->vcc = avr->avcc = avr->aref = 5000;
    for (int addr = RAM_START; addr <= RAM_END; addr++) avr->data[addr] = PAINT;

    uint32_t flags = 0; /* no console echo, no poll sleep: this is a binary line */
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_input = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            uart_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            uart_xoff, NULL);
    for (int k = 0; k < 16; k++) adc_in[k] = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, k);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_OUT_TRIGGER),
                            adc_trigger, NULL);
    /* servo 1..6: OC3B, OC3C, OC3A, OC4A, OC4B, OC4C */
    const char timer[6] = {'3', '3', '3', '4', '4', '4'};
    const int comp[6] = {1, 2, 0, 0, 1, 2};
    for (int i = 0; i < 6; i++)
        avr_irq_register_notify(
            avr_io_getirq(avr, AVR_IOCTL_TIMER_GETIRQ(timer[i]), TIMER_IRQ_OUT_COMP + comp[i]),
            pwm_edge, &ch[i]);
    avr_register_io_write(avr, ADDR_MCUSR, mcusr_write, NULL);
    avr_irq_register_notify(avr_get_interrupt_irq(avr, VECTOR_TICK) + AVR_INT_IRQ_PENDING,
                            tick_flag, NULL);
    avr->sleep = sleep_hook;
    wall_base_ns = hostio_now_ns();
    start_timers();
    stall_after_cycles = (uint64_t)(stall_ms * 16000.0);
    duration_cycles = (uint64_t)(duration_ms * 16000.0);

    if (profile_path) profile = calloc(FLASH_WORDS, sizeof *profile);
    int state = cpu_Running;
    for (uint64_t k = 0; !stop_flag && !line_gone; k++) {
        if (profile) {
            uint32_t pc = avr->pc;
            avr_cycle_count_t c0 = avr->cycle, s0 = slept;
            state = avr_run(avr);
            if (pc / 2u < FLASH_WORDS) profile[pc / 2u] += (avr->cycle - c0) - (slept - s0);
        } else {
            state = avr_run(avr);
        }
        if (state == cpu_Done || state == cpu_Crashed) break;
        if ((k & 1023u) == 0) {
            if (!avr_cycle_timer_status(avr, window, NULL)) start_timers(); /* after a reset */
            if (duration_cycles && avr->cycle >= duration_cycles) break;
        }
    }
    if (state == cpu_Crashed) fprintf(stderr, "mega_sim: the simulated CPU crashed\n");
    FILE *out = report_path ? fopen(report_path, "w") : stdout;
    if (out) {
        if (!report_path) printf("REPORT ");
        report(out);
        if (report_path) fclose(out);
        else fflush(stdout);
    }
    if (tick_log) fclose(tick_log);
    if (profile) profile_write(profile_path);
    if (slave >= 0) close(slave);
    return state == cpu_Crashed ? 1 : 0;
}
