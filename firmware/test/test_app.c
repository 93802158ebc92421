/* Application loop tests on the host board: host-driven inference, fail-safes, watchdog,
 * telemetry, model update with atomic swap and rollback, sonar mode, the drive modes. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <cmocka.h>

#include "golden/infer_vectors.h"
#include "host_board.h"
#include "navhd/app.h"
#include "navhd/crc32.h"

static navhd_app_t app;
static size_t tx_read; /* how much of host_board.tx the test has parsed */

typedef struct {
    uint8_t type;
    navhd_msg_t msg;
} frame_t;

/* Parse the frames the firmware sent since the last call. */
static size_t take_frames(frame_t *out, size_t cap)
{
    static navhd_frame_decoder_t dec;
    size_t n = 0;
    for (; tx_read < host_board.tx_len; ++tx_read) {
        navhd_msg_t msg;
        navhd_status_t st = navhd_frame_feed(&dec, host_board.tx[tx_read], &msg);
        if (st == NAVHD_OK && n < cap) {
            out[n].type = dec.type;
            out[n].msg = msg;
            n++;
        } else if (st != NAVHD_PENDING) {
            fail_msg("firmware sent a malformed frame: status %d", st);
        }
    }
    return n;
}

/* Move the clock to ms, poll, and return the Telemetry the firmware sent (the last frame). */
static navhd_telemetry_t telemetry_at(uint32_t ms)
{
    host_board.now_ms = ms;
    navhd_app_poll(&app);
    frame_t f[8];
    size_t n = take_frames(f, 8);
    if (n == 0 || f[n - 1].type != NAVHD_MSG_TELEMETRY) fail_msg("no Telemetry at %u ms", ms);
    return f[n - 1].msg.telemetry;
}

static void send_msg(uint8_t type, uint8_t seq, const navhd_msg_t *msg)
{
    uint8_t buf[NAVHD_FRAME_MAX_ENCODED];
    size_t len;
    assert_int_equal(navhd_frame_encode(type, seq, msg, buf, sizeof buf, &len), NAVHD_OK);
    host_board_send(buf, len);
}

static int setup(void **state)
{
    (void)state;
    host_board_reset();
    tx_read = 0;
    assert_int_equal(navhd_app_init(&app, golden_shipped_blob, sizeof golden_shipped_blob),
                     NAVHD_OK);
    frame_t f[4];
    assert_int_equal(take_frames(f, 4), 1);
    assert_int_equal(f[0].type, NAVHD_MSG_HELLO);
    assert_int_equal(f[0].msg.hello.model_version, app.model.version);
    assert_int_equal(f[0].msg.hello.num_sensors, 8);
    return 0;
}

static navhd_msg_t ranges(float r)
{
    navhd_msg_t m;
    memset(&m, 0, sizeof m);
    m.range_array.header.sec = 5;
    m.range_array.header.nanosec = 6;
    m.range_array.ranges_count = 8;
    for (int j = 0; j < 8; ++j) m.range_array.ranges[j] = r * (float)(j + 1) / 8.0f;
    return m;
}

static void test_host_frame_answered_with_action(void **state)
{
    (void)state;
    navhd_msg_t m = ranges(3.0f);
    send_msg(NAVHD_MSG_RANGE_ARRAY, 0, &m);
    navhd_app_poll(&app);
    frame_t f[4];
    assert_int_equal(take_frames(f, 4), 1);
    assert_int_equal(f[0].type, NAVHD_MSG_ACTION);
    const navhd_action_t *a = &f[0].msg.action;
    assert_int_equal(a->header.sec, 5);
    assert_int_equal(a->header.nanosec, 6);
    assert_int_equal(a->reason, NAVHD_ACTION_REASON_GREEDY);
    assert_int_equal(a->source, NAVHD_ACTION_SOURCE_FIRMWARE);
    /* the same action as the core on the same normalized input */
    int16_t s[8];
    for (int j = 0; j < 8; ++j) {
        s[j] = navhd_normalize_q15(navhd_range_m_to_mm(m.range_array.ranges[j]),
                                   app.model.max_range_mm[j]);
    }
    int32_t scores[4];
    uint8_t best;
    assert_int_equal(navhd_infer(&app.model, s, 8, scores, 4, &best), NAVHD_OK);
    assert_int_equal(a->action, best);
    assert_true(a->scores[best] == (float)scores[best] * app.model.score_scale);
    assert_true(host_board.motor_calls >= 2);
}

static void test_fail_safes(void **state)
{
    (void)state;
    host_board.now_ms = 600; /* the first Telemetry (1000 ms) then comes before the watchdog */
    navhd_msg_t m = ranges(2.0f);
    m.range_array.ranges_count = 7;
    send_msg(NAVHD_MSG_RANGE_ARRAY, 0, &m);
    m = ranges(2.0f);
    m.range_array.ranges[0] = m.range_array.ranges[3] = m.range_array.ranges[5] = NAN;
    send_msg(NAVHD_MSG_RANGE_ARRAY, 1, &m);
    m.range_array.ranges[5] = INFINITY; /* two unknown: still inferred */
    send_msg(NAVHD_MSG_RANGE_ARRAY, 2, &m);
    navhd_app_poll(&app);
    frame_t f[4];
    assert_int_equal(take_frames(f, 4), 3);
    assert_int_equal(f[0].msg.action.reason, NAVHD_ACTION_REASON_MALFORMED);
    assert_int_equal(f[0].msg.action.action, NAVHD_ACTION_STOP);
    assert_true(isnan(f[0].msg.action.scores[0]));
    assert_int_equal(f[1].msg.action.reason, NAVHD_ACTION_REASON_UNKNOWN);
    assert_int_equal(f[1].msg.action.action, NAVHD_ACTION_STOP);
    assert_int_equal(f[2].msg.action.reason, NAVHD_ACTION_REASON_GREEDY);
    /* Telemetry keeps the last fail-safe's reason after a greedy answer; no host Action, so no
     * host counter moved */
    navhd_telemetry_t t = telemetry_at(1000);
    assert_int_equal(t.stop_reason, NAVHD_ACTION_REASON_UNKNOWN);
    assert_int_equal(t.host_action_timeouts, 0);
    assert_int_equal(t.malformed_actions, 0);
}

static void test_watchdog_and_telemetry(void **state)
{
    (void)state;
    /* find an input the model answers with a moving action */
    navhd_msg_t m;
    int found = 0;
    for (int i = 1; i <= 40 && !found; ++i) {
        m = ranges(0.1f * (float)i);
        navhd_action_t a;
        navhd_app_decide(&app, &m.range_array, &a);
        found = a.action != NAVHD_ACTION_STOP;
    }
    assert_true(found);
    send_msg(NAVHD_MSG_RANGE_ARRAY, 0, &m);
    navhd_app_poll(&app);
    assert_true(host_board.left != 0 || host_board.right != 0);
    host_board.now_ms = 500;
    navhd_app_poll(&app);
    assert_true(host_board.left != 0 || host_board.right != 0); /* 500 ms is still in time */
    host_board.now_ms = 501;
    navhd_app_poll(&app);
    assert_int_equal(host_board.left, 0);
    assert_int_equal(host_board.right, 0);
    assert_int_equal(app.watchdog_trips, 1);
    host_board.now_ms = 700;
    navhd_app_poll(&app);
    assert_int_equal(app.watchdog_trips, 1); /* one trip per stall, not one per poll */
    /* a corrupt frame, then the report */
    uint8_t bad[] = {0x03, 0x02, 0x01, 0x05, 0x00};
    host_board_send(bad, sizeof bad);
    host_board.now_ms = 1000;
    navhd_app_poll(&app);
    frame_t f[8];
    size_t n = take_frames(f, 8);
    assert_true(n >= 2);
    assert_int_equal(f[n - 1].type, NAVHD_MSG_TELEMETRY);
    const navhd_telemetry_t *t = &f[n - 1].msg.telemetry;
    assert_int_equal(t->uptime_ms, 1000);
    assert_int_equal(t->watchdog_trips, 1);
    assert_int_equal(t->frames_received, 1);
    assert_int_equal(t->frames_dropped, 1);
    assert_int_equal(t->model_version, app.model.version);
    assert_int_equal(t->header.sec, 1);
    assert_int_equal(t->stop_reason, NAVHD_ACTION_REASON_STALE);
    assert_int_equal(t->host_action_timeouts, 0); /* an on-board trip */
    assert_int_equal(t->malformed_actions, 0);
}

/* A second model: the shipped blob with a new version and CRC, sent in chunks. */
static uint8_t new_blob[sizeof golden_shipped_blob] __attribute__((aligned(4)));

static void make_new_blob(uint32_t version)
{
    memcpy(new_blob, golden_shipped_blob, sizeof new_blob);
    memcpy(new_blob + 8, &version, 4);
    new_blob[400] ^= 0x11; /* change a weight too */
    uint32_t crc = navhd_crc32_update(0, new_blob, sizeof new_blob - 4);
    memcpy(new_blob + sizeof new_blob - 4, &crc, 4);
}

static void send_update(uint32_t version, uint32_t crc, size_t skip_chunk)
{
    uint8_t seq = 10;
    size_t idx = 0;
    for (size_t off = 0; off < sizeof new_blob; off += NAVHD_MODEL_CHUNK_MAX_CHUNK, ++idx) {
        if (idx == skip_chunk) continue;
        navhd_msg_t m;
        memset(&m, 0, sizeof m);
        navhd_model_chunk_t *c = &m.model_chunk;
        c->model_version = version;
        c->total_size = sizeof new_blob;
        c->offset = (uint32_t)off;
        c->crc32 = crc;
        size_t left = sizeof new_blob - off;
        c->data_count = (uint8_t)(left < 192u ? left : 192u);
        memcpy(c->data, new_blob + off, c->data_count);
        send_msg(NAVHD_MSG_MODEL_CHUNK, seq++, &m);
        navhd_app_poll(&app); /* keep the host queue short, as a paced sender would */
    }
}

static uint32_t last_hello_version(void)
{
    frame_t f[64];
    size_t n = take_frames(f, 64);
    for (size_t i = n; i-- > 0;) {
        if (f[i].type == NAVHD_MSG_HELLO) return f[i].msg.hello.model_version;
    }
    fail_msg("no Hello after the update");
    return 0;
}

static void test_model_update_swap_and_rollback(void **state)
{
    (void)state;
    const uint32_t old_version = app.model.version;
    make_new_blob(old_version + 1);
    uint32_t crc = navhd_crc32_update(0, new_blob, sizeof new_blob);
    send_update(old_version + 1, crc, SIZE_MAX);
    assert_int_equal(last_hello_version(), old_version + 1);
    assert_int_equal(app.model.version, old_version + 1);
    assert_ptr_equal(app.model_blob, app.slots[0]);
    /* the new model answers */
    navhd_msg_t m = ranges(1.0f);
    send_msg(NAVHD_MSG_RANGE_ARRAY, 40, &m);
    navhd_app_poll(&app);
    frame_t f[4];
    assert_int_equal(take_frames(f, 4), 1);
    assert_int_equal(f[0].msg.action.model_version, old_version + 1);

    /* wrong whole-blob CRC: rolled back, the running model untouched */
    make_new_blob(old_version + 2);
    send_update(old_version + 2, crc ^ 1u, SIZE_MAX);
    assert_int_equal(last_hello_version(), old_version + 1);
    assert_ptr_equal(app.model_blob, app.slots[0]);
    /* a missing chunk: refused at the gap */
    make_new_blob(old_version + 3);
    send_update(old_version + 3, navhd_crc32_update(0, new_blob, sizeof new_blob), 5);
    assert_int_equal(last_hello_version(), old_version + 1);
    assert_int_equal(app.model.version, old_version + 1);
    /* and a good one after the failures swaps into the other slot */
    send_update(old_version + 3, navhd_crc32_update(0, new_blob, sizeof new_blob), SIZE_MAX);
    assert_int_equal(last_hello_version(), old_version + 3);
    assert_ptr_equal(app.model_blob, app.slots[1]);
    assert_true(app.refused >= 2);
}

static void test_oversize_update_refused(void **state)
{
    (void)state;
    navhd_msg_t m;
    memset(&m, 0, sizeof m);
    m.model_chunk.model_version = 99;
    m.model_chunk.total_size = NAVHD_MODEL_BLOB_MAX + 1u;
    m.model_chunk.data_count = 4;
    send_msg(NAVHD_MSG_MODEL_CHUNK, 0, &m);
    navhd_app_poll(&app);
    assert_int_not_equal(last_hello_version(), 99);
    assert_int_equal(app.refused, 1);
}

static void test_sonar_mode(void **state)
{
    (void)state;
    host_board.sensors = 1;
    for (int j = 0; j < 8; ++j) host_board.sonar_mm[j] = (uint16_t)(300 * (j + 1));
    host_board.sonar_mm[7] = NAVHD_RANGE_NO_ECHO;
    host_board.now_ms = 200;
    navhd_app_poll(&app);
    frame_t f[4];
    assert_int_equal(take_frames(f, 4), 2);
    assert_int_equal(f[0].type, NAVHD_MSG_RANGE_ARRAY);
    assert_int_equal(f[0].msg.range_array.ranges_count, 8);
    assert_true(f[0].msg.range_array.ranges[1] == 0.6f);
    assert_true(isinf(f[0].msg.range_array.ranges[7]));
    assert_int_equal(f[1].type, NAVHD_MSG_ACTION);
    assert_int_equal(f[1].msg.action.reason, NAVHD_ACTION_REASON_GREEDY);
    /* a host frame switches the loop to host-driven: no more sonar sampling */
    navhd_msg_t m = ranges(1.0f);
    send_msg(NAVHD_MSG_RANGE_ARRAY, 0, &m);
    host_board.now_ms = 400;
    navhd_app_poll(&app);
    assert_int_equal(take_frames(f, 4), 1);
    assert_int_equal(f[0].type, NAVHD_MSG_ACTION);
}

static void test_hello_answered(void **state)
{
    (void)state;
    navhd_msg_t m;
    memset(&m, 0, sizeof m);
    m.hello.protocol_version = 1;
    send_msg(NAVHD_MSG_HELLO, 0, &m);
    navhd_app_poll(&app);
    assert_int_equal(last_hello_version(), app.model.version);
}

/* --- drive modes: the on-board model (default) or host Actions ------------------------------ */

static void set_drive_mode(uint8_t mode, uint8_t seq)
{
    navhd_msg_t m;
    memset(&m, 0, sizeof m);
    m.drive_mode.mode = mode;
    send_msg(NAVHD_MSG_DRIVE_MODE, seq, &m);
}

static navhd_msg_t host_action(uint8_t action, uint8_t source)
{
    navhd_msg_t m;
    memset(&m, 0, sizeof m);
    m.action.header.sec = 40;
    m.action.action = action;
    m.action.source = source;
    m.action.reason = NAVHD_ACTION_REASON_GREEDY;
    return m;
}

/* Switch to host mode and check the answer (the mode now running) and the standstill. */
static void enter_host_mode(void)
{
    set_drive_mode(NAVHD_DRIVE_MODE_HOST, 0);
    navhd_app_poll(&app);
    frame_t f[4];
    assert_int_equal(take_frames(f, 4), 1);
    assert_int_equal(f[0].type, NAVHD_MSG_DRIVE_MODE);
    assert_int_equal(f[0].msg.drive_mode.mode, NAVHD_DRIVE_MODE_HOST);
    assert_int_equal(host_board.left, 0);
    assert_int_equal(host_board.right, 0);
}

static void test_onboard_mode_ignores_host_actions(void **state)
{
    (void)state;
    navhd_msg_t m = host_action(NAVHD_ACTION_FORWARD, NAVHD_ACTION_SOURCE_POLICY);
    send_msg(NAVHD_MSG_ACTION, 0, &m);
    navhd_app_poll(&app);
    frame_t f[4];
    assert_int_equal(take_frames(f, 4), 0);
    assert_int_equal(host_board.left, 0);
    assert_int_equal(host_board.right, 0);
    assert_int_equal(app.refused, 1);
    m = ranges(3.0f); /* and the model still answers frames */
    host_board.now_ms = 600; /* the first Telemetry (1000 ms) then comes before the watchdog */
    send_msg(NAVHD_MSG_RANGE_ARRAY, 1, &m);
    navhd_app_poll(&app);
    assert_int_equal(take_frames(f, 4), 1);
    assert_int_equal(f[0].msg.action.source, NAVHD_ACTION_SOURCE_FIRMWARE);
    assert_int_equal(f[0].msg.action.reason, NAVHD_ACTION_REASON_GREEDY);
    /* refused, not malformed: on board no host Action is judged, nothing stopped */
    navhd_telemetry_t t = telemetry_at(1000);
    assert_int_equal(t.stop_reason, NAVHD_TELEMETRY_STOP_REASON_NONE);
    assert_int_equal(t.malformed_actions, 0);
    assert_int_equal(t.host_action_timeouts, 0);
    assert_int_equal(t.watchdog_trips, 0);
}

static void test_host_mode_obeys_fresh_actions_only(void **state)
{
    (void)state;
    enter_host_mode();
    navhd_msg_t m = host_action(NAVHD_ACTION_FORWARD_LEFT, NAVHD_ACTION_SOURCE_TELEOP);
    send_msg(NAVHD_MSG_ACTION, 1, &m);
    navhd_app_poll(&app);
    frame_t f[4];
    assert_int_equal(take_frames(f, 4), 0); /* obeyed silently: the host knows what it sent */
    assert_int_equal(host_board.left, NAVHD_MOTOR_SPEED / 2);
    assert_int_equal(host_board.right, NAVHD_MOTOR_SPEED);
    host_board.now_ms = 300;
    m = host_action(NAVHD_ACTION_FORWARD, NAVHD_ACTION_SOURCE_POLICY);
    send_msg(NAVHD_MSG_ACTION, 2, &m);
    navhd_app_poll(&app);
    host_board.now_ms = 800; /* 500 ms after the last one: still fresh */
    navhd_app_poll(&app);
    assert_int_equal(host_board.left, NAVHD_MOTOR_SPEED);
    assert_int_equal(take_frames(f, 4), 0);
    host_board.now_ms = 801; /* the host fell silent */
    navhd_app_poll(&app);
    assert_int_equal(host_board.left, 0);
    assert_int_equal(host_board.right, 0);
    assert_int_equal(take_frames(f, 4), 1);
    assert_int_equal(f[0].type, NAVHD_MSG_ACTION);
    const navhd_action_t *a = &f[0].msg.action;
    assert_int_equal(a->action, NAVHD_ACTION_STOP);
    assert_int_equal(a->reason, NAVHD_ACTION_REASON_STALE);
    assert_int_equal(a->source, NAVHD_ACTION_SOURCE_FIRMWARE);
    assert_int_equal(a->model_version, 0);
    assert_true(isnan(a->scores[0]));
    assert_int_equal(a->header.sec, 0); /* the firmware's uptime: 801 ms */
    assert_int_equal(a->header.nanosec, 801000000u);
    host_board.now_ms = 1000;
    navhd_app_poll(&app);
    assert_int_equal(take_frames(f, 4), 1); /* one STOP per silence; then the telemetry */
    assert_int_equal(f[0].type, NAVHD_MSG_TELEMETRY);
    assert_int_equal(f[0].msg.telemetry.watchdog_trips, 1);
    assert_int_equal(f[0].msg.telemetry.frames_dropped, 0);
    assert_int_equal(f[0].msg.telemetry.stop_reason, NAVHD_ACTION_REASON_STALE);
    assert_int_equal(f[0].msg.telemetry.host_action_timeouts, 1);
    assert_int_equal(f[0].msg.telemetry.malformed_actions, 0);
    /* a host STOP is obeyed and leaves nothing for the watchdog */
    m = host_action(NAVHD_ACTION_FORWARD, NAVHD_ACTION_SOURCE_POLICY);
    send_msg(NAVHD_MSG_ACTION, 3, &m);
    m = host_action(NAVHD_ACTION_STOP, NAVHD_ACTION_SOURCE_POLICY);
    send_msg(NAVHD_MSG_ACTION, 4, &m);
    navhd_app_poll(&app);
    assert_int_equal(host_board.left, 0);
    host_board.now_ms = 1600;
    navhd_app_poll(&app);
    assert_int_equal(app.watchdog_trips, 1);
    assert_int_equal(telemetry_at(2000).host_action_timeouts, 1);
}

static void test_host_mode_malformed_action_stops(void **state)
{
    (void)state;
    enter_host_mode();
    const navhd_msg_t bad[] = {
        host_action(NAVHD_ACTION_NUM_ACTIONS, NAVHD_ACTION_SOURCE_POLICY), /* no such action */
        host_action(NAVHD_ACTION_FORWARD, NAVHD_ACTION_SOURCE_FIRMWARE),   /* not the host's */
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; ++i) {
        navhd_msg_t m = host_action(NAVHD_ACTION_FORWARD, NAVHD_ACTION_SOURCE_POLICY);
        send_msg(NAVHD_MSG_ACTION, (uint8_t)(2 * i + 1), &m);
        send_msg(NAVHD_MSG_ACTION, (uint8_t)(2 * i + 2), &bad[i]);
        navhd_app_poll(&app);
        assert_int_equal(host_board.left, 0);
        assert_int_equal(host_board.right, 0);
        frame_t f[4];
        assert_int_equal(take_frames(f, 4), 1);
        assert_int_equal(f[0].msg.action.action, NAVHD_ACTION_STOP);
        assert_int_equal(f[0].msg.action.reason, NAVHD_ACTION_REASON_MALFORMED);
        assert_int_equal(f[0].msg.action.source, NAVHD_ACTION_SOURCE_FIRMWARE);
        assert_int_equal(app.refused, i + 1);
    }
    navhd_telemetry_t t = telemetry_at(1000); /* says why the motors stopped, and how often */
    assert_int_equal(t.stop_reason, NAVHD_ACTION_REASON_MALFORMED);
    assert_int_equal(t.malformed_actions, 2);
    assert_int_equal(t.host_action_timeouts, 0);
    assert_int_equal(t.watchdog_trips, 0);
    /* a corrupt Action frame is no Action at all: counted, and the watchdog still stops */
    navhd_msg_t m = host_action(NAVHD_ACTION_FORWARD, NAVHD_ACTION_SOURCE_POLICY);
    send_msg(NAVHD_MSG_ACTION, 5, &m);
    navhd_app_poll(&app);
    uint8_t corrupt[] = {0x03, 0x03, 0x06, 0x01, 0x00};
    host_board_send(corrupt, sizeof corrupt);
    navhd_app_poll(&app);
    assert_int_equal(host_board.left, NAVHD_MOTOR_SPEED);
    host_board.now_ms = 1501;
    navhd_app_poll(&app);
    assert_int_equal(host_board.left, 0);
    frame_t f[4];
    assert_int_equal(take_frames(f, 4), 1);
    assert_int_equal(f[0].msg.action.reason, NAVHD_ACTION_REASON_STALE);
    t = telemetry_at(2000);
    assert_int_equal(t.stop_reason, NAVHD_ACTION_REASON_STALE); /* the latest stop's reason */
    assert_int_equal(t.host_action_timeouts, 1);
    assert_int_equal(t.watchdog_trips, 1);
    assert_int_equal(t.malformed_actions, 2); /* the corrupt frame is a frame error instead */
}

static void test_drive_mode_switches_and_refusals(void **state)
{
    (void)state;
    host_board.sensors = 1;
    enter_host_mode();
    host_board.now_ms = 200; /* the sonars are still sampled and sent; the model does not act */
    navhd_app_poll(&app);
    frame_t f[4];
    assert_int_equal(take_frames(f, 4), 1);
    assert_int_equal(f[0].type, NAVHD_MSG_RANGE_ARRAY);
    navhd_msg_t m = ranges(3.0f); /* nor does it answer host frames */
    send_msg(NAVHD_MSG_RANGE_ARRAY, 1, &m);
    navhd_app_poll(&app);
    assert_int_equal(take_frames(f, 4), 0);
    assert_int_equal(app.refused, 1);
    set_drive_mode(7, 2); /* no such mode: refused, the answer names the mode kept */
    navhd_app_poll(&app);
    assert_int_equal(take_frames(f, 4), 1);
    assert_int_equal(f[0].msg.drive_mode.mode, NAVHD_DRIVE_MODE_HOST);
    assert_int_equal(app.refused, 2);
    m = host_action(NAVHD_ACTION_FORWARD, NAVHD_ACTION_SOURCE_POLICY);
    send_msg(NAVHD_MSG_ACTION, 3, &m);
    set_drive_mode(NAVHD_DRIVE_MODE_ONBOARD, 4); /* back to the model, from standstill */
    navhd_app_poll(&app);
    assert_int_equal(host_board.left, 0);
    assert_int_equal(take_frames(f, 4), 1);
    assert_int_equal(f[0].msg.drive_mode.mode, NAVHD_DRIVE_MODE_ONBOARD);
    host_board.now_ms = 400;
    navhd_app_poll(&app);
    assert_int_equal(take_frames(f, 4), 2);
    assert_int_equal(f[0].type, NAVHD_MSG_RANGE_ARRAY);
    assert_int_equal(f[1].type, NAVHD_MSG_ACTION);
    assert_int_equal(f[1].msg.action.reason, NAVHD_ACTION_REASON_GREEDY);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup(test_host_frame_answered_with_action, setup),
        cmocka_unit_test_setup(test_fail_safes, setup),
        cmocka_unit_test_setup(test_watchdog_and_telemetry, setup),
        cmocka_unit_test_setup(test_model_update_swap_and_rollback, setup),
        cmocka_unit_test_setup(test_oversize_update_refused, setup),
        cmocka_unit_test_setup(test_sonar_mode, setup),
        cmocka_unit_test_setup(test_hello_answered, setup),
        cmocka_unit_test_setup(test_onboard_mode_ignores_host_actions, setup),
        cmocka_unit_test_setup(test_host_mode_obeys_fresh_actions_only, setup),
        cmocka_unit_test_setup(test_host_mode_malformed_action_stops, setup),
        cmocka_unit_test_setup(test_drive_mode_switches_and_refusals, setup),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
