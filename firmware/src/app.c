#include "navhd/app.h"

#include <string.h>

#include "navhd/crc32.h"
#include "navhd/hal.h"

/* On-board learning is a build option (NAVHD_WITH_ADAPT, app.h): without it an AdaptCommand is
 * refused as any unknown frame and the learner's code is left out of the image. */
#define ADAPTING(ad) (NAVHD_WITH_ADAPT && (ad)->active)

static void send(navhd_app_t *app, uint8_t type)
{
    size_t len = 0;
    if (navhd_frame_encode(type, app->tx_seq, &app->tx, app->out, sizeof app->out, &len) ==
        NAVHD_OK) {
        hal_uart_write(app->out, len);
        app->tx_seq++;
    }
}

static void send_hello(navhd_app_t *app)
{
    navhd_hello_t *h = &app->tx.hello; /* every field set below: no memset needed */
    h->protocol_version = NAVHD_HELLO_PROTOCOL_VERSION;
    h->firmware_version = NAVHD_FIRMWARE_VERSION;
    h->model_version = app->model_blob ? app->model.version : 0u;
    h->num_sensors = app->model_blob ? (uint8_t)app->model.d : 0u;
    h->num_actions = NAVHD_ACTION_NUM_ACTIONS;
    send(app, NAVHD_MSG_HELLO);
}

static void stamp_now(navhd_stamp_t *stamp)
{
    uint32_t ms = hal_millis();
    stamp->sec = (int32_t)(ms / 1000u);
    stamp->nanosec = (ms % 1000u) * 1000000u;
}

/* Wheel speeds per action (Action.msg: STOP, FORWARD, FORWARD_LEFT, FORWARD_RIGHT), left then
 * right; a table is smaller than the switch it replaces. */
static const int8_t k_wheels[NAVHD_ACTION_NUM_ACTIONS][2] = {
    {0, 0},
    {NAVHD_MOTOR_SPEED, NAVHD_MOTOR_SPEED},
    {NAVHD_MOTOR_SPEED / 2, NAVHD_MOTOR_SPEED},
    {NAVHD_MOTOR_SPEED, NAVHD_MOTOR_SPEED / 2},
};

static void drive(navhd_app_t *app, uint8_t action)
{
    if (action >= NAVHD_ACTION_NUM_ACTIONS) action = NAVHD_ACTION_STOP; /* a model with k > 4 */
    const int8_t *w = k_wheels[action];
    if (hal_motors(w[0], w[1]) != NAVHD_OK) app->motor_errors++;
    app->motors_on = (uint8_t)(action != NAVHD_ACTION_STOP);
}

/* A STOP of the firmware's own, no scores: what every decision starts from. */
__attribute__((noinline)) static void stop_action(navhd_action_t *action, const navhd_stamp_t *stamp)
{
    memset(action, 0, sizeof *action);
    action->header = *stamp;
    action->source = NAVHD_ACTION_SOURCE_FIRMWARE;
    action->action = NAVHD_ACTION_STOP;
    for (unsigned a = 0; a < 4u; ++a) action->scores[a] = __builtin_nanf("");
}

navhd_status_t navhd_app_decide(navhd_app_t *app, const navhd_range_array_t *ranges,
                                navhd_action_t *action)
{
    stop_action(action, &ranges->header);
    if (app->model_blob == NULL) {
        action->reason = NAVHD_ACTION_REASON_MALFORMED;
        return NAVHD_ERR_BAD_MODEL;
    }
    const navhd_model_t *m = &app->model;
    action->model_version = m->version;
    if (ranges->ranges_count != m->d) {
        action->reason = NAVHD_ACTION_REASON_MALFORMED;
        return NAVHD_ERR_BAD_LENGTH;
    }
    int16_t s[NAVHD_MAX_D];
    unsigned unknown = 0;
    uint16_t nearest = NAVHD_RANGE_INVALID; /* the reward's: valid readings only */
    for (uint16_t j = 0; j < m->d; ++j) {
        uint16_t mm = navhd_range_m_to_mm(ranges->ranges[j]);
        if (mm < nearest) nearest = mm;
        if (mm == NAVHD_RANGE_INVALID) {
            unknown++;
            mm = NAVHD_RANGE_TOO_CLOSE; /* an unknown sensor reads as an obstacle */
        }
        s[j] = navhd_normalize_q15(mm, m->max_range_mm[j]);
    }
    if (unknown > NAVHD_MAX_UNKNOWN) {
        action->reason = NAVHD_ACTION_REASON_UNKNOWN;
        return NAVHD_ERR_BAD_VALUE;
    }
    int32_t scores[NAVHD_MAX_K];
    uint8_t best = 0;
    navhd_adapt_t *ad = &app->adapt;
    uint32_t c0 = hal_cycles();
    navhd_status_t st = ADAPTING(ad)
                            ? navhd_infer_keep(m, s, scores, &best, navhd_adapt_next_h(ad))
                            : navhd_infer(m, s, m->d, scores, m->k, &best);
    app->last_cycles = hal_cycles() - c0;
    app->last_min_mm = nearest;
    if (st != NAVHD_OK) {
        action->reason = NAVHD_ACTION_REASON_MALFORMED;
        return st;
    }
    for (uint16_t a = 0; a < m->k && a < 4u; ++a) {
        action->scores[a] = (float)scores[a] * m->score_scale;
    }
    action->action = best;
    action->reason = NAVHD_ACTION_REASON_GREEDY;
    if (ADAPTING(ad)) navhd_adapt_decided(ad, ranges->header.sec, ranges->header.nanosec, scores,
                                          best);
    return NAVHD_OK;
}

#if NAVHD_WITH_ADAPT
/* The answer to an AdaptCommand, and the news of an automatic rollback. */
static void send_adapt_status(navhd_app_t *app)
{
    const navhd_adapt_t *ad = &app->adapt;
    navhd_adapt_command_t *c = &app->tx.adapt_command;
    memset(c, 0, sizeof *c);
    c->command = ad->active ? ad->cfg.mode : 0u;
    c->rate = ad->cfg.rate;
    c->max_step = ad->cfg.max_step;
    c->close_mm = ad->cfg.close_mm;
    c->rollback_below = ad->cfg.rollback_below_q8;
    c->updates = ad->updates;
    c->refused = ad->refused;
    c->frames = ad->frames;
    c->reward_avg = ad->reward_avg_q8;
    c->rolled_back = ad->rolled_back;
    send(app, NAVHD_MSG_ADAPT_COMMAND);
}
#endif

static void act_on(navhd_app_t *app, const navhd_range_array_t *ranges)
{
    navhd_action_t action;
    navhd_status_t st = navhd_app_decide(app, ranges, &action);
    uint32_t now = hal_millis();
    if (st == NAVHD_OK) {
        if (app->inferences_since_report == 0) app->first_inference_ms = now;
        app->inferences_since_report++;
        app->last_inference_ms = now;
    } else {
        app->stop_reason = action.reason; /* the Action says it too; Telemetry keeps it */
    }
    drive(app, action.action);
    app->tx.action = action;
    send(app, NAVHD_MSG_ACTION);
    /* Learning after the Action is out: it never delays a decision or a fail-safe STOP. */
#if NAVHD_WITH_ADAPT
    if (st == NAVHD_OK && navhd_adapt_observe(&app->adapt, &app->model, app->last_min_mm))
        send_adapt_status(app);
#endif
}

static void reject_update(navhd_app_t *app)
{
    app->update.active = 0;
    app->refused++;
    send_hello(app); /* reports the model still running: the host sees the rollback */
}

static uint8_t *spare_slot(navhd_app_t *app)
{
    return app->model_blob == app->slots[0] ? app->slots[1] : app->slots[0];
}

static void on_chunk(navhd_app_t *app, const navhd_model_chunk_t *c)
{
    navhd_update_t *u = &app->update;
    if (c->offset == 0) {
        app->reading = 0; /* the spare slot is the transfer's now */
        if (c->total_size == 0 || c->total_size > NAVHD_MODEL_BLOB_MAX) {
            reject_update(app);
            return;
        }
        u->version = c->model_version;
        u->total = c->total_size;
        u->crc32 = c->crc32;
        u->received = 0;
        u->active = 1;
    }
    if (!u->active || c->model_version != u->version || c->total_size != u->total ||
        c->crc32 != u->crc32 || c->offset != u->received ||
        c->data_count > u->total - u->received) {
        reject_update(app);
        return;
    }
    uint8_t *slot = spare_slot(app);
    memcpy(slot + u->received, c->data, c->data_count);
    u->received += c->data_count;
    if (u->received < u->total) return;
    u->active = 0;
    navhd_model_t candidate;
    if (navhd_crc32_update(0, slot, u->total) != u->crc32 ||
        navhd_model_parse(&candidate, slot, u->total) != NAVHD_OK ||
        candidate.version != u->version || !navhd_model_supported(&candidate)) {
        reject_update(app);
        return;
    }
    /* The swap: the loop is single-threaded, so between two frames the model is either the old
     * one or the new one, never half of each. The old RAM slot becomes the next spare. */
    if (NAVHD_WITH_ADAPT) navhd_adapt_forget(&app->adapt); /* the new model's own C runs */
    app->model = candidate;
    app->model_blob = slot;
    send_hello(app);
}

/* The fail-safe STOP. Telemetry's stop_reason keeps why. From the host's seat (host drive mode)
 * an Action frame also says it: no model chose it (model_version 0, no scores). On board, the
 * Actions already say it. */
static void fail_safe_stop(navhd_app_t *app, uint8_t reason)
{
    drive(app, NAVHD_ACTION_STOP);
    app->stop_reason = reason;
    if (app->drive != NAVHD_DRIVE_MODE_HOST) return;
    navhd_stamp_t now;
    stamp_now(&now);
    stop_action(&app->tx.action, &now);
    app->tx.action.reason = reason;
    send(app, NAVHD_MSG_ACTION);
}

static void on_host_action(navhd_app_t *app, const navhd_action_t *a)
{
    if (app->drive != NAVHD_DRIVE_MODE_HOST) {
        /* on-board mode: the model drives, host Actions are not obeyed; while it learns from
         * labels, a commanded one is a label for the decision it names (its stamp) */
        if (!((app->adapt.cfg.mode & NAVHD_ADAPT_IMITATION) && ADAPTING(&app->adapt) &&
              a->reason == NAVHD_ACTION_REASON_COMMANDED &&
              a->source != NAVHD_ACTION_SOURCE_FIRMWARE))
            app->refused++;
        else
            (void)navhd_adapt_label(&app->adapt, &app->model, a->header.sec, a->header.nanosec,
                                    a->action);
        return;
    }
    /* A host cannot speak for the firmware: such an Action is as malformed as a bad action. */
    if (a->action >= NAVHD_ACTION_NUM_ACTIONS || a->source == NAVHD_ACTION_SOURCE_FIRMWARE) {
        app->refused++;
        app->malformed_actions++;
        fail_safe_stop(app, NAVHD_ACTION_REASON_MALFORMED);
        return;
    }
    app->last_inference_ms = hal_millis(); /* fresh: the watchdog counts from here */
    drive(app, a->action);
}

static void on_drive_mode(navhd_app_t *app, uint8_t mode)
{
    if (mode > NAVHD_DRIVE_MODE_HOST) {
        app->refused++;
    } else if (mode != app->drive) {
        app->drive = mode;
        drive(app, NAVHD_ACTION_STOP); /* a hand-over starts from standstill */
    }
    app->tx.drive_mode.mode = app->drive; /* the answer: the mode now running */
    send(app, NAVHD_MSG_DRIVE_MODE);
}

#if NAVHD_WITH_ADAPT
static void on_adapt(navhd_app_t *app, const navhd_adapt_command_t *c)
{
    navhd_adapt_t *ad = &app->adapt;
    uint8_t *spare = spare_slot(app);
    if (c->command >= 1u && c->command <= 3u) {
        const navhd_adapt_config_t cfg = {c->command, c->rate, c->max_step, c->close_mm,
                                          c->rollback_below};
        if (app->model_blob == NULL || navhd_adapt_start(ad, &app->model, &cfg) != NAVHD_OK)
            app->refused++;
    } else if (c->command == NAVHD_ADAPT_COMMAND_OFF) {
        navhd_adapt_stop(ad);
    } else if (c->command == NAVHD_ADAPT_COMMAND_ROLLBACK) {
        navhd_adapt_rollback(ad, &app->model);
    } else if (c->command == NAVHD_ADAPT_COMMAND_READ && app->model_blob != NULL) {
        const navhd_model_t *m = &app->model;
        app->read_total = (uint32_t)navhd_blob_size(m->n, m->d, m->k);
        app->update.active = 0; /* a read-back takes the spare slot from a transfer */
        app->reading = navhd_adapt_snapshot(m, app->model_blob, app->read_total, spare) ==
                       NAVHD_OK;
        app->read_offset = 0;
        app->read_crc32 = navhd_crc32_update(0, spare, app->read_total);
    } else if (c->command != NAVHD_ADAPT_COMMAND_STATUS) {
        app->refused++;
    }
    send_adapt_status(app);
}

/* One ModelChunk of the read-back per pass of the loop: the watchdog runs between them. */
static void send_read_chunk(navhd_app_t *app)
{
    navhd_model_chunk_t *c = &app->tx.model_chunk;
    uint32_t left = app->read_total - app->read_offset;
    c->model_version = app->model.version;
    c->total_size = app->read_total;
    c->offset = app->read_offset;
    c->crc32 = app->read_crc32;
    c->data_count = (uint8_t)(left < NAVHD_MODEL_CHUNK_MAX_CHUNK ? left
                                                                 : NAVHD_MODEL_CHUNK_MAX_CHUNK);
    memcpy(c->data, spare_slot(app) + app->read_offset, c->data_count);
    app->read_offset += c->data_count;
    app->reading = app->read_offset < app->read_total;
    send(app, NAVHD_MSG_MODEL_CHUNK);
}
#endif

static void on_frame(navhd_app_t *app)
{
    if (app->have_rx_seq) app->seq_gaps += (uint8_t)(app->dec.seq - app->last_rx_seq - 1u);
    app->have_rx_seq = 1;
    app->last_rx_seq = app->dec.seq;
    switch (app->dec.type) {
    case NAVHD_MSG_RANGE_ARRAY:
        if (app->drive == NAVHD_DRIVE_MODE_HOST) {
            app->refused++; /* the host decides: nothing for the model to answer */
            break;
        }
        app->host_driven = 1;
        act_on(app, &app->rx.range_array);
        break;
    case NAVHD_MSG_ACTION: on_host_action(app, &app->rx.action); break;
    case NAVHD_MSG_DRIVE_MODE: on_drive_mode(app, app->rx.drive_mode.mode); break;
    case NAVHD_MSG_MODEL_CHUNK: on_chunk(app, &app->rx.model_chunk); break;
#if NAVHD_WITH_ADAPT
    case NAVHD_MSG_ADAPT_COMMAND: on_adapt(app, &app->rx.adapt_command); break;
#endif
    case NAVHD_MSG_HELLO: send_hello(app); break;
    default: app->refused++; break; /* Telemetry is ours to send, not to receive */
    }
}

static void send_telemetry(navhd_app_t *app, uint32_t now)
{
    memset(&app->tx, 0, sizeof app->tx);
    navhd_telemetry_t *t = &app->tx.telemetry;
    stamp_now(&t->header);
    t->uptime_ms = now;
    if (app->inferences_since_report > 1u) {
        t->loop_period = (float)(app->last_inference_ms - app->first_inference_ms) / 1000.0f /
                         (float)(app->inferences_since_report - 1u);
    }
    t->inference_cycles = app->last_cycles;
    const uint32_t *c = app->dec.counts;
    t->frames_received = c[NAVHD_OK];
    uint32_t errors = 0;
    for (unsigned s = NAVHD_ERR_BAD_CRC; s < NAVHD_STATUS_COUNT; ++s) errors += c[s];
    t->frames_dropped = errors + app->seq_gaps + app->refused;
    t->crc_errors = c[NAVHD_ERR_BAD_CRC];
    t->watchdog_trips = app->watchdog_trips;
    t->model_version = app->model_blob ? app->model.version : 0u;
    t->host_action_timeouts = app->host_action_timeouts;
    t->malformed_actions = app->malformed_actions;
    t->stop_reason = app->stop_reason;
    app->inferences_since_report = 0;
    send(app, NAVHD_MSG_TELEMETRY);
}

static void sample_sonars(navhd_app_t *app)
{
    navhd_range_array_t *r = &app->tx.range_array;
    memset(r, 0, sizeof *r);
    stamp_now(&r->header);
    uint8_t d = app->model_blob ? (uint8_t)app->model.d : 8u;
    r->ranges_count = d;
    for (uint8_t j = 0; j < d; ++j) {
        uint16_t mm = hal_read_sonar_mm(j);
        r->ranges[j] = mm == NAVHD_RANGE_NO_ECHO   ? __builtin_inff()
                       : mm == NAVHD_RANGE_INVALID ? __builtin_nanf("")
                                                   : (float)mm / 1000.0f;
    }
    send(app, NAVHD_MSG_RANGE_ARRAY);
    /* In host drive mode the frame is for the host's policy. Else decide reads the frame before
     * act_on overwrites tx with the Action. */
    if (app->drive != NAVHD_DRIVE_MODE_HOST) act_on(app, r);
}

navhd_status_t navhd_app_init(navhd_app_t *app, const uint8_t *blob, size_t len)
{
    memset(app, 0, sizeof *app); /* zeroes the frame decoder too: its init (frame.h) */
    navhd_status_t st = navhd_model_parse(&app->model, blob, len);
    app->model_blob = st == NAVHD_OK ? blob : NULL;
    (void)hal_motors(0, 0);
    uint32_t now = hal_millis();
    app->last_inference_ms = app->last_sample_ms = app->last_telemetry_ms = now;
    send_hello(app);
    return st;
}

void navhd_app_poll(navhd_app_t *app)
{
    uint8_t byte;
    while (hal_uart_read(&byte)) {
        navhd_status_t st = navhd_frame_feed(&app->dec, byte, &app->rx);
        if (st == NAVHD_OK) on_frame(app);
    }
#if NAVHD_WITH_ADAPT
    if (app->reading) send_read_chunk(app);
#endif
    uint32_t now = hal_millis();
    if (!app->host_driven && hal_has_sensors() &&
        now - app->last_sample_ms >= NAVHD_SAMPLE_PERIOD_MS) {
        app->last_sample_ms = now;
        sample_sonars(app);
        now = hal_millis();
    }
    /* The fail-safe: no mode can skip it. On board, no valid inference; from the host, no
     * Action within NAVHD_DRIVE_MODE_HOST_TIMEOUT_MS (the same 500 ms). */
    if (app->motors_on && now - app->last_inference_ms > NAVHD_WATCHDOG_MS) {
        app->watchdog_trips++;
        if (app->drive == NAVHD_DRIVE_MODE_HOST) app->host_action_timeouts++;
        fail_safe_stop(app, NAVHD_ACTION_REASON_STALE);
    }
    if (now - app->last_telemetry_ms >= NAVHD_TELEMETRY_PERIOD_MS) {
        app->last_telemetry_ms = now;
        send_telemetry(app, now);
    }
}
