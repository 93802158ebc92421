/* Early exit (blob format 3): the portable path, the SMLAD path's C model and navhd_infer give
 * the Python reference's actions, partial scores and dimensions summed bit for bit; a format 3
 * blob with no checkpoint runs the full path; bad early-exit sections are refused. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <cmocka.h>

#include "golden/infer_vectors.h"
#include "navhd/adapt.h"
#include "navhd/crc32.h"
#include "navhd/model.h"

static navhd_model_t parse_or_fail(const uint8_t *blob, size_t len)
{
    navhd_model_t m;
    assert_int_equal(navhd_model_parse(&m, blob, len), NAVHD_OK);
    return m;
}

static void test_shipped_shape_every_path(void **state)
{
    (void)state;
    navhd_model_t m = parse_or_fail(golden_early_shipped_blob, sizeof golden_early_shipped_blob);
    assert_int_equal(m.ee_count, 2);
    for (int i = 0; i < GOLDEN_EARLY_SHIPPED_COUNT; ++i) {
        const int16_t *s = &golden_early_shipped_input[i * 8];
        const int32_t *want = &golden_early_shipped_scores[i * 4];
        int32_t got[4];
        uint8_t a = 0xFF;
        uint16_t dims = 0;
        assert_int_equal(navhd_infer_portable(&m, s, got, &a, &dims), NAVHD_OK);
        assert_memory_equal(got, want, sizeof got);
        assert_int_equal(a, golden_early_shipped_action[i]);
        assert_int_equal(dims, golden_early_shipped_dims[i]);
        memset(got, 0, sizeof got);
        a = 0xFF;
        dims = 0;
        assert_int_equal(navhd_infer_early(&m, s, got, &a, &dims), NAVHD_OK);
        assert_memory_equal(got, want, sizeof got);
        assert_int_equal(a, golden_early_shipped_action[i]);
        assert_int_equal(dims, golden_early_shipped_dims[i]);
        assert_int_equal(navhd_infer(&m, s, 8, got, 4, &a), NAVHD_OK);
        assert_memory_equal(got, want, sizeof got);
        assert_int_equal(a, golden_early_shipped_action[i]);
        /* navhd_infer_dsp is the full path; so is learning, which keeps h whole */
        assert_int_equal(navhd_infer_dsp(&m, s, got, &a), NAVHD_OK);
        assert_memory_equal(got, &golden_early_shipped_full_scores[i * 4], sizeof got);
        uint32_t h[NAVHD_DSP_MAX_N / 2u];
        assert_int_equal(navhd_infer_keep(&m, s, got, &a, h), NAVHD_OK);
        assert_memory_equal(got, &golden_early_shipped_full_scores[i * 4], sizeof got);
        assert_int_equal(a, golden_early_shipped_full_action[i]);
    }
}

static void test_generic_shape_portable(void **state)
{
    (void)state;
    navhd_model_t m = parse_or_fail(golden_early_generic_blob, sizeof golden_early_generic_blob);
    const int d = GOLDEN_EARLY_GENERIC_D, k = GOLDEN_EARLY_GENERIC_K;
    for (int i = 0; i < GOLDEN_EARLY_GENERIC_COUNT; ++i) {
        int32_t got[GOLDEN_EARLY_GENERIC_K];
        uint8_t a;
        uint16_t dims;
        assert_int_equal(navhd_infer_portable(&m, &golden_early_generic_input[i * d], got, &a,
                                              &dims), NAVHD_OK);
        assert_memory_equal(got, &golden_early_generic_scores[i * k], sizeof got);
        assert_int_equal(a, golden_early_generic_action[i]);
        assert_int_equal(dims, golden_early_generic_dims[i]);
        assert_int_equal(navhd_infer(&m, &golden_early_generic_input[i * d], (size_t)d, got,
                                     (size_t)k, &a), NAVHD_OK);
        assert_memory_equal(got, &golden_early_generic_scores[i * k], sizeof got);
    }
}

static uint8_t blob[sizeof golden_early_shipped_blob + 64] __attribute__((aligned(4)));
#define EE_AT (sizeof golden_early_shipped_blob - 4u - NAVHD_EE_SIZE(2u, 4u))

static size_t resealed(size_t len)
{
    uint32_t crc = navhd_crc32_update(0, blob, len - 4);
    memcpy(blob + len - 4, &crc, 4);
    return len;
}

/* Zero checkpoints: the section's 4 bytes and the full path, whatever the paths. */
static void test_no_checkpoint_is_the_full_path(void **state)
{
    (void)state;
    memcpy(blob, golden_early_shipped_blob, EE_AT);
    memset(blob + EE_AT, 0, 4);
    const size_t len = resealed(EE_AT + NAVHD_EE_SIZE(0u, 4u) + 4u);
    navhd_model_t m = parse_or_fail(blob, len);
    assert_int_equal(m.ee_count, 0);
    for (int i = 0; i < GOLDEN_EARLY_SHIPPED_COUNT; ++i) {
        int32_t got[4];
        uint8_t a;
        uint16_t dims;
        assert_int_equal(navhd_infer(&m, &golden_early_shipped_input[i * 8], 8, got, 4, &a),
                         NAVHD_OK);
        assert_memory_equal(got, &golden_early_shipped_full_scores[i * 4], sizeof got);
        assert_int_equal(a, golden_early_shipped_full_action[i]);
        assert_int_equal(navhd_infer_portable(&m, &golden_early_shipped_input[i * 8], got, &a,
                                              &dims), NAVHD_OK);
        assert_memory_equal(got, &golden_early_shipped_full_scores[i * 4], sizeof got);
        assert_int_equal(dims, 256);
    }
}

static void test_bad_sections_refused(void **state)
{
    (void)state;
    const size_t len = sizeof golden_early_shipped_blob;
    navhd_model_t m;
    memcpy(blob, golden_early_shipped_blob, len);
    assert_int_equal(navhd_model_parse(&m, blob, resealed(len)), NAVHD_OK);
    /* dims: 0, off a block, not increasing, n or past it, past fine_start */
    static const uint16_t bad[][2] = {{0, 64},   {30, 64},  {64, 32}, {32, 32},
                                      {32, 256}, {32, 300}, {32, 68}};
    for (size_t t = 0; t < sizeof bad / sizeof bad[0]; ++t) {
        memcpy(blob, golden_early_shipped_blob, len);
        memcpy(blob + EE_AT + 2, bad[t], sizeof bad[t]);
        assert_int_equal(navhd_model_parse(&m, blob, resealed(len)), NAVHD_ERR_BAD_MODEL);
    }
    /* more checkpoints than the section holds, a count that disagrees with the length, an
     * unknown format */
    static const uint8_t counts[] = {NAVHD_EE_MAX + 1u, 1, 3};
    for (size_t t = 0; t < sizeof counts; ++t) {
        memcpy(blob, golden_early_shipped_blob, len);
        blob[EE_AT] = counts[t];
        assert_int_equal(navhd_model_parse(&m, blob, resealed(len)), NAVHD_ERR_BAD_MODEL);
    }
    memcpy(blob, golden_early_shipped_blob, len);
    blob[4] = 4;
    assert_int_equal(navhd_model_parse(&m, blob, resealed(len)), NAVHD_ERR_BAD_MODEL);
    /* the first format 3 layout's length (12 + 80 B a checkpoint), format 2's length with
     * format 3, and a section shorter than its count */
    memcpy(blob, golden_early_shipped_blob, len);
    assert_int_equal(navhd_model_parse(&m, blob, resealed(EE_AT + 12u + 2u * 80u + 4u)),
                     NAVHD_ERR_BAD_MODEL);
    memcpy(blob, golden_early_shipped_blob, EE_AT);
    assert_int_equal(navhd_model_parse(&m, blob, resealed(EE_AT + 4u)), NAVHD_ERR_BAD_MODEL);
    blob[EE_AT] = 1;
    assert_int_equal(navhd_model_parse(&m, blob, resealed(EE_AT + 8u)), NAVHD_ERR_BAD_MODEL);
    blob[EE_AT] = 0;
    assert_int_equal(navhd_model_parse(&m, blob, resealed(EE_AT + 8u)), NAVHD_OK);
}

/* On-board learning changes C, to which the tables were fitted: while C is adapted the model
 * runs the full path, a rollback brings the checkpoints back, and the READ snapshot is a
 * format 2 blob of the adapted C. */
static void test_learning_runs_the_full_path(void **state)
{
    (void)state;
    static navhd_adapt_t ad;
    static uint8_t snap[sizeof golden_early_shipped_blob] __attribute__((aligned(4)));
    navhd_model_t m = parse_or_fail(golden_early_shipped_blob, sizeof golden_early_shipped_blob);
    const navhd_adapt_config_t cfg = {NAVHD_ADAPT_IMITATION, 16, 2, 300u, -20 * 256};
    assert_int_equal(navhd_adapt_start(&ad, &m, &cfg), NAVHD_OK);
    assert_int_equal(m.ee_count, 0);
    int32_t got[4];
    uint8_t a;
    assert_int_equal(navhd_infer(&m, golden_early_shipped_input, 8, got, 4, &a), NAVHD_OK);
    assert_memory_equal(got, golden_early_shipped_full_scores, sizeof got);
    const size_t len = navhd_blob_size(256, 8, 4);
    assert_int_equal(navhd_adapt_snapshot(&m, golden_early_shipped_blob, len, snap), NAVHD_OK);
    navhd_model_t back = parse_or_fail(snap, len);
    assert_int_equal(back.ee_count, 0);
    navhd_adapt_rollback(&ad, &m);
    assert_int_equal(m.ee_count, 2);
    assert_int_equal(navhd_infer(&m, golden_early_shipped_input, 8, got, 4, &a), NAVHD_OK);
    assert_memory_equal(got, golden_early_shipped_scores, sizeof got);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_shipped_shape_every_path),
        cmocka_unit_test(test_generic_shape_portable),
        cmocka_unit_test(test_no_checkpoint_is_the_full_path),
        cmocka_unit_test(test_bad_sections_refused),
        cmocka_unit_test(test_learning_runs_the_full_path),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
