#include "navhd/dsp.h"
#include "navhd/model.h"


static navhd_status_t argmax(const int32_t *scores, uint16_t k, uint8_t *action)
{
    uint8_t best = 0;
    for (uint16_t a = 1; a < k; ++a) {
        if (scores[a] > scores[best]) best = (uint8_t)a;
    }
    *action = best;
    return NAVHD_OK;
}

#if NAVHD_WITH_PORTABLE || !NAVHD_HAVE_DSP
/* Subtracts K from the stored rows' scores and returns the last action's: minus their sum (C is
 * centred). Unsigned sums: the export checks that every true score fits int32, and then the
 * wrapping sum is exact. (On the Cortex-M4, navhd_m4_score does this in assembly.) */
static int32_t implied_score(int32_t *scores, uint16_t rows, const int32_t *k_q)
{
    uint32_t sum = 0;
    for (uint16_t a = 0; a < rows; ++a) {
        scores[a] = (int32_t)((uint32_t)scores[a] - (uint32_t)k_q[a]);
        sum += (uint32_t)scores[a];
    }
    return (int32_t)(0u - sum);
}
#endif

#if NAVHD_WITH_PORTABLE
navhd_status_t navhd_infer_portable(const navhd_model_t *m, const int16_t *s_q15,
                                    int32_t *scores, uint8_t *action)
{
    const uint16_t n = m->n, d = m->d, k = m->k, rows = (uint16_t)(k - 1u);
    uint32_t sums[NAVHD_MAX_K] = {0}; /* wrapping: only the final scores are known to fit */
    for (uint16_t i = 0; i < n; ++i) {
        if (i == m->fine_start) {
            for (uint16_t a = 0; a < rows; ++a) sums[a] <<= m->fine_shift;
        }
        /* uint32 on purpose: the phase wraps mod 2^32 = one turn, so overflow is the math. */
        uint32_t acc = 0;
        for (uint16_t j = 0; j < d; ++j) {
            acc += (uint32_t)((int32_t)m->b_q[(uint32_t)i * d + j] * (int32_t)s_q15[j]);
        }
        uint32_t phase = (acc << m->shift) + ((uint32_t)m->b_phase[i] << 16);
        int32_t h = navhd_sin_q14(phase);
        const int8_t *c_blk = m->c_q + (uint32_t)(i >> 2) * 4u * rows + (i & 3u);
        for (uint16_t a = 0; a < rows; ++a) sums[a] += (uint32_t)((int32_t)c_blk[4u * a] * h);
    }
    for (uint16_t a = 0; a < rows; ++a) {
        if (m->fine_start == n) sums[a] <<= m->fine_shift;
        scores[a] = (int32_t)sums[a];
    }
    scores[rows] = implied_score(scores, rows, m->k_q);
    return argmax(scores, k, action);
}
#endif

/* Two passes keep every loop within the Cortex-M4's registers (one fused loop needs the
 * 4 packed inputs, 4 score accumulators, pointers and temporaries at once, and spills):
 *   1. h[i] = SIN(phase_i) for all i, stored as halfword pairs (h0, h2), (h1, h3) per block;
 *   2. scores += SXTB16(C) . pairs, two SMLADs per 32-bit load of C, for the 3 stored rows:
 *      over the coarse blocks, then the sums shifted by fine_shift, then over the fine ones.
 * The phase is computed as ((b << (16 - shift)) + B s) << shift, so the offset rides in the
 * SMLAD accumulator. Same integers as the portable path. On the Cortex-M4 both loops are the
 * assembly in infer_m4.S; elsewhere the C below models them instruction for instruction. */
#if NAVHD_HAVE_DSP
void navhd_m4_encode(const uint32_t *b_rows, const uint16_t *b_phase, uint32_t *h_pairs,
                     const uint32_t args[7]);
void navhd_m4_score(const uint32_t *h_pairs, const uint32_t *h_fine, const uint32_t *c_blocks,
                    int32_t scores[4], const uint32_t *h_end, uint32_t fine_shift,
                    const int32_t k_q[3]);
#else
/* Not static: reacthd.c runs the same encoder. */
void navhd_m4_encode(const uint32_t *row, const uint16_t *bp, uint32_t *hp,
                     const uint32_t args[7]);
void navhd_m4_encode(const uint32_t *row, const uint16_t *bp, uint32_t *hp,
                            const uint32_t args[7])
{
    const uint32_t *const h_end = hp + args[4] / 4u;
    const unsigned offset_shift = args[5], up = args[6];
    while (hp != h_end) {
        int16_t h[4];
        for (unsigned e = 0; e < 4u; ++e) {
            uint32_t acc = (uint32_t)bp[e] << offset_shift;
            acc = navhd_smlad(row[0], args[0], acc);
            acc = navhd_smlad(row[1], args[1], acc);
            acc = navhd_smlad(row[2], args[2], acc);
            acc = navhd_smlad(row[3], args[3], acc);
            h[e] = (int16_t)navhd_sin_q14(acc << up);
            row += 4;
        }
        bp += 4;
        hp[0] = navhd_pack16(h[0], h[2]);
        hp[1] = navhd_pack16(h[1], h[3]);
        hp += 2;
    }
}

static void navhd_m4_score(const uint32_t *hp, const uint32_t *h_fine, const uint32_t *c,
                           int32_t scores[4], const uint32_t *h_end, uint32_t fine_shift,
                           const int32_t k_q[3])
{
    uint32_t acc[3] = {0, 0, 0};
    for (;; hp += 2, c += 3) {
        if (hp == h_fine) {
            for (unsigned a = 0; a < 3u; ++a) acc[a] <<= fine_shift;
        }
        if (hp == h_end) break;
        for (unsigned a = 0; a < 3u; ++a) {
            acc[a] = navhd_smlad(navhd_sxtb16(c[a]), hp[0], acc[a]);
            acc[a] = navhd_smlad(navhd_sxtb16_ror8(c[a]), hp[1], acc[a]);
        }
    }
    for (unsigned a = 0; a < 3u; ++a) scores[a] = (int32_t)acc[a];
    scores[3] = implied_score(scores, 3, k_q);
}
#endif

/* The SMLAD path into a caller's h buffer; inlined into both callers, so navhd_infer runs the
 * very code it ran before navhd_infer_keep existed. */
__attribute__((always_inline)) static inline navhd_status_t
infer_dsp_into(const navhd_model_t *m, const int16_t *s_q15, int32_t *scores, uint8_t *action,
               uint32_t *h_pairs)
{
    if (m->d != 8u || m->k != 4u || m->n > NAVHD_DSP_MAX_N) return NAVHD_ERR_BAD_LENGTH;
    const uint32_t *h_end = h_pairs + m->n / 2u;
    const uint32_t args[7] = {
        navhd_pack16(s_q15[0], s_q15[1]), navhd_pack16(s_q15[2], s_q15[3]),
        navhd_pack16(s_q15[4], s_q15[5]), navhd_pack16(s_q15[6], s_q15[7]),
        2u * m->n, 16u - m->shift, m->shift,
    };
    navhd_m4_encode((const uint32_t *)(const void *)m->b_q, m->b_phase, h_pairs, args);
    navhd_m4_score(h_pairs, h_pairs + m->fine_start / 2u, (const uint32_t *)(const void *)m->c_q,
                   scores, h_end, m->fine_shift, m->k_q);
    return argmax(scores, 4, action);
}

/* noipa: GCC -Os would otherwise split this function in two (an extra call per inference:
 * 5,270 instructions instead of 5,267). Clang has no such attribute and no such split. */
#if defined(__GNUC__) && !defined(__clang__)
#define NAVHD_NO_SPLIT __attribute__((noipa))
#else
#define NAVHD_NO_SPLIT
#endif
NAVHD_NO_SPLIT navhd_status_t navhd_infer_dsp(const navhd_model_t *m,
                                                      const int16_t *s_q15, int32_t *scores,
                                                      uint8_t *action)
{
    uint32_t h_pairs[NAVHD_DSP_MAX_N / 2u];
    return infer_dsp_into(m, s_q15, scores, action, h_pairs);
}

navhd_status_t navhd_infer_keep(const navhd_model_t *m, const int16_t *s_q15, int32_t *scores,
                                uint8_t *action, uint32_t *h_pairs)
{
    for (unsigned j = 0; j < 8u && j < m->d; ++j) {
        if (s_q15[j] < 0) return NAVHD_ERR_BAD_VALUE;
    }
    return infer_dsp_into(m, s_q15, scores, action, h_pairs);
}

int navhd_model_supported(const navhd_model_t *model)
{
    if (NAVHD_WITH_PORTABLE) return 1;
    return model->d == 8u && model->k == 4u && model->n <= NAVHD_DSP_MAX_N;
}

navhd_status_t navhd_infer(const navhd_model_t *model, const int16_t *s_q15, size_t d,
                           int32_t *scores, size_t k, uint8_t *action)
{
    if (d != model->d || k != model->k) return NAVHD_ERR_BAD_LENGTH;
    for (size_t j = 0; j < d; ++j) {
        if (s_q15[j] < 0) return NAVHD_ERR_BAD_VALUE;
    }
#if NAVHD_HAVE_DSP
    if (d == 8u && k == 4u) return navhd_infer_dsp(model, s_q15, scores, action);
#endif
#if NAVHD_WITH_PORTABLE
    return navhd_infer_portable(model, s_q15, scores, action);
#else
    return NAVHD_ERR_BAD_LENGTH;
#endif
}
