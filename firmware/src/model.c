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
    const uint32_t n = h->n, d = h->d, k = h->k;
    if (h->magic != NAVHD_BLOB_MAGIC || h->header_size != NAVHD_BLOB_HEADER || n == 0 ||
        (n & 3u) != 0 || d == 0 || (d & 1u) != 0 || d > NAVHD_MAX_D || k < 2u ||
        k > NAVHD_MAX_K || h->shift > 16u || h->fine_start > n || (h->fine_start & 3u) != 0 ||
        h->fine_shift > NAVHD_MAX_FINE_SHIFT)
        return NAVHD_ERR_BAD_MODEL;
    /* the sections' offsets; format 3's early-exit section lies where format 2's CRC would be
     * (4-aligned) */
    const size_t b_q = NAVHD_BLOB_HEADER + align4(2u * d), b_phase = b_q + 2u * n * d,
                 c_q = b_phase + 2u * n, k_q = c_q + n * (k - 1u), ee = k_q + 4u * (k - 1u);
    uint32_t count = 0, head = 0;
    if (h->format == NAVHD_BLOB_FORMAT_EARLY) {
        if (len < ee + 4u) return NAVHD_ERR_BAD_MODEL; /* before reading the count */
        count = blob[ee];
        if (count > NAVHD_EE_MAX) return NAVHD_ERR_BAD_MODEL;
        head = (count * 2u + 5u) & ~3u;
    } else if (h->format != NAVHD_BLOB_FORMAT) {
        return NAVHD_ERR_BAD_MODEL;
    }
    if (ee + head + 4u * count * (k * k - 1u) + 4u != len) return NAVHD_ERR_BAD_MODEL;
    /* the length checked: every section lies inside the blob */
    navhd_model_t m;
    /* version .. score_scale as laid out, a word at a time (one memcpy of 16 is a loop) */
    __builtin_memcpy(&m.version, &h->version, 4);
    __builtin_memcpy(&m.n, &h->n, 4);
    __builtin_memcpy(&m.fine_start, &h->fine_start, 4);
    __builtin_memcpy(&m.score_scale, &h->score_scale, 4);
    m.max_range_mm = (const uint16_t *)(const void *)(blob + NAVHD_BLOB_HEADER);
    m.b_q = (const int16_t *)(const void *)(blob + b_q);
    m.b_phase = (const uint16_t *)(const void *)(blob + b_phase);
    m.c_q = (const int8_t *)(const void *)(blob + c_q);
    m.k_q = (const int32_t *)(const void *)(blob + k_q);
    m.ee_count = (uint8_t)count;
    m.ee_dims = (const uint16_t *)(const void *)(blob + ee + 2u);
    m.ee_table = (const int32_t *)(const void *)(blob + ee + head);
    /* checkpoints: increasing multiples of 4 in (0, n), whole SMLAD blocks, in the coarse part
     * or at its end (the SMLAD path shifts the coarse sums only between stretches) */
    for (uint32_t c = 0, last = 0; c < count; last = m.ee_dims[c++]) {
        const uint32_t at = m.ee_dims[c];
        if (at <= last || at >= n || (at & 3u) != 0 || at > h->fine_start)
            return NAVHD_ERR_BAD_MODEL;
    }
    for (const uint16_t *r = m.max_range_mm; r != m.max_range_mm + d; ++r) {
        if ((uint32_t)*r - 1u >= NAVHD_RANGE_MAX_MM) return NAVHD_ERR_BAD_MODEL;
    }
    uint32_t crc;
    __builtin_memcpy(&crc, blob + len - 4u, 4); /* one load: blob and len are 4-aligned */
    if (navhd_crc32_update(0, blob, len - 4u) != crc) return NAVHD_ERR_BAD_MODEL;
    *model = m;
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
