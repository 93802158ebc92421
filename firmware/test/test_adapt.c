/* On-board learning tests: the C update and learner equal navhd.export.adapt bit for bit
 * (golden/adapt_vectors.h), on the golden shipped-shape model. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <cmocka.h>

#include "golden/adapt_vectors.h"
#include "navhd/adapt.h"
#include "navhd/crc32.h"
#include "navhd/model.h"

static navhd_adapt_t ad;
static navhd_model_t model;
static uint8_t snap[sizeof golden_shipped_blob] __attribute__((aligned(4)));

static int setup(void **state)
{
    (void)state;
    memset(&ad, 0, sizeof ad);
    assert_int_equal(navhd_model_parse(&model, golden_shipped_blob, sizeof golden_shipped_blob),
                     NAVHD_OK);
    return 0;
}

static uint32_t body_crc(void)
{
    assert_int_equal(navhd_adapt_snapshot(&model, golden_shipped_blob, sizeof snap, snap),
                     NAVHD_OK);
    navhd_model_t check;
    assert_int_equal(navhd_model_parse(&check, snap, sizeof snap), NAVHD_OK); /* CRC redone */
    return navhd_crc32_update(0, snap, sizeof snap - 4u);
}

static navhd_adapt_config_t config(uint8_t mode, uint8_t rate, uint8_t step)
{
    navhd_adapt_config_t c = {mode, rate, step, 300u, -20 * 256};
    return c;
}

static void test_sin_peak_matches_reference(void **state)
{
    (void)state;
    assert_int_equal(NAVHD_SIN_PEAK, GOLDEN_SIN_PEAK);
}

static void test_infer_keep_matches_infer(void **state)
{
    (void)state;
    uint32_t h[NAVHD_ADAPT_MAX_N / 2u];
    for (int i = 0; i < GOLDEN_SHIPPED_COUNT; ++i) {
        int32_t got[4];
        uint8_t a = 0xFF;
        assert_int_equal(navhd_infer_keep(&model, &golden_shipped_input[i * 8], got, &a, h),
                         NAVHD_OK);
        assert_memory_equal(got, &golden_shipped_scores[i * 4], sizeof got);
        assert_int_equal(a, golden_shipped_action[i]);
    }
    int16_t bad[8] = {0, 0, 0, 0, 0, 0, 0, -1};
    int32_t got[4];
    uint8_t a;
    assert_int_equal(navhd_infer_keep(&model, bad, got, &a, h), NAVHD_ERR_BAD_VALUE);
}

static void test_single_updates(void **state)
{
    (void)state;
    const uint32_t base = body_crc();
    for (int t = 0; t < GOLDEN_ADAPT_SINGLE_COUNT; ++t) {
        const uint8_t *v = &golden_adapt_single[t * 5];
        memset(&ad, 0, sizeof ad);
        assert_int_equal(navhd_model_parse(&model, golden_shipped_blob,
                                           sizeof golden_shipped_blob), NAVHD_OK);
        navhd_adapt_config_t cfg = config(NAVHD_ADAPT_IMITATION, v[3], v[4]);
        assert_int_equal(navhd_adapt_start(&ad, &model, &cfg), NAVHD_OK);
        assert_ptr_equal(model.c_q, ad.c_q);
        int32_t scores[4];
        uint8_t a;
        assert_int_equal(navhd_infer_keep(&model, &golden_shipped_input[v[0] * 8], scores, &a,
                                          ad.h[0]), NAVHD_OK);
        assert_int_equal(navhd_adapt_update(&model, ad.c_q, ad.k_q, ad.l1, ad.h[0], v[1], v[2],
                                            v[3], v[4]), NAVHD_OK);
        assert_int_equal(body_crc(), golden_adapt_single_crc[t]);
        assert_int_equal(navhd_infer(&model, &golden_shipped_input[GOLDEN_ADAPT_PROBE * 8], 8,
                                     scores, 4, &a), NAVHD_OK);
        assert_memory_equal(scores, &golden_adapt_single_scores[t * 4], sizeof scores);
        /* the portable path agrees on the adapted C too */
        assert_int_equal(navhd_infer_portable(&model,
                                              &golden_shipped_input[GOLDEN_ADAPT_PROBE * 8],
                                              scores, &a, NULL), NAVHD_OK);
        assert_memory_equal(scores, &golden_adapt_single_scores[t * 4], sizeof scores);
        navhd_adapt_rollback(&ad, &model);
        assert_ptr_equal(model.c_q, golden_shipped_blob + (sizeof golden_shipped_blob - 4u -
                                                           12u - 256u * 3u));
        assert_int_equal(body_crc(), base);
    }
    /* refusals write nothing */
    navhd_adapt_config_t cfg = config(NAVHD_ADAPT_IMITATION, 16, 2);
    assert_int_equal(navhd_adapt_start(&ad, &model, &cfg), NAVHD_OK);
    const uint32_t before = body_crc();
    assert_int_equal(navhd_adapt_update(&model, ad.c_q, ad.k_q, ad.l1, ad.h[0], 1, 1, 16, 2),
                     NAVHD_ERR_BAD_VALUE);
    assert_int_equal(navhd_adapt_update(&model, ad.c_q, ad.k_q, ad.l1, ad.h[0], 4, 1, 16, 2),
                     NAVHD_ERR_BAD_VALUE);
    assert_int_equal(navhd_adapt_update(&model, ad.c_q, ad.k_q, ad.l1, ad.h[0], 0, 1, 16,
                                        NAVHD_ADAPT_MAX_STEP + 1u), NAVHD_ERR_BAD_VALUE);
    assert_int_equal(body_crc(), before);
    cfg.max_step = 0;
    assert_int_equal(navhd_adapt_start(&ad, &model, &cfg), NAVHD_ERR_BAD_VALUE);
}

static void replay(const int16_t *s, const uint16_t *min_mm, const uint8_t *label,
                   const int32_t *label_sec, const uint8_t *want_action,
                   const uint32_t *want_updates, const uint32_t *want_refused,
                   const int32_t *want_avg, const uint8_t *want_ok, const uint8_t *want_rolled,
                   int frames)
{
    navhd_adapt_config_t cfg = config(NAVHD_ADAPT_IMITATION | NAVHD_ADAPT_REINFORCE, 32, 2);
    assert_int_equal(navhd_adapt_start(&ad, &model, &cfg), NAVHD_OK);
    for (int t = 0; t < frames; ++t) {
        int32_t scores[4];
        uint8_t a;
        assert_int_equal(navhd_infer_keep(&model, &s[t * 8], scores, &a, navhd_adapt_next_h(&ad)),
                         NAVHD_OK);
        if (a != want_action[t]) fail_msg("frame %d: action %u, want %u", t, a, want_action[t]);
        navhd_adapt_decided(&ad, t + 1, 0, scores, a);
        int rolled = navhd_adapt_observe(&ad, &model, min_mm[t]);
        assert_int_equal(rolled, want_rolled[t]);
        int ok = 0;
        if (label[t] != GOLDEN_ADAPT_NO_LABEL) {
            ok = navhd_adapt_label(&ad, &model, label_sec[t], 0, label[t]) == NAVHD_OK;
        }
        if (ok != want_ok[t]) fail_msg("frame %d: label taken %d, want %u", t, ok, want_ok[t]);
        if (ad.updates != want_updates[t] || ad.refused != want_refused[t])
            fail_msg("frame %d: %u updates %u refused, want %u %u", t, ad.updates, ad.refused,
                     want_updates[t], want_refused[t]);
        assert_int_equal(ad.reward_avg_q8, want_avg[t]);
    }
}

static void test_learner_run(void **state)
{
    (void)state;
    replay(golden_adapt_run_s, golden_adapt_run_min_mm, golden_adapt_run_label,
           golden_adapt_run_label_sec, golden_adapt_run_action, golden_adapt_run_updates,
           golden_adapt_run_refused, golden_adapt_run_avg, golden_adapt_run_ok,
           golden_adapt_run_rolled, GOLDEN_ADAPT_RUN_FRAMES);
    assert_int_equal(body_crc(), GOLDEN_ADAPT_RUN_CRC);
    assert_true(ad.updates > 0);
}

static void test_learner_rolls_back_on_low_reward(void **state)
{
    (void)state;
    const uint32_t base = body_crc();
    replay(golden_adapt_rollback_s, golden_adapt_rollback_min_mm, golden_adapt_rollback_label,
           golden_adapt_rollback_label_sec, golden_adapt_rollback_action,
           golden_adapt_rollback_updates, golden_adapt_rollback_refused,
           golden_adapt_rollback_avg, golden_adapt_rollback_ok, golden_adapt_rollback_rolled,
           GOLDEN_ADAPT_ROLLBACK_FRAMES);
    assert_int_equal(body_crc(), GOLDEN_ADAPT_ROLLBACK_CRC);
    assert_int_equal(GOLDEN_ADAPT_ROLLBACK_CRC, base);
    assert_false(ad.active);
    assert_true(ad.rolled_back);
    assert_ptr_not_equal(model.c_q, ad.c_q);
}

static void test_update_refused_before_overflow(void **state)
{
    (void)state;
    navhd_adapt_config_t cfg = config(NAVHD_ADAPT_IMITATION, 255, 8);
    assert_int_equal(navhd_adapt_start(&ad, &model, &cfg), NAVHD_OK);
    int32_t scores[4];
    uint8_t a;
    assert_int_equal(navhd_infer_keep(&model, &golden_shipped_input[GOLDEN_ADAPT_OVERFLOW_INPUT *
                                                                    8], scores, &a, ad.h[0]),
                     NAVHD_OK);
    static const uint8_t pairs[3][2] = {{3, 0}, {3, 1}, {3, 2}};
    unsigned applied = 0;
    for (;;) {
        const uint8_t *p = pairs[(applied / 40u) % 3u];
        uint32_t before = body_crc();
        if (navhd_adapt_update(&model, ad.c_q, ad.k_q, ad.l1, ad.h[0], p[0], p[1], 255, 8) !=
            NAVHD_OK) {
            assert_int_equal(body_crc(), before);
            break;
        }
        applied++;
        assert_true(applied < 10000u);
    }
    assert_int_equal(applied, GOLDEN_ADAPT_OVERFLOW_APPLIED);
    assert_int_equal(body_crc(), GOLDEN_ADAPT_OVERFLOW_CRC);
}

static void test_labels_need_imitation_and_a_decision(void **state)
{
    (void)state;
    assert_int_equal(navhd_adapt_label(&ad, &model, 0, 0, 1), NAVHD_ERR_BAD_VALUE); /* off */
    navhd_adapt_config_t cfg = config(NAVHD_ADAPT_REINFORCE, 32, 2);
    assert_int_equal(navhd_adapt_start(&ad, &model, &cfg), NAVHD_OK);
    int32_t scores[4];
    uint8_t a;
    assert_int_equal(navhd_infer_keep(&model, golden_shipped_input, scores, &a,
                                      navhd_adapt_next_h(&ad)), NAVHD_OK);
    navhd_adapt_decided(&ad, 5, 0, scores, a);
    assert_int_equal(navhd_adapt_label(&ad, &model, 5, 0, (uint8_t)((a + 1u) % 4u)),
                     NAVHD_ERR_BAD_VALUE); /* reinforcement only */
    cfg.mode = NAVHD_ADAPT_IMITATION;
    assert_int_equal(navhd_adapt_start(&ad, &model, &cfg), NAVHD_OK); /* forgets decisions */
    assert_int_equal(navhd_adapt_label(&ad, &model, 0, 0, 1), NAVHD_ERR_BAD_VALUE);
    navhd_adapt_decided(&ad, 5, 0, scores, a);
    assert_int_equal(navhd_adapt_label(&ad, &model, 5, 0, 4), NAVHD_ERR_BAD_VALUE);
    assert_int_equal(navhd_adapt_label(&ad, &model, 5, 0, a), NAVHD_ERR_BAD_VALUE);
    assert_int_equal(navhd_adapt_label(&ad, &model, 6, 0, (uint8_t)((a + 1u) % 4u)),
                     NAVHD_ERR_BAD_VALUE); /* no such decision */
    assert_int_equal(navhd_adapt_label(&ad, &model, 5, 0, (uint8_t)((a + 1u) % 4u)), NAVHD_OK);
    assert_int_equal(ad.updates, 1);
    navhd_adapt_stop(&ad);
    assert_int_equal(navhd_adapt_label(&ad, &model, 5, 0, (uint8_t)((a + 1u) % 4u)),
                     NAVHD_ERR_BAD_VALUE);
    assert_true(ad.active); /* stopped, the adapted C still runs */
    assert_ptr_equal(model.c_q, ad.c_q);
}

static void test_unsupported_shape_refused(void **state)
{
    (void)state;
    navhd_model_t generic;
    assert_int_equal(navhd_model_parse(&generic, golden_generic_blob, sizeof golden_generic_blob),
                     NAVHD_OK);
    navhd_adapt_config_t cfg = config(NAVHD_ADAPT_IMITATION, 16, 2);
    assert_int_equal(navhd_adapt_start(&ad, &generic, &cfg), NAVHD_ERR_BAD_LENGTH);
    assert_false(ad.active);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup(test_sin_peak_matches_reference, setup),
        cmocka_unit_test_setup(test_infer_keep_matches_infer, setup),
        cmocka_unit_test_setup(test_single_updates, setup),
        cmocka_unit_test_setup(test_learner_run, setup),
        cmocka_unit_test_setup(test_learner_rolls_back_on_low_reward, setup),
        cmocka_unit_test_setup(test_update_refused_before_overflow, setup),
        cmocka_unit_test_setup(test_labels_need_imitation_and_a_decision, setup),
        cmocka_unit_test_setup(test_unsupported_shape_refused, setup),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
