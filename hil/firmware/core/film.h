/* The 4-wire resistive touch film: the read sequence and the conversion to wire units.
 *
 * Electrodes: X+ and X- at the +x and -x edges of the X layer, Y+ and Y- at the +y and -y
 * edges of the Y layer. One reading is four phases:
 *   X:  X+ high, X- low; settle; sample Y+ (the X layer's voltage where the ball presses).
 *   Y:  Y+ high, Y- low; settle; sample X+.
 *   Z1: Y+ high, X- low; settle; sample X+ (the X layer at the contact).
 *   Z2: same drive;              sample Y- (the Y layer at the contact).
 * Each sample phase takes `oversampling` ADC samples and sums them. The pressure is
 * 1023 - (Z2 - Z1) averaged (Z2 - Z1 is the drop across the contact: 0 when pressed hard,
 * the whole supply when nothing touches, so the pressure reads 0 with no contact); contact
 * is pressure >= film_contact_threshold. Positions map linearly onto the nominal film size.
 *
 * The sequencer is a pure state machine: the board applies film_drive() to its four pins,
 * waits the settle time when film_sample() says so, converts the phase's ADC pin and feeds
 * the result back (from the ADC interrupt on the board: integers only).
 */
#ifndef FW_FILM_H
#define FW_FILM_H

#include <stdint.h>

/* Pin bits. */
#define FILM_XP 0x01u
#define FILM_XM 0x02u
#define FILM_YP 0x04u
#define FILM_YM 0x08u

typedef enum { FILM_X = 0, FILM_Y, FILM_Z1, FILM_Z2, FILM_DONE } film_phase_t;

typedef struct {
    uint8_t high;    /* pins driven to the supply */
    uint8_t low;     /* pins driven to ground */
    uint8_t sense;   /* the one pin sampled (an ADC input, not driven, no pull-up) */
    uint8_t settle;  /* the drive changed: wait film_settle_us before the first sample */
} film_drive_t;

/* What film_sample() asks of the board next. */
typedef enum {
    FILM_NEXT_SAMPLE = 0, /* sample the same pin again */
    FILM_NEXT_PHASE,      /* apply the new phase's drive (settle if it says so), then sample */
    FILM_NEXT_DONE,       /* the reading is complete */
} film_next_t;

typedef struct {
    film_phase_t phase;
    uint8_t oversampling;
    uint8_t count;       /* samples of this phase so far */
    uint16_t sum[4];     /* per phase: sum of its samples (16 x 1023 fits) */
    uint32_t t_first_us; /* time of the first X sample */
    uint32_t t_last_us;  /* time of the last Y sample */
} film_seq_t;

typedef struct {
    int16_t x, y;       /* [10 um counts], 0 without contact */
    uint16_t pressure;  /* 0 .. 1023 */
    uint8_t contact;
    uint32_t timestamp_us; /* when the position was sampled: midway between first X and last Y */
} film_reading_t;

void film_start(film_seq_t *s, uint8_t oversampling);
const film_drive_t *film_drive(film_phase_t phase);
/* Whether the next sample's time is used (the first X and the Y samples): a board may skip
 * reading its clock for the others. */
static inline uint8_t film_needs_time(const film_seq_t *s)
{
    return (uint8_t)((s->phase == FILM_X && s->count == 0) || s->phase == FILM_Y);
}
/* One ADC sample (0 .. 1023) of the current phase's sense pin, taken at now_us. */
film_next_t film_sample(film_seq_t *s, uint16_t adc, uint32_t now_us);
/* x / n, rounded down, for n >= 1 and x up to 4 x 1023 n + n / 2 (a sum of n codes in
 * quarter codes, rounding included); for the configurable n (1 .. 16) by a multiplication:
 * the AVR has no divider. */
uint16_t film_div(uint16_t x, uint8_t n);
/* The reading of a completed sequence. */
void film_convert(const film_seq_t *s, uint16_t threshold, film_reading_t *out);
/* Duration of the read sequence on the board [us] (section 10's "fits in the period"). */
uint32_t film_sequence_us(uint8_t oversampling, uint16_t settle_us);

#endif
