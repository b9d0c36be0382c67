/* Board layer for the Arduino Mega 2560 (ATmega2560, 16 MHz): the core of ../../core on the
 * board's peripherals.
 *
 *   USART0 (D0/D1, the USB-serial chip)  500000 baud 8N1 (U2X, UBRR 3: exact), interrupt-
 *                                        driven ring buffers, the core runs in the main loop
 *   Timer1                               the clock: free-running at 2 MHz, 32-bit with its
 *                                        overflow count (nothing ever writes its registers)
 *   Timer5, CTC                          the 5 ms tick (TOP = 9999 at 2 MHz, set once)
 *   Timer2, CTC one-shot                 the film's settle time (8 us steps, up to 2040 us)
 *   Timer3 / Timer4, fast PWM (mode 14)  six servo pulses in hardware, 0.5 us resolution,
 *                                        period ICR = 2 MHz / servo_rate_hz; no interrupt per
 *                                        pulse
 *   ADC (AVcc reference, 250 kHz)        the film's sense pins, one conversion per interrupt
 *   Port F (A0-A3)                       the film's four electrodes
 *   Watchdog, 60 ms                      reset when no tick has been processed for 60 ms
 *
 * Pins (the README's wiring table):
 *   servo 1 D2 (OC3B, PE4)   servo 2 D3 (OC3C, PE5)   servo 3 D5 (OC3A, PE3)
 *   servo 4 D6 (OC4A, PH3)   servo 5 D7 (OC4B, PH4)   servo 6 D8 (OC4C, PH5)
 *   film X+ A0 (PF0, ADC0)   film Y+ A1 (PF1, ADC1)   film X- A2 (PF2)   film Y- A3 (PF3, ADC3)
 *   LED D13 (PB7): on while the servos are enabled
 *
 * Interrupt handlers do integer work only: bytes in and out of the rings, the clock, the
 * film sequencer's bookkeeping (core/film.c). Everything else runs in the main loop, which
 * sleeps (idle mode) whenever it has nothing to do.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <stdint.h>
#include <util/atomic.h>

#include "../../core/config.h"
#include "../../core/fw.h"

#if F_CPU != 16000000UL
#error "the timer and UART settings below assume a 16 MHz clock"
#endif

#define TIMER_COUNTS_PER_US 2u                       /* Timer1/3/4/5 at F_CPU / 8 */
#define TICK_COUNTS (FW_TICK_US * TIMER_COUNTS_PER_US) /* 10000: one 5 ms tick */
#define SETTLE_US_PER_COUNT 8u                       /* Timer2 at F_CPU / 128 */
#define UBRR_VALUE ((F_CPU / (8ul * FW_BAUD)) - 1ul)     /* U2X: 3 */
#if F_CPU / (8ul * (UBRR_VALUE + 1ul)) != FW_BAUD
#error "FW_BAUD is not exact from this clock"
#endif

/* ---- film pins on port F ------------------------------------------------------------------ */
#define PIN_XP _BV(PF0)
#define PIN_YP _BV(PF1)
#define PIN_XM _BV(PF2)
#define PIN_YM _BV(PF3)
#define FILM_MASK (PIN_XP | PIN_YP | PIN_XM | PIN_YM)

static inline uint8_t film_pins(uint8_t bits)
{
    return (uint8_t)(((bits & FILM_XP) ? PIN_XP : 0) | ((bits & FILM_XM) ? PIN_XM : 0) |
                     ((bits & FILM_YP) ? PIN_YP : 0) | ((bits & FILM_YM) ? PIN_YM : 0));
}

static inline uint8_t adc_channel(uint8_t sense)
{
    return sense == FILM_XP ? 0 : sense == FILM_YP ? 1 : 3;
}

/* ---- the clock ----------------------------------------------------------------------------- */
static volatile uint32_t timer1_base_us; /* the clock at the last Timer1 overflow */

ISR(TIMER1_OVF_vect) { timer1_base_us += 32768u; /* 2^16 counts of 0.5 us */ }

/* The interrupt handlers' helpers are inlined into them: a call from a handler makes it save
 * every register a function may clobber, which costs more than the work. */
#define IRQ_INLINE static inline __attribute__((always_inline))

/* Microseconds since boot (wraps after 71.6 minutes), with the interrupts off. */
IRQ_INLINE uint32_t clock_us(void)
{
    uint16_t t = TCNT1;
    uint32_t base = timer1_base_us;
    if ((TIFR1 & _BV(TOV1)) && t < 0x8000u) base += 32768u; /* the overflow is pending */
    return base + (t >> 1);
}

/* The same outside the interrupt handlers. */
static uint32_t now_us(void)
{
    uint32_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = clock_us(); }
    return t;
}

/* ---- what wakes the main loop --------------------------------------------------------------- */
#define EV_RX 0x01u   /* a frame's END arrived, or the receive ring filled another 64 bytes */
#define EV_FILM 0x02u /* a film reading is complete: the tick's work */
static volatile uint8_t events;

#define RX_MESSAGES_PER_TICK 2u     /* messages handled per tick at most (receive()) */
#define RX_BURST_BYTES 32u          /* more received in one tick: a burst, one message */
static volatile uint8_t tick_count; /* Timer5 compare matches, wrapping */
static volatile uint8_t tick_head;  /* rx_head when the tick began */

/* The compiler keeps memory accesses on their side of this (the rings' bytes and indices). */
#define BARRIER() __asm__ __volatile__("" ::: "memory")

/* ---- UART rings ------------------------------------------------------------------------------ */
/* 256 bytes each: the uint8_t indices wrap by themselves. The receive ring holds twelve
 * frames (a burst waits there, receive()). */
#define RX_SIZE 256u
#define TX_SIZE 256u
static uint8_t rx_buf[RX_SIZE];
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t rx_head, rx_tail, tx_head, tx_tail;
static volatile uint16_t rx_overflows, uart_errors;

/* The two UART handlers run once per byte, up to one every 20 us, and are written in
 * assembly: four registers saved instead of the compiler's eleven (r0, r1, RAMPZ and the
 * rest), a third of the cycles. */

/* Every byte into the ring (a frame error or a data overrun counted in uart_errors; a full
 * ring drops the byte and counts it in rx_overflows: the frame fails its CRC, counted there).
 * The main loop is woken only for whole frames (at their END) or when 64 bytes without one
 * piled up, and then takes the waiting bytes in one pass. In C:
 *
 *     uint8_t status = UCSR0A, b = UDR0;
 *     if (status & (_BV(FE0) | _BV(DOR0))) uart_errors++;
 *     uint8_t next = rx_head + 1;
 *     if (next == rx_tail) { rx_overflows++; return; }
 *     rx_buf[rx_head] = b;
 *     rx_head = next;                 (after the byte: the main loop reads head first)
 *     if (b == SLIP_END || !(next & 63)) events |= EV_RX;
 */
ISR(USART0_RX_vect, ISR_NAKED)
{
    __asm__ __volatile__(
        "push r24\n\t"
        "in r24, __SREG__\n\t"
        "push r24\n\t"
        "push r25\n\t"
        "push r30\n\t"
        "push r31\n\t"
        "lds r24, %[ucsra]\n\t"
        "lds r25, %[udr]\n\t"
        "andi r24, %[errors]\n\t"
        "breq 1f\n\t"
        "lds r30, %[uerr]\n\t"
        "lds r31, %[uerr]+1\n\t"
        "adiw r30, 1\n\t"
        "sts %[uerr]+1, r31\n\t"
        "sts %[uerr], r30\n\t"
        "1:\n\t"
        "lds r30, %[head]\n\t"
        "mov r24, r30\n\t"
        "inc r24\n\t"
        "lds r31, %[tail]\n\t"
        "cp r24, r31\n\t"
        "breq 3f\n\t"
        "ldi r31, 0\n\t"
        "subi r30, lo8(-(%[buf]))\n\t"
        "sbci r31, hi8(-(%[buf]))\n\t"
        "st Z, r25\n\t"
        "sts %[head], r24\n\t"
        "cpi r25, %[end]\n\t"
        "breq 2f\n\t"
        "andi r24, 63\n\t"
        "brne 4f\n\t"
        "2:\n\t"
        "lds r24, %[events]\n\t"
        "ori r24, %[ev_rx]\n\t"
        "sts %[events], r24\n\t"
        "4:\n\t"
        "pop r31\n\t"
        "pop r30\n\t"
        "pop r25\n\t"
        "pop r24\n\t"
        "out __SREG__, r24\n\t"
        "pop r24\n\t"
        "reti\n\t"
        "3:\n\t"
        "lds r30, %[ovf]\n\t"
        "lds r31, %[ovf]+1\n\t"
        "adiw r30, 1\n\t"
        "sts %[ovf]+1, r31\n\t"
        "sts %[ovf], r30\n\t"
        "rjmp 4b\n\t"
        :
        : [ucsra] "n"(_SFR_MEM_ADDR(UCSR0A)), [udr] "n"(_SFR_MEM_ADDR(UDR0)),
          [errors] "n"(_BV(FE0) | _BV(DOR0)), [uerr] "i"(&uart_errors), [head] "i"(&rx_head),
          [tail] "i"(&rx_tail), [buf] "i"(rx_buf), [end] "n"(SLIP_END),
          [events] "i"(&events), [ev_rx] "n"(EV_RX), [ovf] "i"(&rx_overflows));
}

/* The next byte out, or the interrupt off when the ring is empty. In C:
 *
 *     if (tx_tail == tx_head) { UCSR0B &= ~_BV(UDRIE0); return; }
 *     UDR0 = tx_buf[tx_tail++];
 */
ISR(USART0_UDRE_vect, ISR_NAKED)
{
    __asm__ __volatile__(
        "push r24\n\t"
        "in r24, __SREG__\n\t"
        "push r24\n\t"
        "push r30\n\t"
        "push r31\n\t"
        "lds r30, %[tail]\n\t"
        "lds r24, %[head]\n\t"
        "cp r30, r24\n\t"
        "breq 1f\n\t"
        "mov r24, r30\n\t"
        "inc r24\n\t"
        "sts %[tail], r24\n\t"
        "ldi r31, 0\n\t"
        "subi r30, lo8(-(%[buf]))\n\t"
        "sbci r31, hi8(-(%[buf]))\n\t"
        "ld r24, Z\n\t"
        "sts %[udr], r24\n\t"
        "2:\n\t"
        "pop r31\n\t"
        "pop r30\n\t"
        "pop r24\n\t"
        "out __SREG__, r24\n\t"
        "pop r24\n\t"
        "reti\n\t"
        "1:\n\t"
        "lds r24, %[ucsrb]\n\t"
        "andi r24, %[not_udrie]\n\t"
        "sts %[ucsrb], r24\n\t"
        "rjmp 2b\n\t"
        :
        : [tail] "i"(&tx_tail), [head] "i"(&tx_head), [buf] "i"(tx_buf),
          [udr] "n"(_SFR_MEM_ADDR(UDR0)), [ucsrb] "n"(_SFR_MEM_ADDR(UCSR0B)),
          [not_udrie] "n"((uint8_t)~_BV(UDRIE0)));
}

/* The core's tx function: a whole frame into the ring, or nothing. */
static uint8_t uart_send(void *ctx, const uint8_t *p, uint8_t n)
{
    (void)ctx;
    uint8_t used = (uint8_t)(tx_head - tx_tail);
    uint8_t room = (uint8_t)(TX_SIZE - 1u - used);
    if (room < n) return 0;
    uint8_t h = tx_head;
    for (uint8_t i = 0; i < n; i++) tx_buf[h++] = p[i];
    tx_head = h;
    UCSR0B |= _BV(UDRIE0);
    return 1;
}

/* ---- the film sequence, driven by Timer1 compare A (tick), compare B (settle), the ADC ----- */
static film_seq_t film_seq;           /* owned by the interrupts while a reading runs */
static film_seq_t film_done;          /* the last completed reading */
static volatile uint8_t film_busy;
static volatile uint16_t film_overruns;
static volatile uint8_t film_oversampling = FW_DEFAULT_OVERSAMPLING;
static volatile uint8_t film_settle_counts =
    (FW_DEFAULT_SETTLE_US + SETTLE_US_PER_COUNT - 1u) / SETTLE_US_PER_COUNT;
static uint32_t sample_time_us;

IRQ_INLINE void film_release(void)
{
    DDRF &= (uint8_t)~FILM_MASK;
    PORTF &= (uint8_t)~FILM_MASK;
}

IRQ_INLINE void adc_start(void)
{
    if (film_needs_time(&film_seq)) sample_time_us = clock_us();
    ADCSRA |= _BV(ADSC);
}

IRQ_INLINE void film_phase_begin(void)
{
    const film_drive_t *d = film_drive(film_seq.phase);
    if (d->settle) {
        film_release(); /* never two drivers on one electrode, even for a cycle */
        PORTF |= film_pins(d->high);
        DDRF |= film_pins((uint8_t)(d->high | d->low));
    }
    ADMUX = (uint8_t)(_BV(REFS0) | adc_channel(d->sense));
    uint8_t settle = film_settle_counts;
    if (d->settle && settle) {
        TCNT2 = 0;
        OCR2A = (uint8_t)(settle - 1u); /* CTC: the match comes settle counts after the start */
        TIFR2 = _BV(OCF2A);
        TCCR2B = _BV(CS22) | _BV(CS20); /* start: F_CPU / 128 */
    } else {
        adc_start();
    }
}

ISR(TIMER5_COMPA_vect)
{
    tick_count++;
    tick_head = rx_head;
    if (rx_head != rx_tail) events |= EV_RX; /* bytes left over from the last tick */
    if (film_busy) {
        film_overruns++;
        return;
    }
    film_busy = 1;
    film_start(&film_seq, film_oversampling);
    film_phase_begin();
}

ISR(TIMER2_COMPA_vect)
{
    TCCR2B = 0; /* one shot */
    adc_start();
}

ISR(ADC_vect)
{
    film_next_t next = film_sample(&film_seq, ADC, sample_time_us);
    if (next == FILM_NEXT_SAMPLE) {
        adc_start();
    } else if (next == FILM_NEXT_PHASE) {
        film_phase_begin();
    } else {
        film_release();
        film_done = film_seq;
        film_busy = 0;
        events |= EV_FILM;
    }
}

/* ---- servos ---------------------------------------------------------------------------------- */
#define COM3 (_BV(COM3A1) | _BV(COM3B1) | _BV(COM3C1))
#define COM4 (_BV(COM4A1) | _BV(COM4B1) | _BV(COM4C1))
static uint16_t servo_rate_applied;
static uint8_t servos_on;

/* Switching a channel off in its own compare interrupt: the pulse of this period has just
 * ended, so no servo ever sees a cut-short pulse (which it would read as another angle). */
#define OFF_ISR(vect, tccr, com, timsk, ocie)                                                   \
    ISR(vect)                                                                                   \
    {                                                                                           \
        tccr &= (uint8_t)~_BV(com);                                                             \
        timsk &= (uint8_t)~_BV(ocie);                                                           \
    }
OFF_ISR(TIMER3_COMPA_vect, TCCR3A, COM3A1, TIMSK3, OCIE3A)
OFF_ISR(TIMER3_COMPB_vect, TCCR3A, COM3B1, TIMSK3, OCIE3B)
OFF_ISR(TIMER3_COMPC_vect, TCCR3A, COM3C1, TIMSK3, OCIE3C)
OFF_ISR(TIMER4_COMPA_vect, TCCR4A, COM4A1, TIMSK4, OCIE4A)
OFF_ISR(TIMER4_COMPB_vect, TCCR4A, COM4B1, TIMSK4, OCIE4B)
OFF_ISR(TIMER4_COMPC_vect, TCCR4A, COM4C1, TIMSK4, OCIE4C)

static void servo_timers_init(void)
{
    DDRE |= _BV(PE3) | _BV(PE4) | _BV(PE5);
    DDRH |= _BV(PH3) | _BV(PH4) | _BV(PH5);
    PORTE &= (uint8_t)~(_BV(PE3) | _BV(PE4) | _BV(PE5)); /* low while disconnected */
    PORTH &= (uint8_t)~(_BV(PH3) | _BV(PH4) | _BV(PH5));
    TCCR3A = _BV(WGM31); /* fast PWM, TOP = ICR (mode 14), outputs disconnected */
    TCCR3B = _BV(WGM33) | _BV(WGM32) | _BV(CS31);
    TCCR4A = _BV(WGM41);
    TCCR4B = _BV(WGM43) | _BV(WGM42) | _BV(CS41);
}

static void servo_apply(const fw_t *f)
{
    uint16_t p[SERVO_COUNT];
    uint8_t on = fw_servo_pulses(f, p);
    if (f->servo_rate_hz != servo_rate_applied) {
        uint16_t top = (uint16_t)(F_CPU / 8ul / f->servo_rate_hz - 1ul);
        ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
        {
            ICR3 = top;
            ICR4 = top;
            TCNT3 = 0; /* both periods restart together, never past the new TOP */
            TCNT4 = 0;
        }
        servo_rate_applied = f->servo_rate_hz;
    }
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        /* fast PWM holds the pin high for OCR + 1 counts */
        OCR3B = p[0] - 1u;
        OCR3C = p[1] - 1u;
        OCR3A = p[2] - 1u;
        OCR4A = p[3] - 1u;
        OCR4B = p[4] - 1u;
        OCR4C = p[5] - 1u;
        if (on && !servos_on) {
            TIMSK3 &= (uint8_t)~(_BV(OCIE3A) | _BV(OCIE3B) | _BV(OCIE3C));
            TIMSK4 &= (uint8_t)~(_BV(OCIE4A) | _BV(OCIE4B) | _BV(OCIE4C));
            TCCR3A |= COM3; /* the pins go high at the next period's start */
            TCCR4A |= COM4;
            PORTB |= _BV(PB7);
        } else if (!on && servos_on) {
            TIFR3 = _BV(OCF3A) | _BV(OCF3B) | _BV(OCF3C);
            TIFR4 = _BV(OCF4A) | _BV(OCF4B) | _BV(OCF4C);
            TIMSK3 |= _BV(OCIE3A) | _BV(OCIE3B) | _BV(OCIE3C);
            TIMSK4 |= _BV(OCIE4A) | _BV(OCIE4B) | _BV(OCIE4C);
            PORTB &= (uint8_t)~_BV(PB7);
        }
    }
    servos_on = on;
}

/* ---- boot ------------------------------------------------------------------------------------ */
/* Before main: a watchdog reset leaves the watchdog running at its shortest period; stop it
 * before the C runtime spends that time clearing memory. */
uint8_t reset_cause __attribute__((section(".noinit")));
void early_init(void) __attribute__((naked, used, section(".init3")));
void early_init(void)
{
    reset_cause = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

static fw_t fw;

static void settings_apply(const fw_t *f)
{
    film_oversampling = f->oversampling;
    /* section 10 allows up to 2000 us: 250 counts of 8 us */
    film_settle_counts = (uint8_t)((f->settle_us + SETTLE_US_PER_COUNT - 1u) / SETTLE_US_PER_COUNT);
}

/* The bytes waiting in the receive ring, in runs up to its wrap; one clock reading for them
 * all: they arrived since the last wake-up. At most RX_MESSAGES_PER_TICK messages are
 * handled per 5 ms tick, one once more than RX_BURST_BYTES arrived in it: the rest of a
 * burst (a PC, or a USB link, that fell behind delivers several setpoints at once) waits in
 * the ring for the next ticks, whose interrupt wakes the loop for it. Every message still
 * reaches the core, in order; the bound keeps each tick's work within its budget. */
static void receive(void)
{
    static uint8_t done, done_tick; /* messages handled in the tick done_tick */
    uint8_t t, head, tail, since;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        t = tick_count;
        head = rx_head;
        since = (uint8_t)(head - tick_head); /* bytes received in this tick so far */
    }
    tail = rx_tail;
    BARRIER(); /* the bytes up to head are in the ring */
    if (t != done_tick) {
        done_tick = t;
        done = 0;
    }
    /* a tick that receives a burst spends its time on the bytes' interrupts: one message */
    uint8_t limit = since > RX_BURST_BYTES ? 1u : RX_MESSAGES_PER_TICK;
    if (head == tail || done >= limit) return;
    uint32_t arrival = now_us();
    uint8_t configured = 0;
    while (tail != head && done < limit) {
        uint16_t run = head > tail ? (uint16_t)(head - tail) : (uint16_t)(RX_SIZE - tail);
        uint8_t handled;
        uint16_t used = fw_rx_block(&fw, rx_buf + tail, run, arrival, &handled);
        tail = (uint8_t)(tail + used);
        if (handled) done++;
        if (handled == MSG_CONFIGURATION) configured = 1;
    }
    BARRIER(); /* done with the bytes before giving their room back */
    rx_tail = tail;
    if (configured) {
        settings_apply(&fw); /* settings and the servos' on/off: at once */
        servo_apply(&fw);
    } /* a setpoint's angles reach the pins at the next tick, through the slew */
}

int main(void)
{
    DDRB |= _BV(PB7);
    film_release();
    DIDR0 = _BV(ADC0D) | _BV(ADC1D) | _BV(ADC2D) | _BV(ADC3D);
    ADCSRA = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1); /* 16 MHz / 64 = 250 kHz */

    UBRR0 = UBRR_VALUE;
    UCSR0A = _BV(U2X0);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);

    TCCR1A = 0;
    TCCR1B = _BV(CS11); /* normal mode, 2 MHz: the clock */
    TIMSK1 = _BV(TOIE1);
    TCCR2A = _BV(WGM21); /* CTC, stopped until a settle time starts it */
    TCCR2B = 0;
    TIMSK2 = _BV(OCIE2A);
    OCR5A = TICK_COUNTS - 1u; /* CTC at 2 MHz: a match every 5 ms */
    TCCR5A = 0;
    TCCR5B = _BV(WGM52) | _BV(CS51);
    TIMSK5 = _BV(OCIE5A);

    servo_timers_init();
    fw_init(&fw, &SERVO_TABLE, uart_send, 0);
    servo_apply(&fw);
    settings_apply(&fw);
    wdt_enable(WDTO_60MS);
    set_sleep_mode(SLEEP_MODE_IDLE);
    sleep_enable(); /* only the loop below sleeps */
    sei();

    for (;;) {
        /* sleep until an event: every interrupt wakes the CPU, most of them (a byte in or
         * out, a film sample) only to sleep again here (avr-libc's idiom: the instruction
         * after sei runs before any interrupt, so an event between the test and the sleep
         * is never lost) */
        cli();
        uint8_t ev = events;
        if (!ev) {
            sei();
            sleep_cpu();
            /* simavr takes an interrupt pending at the sleep one instruction later than the
             * chip: without this the cli above would keep it pending */
            __asm__ __volatile__("nop");
            continue;
        }
        events = 0;
        sei();
        if (ev & EV_RX) receive();
        if (ev & EV_FILM) {
            film_seq_t reading;
            ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { reading = film_done; }
            fw_tick(&fw, &reading, now_us());
            servo_apply(&fw);
            wdt_reset(); /* only a tick that ran feeds the watchdog */
        }
    }
}
