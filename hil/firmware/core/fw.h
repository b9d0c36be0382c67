/* The device side of hil/PROTOCOL.md: the firmware's state machine, independent of any board.
 *
 * States: servos off (boot; pulses off, the last setpoint received is kept), servos on
 * (following setpoints through the slew limit), safing (the watchdog fired: slewing to the
 * safe pose) and fault (servos off after the watchdog; cleared by the next valid
 * Configuration). Streaming (one BallMeasurement per tick) is a flag of its own.
 *
 * The board calls fw_rx_byte() for every received byte, or fw_rx_block() for the bytes
 * waiting (from its main loop, not from the UART interrupt), fw_tick() once per 5 ms tick
 * with the completed film reading, and reads the servo outputs with fw_servo_pulses(). The
 * core sends whole frames through the board's tx function. No heap, no floating point, every
 * buffer bounded.
 */
#ifndef FW_FW_H
#define FW_FW_H

#include <stdint.h>

#include "film.h"
#include "protocol.h"
#include "servo.h"

/* Send one whole frame; return 0 if it does not fit (then nothing of it is sent). */
typedef uint8_t (*fw_tx_fn)(void *ctx, const uint8_t *frame, uint8_t n);

/* Ticks the safe pose is held before the servos are switched off (the servos catch up). */
#define FW_SAFING_SETTLE_TICKS 10u

typedef enum { FW_OFF = 0, FW_ON, FW_SAFING, FW_FAULT } fw_state_t;

typedef struct {
    uint32_t ticks, measurements, setpoints, setpoints_held, setpoints_ignored;
    uint32_t setpoints_refused, configurations, configurations_refused, watchdog_trips;
    uint32_t wrong_direction, tx_dropped, answered, unanswered;
    uint32_t answer_max_us;  /* longest measurement sent -> its answer received [us] */
    uint32_t answer_sum_us;
} fw_stats_t;

typedef struct {
    const servo_table_t *table;
    fw_tx_fn tx;
    void *tx_ctx;
    msg_decoder_t dec;
    /* settings (a Configuration applies them all or none) */
    uint16_t servo_rate_hz;
    uint8_t oversampling;
    uint16_t threshold;
    uint16_t settle_us;
    uint16_t watchdog_ms;
    /* state */
    fw_state_t state;
    uint8_t streaming;
    uint8_t has_held;
    uint8_t seq;            /* the next outgoing sequence number */
    uint8_t settle_ticks;   /* safing: ticks at the safe pose */
    uint8_t meas_seq;       /* seq of the last measurement sent */
    uint8_t answered;       /* it was answered */
    int16_t current[SERVO_COUNT];     /* commanded now (slewed) [0.01 degree] */
    int16_t target[SERVO_COUNT];      /* last accepted setpoint, or the safe pose */
    int16_t held[SERVO_COUNT];        /* last setpoint received while the servos were off */
    int16_t enable_pose[SERVO_COUNT]; /* where the servos were enabled */
    uint32_t last_setpoint_us;
    uint32_t safing_start_us;
    uint32_t meas_sent_us;
    fw_stats_t stats;
} fw_t;

void fw_init(fw_t *f, const servo_table_t *table, fw_tx_fn tx, void *tx_ctx);
/* Returns the type of the message the byte completed and handled (MSG_*), or 0. */
uint8_t fw_rx_byte(fw_t *f, uint8_t byte, uint32_t now_us);
/* n received bytes at once, as fw_rx_byte() for each; returns 1 if one of them completed a
 * Configuration (the board applies its settings), else 0. */
uint8_t fw_rx_block(fw_t *f, const uint8_t *p, uint16_t n, uint32_t now_us);
/* One tick: the watchdog, the slew, then the measurement of the completed reading `film`. */
void fw_tick(fw_t *f, const film_seq_t *film, uint32_t now_us);
/* The pulses to output [0.5 us counts]; returns 0 when the servos are off (no pulses). */
uint8_t fw_servo_pulses(const fw_t *f, uint16_t out[SERVO_COUNT]);
/* Bad frames received, saturating at 65535 (the Acknowledgement's rx_errors). */
uint16_t fw_rx_errors(const fw_t *f);
/* Whether a Configuration's values are all in range (section 10; the version aside). */
int fw_config_in_range(const msg_config_t *c);

#endif
