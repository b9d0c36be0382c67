#include "film.h"

#include "config.h"
#include "fw_port.h"

static const film_drive_t DRIVES[4] = {
    [FILM_X] = {FILM_XP, FILM_XM, FILM_YP, 1},
    [FILM_Y] = {FILM_YP, FILM_YM, FILM_XP, 1},
    [FILM_Z1] = {FILM_YP, FILM_XM, FILM_XP, 1},
    [FILM_Z2] = {FILM_YP, FILM_XM, FILM_YM, 0},
};

void film_start(film_seq_t *s, uint8_t oversampling)
{
    s->phase = FILM_X;
    s->oversampling = oversampling ? oversampling : 1;
    s->count = 0;
    s->sum[0] = s->sum[1] = s->sum[2] = s->sum[3] = 0;
    s->t_first_us = s->t_last_us = 0;
}

const film_drive_t *film_drive(film_phase_t phase)
{
    return phase < FILM_DONE ? &DRIVES[phase] : 0;
}

film_next_t film_sample(film_seq_t *s, uint16_t adc, uint32_t now_us)
{
    if (s->phase >= FILM_DONE) return FILM_NEXT_DONE;
    if (adc > FW_ADC_CODES - 1u) adc = FW_ADC_CODES - 1u;
    if (s->phase == FILM_X && s->count == 0) s->t_first_us = now_us;
    if (s->phase == FILM_Y) s->t_last_us = now_us;
    s->sum[s->phase] += adc;
    if (++s->count < s->oversampling) return FILM_NEXT_SAMPLE;
    s->count = 0;
    s->phase = (film_phase_t)(s->phase + 1);
    return s->phase == FILM_DONE ? FILM_NEXT_DONE : FILM_NEXT_PHASE;
}

/* ceil(2^20 / n) for n = 1 .. 16: x / n = (x * RECIP[n]) >> 20 exactly for every x up to
 * 4 x 1023 n + n / 2, and the product fits 32 bits (tests/test_film.c checks every x). */
static const uint32_t RECIP[FW_OVERSAMPLING_MAX + 1] FW_ROM = {
    0, 1048576, 524288, 349526, 262144, 209716, 174763, 149797, 131072,
    116509, 104858, 95326, 87382, 80660, 74899, 69906, 65536,
};

uint16_t film_div(uint16_t x, uint8_t n)
{
    if (n > FW_OVERSAMPLING_MAX) return (uint16_t)(x / n); /* never configured: kept exact */
    uint32_t product = (uint32_t)x * FW_ROM_U32(&RECIP[n]);
    return (uint16_t)((uint16_t)(product >> 16) >> 4); /* >> 20: the high word, then 4 bits
                                                         (the AVR shifts by one bit a cycle) */
}

/* The average of n codes in quarter codes, rounded (4 x 16 x 1023 fits 16 bits), a
 * resolution of 1/4 code (22 um on y) against the ADC's code of 88 / 107 um. */
static uint16_t average_q2(uint16_t sum, uint8_t n)
{
    return film_div((uint16_t)((uint16_t)(sum << 2) + (uint16_t)(n >> 1)), n);
}

/* Position from an average of codes in quarter codes, a: each code c stands for the middle
 * of its bin, (c + 1/2) / 1024 of the supply, and the supply spans -half .. +half:
 * half * (2 c + 1 - 1024) / 1024 = half * (2 a + 4 - 4096) / 4096, rounded. */
static int16_t position(uint16_t a, int32_t half)
{
    int32_t num = half * ((int32_t)2 * a + 4 - 4 * (int32_t)FW_ADC_CODES);
    /* mag >> 12 from its two words (mag < 2^28): the AVR shifts by one bit a cycle, a
     * 32-bit shift by 12 would take 60 */
    uint32_t mag = (uint32_t)(num >= 0 ? num : -num) + 2048u;
    int16_t counts = (int16_t)(((uint16_t)(mag >> 16) << 4) | ((uint16_t)mag >> 12));
    return num >= 0 ? counts : (int16_t)-counts;
}

void film_convert(const film_seq_t *s, uint16_t threshold, film_reading_t *out)
{
    uint8_t n = s->oversampling;
    /* pressure = 1023 - (Z2 - Z1) on the averages; the sums' form stays in 0 .. 2046 n */
    int32_t p = (int32_t)(FW_ADC_CODES - 1u) * n - ((int32_t)s->sum[FILM_Z2] - s->sum[FILM_Z1]);
    if (p < 0) p = 0;
    p = film_div((uint16_t)((uint16_t)p + (uint16_t)(n >> 1)), n);
    if (p > (int32_t)(FW_ADC_CODES - 1u)) p = FW_ADC_CODES - 1u;
    out->pressure = (uint16_t)p;
    out->contact = out->pressure >= threshold;
    if (out->contact) {
        out->x = position(average_q2(s->sum[FILM_X], n), FW_FILM_HALF_X);
        out->y = position(average_q2(s->sum[FILM_Y], n), FW_FILM_HALF_Y);
    } else {
        out->x = out->y = 0;
    }
    out->timestamp_us = s->t_first_us + (uint32_t)(s->t_last_us - s->t_first_us) / 2u;
}

uint32_t film_sequence_us(uint8_t oversampling, uint16_t settle_us)
{
    return (uint32_t)(3u * (uint32_t)settle_us + 4u * (uint32_t)oversampling * FW_ADC_SAMPLE_US);
}
