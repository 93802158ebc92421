/* Inference tests: both C paths equal the Python integer reference bit for bit. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <cmocka.h>

#include "golden/infer_vectors.h"
#include "navhd/crc32.h"
#include "navhd/model.h"

static navhd_model_t parse_or_fail(const uint8_t *blob, size_t len)
{
    navhd_model_t m;
    assert_int_equal(navhd_model_parse(&m, blob, len), NAVHD_OK);
    return m;
}

static void test_shipped_model_both_paths(void **state)
{
    (void)state;
    navhd_model_t m = parse_or_fail(golden_shipped_blob, sizeof golden_shipped_blob);
    assert_int_equal(m.n, 256);
    assert_int_equal(m.d, 8);
    assert_int_equal(m.k, 4);
    assert_int_equal(sizeof golden_shipped_blob, navhd_blob_size(256, 8, 4));
    for (int i = 0; i < GOLDEN_SHIPPED_COUNT; ++i) {
        const int16_t *s = &golden_shipped_input[i * 8];
        const int32_t *want = &golden_shipped_scores[i * 4];
        int32_t got[4];
        uint8_t a = 0xFF;
        assert_int_equal(navhd_infer_portable(&m, s, got, &a, NULL), NAVHD_OK);
        assert_memory_equal(got, want, sizeof got);
        assert_int_equal(a, golden_shipped_action[i]);
        memset(got, 0, sizeof got);
        a = 0xFF;
        assert_int_equal(navhd_infer_dsp(&m, s, got, &a), NAVHD_OK);
        assert_memory_equal(got, want, sizeof got);
        assert_int_equal(a, golden_shipped_action[i]);
        assert_int_equal(navhd_infer(&m, s, 8, got, 4, &a), NAVHD_OK);
        assert_memory_equal(got, want, sizeof got);
    }
}

static void test_generic_shape_portable(void **state)
{
    (void)state;
    navhd_model_t m = parse_or_fail(golden_generic_blob, sizeof golden_generic_blob);
    const int d = GOLDEN_GENERIC_D, k = GOLDEN_GENERIC_K;
    for (int i = 0; i < GOLDEN_GENERIC_COUNT; ++i) {
        int32_t got[GOLDEN_GENERIC_K];
        uint8_t a;
        assert_int_equal(navhd_infer(&m, &golden_generic_input[i * d], (size_t)d, got,
                                     (size_t)k, &a), NAVHD_OK);
        assert_memory_equal(got, &golden_generic_scores[i * k], sizeof got);
        assert_int_equal(a, golden_generic_action[i]);
    }
    int32_t got[GOLDEN_GENERIC_K];
    uint8_t a;
    assert_int_equal(navhd_infer_dsp(&m, golden_generic_input, got, &a), NAVHD_ERR_BAD_LENGTH);
}

static void test_bad_inputs_refused(void **state)
{
    (void)state;
    navhd_model_t m = parse_or_fail(golden_shipped_blob, sizeof golden_shipped_blob);
    int16_t s[8] = {0, 1, 2, 3, 4, 5, 6, -1};
    int32_t scores[4];
    uint8_t a;
    assert_int_equal(navhd_infer(&m, s, 8, scores, 4, &a), NAVHD_ERR_BAD_VALUE);
    assert_int_equal(navhd_infer(&m, s, 7, scores, 4, &a), NAVHD_ERR_BAD_LENGTH);
    assert_int_equal(navhd_infer(&m, s, 8, scores, 3, &a), NAVHD_ERR_BAD_LENGTH);
}

static void test_corrupt_blobs_refused(void **state)
{
    (void)state;
    static uint8_t blob[sizeof golden_shipped_blob + 8] __attribute__((aligned(4)));
    const size_t len = sizeof golden_shipped_blob;
    navhd_model_t m;
    for (size_t i = 0; i < len; i += 7) {
        memcpy(blob, golden_shipped_blob, len);
        blob[i] ^= 0x40;
        assert_int_equal(navhd_model_parse(&m, blob, len), NAVHD_ERR_BAD_MODEL);
    }
    memcpy(blob, golden_shipped_blob, len);
    assert_int_equal(navhd_model_parse(&m, blob, len - 1), NAVHD_ERR_BAD_MODEL);
    assert_int_equal(navhd_model_parse(&m, blob, 3), NAVHD_ERR_BAD_MODEL);
    assert_int_equal(navhd_model_parse(&m, NULL, len), NAVHD_ERR_BAD_MODEL);
    memmove(blob + 1, blob, len);
    assert_int_equal(navhd_model_parse(&m, blob + 1, len), NAVHD_ERR_BAD_MODEL); /* unaligned */
    /* a consistent CRC over a bad shape is still refused */
    memcpy(blob, golden_shipped_blob, len);
    blob[14] = 9; /* odd d */
    uint32_t crc = navhd_crc32_update(0, blob, len - 4);
    memcpy(blob + len - 4, &crc, 4);
    assert_int_equal(navhd_model_parse(&m, blob, len), NAVHD_ERR_BAD_MODEL);
    /* a format-1 blob (256-bin table, all k rows of C) with a good CRC is refused */
    memcpy(blob, golden_shipped_blob, len);
    blob[4] = 1;
    crc = navhd_crc32_update(0, blob, len - 4);
    memcpy(blob + len - 4, &crc, 4);
    assert_int_equal(navhd_model_parse(&m, blob, len), NAVHD_ERR_BAD_MODEL);
    /* k = 1 stores no row of C at all: refused, whatever its size */
    memcpy(blob, golden_shipped_blob, len);
    blob[15] = 1;
    crc = navhd_crc32_update(0, blob, len - 4);
    memcpy(blob + len - 4, &crc, 4);
    assert_int_equal(navhd_model_parse(&m, blob, len), NAVHD_ERR_BAD_MODEL);
    /* a fine part off a 4-dimension block or past n, or too large a fine shift */
    static const uint16_t bad_start[] = {2, 260, 0};
    for (size_t t = 0; t < 3; ++t) {
        memcpy(blob, golden_shipped_blob, len);
        if (t < 2) memcpy(blob + 16, &bad_start[t], 2);
        else blob[19] = NAVHD_MAX_FINE_SHIFT + 1u;
        crc = navhd_crc32_update(0, blob, len - 4);
        memcpy(blob + len - 4, &crc, 4);
        assert_int_equal(navhd_model_parse(&m, blob, len), NAVHD_ERR_BAD_MODEL);
    }
}

/* The interpolated sine against the libm one: within 16 Q14 units (the Python table fit
 * measures ~14 at worst), and the two half-turns exactly one's complements of each other. */
static void test_sine_accuracy(void **state)
{
    (void)state;
    for (uint32_t p = 0; p < 0x80000000u; p += 0x00012345u) {
        double want = 16384.0 * sin(6.283185307179586 * (double)p / 4294967296.0) - 0.5;
        int32_t got = navhd_sin_q14(p);
        if (fabs(got - want) > 16.0) fail_msg("phase 0x%08x: %d, want %.1f", p, got, want);
        assert_int_equal(navhd_sin_q14(p + 0x80000000u), ~got);
    }
}

static void test_range_conversion_matches_reference(void **state)
{
    (void)state;
    for (int i = 0; i < GOLDEN_RANGE_COUNT; ++i) {
        uint16_t mm = navhd_range_m_to_mm(golden_range_m[i]);
        if (mm != golden_range_mm[i]) fail_msg("range %d: %u mm, want %u", i, mm,
                                               golden_range_mm[i]);
        assert_int_equal(navhd_normalize_q15(mm, 4000), golden_range_q15[i]);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_shipped_model_both_paths),
        cmocka_unit_test(test_generic_shape_portable),
        cmocka_unit_test(test_bad_inputs_refused),
        cmocka_unit_test(test_corrupt_blobs_refused),
        cmocka_unit_test(test_sine_accuracy),
        cmocka_unit_test(test_range_conversion_matches_reference),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
