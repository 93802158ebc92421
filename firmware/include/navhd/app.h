/**
 * @file app.h
 * @brief The robot loop: sense (ADC or host frames), infer, act, report, watchdog, model update.
 *
 * Sensor frames come from the sonars every NAVHD_SAMPLE_PERIOD_MS (boards with sensors), or as
 * RangeArray frames over the UART (host-driven mode, for hardware-in-the-loop with the
 * simulator; the first RangeArray received switches the loop to it). Every inference answers
 * with an Action frame carrying the frame's stamp. Telemetry goes out every
 * NAVHD_TELEMETRY_PERIOD_MS. When no valid inference happened for NAVHD_WATCHDOG_MS the motors
 * stop; Telemetry's stop_reason says why the firmware last stopped them (this watchdog, a
 * malformed frame or Action, too many unknown ranges), its counters how often. ModelChunk
 * frames assemble a new blob in a spare RAM slot; when the last chunk arrives and the blob's
 * CRC-32 and shape check out the model swaps atomically (one pointer), otherwise the running
 * model stays; either way a Hello frame reports the model now running.
 *
 * On-board learning (adapt.h) is off at boot; an AdaptCommand frame switches it on (imitation:
 * host Actions of reason COMMANDED in on-board mode are labels, never obeyed; reinforcement:
 * the on-board reward), off, rolls C back, or reads the running model back (ModelChunk frames
 * to the host, one per pass of the loop from a snapshot in the spare slot). Updates run after
 * the Action of their frame was sent; the fail-safes are decided before any of it.
 *
 * Ranges on the wire are float32 metres (REP 117); inside, millimetres (uint16) and Q15.
 */
#ifndef NAVHD_APP_H
#define NAVHD_APP_H

#include <stddef.h>
#include <stdint.h>

#include "navhd/adapt.h"

/** 1 (default): on-board learning (AdaptCommand) is built in; 0 leaves it out (the board image
 *  navhd_fw_lite; flash in firmware/README.md). */
#ifndef NAVHD_WITH_ADAPT
#define NAVHD_WITH_ADAPT 1
#endif
#include "navhd/frame.h"
#include "navhd/model.h"

#define NAVHD_FIRMWARE_VERSION 0x000100u /**< major << 16 | minor << 8 | patch */
#define NAVHD_MODEL_BLOB_MAX 8192u       /**< largest blob a model update may carry */
#define NAVHD_SAMPLE_PERIOD_MS 200u      /**< 5 Hz sonar polling, as the paper's robot */
#define NAVHD_TELEMETRY_PERIOD_MS 1000u
#define NAVHD_WATCHDOG_MS 500u
#define NAVHD_MAX_UNKNOWN 2u   /**< more NaN sensors than this: fail-safe STOP */
#define NAVHD_MOTOR_SPEED 100  /**< of 127 */

typedef struct {
    uint32_t version;
    uint32_t total;
    uint32_t crc32;
    uint32_t received;
    uint8_t active; /**< a transfer is in progress */
} navhd_update_t;

typedef struct {
    /* Small fields first: their offsets then fit the short load/store encodings. */
    navhd_model_t model;       /**< the running model */
    const uint8_t *model_blob; /**< the blob it points into (flash or a RAM slot) */
    navhd_update_t update;
    uint8_t tx_seq;
    uint8_t host_driven; /**< sensor frames come from the host (the sonars are not polled) */
    uint8_t drive;       /**< NAVHD_DRIVE_MODE_*: who drives the motors (ONBOARD at boot) */
    uint8_t motors_on;
    uint8_t have_rx_seq;
    uint8_t last_rx_seq;
    uint8_t stop_reason; /**< NAVHD_ACTION_REASON_* of the last fail-safe STOP (0: none yet) */
    uint32_t seq_gaps;
    uint32_t refused; /**< valid frames refused by the app (bad update chunk, ...) */
    uint32_t watchdog_trips;
    uint32_t host_action_timeouts; /**< of watchdog_trips, those in host drive mode */
    uint32_t malformed_actions;    /**< host Actions refused as malformed (host drive mode) */
    uint32_t motor_errors;
    uint32_t last_inference_ms;
    uint32_t last_sample_ms;
    uint32_t last_telemetry_ms;
    uint32_t inferences_since_report;
    uint32_t first_inference_ms; /**< of the current report window */
    uint32_t last_cycles;
    uint16_t last_min_mm;  /**< nearest valid range of the last frame decided on */
    uint8_t reading;       /**< a read-back (AdaptCommand READ) is being sent */
    uint32_t read_offset;  /**< next byte of the read-back snapshot to send */
    uint32_t read_total;
    uint32_t read_crc32;
    navhd_adapt_t adapt;   /**< on-board learning of C (off at boot) */
    navhd_msg_t rx;
    navhd_msg_t tx;
    navhd_frame_decoder_t dec;
    uint8_t out[NAVHD_FRAME_MAX_ENCODED];
    uint8_t slots[2][NAVHD_MODEL_BLOB_MAX] __attribute__((aligned(4)));
} navhd_app_t;

/**
 * @brief Start the loop with the linked-in model and send Hello.
 * @return NAVHD_ERR_BAD_MODEL when the default blob does not parse (the loop then keeps the
 *         motors stopped and waits for a model update)
 */
navhd_status_t navhd_app_init(navhd_app_t *app, const uint8_t *blob, size_t len);
/** One pass of the loop: drain the UART, sample if due, watchdog, telemetry. Never blocks. */
void navhd_app_poll(navhd_app_t *app);

/**
 * @brief Infer on one RangeArray and fill an Action (exposed for the tests).
 * @return NAVHD_OK when a model chose (REASON_GREEDY); otherwise the Action is a fail-safe STOP
 */
navhd_status_t navhd_app_decide(navhd_app_t *app, const navhd_range_array_t *ranges,
                                navhd_action_t *action);

#endif /* NAVHD_APP_H */
