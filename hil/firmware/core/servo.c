#include "servo.h"

uint16_t servo_pulse(const servo_table_t *t, uint8_t i, int16_t angle_cdeg)
{
    const servo_channel_t *c = &t->ch[i];
    int32_t delta = (int32_t)angle_cdeg * c->per_cdeg_q16;
    /* round half away from zero */
    int32_t counts = delta >= 0 ? (delta + 32768) >> 16 : -((-delta + 32768) >> 16);
    int32_t pulse = (int32_t)c->centre_half_us + counts;
    if (pulse < (int32_t)t->pulse_min_half_us) pulse = t->pulse_min_half_us;
    if (pulse > (int32_t)t->pulse_max_half_us) pulse = t->pulse_max_half_us;
    return (uint16_t)pulse;
}

int servo_in_limits(const servo_table_t *t, const int16_t angles[SERVO_COUNT])
{
    const servo_channel_t *c = t->ch;
    for (uint8_t i = 0; i < SERVO_COUNT; i++, c++) {
        int16_t a = angles[i];
        if (a < c->min_cdeg || a > c->max_cdeg) return 0;
    }
    return 1;
}

int servo_slew(int16_t cur[SERVO_COUNT], const int16_t target[SERVO_COUNT], int16_t max_step)
{
    /* the common case first, in 16 bits: every servo within a step of its target (the
     * difference of two int16_t always fits a uint16_t magnitude) */
    uint8_t near = 1;
    for (uint8_t i = 0; i < SERVO_COUNT; i++) {
        int16_t t = target[i], c = cur[i];
        uint16_t a = t >= c ? (uint16_t)((uint16_t)t - (uint16_t)c)
                            : (uint16_t)((uint16_t)c - (uint16_t)t);
        if ((int32_t)a > max_step) near = 0;
    }
    if (near) {
        for (uint8_t i = 0; i < SERVO_COUNT; i++) cur[i] = target[i];
        return 1;
    }
    int32_t delta[SERVO_COUNT];
    int32_t biggest = 0;
    for (uint8_t i = 0; i < SERVO_COUNT; i++) {
        delta[i] = (int32_t)target[i] - cur[i];
        int32_t a = delta[i] < 0 ? -delta[i] : delta[i];
        if (a > biggest) biggest = a;
    }
    if (biggest <= max_step) {
        for (uint8_t i = 0; i < SERVO_COUNT; i++) cur[i] = target[i];
        return 1;
    }
    /* every step scaled by max_step / biggest (Q16, rounded down: one division), magnitudes
     * truncated: none exceeds max_step; the biggest moves by max_step exactly */
    uint32_t factor = ((uint32_t)max_step << 16) / (uint32_t)biggest;
    for (uint8_t i = 0; i < SERVO_COUNT; i++) {
        uint32_t a = (uint32_t)(delta[i] < 0 ? -delta[i] : delta[i]);
        int16_t step = a == (uint32_t)biggest ? max_step : (int16_t)((a * factor) >> 16);
        cur[i] = (int16_t)(cur[i] + (delta[i] < 0 ? -step : step));
    }
    return 0;
}
