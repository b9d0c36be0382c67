/* SLIP framing (RFC 1055) with the receiver rules of hil/PROTOCOL.md, section 1, byte by byte.
 *
 * The decoder is the same state machine as hil/slip.py's SlipDecoder, one byte at a time:
 * every byte before the first END is discarded; every END closes a frame and an empty frame
 * is ignored; a bad escape (ESC followed by anything but ESC_END / ESC_ESC, or ESC right before
 * the END) drops the frame; a frame whose decoded length exceeds the cap is dropped, and the
 * decoder stops buffering it once its escaped length passes twice the cap. The counters are
 * the Python decoder's, with the same meaning (tests/hil/firmware compares them byte stream by
 * byte stream). slip_feed_block() runs the same machine over a block, with a short loop for
 * the plain data bytes of a frame. The decoder also keeps the CRC-16 (crc16.h) of the bytes
 * it stores, the message layer's check, so that a frame is unescaped and checked in one
 * pass. Memory: the caller's buffer of `cap` bytes, nothing else.
 */
#ifndef FW_SLIP_H
#define FW_SLIP_H

#include <stddef.h>
#include <stdint.h>

#define SLIP_END 0xC0u
#define SLIP_ESC 0xDBu
#define SLIP_ESC_END 0xDCu
#define SLIP_ESC_ESC 0xDDu

typedef struct {
    uint32_t frames;             /* frames delivered */
    uint32_t dropped_bad_escape; /* frames dropped for a bad escape */
    uint32_t dropped_oversize;   /* frames dropped for exceeding the cap */
    uint32_t bytes_discarded;    /* non-END bytes that reached no delivered frame */
} slip_counters_t;

typedef struct {
    uint8_t *buf;      /* decoded bytes of the frame in progress (cap bytes) */
    uint16_t cap;      /* largest decoded frame accepted [bytes] */
    uint16_t len;      /* decoded length so far (may pass cap: then only counted) */
    uint16_t raw_len;  /* escaped length so far */
    uint8_t synced;    /* an END has been seen */
    uint8_t esc;       /* the previous byte was ESC */
    uint8_t bad;       /* a bad escape was seen in this frame */
    uint8_t overflow;  /* discarding an oversize frame until the next END */
    uint16_t crc;      /* CRC-16 (crc16.h) of the bytes in buf so far: the frame's check
                          comes with its decoding, in the same pass */
    uint16_t check;    /* the CRC register of the frame last completed */
    slip_counters_t c;
} slip_decoder_t;

void slip_init(slip_decoder_t *d, uint8_t *buf, uint16_t cap);

/* Feed one received byte. Returns the length of the frame it completed (its bytes are in
 * d->buf and their CRC register in d->check until the next call), or 0. */
uint16_t slip_feed(slip_decoder_t *d, uint8_t byte);

/* Feed up to n received bytes, stopping after the first one that completes a frame. Returns
 * the bytes consumed; *frame is the completed frame's length (its bytes in d->buf until the
 * next call), or 0 when all n were consumed without completing one. The same state machine
 * and counters as slip_feed() byte by byte; plain data bytes of a frame in progress take a
 * short loop of their own. */
uint16_t slip_feed_block(slip_decoder_t *d, const uint8_t *p, uint16_t n, uint16_t *frame);

/* Frame n bytes as END, escaped bytes, END. out must hold 2 n + 2 bytes; returns the length
 * written. */
size_t slip_encode(const uint8_t *in, size_t n, uint8_t *out);

#endif
