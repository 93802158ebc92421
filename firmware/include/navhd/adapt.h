/**
 * @file adapt.h
 * @brief On-board learning of C (the action hypervectors) from the robot's own experience.
 *
 * B and b stay; a RAM copy of the stored rows of C and of K (the folded sin(b) term) is what the
 * model points at while it learns. One update moves action `up` towards the state hypervector
 * h of a recorded decision and action `down` away from it, by the same float amount in every
 * dimension (navhd.export.adapt is the Python twin, bit for bit):
 *
 *     f_i     = SIN_Q14(phase_i) - SIN_Q14(b_i)        (h as the inference computed it)
 *     delta_i = clip((rate f_i + 2^(s-1)) >> s, -max_step, max_step),
 *               s = 16 + fine_shift below fine_start, 16 from there
 *     Cq[up][i] += delta_i, Cq[down][i] -= delta_i    (saturated to -127..127; the implied
 *                                                      last row moves through the others)
 *     K[a]   += sum_i w_i (new - old Cq[a][i]) SIN_Q14(b_i)
 *
 * An update after which some score could leave int32 (any input) is refused, C unchanged.
 * Sources: imitation (a host label that differs from a decision: up = label, down = the
 * decision) and reinforcement (the next frame's reward r = +1, or -100 when a valid range is
 * under close_mm, "too close": down = the action taken, up = its runner-up). A running average
 * of r under rollback_below_q8 (after NAVHD_ADAPT_WARMUP frames) rolls C back and stops
 * learning. No heap: everything lives in navhd_adapt_t.
 */
#ifndef NAVHD_ADAPT_H
#define NAVHD_ADAPT_H

#include <stddef.h>
#include <stdint.h>

#include "navhd/model.h"
#include "navhd/status.h"

#define NAVHD_ADAPT_IMITATION 1u /**< mode bit: host labels update C */
#define NAVHD_ADAPT_REINFORCE 2u /**< mode bit: the on-board reward updates C */
#define NAVHD_ADAPT_MAX_N NAVHD_DSP_MAX_N
#define NAVHD_ADAPT_MAX_STEP 8u   /**< largest |delta| per dimension per update */
#define NAVHD_ADAPT_RATE_SHIFT 16u
#define NAVHD_ADAPT_AVG_SHIFT 5u  /**< running average over ~2^5 frames */
#define NAVHD_ADAPT_WARMUP 32u    /**< frames before the average may roll back */
#define NAVHD_ADAPT_REWARD_ALIVE 1
#define NAVHD_ADAPT_REWARD_CLOSE (-100)
/** Largest |SIN_Q14| (navhd.export.fixed_point.SIN_PEAK; the host tests check it). */
#define NAVHD_SIN_PEAK 16398

/** What a learning run is told (AdaptCommand). */
typedef struct {
    uint8_t mode;              /**< NAVHD_ADAPT_* bits; 0 = learning off */
    uint8_t rate;              /**< step gain, 0..255 (0: no step) */
    uint8_t max_step;          /**< 1..NAVHD_ADAPT_MAX_STEP int8 units per dimension */
    uint16_t close_mm;         /**< a valid range under this is "too close" */
    int16_t rollback_below_q8; /**< running reward (Q8) under this rolls back */
} navhd_adapt_config_t;

/** One recorded decision: where its h is, what it chose, what came second. */
typedef struct {
    int32_t sec;
    uint32_t nanosec;
    uint8_t action, runner_up, valid;
} navhd_adapt_decision_t;

typedef struct {
    navhd_adapt_config_t cfg;
    uint8_t active;   /**< C points into this struct (learning or not) */
    uint8_t latest;   /**< index of the latest decision (and of its h) */
    uint8_t rolled_back; /**< set by an automatic rollback, cleared by the next start */
    int32_t reward_avg_q8;
    uint32_t frames;  /**< frames observed since start */
    uint32_t updates; /**< updates applied since start */
    uint32_t refused; /**< updates refused (a score could overflow) since start */
    const int8_t *base_c;  /**< the model's own C and K, restored by a rollback */
    const int32_t *base_k;
    uint8_t base_ee; /**< the model's early-exit checkpoints, off while C is adapted */
    uint32_t l1[NAVHD_MAX_K]; /**< sum_i w_i |C[a][i]| per action (implied row included) */
    navhd_adapt_decision_t dec[2];
    int32_t k_q[NAVHD_MAX_K - 1];
    int8_t c_q[NAVHD_ADAPT_MAX_N * 3u] __attribute__((aligned(4)));
    uint32_t h[2][NAVHD_ADAPT_MAX_N / 2u]; /**< SIN_Q14 pairs as navhd_infer_keep writes them */
} navhd_adapt_t;

/** 1 when a model can learn on board (the SMLAD path's shape: d 8, k 4, n <= 512). */
int navhd_adapt_supported(const navhd_model_t *model);

/**
 * @brief Start learning: copy the model's C and K to RAM (unless already there) and point the
 *        model at the copy; counters and the running reward restart.
 * @return NAVHD_OK, NAVHD_ERR_BAD_LENGTH for an unsupported shape, NAVHD_ERR_BAD_VALUE for a
 *         config out of range (nothing changed then)
 */
navhd_status_t navhd_adapt_start(navhd_adapt_t *ad, navhd_model_t *model,
                                 const navhd_adapt_config_t *cfg);
/** Stop learning; the adapted C keeps running. */
void navhd_adapt_stop(navhd_adapt_t *ad);
/** The model's own C and K back (the one adaptation started from); learning off. */
void navhd_adapt_rollback(navhd_adapt_t *ad, navhd_model_t *model);
/** Forget the RAM copy without touching the model (a new model replaced it). */
void navhd_adapt_forget(navhd_adapt_t *ad);

/** Where the next inference writes its h (the older of the two recorded ones). */
uint32_t *navhd_adapt_next_h(navhd_adapt_t *ad);
/**
 * @brief Record the decision just made on the h from navhd_adapt_next_h.
 * @param scores [4] its integer scores (the runner-up is taken from them)
 */
void navhd_adapt_decided(navhd_adapt_t *ad, int32_t sec, uint32_t nanosec,
                         const int32_t *scores, uint8_t action);
/**
 * @brief The frame just decided on, as the outcome of the decision before it: reward, running
 *        average, a reinforcement update, and the automatic rollback.
 * @param min_mm the nearest valid range of the frame (NAVHD_RANGE_INVALID when none)
 * @return 1 when it rolled the model back (learning is off), else 0
 */
int navhd_adapt_observe(navhd_adapt_t *ad, navhd_model_t *model, uint16_t min_mm);
/**
 * @brief A host's corrective label for one of the last two decisions.
 * @param sec,nanosec the stamp of the decision (the Action it answered); 0, 0 = the latest
 * @return NAVHD_OK when C changed; NAVHD_ERR_BAD_VALUE when not learning from labels, no such
 *         decision, an action out of range, a label equal to the decision, or a refused step
 */
navhd_status_t navhd_adapt_label(navhd_adapt_t *ad, const navhd_model_t *model, int32_t sec,
                                 uint32_t nanosec, uint8_t action);

/**
 * @brief One zero-sum update of C and K (the rule above), for rows up and down.
 * @param c_q [n/4][k-1][4] blocked like the blob; k_q [k-1]; l1 [k] kept in step
 * @param h_pairs [n/2] SIN_Q14 pairs (h0, h2), (h1, h3) per block of 4 dimensions
 * @return NAVHD_OK, or NAVHD_ERR_BAD_VALUE (up == down, out of range, or a score could
 *         overflow: nothing written)
 */
navhd_status_t navhd_adapt_update(const navhd_model_t *model, int8_t *c_q, int32_t *k_q,
                                  uint32_t *l1, const uint32_t *h_pairs, uint8_t up,
                                  uint8_t down, uint8_t rate, uint8_t max_step);

/**
 * @brief The running blob with its C and K replaced by the model's current ones, CRC redone:
 *        what the host reads back.
 * @param out 4-byte aligned, len bytes (the running blob's size)
 */
navhd_status_t navhd_adapt_snapshot(const navhd_model_t *model, const uint8_t *blob,
                                    size_t len, uint8_t *out);

#endif /* NAVHD_ADAPT_H */
