#include "navhd/dsp.h"
#include "navhd/model.h"


/* always_inline: out of line (two callers at -Os) it cost the full path 4 instructions */
__attribute__((always_inline)) static inline navhd_status_t argmax(const int32_t *scores,
                                                                   uint16_t k, uint8_t *action)
{
    uint8_t best = 0;
    for (uint16_t a = 1; a < k; ++a) {
        if (scores[a] > scores[best]) best = (uint8_t)a;
    }
    *action = best;
    return NAVHD_OK;
}

#if NAVHD_WITH_PORTABLE
/* Subtracts K from the stored rows' scores and returns the last action's: minus their sum (C is
 * centred). Unsigned sums: the export checks that every true score fits int32, and then the
 * wrapping sum is exact. (On the Cortex-M4, navhd_m4_infer does this in assembly.) */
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

#if NAVHD_WITH_PORTABLE || !NAVHD_HAVE_DSP
/* The partial scores a stop answers: (acc_a << sc) - K_a and minus their sum. */
static void early_scores(const navhd_model_t *m, const uint32_t *acc, unsigned sc,
                         int32_t *scores)
{
    const uint16_t rows = (uint16_t)(m->k - 1u);
    uint32_t sum = 0;
    for (uint16_t a = 0; a < rows; ++a) {
        scores[a] = (int32_t)((acc[a] << sc) - (uint32_t)m->k_q[a]);
        sum += (uint32_t)scores[a];
    }
    scores[rows] = (int32_t)(0u - sum);
}
#endif

#if NAVHD_WITH_PORTABLE
/* Early exit (model.h, format 3). acc [k]: the stored rows' accumulators and the implied last
 * one. 1 when the checkpoint's table `rec` (o[1..k-1], T[k][k - 1]) stops: the leader L =
 * argmax of u = acc - o (o_0 = 0; first on ties) beats every other b by more than T[L][b] (row
 * L holds T[L][L + 1], ..., T[L][L + k - 1], indices mod k). Unsigned differences: the
 * exporter keeps them within int32. */
static int early_stop(const uint32_t *acc, uint16_t k, const int32_t *rec, uint8_t *leader)
{
    uint32_t u[NAVHD_MAX_K];
    uint16_t best = 0;
    for (uint16_t a = 0; a < k; ++a) {
        u[a] = acc[a] - (a ? (uint32_t)rec[a - 1u] : 0u);
        if ((int32_t)u[a] > (int32_t)u[best]) best = a;
    }
    const int32_t *t = rec + (k - 1u) + (uint32_t)best * (k - 1u);
    for (uint16_t j = 1; j < k; ++j) {
        const uint16_t b = (uint16_t)(best + j < k ? best + j : best + j - k);
        if ((int32_t)(u[best] - u[b]) <= t[j - 1u]) return 0;
    }
    *leader = (uint8_t)best;
    return 1;
}

/* The implied last accumulator: minus the sum of the stored rows' (C is centred). */
static uint32_t implied_acc(const uint32_t *acc, uint16_t rows)
{
    uint32_t sum = 0;
    for (uint16_t a = 0; a < rows; ++a) sum += acc[a];
    return 0u - sum;
}

navhd_status_t navhd_infer_portable(const navhd_model_t *m, const int16_t *s_q15,
                                    int32_t *scores, uint8_t *action, uint16_t *dims)
{
    const uint16_t n = m->n, d = m->d, k = m->k, rows = (uint16_t)(k - 1u);
    uint32_t sums[NAVHD_MAX_K] = {0}; /* wrapping: only the final scores are known to fit */
    uint16_t dummy, next = 0; /* the next checkpoint */
    if (dims == NULL) dims = &dummy;
    *dims = n;
    for (uint16_t i = 0; i < n; ++i) {
        if (i == m->fine_start) {
            for (uint16_t a = 0; a < rows; ++a) sums[a] <<= m->fine_shift;
        }
        if (next < m->ee_count && i == m->ee_dims[next]) {
            sums[rows] = implied_acc(sums, rows);
            const int32_t *rec = m->ee_table + (uint32_t)next * (k * (uint32_t)k - 1u);
            if (early_stop(sums, k, rec, action)) {
                early_scores(m, sums, i < m->fine_start ? m->fine_shift : 0u, scores);
                *dims = i;
                return NAVHD_OK;
            }
            ++next;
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
 * SMLAD accumulator. Same integers as the portable path. An early-exit model runs both passes
 * stretch by stretch, [done, checkpoint), with the checkpoint's test after each (model.h).
 * On the Cortex-M4 this is the assembly in infer_m4.S (the passes and the driver around them);
 * elsewhere the C below models it instruction for instruction. */
#if NAVHD_HAVE_DSP
void navhd_m4_encode(const uint32_t *b_rows, const uint16_t *b_phase, uint32_t *h_pairs,
                     const uint32_t args[7]);
uint64_t navhd_m4_infer(const navhd_model_t *m, uint32_t args[7], uint32_t *h_pairs,
                        int32_t scores[4]);
/* the offsets navhd_m4_infer reads (M_* in infer_m4.S) */
_Static_assert(offsetof(navhd_model_t, n) == 4 && offsetof(navhd_model_t, fine_start) == 8 &&
                   offsetof(navhd_model_t, fine_shift) == 11 &&
                   offsetof(navhd_model_t, b_q) == 24 && offsetof(navhd_model_t, b_phase) == 28 &&
                   offsetof(navhd_model_t, c_q) == 32 && offsetof(navhd_model_t, k_q) == 36 &&
                   offsetof(navhd_model_t, ee_dims) == 40 &&
                   offsetof(navhd_model_t, ee_table) == 44,
               "navhd_model_t as infer_m4.S reads it");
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

/* acc[a] += the sums over [hp, h_fine); acc <<= shift; then, unless h_end is NULL, the sums
 * over [h_fine, h_end). */
static void navhd_m4_sum(const uint32_t *hp, const uint32_t *h_fine, const uint32_t *c,
                         unsigned shift, const uint32_t *h_end, uint32_t acc[3])
{
    for (;;) {
        for (; hp != h_fine; hp += 2, c += 3) {
            for (unsigned a = 0; a < 3u; ++a) {
                acc[a] = navhd_smlad(navhd_sxtb16(c[a]), hp[0], acc[a]);
                acc[a] = navhd_smlad(navhd_sxtb16_ror8(c[a]), hp[1], acc[a]);
            }
        }
        for (unsigned a = 0; a < 3u; ++a) acc[a] <<= shift;
        if (h_end == NULL) return;
        h_fine = h_end;
        h_end = NULL;
        shift = 0;
    }
}

/* A checkpoint's test for k = 4 (model.h; early_stop for any k): acc_3 = -(the others),
 * u = acc - o, the leader L = argmax u (first on ties) if u_L - u_b > T[L][b] for every other b
 * (row L: b = L + 1, L + 2, L + 3 mod 4), else -1. */
static int32_t navhd_m4_check(const uint32_t acc[3], const int32_t *rec)
{
    const uint32_t a3 = 0u - acc[0] - acc[1] - acc[2];
    const uint32_t u[4] = {acc[0], acc[1] - (uint32_t)rec[0], acc[2] - (uint32_t)rec[1],
                           a3 - (uint32_t)rec[2]}; /* o_0 = 0 */
    unsigned best = 0;
    for (unsigned a = 1; a < 4u; ++a) {
        if ((int32_t)u[a] > (int32_t)u[best]) best = a;
    }
    for (unsigned j = 1; j < 4u; ++j) {
        if ((int32_t)(u[best] - u[(best + j) & 3u]) <= rec[3u + 3u * best + j - 1u]) return -1;
    }
    return (int32_t)best;
}

/* The driver: args[4] holds the checkpoints to test (0: the full path); returns the action |
 * the dimensions summed << 32. */
static uint64_t navhd_m4_infer(const navhd_model_t *m, uint32_t args[7], uint32_t *h,
                               int32_t scores[4])
{
    const unsigned count = args[4], n = m->n, fine = m->fine_start;
    uint32_t *const acc = (uint32_t *)scores; /* wrapping: only the final scores fit int32 */
    acc[0] = acc[1] = acc[2] = 0;
    const int32_t *rec = m->ee_table;
    unsigned done = 0, sc = 0;
    int32_t action = -1;
    for (unsigned cp = 0;; ++cp, rec += 3u + 12u) {
        const unsigned end = cp < count ? m->ee_dims[cp] : n, len = end - done;
        const unsigned f = fine - done; /* >= 0: checkpoints lie in the coarse part or at its end */
        args[4] = 2u * len;             /* bytes of h */
        navhd_m4_encode((const uint32_t *)(const void *)m->b_q + 4u * done, m->b_phase + done,
                        h, args);
        /* shifted at fine_start unless the prefix reached it at its checkpoint */
        navhd_m4_sum(h, h + (f <= len ? f : len) / 2u,
                     (const uint32_t *)(const void *)m->c_q + 3u * (done / 4u),
                     f != 0 && f <= len ? m->fine_shift : 0u, cp < count ? NULL : h + len / 2u,
                     acc);
        done = end;
        if (cp == count) break;
        action = navhd_m4_check(acc, rec);
        if (action >= 0) {
            sc = done < fine ? m->fine_shift : 0u;
            break;
        }
    }
    early_scores(m, acc, sc, scores);
    if (action < 0) {
        uint8_t best;
        (void)argmax(scores, 4, &best);
        action = best;
    }
    return (uint64_t)done << 32 | (uint32_t)action;
}
#endif

/* d and k in one load (they lie side by side, 2-aligned). */
static inline uint32_t shape_dk(const navhd_model_t *m)
{
    uint16_t dk;
    __builtin_memcpy(&dk, &m->d, 2);
    return dk;
}
_Static_assert(offsetof(navhd_model_t, k) == offsetof(navhd_model_t, d) + 1u &&
               offsetof(navhd_model_t, d) % 2u == 0, "d and k side by side");
#define NAVHD_DK_8_4 (8u | 4u << 8) /* little-endian */

/* The one SMLAD path behind navhd_infer, navhd_infer_early, navhd_infer_dsp and
 * navhd_infer_keep (one copy instead of three: flash; the board build keeps GCC -Os from
 * splitting it in two, firmware/cmake/board.cmake). h_keep NULL: the model's own checkpoints,
 * h on the stack; else the full path into h_keep. */
static navhd_status_t infer_m4(const navhd_model_t *m, const int16_t *s_q15, int32_t *scores,
                               uint8_t *action, uint16_t *dims, uint32_t *h_keep)
{
    if (shape_dk(m) != NAVHD_DK_8_4 || m->n > NAVHD_DSP_MAX_N) return NAVHD_ERR_BAD_LENGTH;
    uint32_t args[7] = {
        navhd_pack16(s_q15[0], s_q15[1]), navhd_pack16(s_q15[2], s_q15[3]),
        navhd_pack16(s_q15[4], s_q15[5]), navhd_pack16(s_q15[6], s_q15[7]),
        h_keep ? 0u : m->ee_count, 16u - m->shift, m->shift,
    };
    /* every input in 0..32767: one test of the packed sign bits */
    if ((args[0] | args[1] | args[2] | args[3]) & 0x80008000u) return NAVHD_ERR_BAD_VALUE;
    uint32_t local[NAVHD_DSP_MAX_N / 2u];
    const uint64_t r = navhd_m4_infer(m, args, h_keep ? h_keep : local, scores);
    *action = (uint8_t)r;
    if (dims != NULL) *dims = (uint16_t)(r >> 32);
    return NAVHD_OK;
}

navhd_status_t navhd_infer_early(const navhd_model_t *m, const int16_t *s_q15, int32_t *scores,
                                 uint8_t *action, uint16_t *dims)
{
    return infer_m4(m, s_q15, scores, action, dims, NULL);
}

navhd_status_t navhd_infer_dsp(const navhd_model_t *m, const int16_t *s_q15, int32_t *scores,
                               uint8_t *action)
{
    uint32_t h_pairs[NAVHD_DSP_MAX_N / 2u];
    return infer_m4(m, s_q15, scores, action, NULL, h_pairs);
}

navhd_status_t navhd_infer_keep(const navhd_model_t *m, const int16_t *s_q15, int32_t *scores,
                                uint8_t *action, uint32_t *h_pairs)
{
    return infer_m4(m, s_q15, scores, action, NULL, h_pairs);
}

int navhd_model_supported(const navhd_model_t *model)
{
    if (NAVHD_WITH_PORTABLE) return 1;
    return model->d == 8u && model->k == 4u && model->n <= NAVHD_DSP_MAX_N;
}

NAVHD_NOIPA navhd_status_t navhd_infer(const navhd_model_t *model, const int16_t *s_q15,
                                       size_t d, int32_t *scores, size_t k, uint8_t *action)
{
    if (d != model->d || k != model->k) return NAVHD_ERR_BAD_LENGTH;
#if NAVHD_HAVE_DSP
    /* the SMLAD path checks the shape, then the inputs (packed: 5 instructions where the loop
     * below takes 48), then runs the model's checkpoints if it has any */
    if (!NAVHD_WITH_PORTABLE || (d == 8u && k == 4u))
        return infer_m4(model, s_q15, scores, action, NULL, NULL);
#endif
    for (size_t j = 0; j < d; ++j) {
        if (s_q15[j] < 0) return NAVHD_ERR_BAD_VALUE;
    }
#if NAVHD_WITH_PORTABLE
    return navhd_infer_portable(model, s_q15, scores, action, NULL);
#else
    return NAVHD_ERR_BAD_LENGTH;
#endif
}

