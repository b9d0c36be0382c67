/* The servo table of the reference platform: six digital hobby servos at 1500 us for the
 * level pose, 10 us per degree (750 .. 2250 us over the firmware limits of -75 .. +75 degrees,
 * which hil/firmware_default.toml gives the PC), all mounted alike (the mirrored mounting of
 * the even servos is the PC's servo map's sign, not the table's). Calibrate a real build by
 * trimming centre_half_us per servo until the arm is horizontal at firmware angle 0.
 *
 * Slew limit: 0.9 x the servos' max_speed (10.47 rad/s, 600 deg/s, in the platform
 * parameters) = 540 deg/s = 2.70 degrees per 5 ms tick; the PC's guard stays at 0.8 x, so
 * the firmware's limit only bites on its own moves (the watchdog's slew to the safe pose) and
 * on setpoints that arrive bunched together.
 *
 * tests/hil/firmware checks these numbers against hil/firmware_default.toml, the level pose of
 * the default platform and its servo speed. */
#include "servo.h"

#define CH(centre_us)                                                                      \
    {(uint16_t)(2 * (centre_us)), SERVO_PER_CDEG_Q16(10.0), -7500, 7500, 0}

const servo_table_t SERVO_TABLE = {
    .ch = {CH(1500), CH(1500), CH(1500), CH(1500), CH(1500), CH(1500)},
    .max_step_cdeg = 270,
    /* never outside 500 .. 2450 us: below the 2500 us period of the fastest servo rate */
    .pulse_min_half_us = 1000,
    .pulse_max_half_us = 4900,
};
