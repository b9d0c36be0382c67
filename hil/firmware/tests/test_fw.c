/* The device's state machine: hil/PROTOCOL.md sections 6, 9 and 10 as the firmware lives
 * them (configuration and refusals, streaming, enable, the firmware's own watchdog). */
#include "helpers.h"

typedef struct {
    fw_t fw;
    capture_t cap;
    uint32_t now;
    film_seq_t reading;
    uint8_t seq;
} rig_t;

static rig_t *rig_new(void)
{
    static rig_t r;
    memset(&r, 0, sizeof r);
    capture_init(&r.cap);
    fw_init(&r.fw, &SERVO_TABLE, capture_tx, &r.cap);
    r.now = 1000;
    r.reading = centre_reading(4);
    return &r;
}

static void tick(rig_t *r, int n)
{
    for (int i = 0; i < n; i++) {
        r->now += FW_TICK_US;
        fw_tick(&r->fw, &r->reading, r->now);
    }
}

static void send_msg(rig_t *r, msg_t m)
{
    m.seq = r->seq++;
    feed_msg(&r->fw, &m, r->now);
}

static const msg_t *last(rig_t *r) { return r->cap.n ? &r->cap.msgs[r->cap.n - 1] : NULL; }

static int count_type(rig_t *r, uint8_t type, int from)
{
    int k = 0;
    for (int i = from; i < r->cap.n; i++) k += r->cap.msgs[i].type == type;
    return k;
}

static void expect_ack(rig_t *r, uint8_t acked_type, uint8_t acked_seq, uint8_t status,
                       uint8_t flags)
{
    const msg_t *m = last(r);
    assert_non_null(m);
    assert_int_equal(m->type, MSG_ACK);
    assert_int_equal(m->u.a.version, PROTOCOL_VERSION);
    assert_int_equal(m->u.a.acked_type, acked_type);
    assert_int_equal(m->u.a.acked_seq, acked_seq);
    assert_int_equal(m->u.a.status, status);
    assert_int_equal(m->u.a.flags, flags);
}

static void boots_quiet_with_the_servos_off(void **state)
{
    (void)state;
    rig_t *r = rig_new();
    tick(r, 50);
    assert_int_equal(r->cap.n, 0); /* streaming is off at boot */
    uint16_t p[6];
    assert_false(fw_servo_pulses(&r->fw, p));
    assert_int_equal(p[0], 3000); /* the rest pose, were they on */
}

static void bad_version_and_bad_values_apply_nothing(void **state)
{
    (void)state;
    rig_t *r = rig_new();
    msg_t c = config_msg(0, CFG_STREAMING | CFG_SERVOS_ENABLED);
    c.u.c.version = 1;
    c.u.c.servo_rate_hz = 0; /* the version is checked first */
    send_msg(r, c);
    expect_ack(r, MSG_CONFIGURATION, 0, STATUS_BAD_VERSION, 0);
    struct { const char *what; uint16_t rate, servo; uint8_t os; uint16_t th, settle, wd;
             uint8_t ok; } cases[] = {
        {"rate 199", 199, 200, 4, 200, 200, 250, 0}, {"rate 201", 201, 200, 4, 200, 200, 250, 0},
        {"servo 49", 200, 49, 4, 200, 200, 250, 0},  {"servo 50", 200, 50, 4, 200, 200, 250, 1},
        {"servo 400", 200, 400, 4, 200, 200, 250, 1}, {"servo 401", 200, 401, 4, 200, 200, 250, 0},
        {"os 0", 200, 200, 0, 200, 200, 250, 0},     {"os 1", 200, 200, 1, 200, 200, 250, 1},
        {"os 16", 200, 200, 16, 200, 100, 250, 1},   {"os 17", 200, 200, 17, 200, 200, 250, 0},
        {"th 0", 200, 200, 4, 0, 200, 250, 0},       {"th 1", 200, 200, 4, 1, 200, 250, 1},
        {"th max", 200, 200, 4, 65535, 200, 250, 1}, {"settle 0", 200, 200, 4, 200, 0, 250, 1},
        {"settle 2001", 200, 200, 1, 200, 2001, 250, 0},
        /* the sequence must fit: 3 settles + 4 n samples of 56 us + 1 ms <= 5 ms */
        {"fits", 200, 200, 16, 200, 250 - 1, 250, 1}, {"too long", 200, 200, 16, 200, 260, 250, 0},
        {"fits 1", 200, 200, 1, 200, 1258, 250, 1},  {"too long 1", 200, 200, 1, 200, 1259, 250, 0},
        {"wd 19", 200, 200, 4, 200, 200, 19, 0},     {"wd 20", 200, 200, 4, 200, 200, 20, 1},
        {"wd 5000", 200, 200, 4, 200, 200, 5000, 1}, {"wd 5001", 200, 200, 4, 200, 200, 5001, 0},
    };
    /* 16 x 4 x 56 = 3584: 3 x 138 fits, 3 x 139 does not */
    cases[15].settle = 138;
    cases[16].settle = 139;
    for (unsigned i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        msg_t m = config_msg(0, 0);
        m.u.c.measurement_rate_hz = cases[i].rate;
        m.u.c.servo_rate_hz = cases[i].servo;
        m.u.c.film_oversampling = cases[i].os;
        m.u.c.film_contact_threshold = cases[i].th;
        m.u.c.film_settle_us = cases[i].settle;
        m.u.c.watchdog_ms = cases[i].wd;
        if (fw_config_in_range(&m.u.c) != cases[i].ok) fail_msg("%s", cases[i].what);
        if (cases[i].ok) continue;
        m.u.c.flags = CFG_STREAMING | CFG_SERVOS_ENABLED;
        uint8_t seq = r->seq;
        send_msg(r, m);
        expect_ack(r, MSG_CONFIGURATION, seq, STATUS_BAD_VALUE, 0);
    }
    /* nothing was applied: still quiet, off, with the boot settings */
    int n = r->cap.n;
    tick(r, 10);
    assert_int_equal(r->cap.n, n);
    assert_int_equal(r->fw.oversampling, FW_DEFAULT_OVERSAMPLING);
    assert_int_equal(r->fw.watchdog_ms, FW_DEFAULT_WATCHDOG_MS);
    assert_int_equal(r->fw.stats.configurations_refused, r->fw.stats.configurations);
}

static void streams_one_measurement_per_tick_with_one_sequence_counter(void **state)
{
    (void)state;
    rig_t *r = rig_new();
    send_msg(r, config_msg(0, CFG_STREAMING));
    expect_ack(r, MSG_CONFIGURATION, 0, STATUS_OK, ACK_STREAMING);
    tick(r, 300);
    assert_int_equal(count_type(r, MSG_MEASUREMENT, 0), 300);
    for (int i = 1; i <= 300; i++) {
        const msg_t *m = &r->cap.msgs[i];
        assert_int_equal(m->seq, (uint8_t)i); /* after the acknowledgement's 0; wraps at 256 */
        assert_int_equal(m->u.m.flags, MEAS_CONTACT);
        assert_true(m->u.m.x == 0 || m->u.m.x == 9 || m->u.m.x == -9); /* the centre +- a bin */
    }
    assert_int_equal(r->cap.dec.c.missing, 0);
    assert_int_equal(r->cap.dec.c.seq_jumps, 0);
    send_msg(r, config_msg(0, 0));
    int n = r->cap.n;
    tick(r, 5);
    assert_int_equal(r->cap.n, n); /* streaming off: quiet again */
}

static void enable_goes_to_the_setpoint_received_while_off(void **state)
{
    (void)state;
    rig_t *r = rig_new();
    send_msg(r, config_msg(0, CFG_STREAMING));
    send_msg(r, setpoint_msg(0, 1000, -1000, 500, 0, 0, 0));
    tick(r, 3);
    uint16_t p[6];
    assert_false(fw_servo_pulses(&r->fw, p)); /* kept, not applied */
    assert_int_equal(r->fw.stats.setpoints_held, 1);
    uint8_t seq = r->seq;
    send_msg(r, config_msg(0, CFG_STREAMING | CFG_SERVOS_ENABLED));
    expect_ack(r, MSG_CONFIGURATION, seq, STATUS_OK, ACK_STREAMING | ACK_SERVOS_ENABLED);
    assert_true(fw_servo_pulses(&r->fw, p));
    assert_int_equal(p[0], 3200);
    assert_int_equal(p[1], 2800);
    assert_int_equal(p[2], 3100);
    tick(r, 1);
    assert_int_equal(last(r)->u.m.flags, MEAS_CONTACT | MEAS_SERVOS_ENABLED);
}

static void enable_without_a_setpoint_holds_where_they_are(void **state)
{
    (void)state;
    rig_t *r = rig_new();
    send_msg(r, config_msg(0, CFG_SERVOS_ENABLED));
    uint16_t p[6];
    assert_true(fw_servo_pulses(&r->fw, p));
    for (int i = 0; i < 6; i++) assert_int_equal(p[i], 3000);
    send_msg(r, config_msg(0, 0));
    assert_false(fw_servo_pulses(&r->fw, p));
}

static void setpoints_are_slew_limited_and_the_last_is_held(void **state)
{
    (void)state;
    rig_t *r = rig_new();
    send_msg(r, config_msg(0, CFG_SERVOS_ENABLED));
    send_msg(r, setpoint_msg(0, 3000, 0, 0, 0, 0, -1500));
    int16_t prev = r->fw.current[0];
    for (int k = 0; k < 20; k++) {
        tick(r, 1);
        int16_t step = (int16_t)(r->fw.current[0] - prev);
        assert_true(step >= 0 && step <= SERVO_TABLE.max_step_cdeg);
        prev = r->fw.current[0];
        send_msg(r, setpoint_msg(0, 3000, 0, 0, 0, 0, -1500)); /* the PC repeats it */
    }
    assert_int_equal(r->fw.current[0], 3000);
    assert_int_equal(r->fw.current[5], -1500);
    uint16_t p[6];
    fw_servo_pulses(&r->fw, p);
    assert_int_equal(p[0], 3600);
    assert_int_equal(p[5], 2700);
}

static void out_of_limit_setpoints_are_refused_whole(void **state)
{
    (void)state;
    rig_t *r = rig_new();
    send_msg(r, setpoint_msg(0, 7501, 0, 0, 0, 0, 0)); /* while off: not kept either */
    assert_false(r->fw.has_held);
    send_msg(r, config_msg(0, CFG_SERVOS_ENABLED));
    uint32_t t0 = r->now;
    for (int k = 0; k < 60; k++) {
        send_msg(r, setpoint_msg(0, 100, 0, 0, 0, 0, -7600));
        tick(r, 1);
    }
    assert_int_equal(r->fw.current[0], 0); /* nothing of it was applied */
    assert_int_equal(r->fw.stats.setpoints_refused, 61);
    /* and it fed no watchdog: 250 ms after the enable it fired */
    assert_int_equal(r->fw.stats.watchdog_trips, 1);
    assert_true(r->now - t0 >= 250000);
}

static void firmware_watchdog_holds_levels_disables_and_reports_fault(void **state)
{
    (void)state;
    rig_t *r = rig_new();
    send_msg(r, config_msg(0, CFG_STREAMING));
    send_msg(r, setpoint_msg(0, 0, 0, 0, 0, 0, 0)); /* the level pose, before enabling */
    send_msg(r, config_msg(0, CFG_STREAMING | CFG_SERVOS_ENABLED));
    uint32_t quiet_from = 0;
    for (int k = 0; k < 40; k++) { /* the PC drives the plate away from level */
        send_msg(r, setpoint_msg(0, (int16_t)(100 * k), (int16_t)(-50 * k), 0, 0, 0, 0));
        quiet_from = r->now; /* the last setpoint */
        tick(r, 1);
    }
    int16_t held = r->fw.current[0];
    assert_int_equal(held, 3900);
    int ticks = 0;
    int from = r->cap.n;
    for (;;) {
        int16_t prev_hold = r->fw.current[0];
        tick(r, 1);
        ticks++;
        if (r->fw.state != FW_ON) {
            /* the tick the watchdog fired in already takes the first step */
            assert_int_equal(prev_hold - r->fw.current[0], SERVO_TABLE.max_step_cdeg);
            break;
        }
        assert_int_equal(r->fw.current[0], held); /* the last setpoint is held meanwhile */
        assert_true(ticks < 1000);
    }
    assert_int_equal(r->fw.state, FW_SAFING);
    assert_true(r->now - quiet_from >= 250000);     /* never early */
    assert_true(r->now - quiet_from < 250000 + FW_TICK_US);
    int16_t prev = r->fw.current[0];
    int slewing = 1;
    while (r->fw.state == FW_SAFING) {
        send_msg(r, setpoint_msg(0, 7000, 7000, 7000, 7000, 7000, 7000)); /* too late */
        tick(r, 1);
        slewing++;
        int16_t step = (int16_t)(prev - r->fw.current[0]);
        assert_true(step >= 0 && step <= SERVO_TABLE.max_step_cdeg);
        prev = r->fw.current[0];
        assert_true(slewing <= 200);
    }
    assert_int_equal(r->fw.state, FW_FAULT);
    assert_int_equal(r->fw.current[0], 0); /* at the safe pose: the level setpoint */
    /* 3900 / 270 = 15 steps, then FW_SAFING_SETTLE_TICKS at the pose */
    assert_int_equal(slewing, 15 + FW_SAFING_SETTLE_TICKS);
    /* one unsolicited FAULT report, then streaming goes on with the servos off */
    int acks = 0;
    for (int i = from; i < r->cap.n; i++) {
        const msg_t *m = &r->cap.msgs[i];
        if (m->type == MSG_ACK) {
            acks++;
            assert_int_equal(m->u.a.acked_type, 0);
            assert_int_equal(m->u.a.acked_seq, 0);
            assert_int_equal(m->u.a.status, STATUS_FAULT);
            assert_int_equal(m->u.a.flags, ACK_STREAMING);
        }
    }
    assert_int_equal(acks, 1);
    tick(r, 3);
    assert_int_equal(last(r)->u.m.flags, MEAS_CONTACT);
    uint16_t p[6];
    assert_false(fw_servo_pulses(&r->fw, p));
    /* setpoints after the watchdog fired are not applied, nor kept for the next enable */
    send_msg(r, setpoint_msg(0, 5000, 0, 0, 0, 0, 0));
    assert_int_equal(r->fw.held[0], 0);
    assert_true(r->fw.stats.setpoints_ignored >= (uint32_t)slewing);
    /* the next valid configuration clears the fault and is answered as usual */
    uint8_t seq = r->seq;
    send_msg(r, config_msg(0, CFG_STREAMING));
    expect_ack(r, MSG_CONFIGURATION, seq, STATUS_OK, ACK_STREAMING);
    assert_int_equal(r->fw.state, FW_OFF);
    send_msg(r, config_msg(0, CFG_STREAMING | CFG_SERVOS_ENABLED));
    assert_int_equal(r->fw.state, FW_ON);
}

static void watchdog_safe_pose_without_a_setpoint_is_the_enable_pose(void **state)
{
    (void)state;
    rig_t *r = rig_new();
    send_msg(r, config_msg(0, CFG_SERVOS_ENABLED));
    for (int k = 0; k < 10; k++) {
        send_msg(r, setpoint_msg(0, -2000, 0, 0, 0, 0, 0));
        tick(r, 1);
    }
    while (r->fw.state != FW_FAULT) tick(r, 1);
    assert_int_equal(r->fw.current[0], SERVO_TABLE.ch[0].rest_cdeg);
}

static void watchdog_gives_up_the_slew_after_one_second(void **state)
{
    (void)state;
    static servo_table_t slow;
    slow = SERVO_TABLE;
    slow.max_step_cdeg = 10; /* 2 degrees per second: the safe pose is out of reach */
    rig_t *r = rig_new();
    fw_init(&r->fw, &slow, capture_tx, &r->cap);
    send_msg(r, setpoint_msg(0, 0, 0, 0, 0, 0, 0));
    send_msg(r, config_msg(0, CFG_SERVOS_ENABLED));
    for (int k = 0; k < 400; k++) {
        send_msg(r, setpoint_msg(0, 4000, 0, 0, 0, 0, 0));
        tick(r, 1);
    }
    while (r->fw.state == FW_ON) tick(r, 1);
    uint32_t fired = r->now;
    while (r->fw.state == FW_SAFING) tick(r, 1);
    assert_int_equal(r->now - fired, FW_SAFING_MAX_US);
    assert_true(r->fw.current[0] > 0); /* not there, but off: at most 1 s of slewing */
    expect_ack(r, 0, 0, STATUS_FAULT, 0);
}

static void a_configuration_during_the_slew_hands_the_servos_back(void **state)
{
    (void)state;
    rig_t *r = rig_new();
    send_msg(r, config_msg(0, CFG_SERVOS_ENABLED));
    send_msg(r, setpoint_msg(0, 3000, 0, 0, 0, 0, 0));
    tick(r, 20);
    while (r->fw.state == FW_ON) tick(r, 1);
    tick(r, 2);
    assert_int_equal(r->fw.state, FW_SAFING);
    int16_t here = r->fw.current[0];
    send_msg(r, config_msg(0, CFG_SERVOS_ENABLED));
    assert_int_equal(r->fw.state, FW_ON);
    tick(r, 5);
    assert_int_equal(r->fw.current[0], here); /* it stays, and setpoints apply again */
    send_msg(r, setpoint_msg(0, 0, 0, 0, 0, 0, 0));
    tick(r, 1);
    assert_true(r->fw.current[0] < here);
    /* a disabling configuration during the slew: off at once, no FAULT report */
    while (r->fw.state == FW_ON) tick(r, 1);
    int n = r->cap.n;
    send_msg(r, config_msg(0, 0));
    assert_int_equal(r->fw.state, FW_OFF);
    tick(r, 300);
    assert_int_equal(count_type(r, MSG_ACK, n), 1); /* the configuration's own */
}

static void rx_errors_count_bad_frames_and_saturate(void **state)
{
    (void)state;
    rig_t *r = rig_new();
    const uint8_t junk[] = {0xC0, 0x41, 0x42, 0x43, 0x44, 0xC0, 0xDB, 0x01, 0xC0};
    feed_frame(&r->fw, junk, sizeof junk, r->now); /* a CRC error, a bad escape */
    send_msg(r, config_msg(0, 0));
    assert_int_equal(last(r)->u.a.rx_errors, 2);
    const uint8_t bad[] = {0x41, 0x42, 0x43, 0x44, 0xC0};
    for (int i = 0; i < 70000; i++) feed_frame(&r->fw, bad, sizeof bad, r->now);
    send_msg(r, config_msg(0, 0));
    assert_int_equal(last(r)->u.a.rx_errors, 65535);
    /* a platform -> PC message is no error, and no reply */
    msg_t m;
    memset(&m, 0, sizeof m);
    m.type = MSG_MEASUREMENT;
    int n = r->cap.n;
    send_msg(r, m);
    assert_int_equal(r->cap.n, n);
    assert_int_equal(r->fw.stats.wrong_direction, 1);
}

static void answers_to_measurements_are_timed(void **state)
{
    (void)state;
    rig_t *r = rig_new();
    send_msg(r, config_msg(0, CFG_STREAMING | CFG_SERVOS_ENABLED));
    for (int k = 0; k < 10; k++) {
        tick(r, 1);
        msg_t s = setpoint_msg(0, 0, 0, 0, 0, 0, 0);
        s.u.s.reply_to = last(r)->seq;
        s.u.s.flags = k < 5 ? SETP_REPLY : 0; /* without the flag reply_to means nothing */
        r->now += 700;
        send_msg(r, s);
        r->now -= 700;
    }
    assert_int_equal(r->fw.stats.answered, 5);
    assert_int_equal(r->fw.stats.answer_max_us, 700);
    assert_int_equal(r->fw.stats.unanswered, 4);
}

static void blocks_of_bytes_act_as_the_bytes_one_by_one(void **state)
{
    (void)state;
    /* one session, a line of configurations, setpoints (some out of limits), junk and
     * ticks: byte by byte into one firmware, in blocks of every length into another */
    static fw_t one, blocks;
    static capture_t cap_one, cap_blocks;
    capture_init(&cap_one);
    capture_init(&cap_blocks);
    fw_init(&one, &SERVO_TABLE, capture_tx, &cap_one);
    fw_init(&blocks, &SERVO_TABLE, capture_tx, &cap_blocks);
    film_seq_t reading = centre_reading(4);
    uint32_t now = 1000, seed = 3;
    uint8_t seq = 0;
    for (int step = 0; step < 400; step++) {
        uint8_t line[8 * MSG_MAX_FRAME + 16];
        uint16_t n = 0;
        seed = seed * 1103515245u + 12345u;
        for (uint32_t k = 0; k < 1u + (seed >> 16) % 6u; k++) {
            seed = seed * 1103515245u + 12345u;
            uint32_t r = seed >> 8;
            msg_t m;
            if (r % 9 == 0) {
                m = config_msg(0, (uint8_t)((r >> 4) & 3u));
            } else {
                int16_t a = (int16_t)((int32_t)(r % 16000u) - 8000);
                m = setpoint_msg(0, a, (int16_t)-a, 100, 0, (int16_t)(a / 2), 0);
                m.u.s.flags = (r >> 3) & 1u ? SETP_REPLY : 0;
                m.u.s.reply_to = (uint8_t)(seq - 1u);
            }
            m.seq = seq++;
            n = (uint16_t)(n + msg_encode_frame(&m, line + n));
            if (r % 13 == 0) line[n - 3] ^= 0x10; /* a CRC error */
            if (r % 17 == 0) line[n++] = 0x55;    /* noise before the next frame */
        }
        uint32_t configurations = one.stats.configurations;
        for (uint16_t i = 0; i < n; i++) fw_rx_byte(&one, line[i], now);
        uint16_t i = 0;
        int configured = 0;
        while (i < n) {
            seed = seed * 1103515245u + 12345u;
            uint16_t len = (uint16_t)(1u + (seed >> 16) % 40u);
            if (len > n - i) len = (uint16_t)(n - i);
            configured |= fw_rx_block(&blocks, line + i, len, now);
            i = (uint16_t)(i + len);
        }
        /* it says when a Configuration came (the board applies the settings then) */
        assert_int_equal(configured, one.stats.configurations != configurations);
        now += FW_TICK_US;
        fw_tick(&one, &reading, now);
        fw_tick(&blocks, &reading, now);
        assert_int_equal(one.state, blocks.state);
        assert_memory_equal(one.current, blocks.current, sizeof one.current);
    }
    assert_memory_equal(&one.stats, &blocks.stats, sizeof one.stats);
    assert_memory_equal(&one.dec.c, &blocks.dec.c, sizeof one.dec.c);
    assert_int_equal(fw_rx_errors(&one), fw_rx_errors(&blocks));
    assert_true(one.stats.setpoints > 500 && one.stats.configurations > 50);
    assert_true(one.dec.c.crc_errors > 10);
    assert_int_equal(cap_one.n, cap_blocks.n);
    for (int k = 0; k < cap_one.n; k++) {
        const msg_t *a = &cap_one.msgs[k], *b = &cap_blocks.msgs[k];
        assert_int_equal(a->type, b->type);
        assert_int_equal(a->seq, b->seq);
        if (a->type == MSG_ACK) {
            assert_int_equal(a->u.a.status, b->u.a.status);
            assert_int_equal(a->u.a.flags, b->u.a.flags);
            assert_int_equal(a->u.a.rx_errors, b->u.a.rx_errors);
        } else {
            assert_int_equal(a->u.m.flags, b->u.m.flags);
        }
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(boots_quiet_with_the_servos_off),
        cmocka_unit_test(bad_version_and_bad_values_apply_nothing),
        cmocka_unit_test(streams_one_measurement_per_tick_with_one_sequence_counter),
        cmocka_unit_test(enable_goes_to_the_setpoint_received_while_off),
        cmocka_unit_test(enable_without_a_setpoint_holds_where_they_are),
        cmocka_unit_test(setpoints_are_slew_limited_and_the_last_is_held),
        cmocka_unit_test(out_of_limit_setpoints_are_refused_whole),
        cmocka_unit_test(firmware_watchdog_holds_levels_disables_and_reports_fault),
        cmocka_unit_test(watchdog_safe_pose_without_a_setpoint_is_the_enable_pose),
        cmocka_unit_test(watchdog_gives_up_the_slew_after_one_second),
        cmocka_unit_test(a_configuration_during_the_slew_hands_the_servos_back),
        cmocka_unit_test(rx_errors_count_bad_frames_and_saturate),
        cmocka_unit_test(answers_to_measurements_are_timed),
        cmocka_unit_test(blocks_of_bytes_act_as_the_bytes_one_by_one),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
