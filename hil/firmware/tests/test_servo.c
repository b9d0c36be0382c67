/* Servos: the angle -> pulse map of the table, its limits, the slew limit. */
#include <stdlib.h>

#include "helpers.h"

static void pulse_map_centre_scale_and_rounding(void **state)
{
    (void)state;
    const servo_table_t *t = &SERVO_TABLE;
    for (uint8_t i = 0; i < SERVO_COUNT; i++) {
        assert_int_equal(servo_pulse(t, i, 0), 3000);         /* 1500 us */
        assert_int_equal(servo_pulse(t, i, 7500), 4500);      /* +75 deg: 2250 us */
        assert_int_equal(servo_pulse(t, i, -7500), 1500);     /* -75 deg: 750 us */
        assert_int_equal(servo_pulse(t, i, 5), 3001);         /* 0.05 deg: one 0.5 us count */
        assert_int_equal(servo_pulse(t, i, -5), 2999);
        assert_int_equal(servo_pulse(t, i, 2), 3000);         /* 0.02 deg rounds to 0 */
        assert_int_equal(servo_pulse(t, i, 3), 3001);         /* 0.03 deg rounds to 1 */
        for (int a = -7500; a <= 7500; a += 37) {
            /* within half a count of 3000 + 0.2 counts per 0.01 degree (x 10: integers) */
            int want10 = 30000 + 2 * a;
            int got10 = 10 * servo_pulse(t, i, (int16_t)a);
            assert_true(abs(got10 - want10) <= 5);
        }
    }
}

static void pulses_stay_inside_the_table_range(void **state)
{
    (void)state;
    const servo_table_t *t = &SERVO_TABLE;
    assert_int_equal(servo_pulse(t, 0, 32767), t->pulse_max_half_us);
    assert_int_equal(servo_pulse(t, 0, -32768), t->pulse_min_half_us);
    /* the longest pulse ends before the shortest period (400 Hz: 2500 us) */
    assert_true(t->pulse_max_half_us < 2 * 1000000 / FW_SERVO_RATE_MAX);
    for (uint8_t i = 0; i < SERVO_COUNT; i++) {
        assert_true(servo_pulse(t, i, t->ch[i].max_cdeg) <= t->pulse_max_half_us);
        assert_true(servo_pulse(t, i, t->ch[i].min_cdeg) >= t->pulse_min_half_us);
    }
}

static void limits_are_inclusive(void **state)
{
    (void)state;
    int16_t a[6] = {7500, -7500, 0, 0, 0, 0};
    assert_true(servo_in_limits(&SERVO_TABLE, a));
    for (int i = 0; i < 6; i++) {
        int16_t b[6] = {0, 0, 0, 0, 0, 0};
        b[i] = 7501;
        assert_false(servo_in_limits(&SERVO_TABLE, b));
        b[i] = -7501;
        assert_false(servo_in_limits(&SERVO_TABLE, b));
    }
}

static void slew_keeps_the_direction_and_never_exceeds_the_step(void **state)
{
    (void)state;
    int16_t cur[6] = {0, 0, 0, 0, 0, 0};
    const int16_t target[6] = {3000, -1500, 600, 0, -3000, 10};
    int ticks = 0;
    while (!servo_slew(cur, target, 270)) {
        ticks++;
        assert_true(ticks < 100);
    }
    assert_memory_equal(cur, target, sizeof cur);
    assert_int_equal(ticks + 1, (3000 + 269) / 270); /* the biggest move at the full step */
    /* one step from the start: the biggest at exactly the step, the others in proportion
       (within one count, never more) */
    int16_t c2[6] = {0, 0, 0, 0, 0, 0};
    servo_slew(c2, target, 270);
    assert_int_equal(c2[0], 270);
    assert_int_equal(c2[4], -270);
    assert_in_range(-c2[1], 134, 135); /* 1500 * 270 / 3000 */
    assert_in_range(c2[2], 53, 54);    /* 600 * 270 / 3000 */
    assert_int_equal(c2[5], 0);        /* 10 * 270 / 3000 truncates toward zero */
    for (int i = 0; i < 6; i++) assert_true(abs(c2[i]) <= 270);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(pulse_map_centre_scale_and_rounding),
        cmocka_unit_test(pulses_stay_inside_the_table_range),
        cmocka_unit_test(limits_are_inclusive),
        cmocka_unit_test(slew_keeps_the_direction_and_never_exceeds_the_step),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
