/* The firmware's own numbers: rates, the line, the film, the ranges a Configuration may set
 * (hil/PROTOCOL.md, section 10). The servo table is in servo_table.c. */
#ifndef FW_CONFIG_H
#define FW_CONFIG_H

/* The control tick: one film reading and one BallMeasurement per tick. */
#define FW_RATE_HZ 200u
#define FW_TICK_US 5000u

/* The serial line: 500000 baud is exact from 16 MHz (U2X, UBRR = 3) on the ATmega2560 and on
 * the Mega's USB-serial chip; `stewart hil --baud` defaults to it. */
#define FW_BAUD 500000ul

/* The touch film's nominal active area, half extents in 10 um counts (the platform's
 * touch_film_half_size, 0.090 m x 0.110 m); raw readings map linearly onto it, the PC
 * applies the calibrated map. */
#define FW_FILM_HALF_X 9000
#define FW_FILM_HALF_Y 11000
/* ADC full scale (10 bits). */
#define FW_ADC_CODES 1024u

/* One film sample on the board: a conversion of 13 ADC clocks at 250 kHz (52 us) plus its
 * interrupt; the read sequence (3 settles, 4 x oversampling samples) must end this long
 * before the next tick, so that the measurement is built and on the line within the period. */
#define FW_ADC_SAMPLE_US 56u
#define FW_FILM_RESERVE_US 1000u

/* Section 10: what a Configuration may set. */
#define FW_SERVO_RATE_MIN 50u
#define FW_SERVO_RATE_MAX 400u
#define FW_OVERSAMPLING_MIN 1u
#define FW_OVERSAMPLING_MAX 16u
#define FW_THRESHOLD_MIN 1u
#define FW_SETTLE_MAX_US 2000u
#define FW_WATCHDOG_MIN_MS 20u
#define FW_WATCHDOG_MAX_MS 5000u

/* Settings at boot (the PC's defaults; hil.protocol.Configuration). */
#define FW_DEFAULT_SERVO_RATE 200u
#define FW_DEFAULT_OVERSAMPLING 4u
#define FW_DEFAULT_THRESHOLD 200u
#define FW_DEFAULT_SETTLE_US 200u
#define FW_DEFAULT_WATCHDOG_MS 250u

/* The watchdog's slew to the safe pose ends after this long even if the pose is not reached
 * (section 9.7: "at most 1 s later"). */
#define FW_SAFING_MAX_US 1000000ul

#endif
