#include "navhd/model.h"

#include "navhd/crc32.h"

#include <string.h>

/* The blob header as it lies in memory (little-endian core, 4-byte aligned blob). */
typedef struct {
    uint32_t magic;
    uint16_t format, header_size;
    uint32_t version;
    uint16_t n;
    uint8_t d, k;
    uint16_t fine_start;
    uint8_t shift, fine_shift;
    float score_scale;
} blob_header_t;
_Static_assert(sizeof(blob_header_t) == NAVHD_BLOB_HEADER, "blob header layout");
#define SAME_AT(field) \
    (offsetof(navhd_model_t, field) == offsetof(blob_header_t, field) - 8u)
_Static_assert(SAME_AT(version) && SAME_AT(n) && SAME_AT(d) && SAME_AT(k) && SAME_AT(fine_start) &&
                   SAME_AT(shift) && SAME_AT(fine_shift) && SAME_AT(score_scale) &&
                   offsetof(navhd_model_t, score_scale) == 12u,
               "navhd_model_t starts as the blob header's bytes 8..23");

static size_t align4(size_t x) { return (x + 3u) & ~(size_t)3u; }

size_t navhd_blob_size(uint16_t n, uint16_t d, uint16_t k)
{
    return NAVHD_BLOB_HEADER + align4(2u * d) + 2u * (size_t)n * d + 2u * (size_t)n +
           (size_t)n * (k - 1u) + 4u * (k - 1u) + 4u; /* n % 4 == 0: sections aligned */
}

navhd_status_t navhd_model_parse(navhd_model_t *model, const uint8_t *blob, size_t len)
{
    if (blob == NULL || ((uintptr_t)blob & 3u) != 0 || len < NAVHD_BLOB_HEADER + 4u)
        return NAVHD_ERR_BAD_MODEL;
    const blob_header_t *h = (const blob_header_t *)(const void *)blob;
    const uint16_t n = h->n, d = h->d, k = h->k;
    if (h->magic != NAVHD_BLOB_MAGIC || h->header_size != NAVHD_BLOB_HEADER || n == 0 ||
        (n & 3u) != 0 || d == 0 || (d & 1u) != 0 || d > NAVHD_MAX_D || k < 2u ||
        k > NAVHD_MAX_K || h->shift > 16u || h->fine_start > n || (h->fine_start & 3u) != 0 ||
        h->fine_shift > NAVHD_MAX_FINE_SHIFT)
        return NAVHD_ERR_BAD_MODEL;
    size_t want = navhd_blob_size(n, d, k);
    /* format 3: the early-exit section lies where format 2's CRC would be (4-aligned) */
    const uint8_t *ee = blob + want - 4u;
    uint32_t count = 0;
    if (h->format == NAVHD_BLOB_FORMAT_EARLY) {
        if (len < want + NAVHD_EE_HEADER) return NAVHD_ERR_BAD_MODEL; /* before reading it */
        count = ee[0];
        const uint16_t *dims = (const uint16_t *)(const void *)(ee + 4);
        if (count > NAVHD_EE_MAX || ee[2] != 0 || ee[3] != 0) return NAVHD_ERR_BAD_MODEL;
        for (uint32_t c = 0, last = 0; c < NAVHD_EE_MAX; last = dims[c++]) {
            /* increasing multiples of 4 in (0, n), whole SMLAD blocks, in the coarse part or at
             * its end (the SMLAD path shifts the coarse sums only between stretches); unused
             * slots 0 */
            if (c < count ? (dims[c] <= last || dims[c] >= n || (dims[c] & 3u) != 0 ||
                             dims[c] > h->fine_start)
                          : dims[c] != 0)
                return NAVHD_ERR_BAD_MODEL;
        }
        want += NAVHD_EE_HEADER + 4u * count * (k + (uint32_t)k * k);
    } else if (h->format != NAVHD_BLOB_FORMAT) {
        return NAVHD_ERR_BAD_MODEL;
    }
    if (want != len)
        return NAVHD_ERR_BAD_MODEL;
    uint32_t crc;
    __builtin_memcpy(&crc, blob + len - 4u, 4); /* one load: blob and len are 4-aligned */
    if (navhd_crc32_update(0, blob, len - 4u) != crc) return NAVHD_ERR_BAD_MODEL;
    const uint16_t *max_range = (const uint16_t *)(const void *)(blob + NAVHD_BLOB_HEADER);
    for (uint16_t j = 0; j < d; ++j) {
        if (max_range[j] == 0 || max_range[j] > NAVHD_RANGE_MAX_MM) return NAVHD_ERR_BAD_MODEL;
    }
    __builtin_memcpy(model, &h->version, 16); /* version .. score_scale, as laid out */
    model->max_range_mm = max_range;
    const uint8_t *p = blob + NAVHD_BLOB_HEADER + align4(2u * d);
    model->b_q = (const int16_t *)(const void *)p;
    p += 2u * (size_t)n * d;
    model->b_phase = (const uint16_t *)(const void *)p;
    p += 2u * (size_t)n;
    model->c_q = (const int8_t *)(const void *)p;
    model->k_q = (const int32_t *)(const void *)(p + (size_t)n * (k - 1u));
    model->ee_count = (uint8_t)count;
    model->ee_dims = (const uint16_t *)(const void *)(ee + 4);
    model->ee_table = (const int32_t *)(const void *)(ee + NAVHD_EE_HEADER);
    return NAVHD_OK;
}

uint16_t navhd_range_m_to_mm(float m)
{
    if (m != m) return NAVHD_RANGE_INVALID;
    if (m <= 0.0f) return NAVHD_RANGE_TOO_CLOSE; /* -Inf too */
    if (m >= 65.5f) return m > 3.0e38f ? NAVHD_RANGE_NO_ECHO : NAVHD_RANGE_MAX_MM;
    float mm = m * 1000.0f + 0.5f;
    uint32_t v = (uint32_t)mm;
    return (uint16_t)(v > NAVHD_RANGE_MAX_MM ? NAVHD_RANGE_MAX_MM : v);
}

int16_t navhd_normalize_q15(uint16_t mm, uint16_t max_mm)
{
    if (mm >= NAVHD_RANGE_INVALID || mm >= max_mm) return 32767;
    return (int16_t)(((uint32_t)mm << 15) / max_mm);
}
