/* The servos: firmware angles (0.01 degree counts, the angles of hil/firmware_default.toml)
 * to pulse widths, limits and the slew limit.
 *
 * Per servo, from a small table (servo_table.c): the pulse at angle 0 (centre), the pulse
 * change per degree (its sign is the servo's direction), the firmware's command limits and
 * the angle at boot. Pulse widths are in 0.5 us counts (the board's timer resolution: the
 * ATmega2560's 16-bit timers at 16 MHz / 8). Integer arithmetic only.
 */
#ifndef FW_SERVO_H
#define FW_SERVO_H

#include <stdint.h>

#define SERVO_COUNT 6u

typedef struct {
    uint16_t centre_half_us;   /* pulse at firmware angle 0 [0.5 us counts] */
    int32_t per_cdeg_q16;      /* pulse change per 0.01 degree [0.5 us counts, Q16] */
    int16_t min_cdeg, max_cdeg; /* firmware command limits [0.01 degree] */
    int16_t rest_cdeg;         /* the commanded angle at boot [0.01 degree] */
} servo_channel_t;

typedef struct {
    servo_channel_t ch[SERVO_COUNT];
    int16_t max_step_cdeg;        /* slew limit: largest change per 5 ms tick [0.01 degree] */
    uint16_t pulse_min_half_us;   /* no pulse outside these, whatever the table says */
    uint16_t pulse_max_half_us;
} servo_table_t;

/* Q16 pulse change per 0.01 degree for a servo of `us_per_deg` microseconds per degree (a
 * constant expression: folded by the compiler, no floating point at run time). */
#define SERVO_PER_CDEG_Q16(us_per_deg) ((int32_t)((us_per_deg) * 2.0 / 100.0 * 65536.0 + \
                                                  ((us_per_deg) >= 0 ? 0.5 : -0.5)))

extern const servo_table_t SERVO_TABLE;

/* Pulse width for a firmware angle [0.5 us counts], rounded, bounded by the table's range. */
uint16_t servo_pulse(const servo_table_t *t, uint8_t i, int16_t angle_cdeg);

/* 1 if all six angles are within the table's limits. */
int servo_in_limits(const servo_table_t *t, const int16_t angles[SERVO_COUNT]);

/* Move cur toward target by at most max_step on every servo, all six scaled by the same
 * factor (the step keeps its direction, as the PC's guard does). Returns 1 when cur reached
 * target. */
int servo_slew(int16_t cur[SERVO_COUNT], const int16_t target[SERVO_COUNT], int16_t max_step);

#endif
