/* The touch film: the drive patterns of the read sequence, and readings against the
 * simulated resistive film (host/sim_film.c: a resistor network and the AVR's ADC). */
#include <math.h>

#include "helpers.h"

static void drives_never_short_and_never_drive_the_sensed_pin(void **state)
{
    (void)state;
    for (int p = FILM_X; p < FILM_DONE; p++) {
        const film_drive_t *d = film_drive((film_phase_t)p);
        assert_non_null(d);
        assert_int_equal(d->high & d->low, 0);
        assert_int_equal(d->sense & (d->high | d->low), 0);
        assert_int_not_equal(d->high, 0);
        assert_int_not_equal(d->low, 0);
    }
    /* X drives the X layer end to end and senses the Y layer, Y the other way round */
    assert_int_equal(film_drive(FILM_X)->high | film_drive(FILM_X)->low, FILM_XP | FILM_XM);
    assert_int_equal(film_drive(FILM_X)->sense & (FILM_YP | FILM_YM), film_drive(FILM_X)->sense);
    assert_int_equal(film_drive(FILM_Y)->high | film_drive(FILM_Y)->low, FILM_YP | FILM_YM);
    assert_int_equal(film_drive(FILM_Y)->sense & (FILM_XP | FILM_XM), film_drive(FILM_Y)->sense);
    /* Z2 keeps Z1's drive: no settling between them */
    assert_int_equal(film_drive(FILM_Z2)->settle, 0);
    assert_int_equal(film_drive(FILM_Z2)->high, film_drive(FILM_Z1)->high);
    assert_null(film_drive(FILM_DONE));
}

/* Run one reading on the simulated film; returns the number of samples taken. */
static int read_film(sim_film_t *f, uint8_t n, uint16_t threshold, film_reading_t *r)
{
    film_seq_t s;
    film_start(&s, n);
    uint32_t t = 1000;
    int samples = 0;
    for (;;) {
        const film_drive_t *d = film_drive(s.phase);
        if (d->settle) t += 200;
        film_next_t next;
        do {
            uint16_t adc = sim_film_adc(f, d->high, d->low, d->sense);
            next = film_sample(&s, adc, t);
            t += FW_ADC_SAMPLE_US;
            samples++;
        } while (next == FILM_NEXT_SAMPLE);
        if (next == FILM_NEXT_DONE) break;
    }
    film_convert(&s, threshold, r);
    return samples;
}

static void positions_across_the_film_within_a_count_or_two(void **state)
{
    (void)state;
    sim_film_t f;
    sim_film_init(&f, 7);
    for (double u = 0.1; u < 0.95; u += 0.1) {
        for (double v = 0.1; v < 0.95; v += 0.1) {
            f.u = u;
            f.v = v;
            film_reading_t r;
            assert_int_equal(read_film(&f, 16, 200, &r), 4 * 16);
            double x = FW_FILM_HALF_X * (2 * u - 1), y = FW_FILM_HALF_Y * (2 * v - 1);
            assert_true(r.contact);
            /* one ADC code is 17.6 (x) / 21.5 (y) counts; 16 noisy samples average to less */
            assert_true(fabs(r.x - x) < 12.0);
            assert_true(fabs(r.y - y) < 14.0);
            assert_true(r.pressure >= 200);
        }
    }
    assert_int_equal(f.violations, 0);
    assert_int_equal(f.floating_reads, 0); /* with contact every sensed pin has a path */
}

static void no_contact_reads_no_pressure_and_no_position(void **state)
{
    (void)state;
    sim_film_t f;
    sim_film_init(&f, 3);
    f.contact = 0;
    f.u = 0.8;
    f.v = 0.3;
    film_reading_t r;
    read_film(&f, 4, 1, &r);
    assert_false(r.contact);
    assert_true(r.pressure <= 1);
    assert_int_equal(r.x, 0);
    assert_int_equal(r.y, 0);
    assert_true(f.floating_reads > 0); /* X and Y float without a ball: known, and ignored */
}

static void pressure_falls_with_the_contact_resistance_against_the_threshold(void **state)
{
    (void)state;
    sim_film_t f;
    sim_film_init(&f, 5);
    f.noise_lsb = 0;
    film_reading_t hard, soft;
    f.r_touch_ohm = 100;
    read_film(&f, 4, 600, &hard);
    f.r_touch_ohm = 3000;
    read_film(&f, 4, 600, &soft);
    assert_true(hard.pressure > soft.pressure);
    assert_true(hard.contact);
    assert_false(soft.contact);
    /* the closed form at the centre: drop = Rt / (Rt + Ry/2 + Rx/2) of the supply */
    double drop = 3000.0 / (3000.0 + 350.0 + 250.0) * 1024.0;
    assert_true(fabs(soft.pressure - (1023.0 - drop)) < 3.0);
}

static void oversampling_averages_the_noise_down(void **state)
{
    (void)state;
    double spread[2];
    uint8_t ns[2] = {1, 16};
    for (int k = 0; k < 2; k++) {
        sim_film_t f;
        sim_film_init(&f, 11);
        f.noise_lsb = 2.0;
        f.u = 0.37;
        double s = 0, s2 = 0;
        for (int i = 0; i < 400; i++) {
            film_reading_t r;
            read_film(&f, ns[k], 200, &r);
            s += r.x;
            s2 += (double)r.x * r.x;
        }
        spread[k] = sqrt(s2 / 400 - (s / 400) * (s / 400));
    }
    /* 16 samples: a quarter of the spread (within sampling error) */
    assert_true(spread[1] < 0.35 * spread[0]);
}

static void time_stamp_is_midway_through_the_position_samples(void **state)
{
    (void)state;
    film_seq_t s;
    film_start(&s, 2);
    const uint32_t times[] = {100, 200, 300, 400, 500, 600, 700, 800};
    int i = 0;
    while (s.phase != FILM_DONE) film_sample(&s, 512, times[i++]);
    assert_int_equal(i, 8);
    film_reading_t r;
    film_convert(&s, 1, &r);
    assert_int_equal(r.timestamp_us, (100 + 400) / 2); /* first X sample, last Y sample */
}

static void the_division_by_the_sample_count_is_exact(void **state)
{
    (void)state;
    for (uint8_t n = 1; n <= 20; n++)
        for (uint32_t x = 0; x <= 4u * 1023u * n + n / 2u && x <= 0xFFFFu; x++)
            assert_int_equal(film_div((uint16_t)x, n), x / n);
}

static void sequence_duration(void **state)
{
    (void)state;
    assert_int_equal(film_sequence_us(4, 200), 3 * 200 + 16 * FW_ADC_SAMPLE_US);
    assert_int_equal(film_sequence_us(16, 0), 64 * FW_ADC_SAMPLE_US);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(drives_never_short_and_never_drive_the_sensed_pin),
        cmocka_unit_test(positions_across_the_film_within_a_count_or_two),
        cmocka_unit_test(no_contact_reads_no_pressure_and_no_position),
        cmocka_unit_test(pressure_falls_with_the_contact_resistance_against_the_threshold),
        cmocka_unit_test(oversampling_averages_the_noise_down),
        cmocka_unit_test(time_stamp_is_midway_through_the_position_samples),
        cmocka_unit_test(the_division_by_the_sample_count_is_exact),
        cmocka_unit_test(sequence_duration),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
