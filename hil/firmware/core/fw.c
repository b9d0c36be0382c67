#include "fw.h"

#include "config.h"

static void copy6(int16_t *dst, const int16_t *src)
{
    for (uint8_t i = 0; i < SERVO_COUNT; i++) dst[i] = src[i];
}

void fw_init(fw_t *f, const servo_table_t *table, fw_tx_fn tx, void *tx_ctx)
{
    uint8_t *p = (uint8_t *)f;
    for (uint16_t i = 0; i < sizeof *f; i++) p[i] = 0;
    f->table = table;
    f->tx = tx;
    f->tx_ctx = tx_ctx;
    msg_decoder_init(&f->dec);
    f->servo_rate_hz = FW_DEFAULT_SERVO_RATE;
    f->oversampling = FW_DEFAULT_OVERSAMPLING;
    f->threshold = FW_DEFAULT_THRESHOLD;
    f->settle_us = FW_DEFAULT_SETTLE_US;
    f->watchdog_ms = FW_DEFAULT_WATCHDOG_MS;
    f->state = FW_OFF;
    f->answered = 1;
    for (uint8_t i = 0; i < SERVO_COUNT; i++) f->current[i] = table->ch[i].rest_cdeg;
    copy6(f->target, f->current);
    copy6(f->enable_pose, f->current);
}

uint16_t fw_rx_errors(const fw_t *f)
{
    uint32_t e = msg_decoder_errors(&f->dec);
    return e > 0xFFFFu ? 0xFFFFu : (uint16_t)e;
}

static uint8_t enabled(const fw_t *f) { return f->state == FW_ON || f->state == FW_SAFING; }

static void send(fw_t *f, msg_t *m)
{
    uint8_t frame[MSG_MAX_FRAME];
    m->seq = f->seq++; /* a frame the line could not take still uses its number: the PC
                          sees the gap as a missing message */
    uint8_t n = msg_encode_frame(m, frame);
    if (!f->tx(f->tx_ctx, frame, n)) f->stats.tx_dropped++;
}

static void send_ack(fw_t *f, uint8_t acked_type, uint8_t acked_seq, uint8_t status,
                     uint32_t now_us)
{
    msg_t m;
    m.type = MSG_ACK;
    m.u.a.version = PROTOCOL_VERSION;
    m.u.a.acked_type = acked_type;
    m.u.a.acked_seq = acked_seq;
    m.u.a.status = status;
    m.u.a.flags = (uint8_t)((enabled(f) ? ACK_SERVOS_ENABLED : 0) |
                            (f->streaming ? ACK_STREAMING : 0));
    m.u.a.rx_errors = fw_rx_errors(f);
    m.u.a.timestamp_us = now_us;
    send(f, &m);
}

int fw_config_in_range(const msg_config_t *c)
{
    if (c->measurement_rate_hz != FW_RATE_HZ) return 0;
    if (c->servo_rate_hz < FW_SERVO_RATE_MIN || c->servo_rate_hz > FW_SERVO_RATE_MAX) return 0;
    if (c->film_oversampling < FW_OVERSAMPLING_MIN || c->film_oversampling > FW_OVERSAMPLING_MAX)
        return 0;
    if (c->film_contact_threshold < FW_THRESHOLD_MIN) return 0;
    if (c->film_settle_us > FW_SETTLE_MAX_US) return 0;
    if (film_sequence_us(c->film_oversampling, c->film_settle_us) + FW_FILM_RESERVE_US >
        FW_TICK_US)
        return 0;
    if (c->watchdog_ms < FW_WATCHDOG_MIN_MS || c->watchdog_ms > FW_WATCHDOG_MAX_MS) return 0;
    return 1;
}

static void on_configuration(fw_t *f, const msg_t *m, uint32_t now_us)
{
    const msg_config_t *c = &m->u.c;
    uint8_t status = STATUS_OK;
    f->stats.configurations++;
    if (c->version != PROTOCOL_VERSION) {
        status = STATUS_BAD_VERSION;
    } else if (!fw_config_in_range(c)) {
        status = STATUS_BAD_VALUE;
    }
    if (status != STATUS_OK) {
        f->stats.configurations_refused++;
        send_ack(f, MSG_CONFIGURATION, m->seq, status, now_us); /* nothing applied */
        return;
    }
    f->servo_rate_hz = c->servo_rate_hz;
    f->oversampling = c->film_oversampling;
    f->threshold = c->film_contact_threshold;
    f->settle_us = c->film_settle_us;
    f->watchdog_ms = c->watchdog_ms;
    f->streaming = (c->flags & CFG_STREAMING) != 0;
    uint8_t want = (c->flags & CFG_SERVOS_ENABLED) != 0;
    if (!want) {
        f->state = FW_OFF; /* also ends a safing slew or a fault */
    } else if (f->state == FW_SAFING) {
        /* the PC is back before the watchdog finished: it drives again from here */
        f->state = FW_ON;
        copy6(f->target, f->current);
        f->last_setpoint_us = now_us;
    } else if (f->state != FW_ON) {
        /* enable: go to the last setpoint received while off, else stay where we are */
        if (f->has_held) copy6(f->current, f->held);
        copy6(f->target, f->current);
        copy6(f->enable_pose, f->current);
        f->last_setpoint_us = now_us;
        f->state = FW_ON;
    }
    send_ack(f, MSG_CONFIGURATION, m->seq, STATUS_OK, now_us);
}

static void on_setpoints(fw_t *f, const msg_t *m, uint32_t now_us)
{
    const msg_setpoints_t *s = &m->u.s;
    f->stats.setpoints++;
    if (!servo_in_limits(f->table, s->angles)) {
        f->stats.setpoints_refused++; /* not applied, not kept, and it feeds no watchdog */
        return;
    }
    if (f->state == FW_SAFING || f->state == FW_FAULT) {
        f->stats.setpoints_ignored++; /* after the watchdog fired: never applied */
        return;
    }
    if (f->state == FW_OFF) {
        copy6(f->held, s->angles);
        f->has_held = 1;
        f->stats.setpoints_held++;
        return;
    }
    copy6(f->target, s->angles);
    f->last_setpoint_us = now_us;
    if ((s->flags & SETP_REPLY) && s->reply_to == f->meas_seq && !f->answered) {
        uint32_t dt = now_us - f->meas_sent_us;
        f->answered = 1;
        f->stats.answered++;
        f->stats.answer_sum_us += dt;
        if (dt > f->stats.answer_max_us) f->stats.answer_max_us = dt;
    }
}

static uint8_t on_message(fw_t *f, const msg_t *m, uint32_t now_us)
{
    if (m->type == MSG_CONFIGURATION)
        on_configuration(f, m, now_us);
    else if (m->type == MSG_SETPOINTS)
        on_setpoints(f, m, now_us);
    else
        f->stats.wrong_direction++; /* a platform -> PC message: echo or crossed wires */
    return m->type;
}

uint8_t fw_rx_byte(fw_t *f, uint8_t byte, uint32_t now_us)
{
    msg_t m;
    if (!msg_decoder_feed(&f->dec, byte, &m)) return 0;
    return on_message(f, &m, now_us);
}

uint8_t fw_rx_block(fw_t *f, const uint8_t *p, uint16_t n, uint32_t now_us)
{
    uint8_t configured = 0;
    while (n) {
        msg_t m;
        uint16_t used;
        int got = msg_decoder_feed_block(&f->dec, p, n, &used, &m);
        p += used;
        n = (uint16_t)(n - used);
        if (got && on_message(f, &m, now_us) == MSG_CONFIGURATION) configured = 1;
    }
    return configured;
}

void fw_tick(fw_t *f, const film_seq_t *film, uint32_t now_us)
{
    f->stats.ticks++;
    if (f->state == FW_ON &&
        (uint32_t)(now_us - f->last_setpoint_us) >= (uint32_t)f->watchdog_ms * 1000u) {
        /* the PC went quiet: slew to the safe pose, then switch off */
        f->state = FW_SAFING;
        f->stats.watchdog_trips++;
        f->safing_start_us = now_us;
        f->settle_ticks = 0;
        copy6(f->target, f->has_held ? f->held : f->enable_pose);
    }
    if (enabled(f)) {
        uint8_t there = (uint8_t)servo_slew(f->current, f->target, f->table->max_step_cdeg);
        if (f->state == FW_SAFING) {
            if (there) f->settle_ticks++;
            if (f->settle_ticks > FW_SAFING_SETTLE_TICKS ||
                (uint32_t)(now_us - f->safing_start_us) >= FW_SAFING_MAX_US) {
                f->state = FW_FAULT;
                send_ack(f, 0, 0, STATUS_FAULT, now_us);
            }
        }
    }
    if (!f->streaming) return;
    if (!f->answered && f->state == FW_ON) f->stats.unanswered++;
    film_reading_t r;
    film_convert(film, f->threshold, &r);
    msg_t m;
    m.type = MSG_MEASUREMENT;
    m.u.m.timestamp_us = r.timestamp_us;
    m.u.m.x = r.x;
    m.u.m.y = r.y;
    m.u.m.pressure = r.pressure;
    m.u.m.flags = (uint8_t)((r.contact ? MEAS_CONTACT : 0) |
                            (enabled(f) ? MEAS_SERVOS_ENABLED : 0));
    f->meas_seq = f->seq;
    f->meas_sent_us = now_us;
    f->answered = 0;
    f->stats.measurements++;
    send(f, &m);
}

uint8_t fw_servo_pulses(const fw_t *f, uint16_t out[SERVO_COUNT])
{
    for (uint8_t i = 0; i < SERVO_COUNT; i++) out[i] = servo_pulse(f->table, i, f->current[i]);
    return enabled(f);
}
