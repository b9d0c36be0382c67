/* The messages of hil/PROTOCOL.md (version 2), as wire integers: encoding and validation.
 *
 * Every message: type (1), seq (1), payload (little-endian, no padding), CRC-16 of the bytes
 * before it, high byte first; inside one SLIP frame. The validation order and the counters are
 * hil/protocol/codec.py's MessageDecoder's: at least 4 bytes (bad_length), CRC (crc_errors), known
 * type (unknown_type), exact length (bad_length), reserved flag bits 0 and known status values
 * (bad_value); sequence gaps of 1..127 count as missing, larger jumps as seq_jumps.
 *
 * All four types are encoded and decoded here (the device sends M and A and receives S and C;
 * the other two are for the host's codec tool and the tests: the linker drops them from the
 * board image).
 */
#ifndef FW_PROTOCOL_H
#define FW_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#include "slip.h"

#define PROTOCOL_VERSION 2u

#define MSG_MEASUREMENT 0x4Du    /* 'M' BallMeasurement, platform -> PC, every tick */
#define MSG_SETPOINTS 0x53u      /* 'S' ServoSetpoints, PC -> platform, every tick */
#define MSG_CONFIGURATION 0x43u  /* 'C' Configuration, PC -> platform */
#define MSG_ACK 0x41u            /* 'A' Acknowledgement, platform -> PC */

#define MSG_MEASUREMENT_SIZE 15u
#define MSG_SETPOINTS_SIZE 18u
#define MSG_CONFIGURATION_SIZE 17u
#define MSG_ACK_SIZE 15u
#define MSG_MAX_SIZE 18u                        /* the SLIP cap: the longest message */
#define MSG_MAX_FRAME (2u * MSG_MAX_SIZE + 2u)  /* worst-case framed size */

/* Flag bits. */
#define MEAS_CONTACT 0x01u
#define MEAS_SERVOS_ENABLED 0x02u
#define SETP_REPLY 0x01u
#define CFG_SERVOS_ENABLED 0x01u
#define CFG_STREAMING 0x02u
#define ACK_SERVOS_ENABLED 0x01u
#define ACK_STREAMING 0x02u

/* Acknowledgement status. */
enum {
    STATUS_OK = 0,
    STATUS_BAD_VERSION = 1,
    STATUS_BAD_VALUE = 2,
    STATUS_NOT_READY = 3,
    STATUS_FAULT = 4,
};

typedef struct {
    uint32_t timestamp_us; /* firmware clock when the film was sampled [us] */
    int16_t x, y;          /* ball position in the plate frame [10 um counts] */
    uint16_t pressure;     /* raw film pressure (firmware units; 0 = none) */
    uint8_t flags;         /* MEAS_* */
} msg_measurement_t;

typedef struct {
    uint8_t reply_to;   /* seq of the measurement answered (if SETP_REPLY) */
    uint8_t flags;      /* SETP_* */
    int16_t angles[6];  /* firmware angles of servos 1..6 [0.01 degree counts] */
} msg_setpoints_t;

typedef struct {
    uint8_t version;
    uint8_t flags; /* CFG_* */
    uint16_t measurement_rate_hz;
    uint16_t servo_rate_hz;
    uint8_t film_oversampling;
    uint16_t film_contact_threshold;
    uint16_t film_settle_us;
    uint16_t watchdog_ms;
} msg_config_t;

typedef struct {
    uint8_t version;
    uint8_t acked_type; /* 0: unsolicited status report */
    uint8_t acked_seq;
    uint8_t status;     /* STATUS_* */
    uint8_t flags;      /* ACK_* */
    uint16_t rx_errors;
    uint32_t timestamp_us;
} msg_ack_t;

typedef struct {
    uint8_t type; /* MSG_* */
    uint8_t seq;
    union {
        msg_measurement_t m;
        msg_setpoints_t s;
        msg_config_t c;
        msg_ack_t a;
    } u;
} msg_t;

/* The message's size before framing [bytes] (0 for an unknown type). */
uint8_t msg_size(uint8_t type);

/* Type, seq, payload and CRC (high byte first) into body (MSG_MAX_SIZE bytes); the length,
 * or 0 for an unknown type. */
uint8_t msg_encode_body(const msg_t *m, uint8_t *body);

/* The SLIP frame of m into out (MSG_MAX_FRAME bytes); the length, or 0 for an unknown type. */
uint8_t msg_encode_frame(const msg_t *m, uint8_t *out);

typedef struct {
    uint32_t messages, crc_errors, unknown_type, bad_length, bad_value, missing, seq_jumps;
} proto_counters_t;

typedef struct {
    slip_decoder_t slip;
    uint8_t buf[MSG_MAX_SIZE];
    proto_counters_t c;
    uint8_t have_seq, last_seq;
} msg_decoder_t;

void msg_decoder_init(msg_decoder_t *d);

/* Feed one received byte; 1 when it completed a valid message (in *out), else 0. */
int msg_decoder_feed(msg_decoder_t *d, uint8_t byte, msg_t *out);

/* Feed up to n received bytes, stopping after the first valid message (in *out): returns 1
 * then, else 0 (all n consumed). *used: the bytes consumed. Byte for byte the same as
 * msg_decoder_feed(), counters included. */
int msg_decoder_feed_block(msg_decoder_t *d, const uint8_t *p, uint16_t n, uint16_t *used,
                           msg_t *out);

/* Validate and decode one SLIP payload (counts a failure in d->c); 1 if valid. */
int msg_decode_frame(msg_decoder_t *d, const uint8_t *frame, uint16_t n, msg_t *out);

/* Bad frames so far: framing (bad escape, oversize) and message checks. */
uint32_t msg_decoder_errors(const msg_decoder_t *d);

#endif
