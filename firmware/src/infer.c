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

#if NAVHD_WITH_PORTABLE
/* Early exit (model.h, format 3). acc [k]: the stored rows' accumulators and the implied last
 * one. 1 when the checkpoint's table `rec` (o[k], T[k][k]) stops: the leader L = argmax of
 * u = acc - o (first on ties) beats every b, itself included (T[L][L] = INT32_MIN), by more
 * than T[L][b]. Unsigned differences: the exporter keeps them within int32. */
static int early_stop(const uint32_t *acc, uint16_t k, const int32_t *rec, uint8_t *leader)
{
    uint32_t u[NAVHD_MAX_K];
    uint16_t best = 0;
    for (uint16_t a = 0; a < k; ++a) {
        u[a] = acc[a] - (uint32_t)rec[a];
        if ((int32_t)u[a] > (int32_t)u[best]) best = a;
    }
    const int32_t *t = rec + k + (uint32_t)best * k;
    for (uint16_t b = 0; b < k; ++b) {
        if ((int32_t)(u[best] - u[b]) <= t[b]) return 0;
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
            const int32_t *rec = m->ee_table + (uint32_t)next * (k + (uint32_t)k * k);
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
 * SMLAD accumulator. Same integers as the portable path. On the Cortex-M4 both loops are the
 * assembly in infer_m4.S; elsewhere the C below models them instruction for instruction. */
#if NAVHD_HAVE_DSP
void navhd_m4_encode(const uint32_t *b_rows, const uint16_t *b_phase, uint32_t *h_pairs,
                     const uint32_t args[7]);
void navhd_m4_score(const uint32_t *h_pairs, const uint32_t *h_fine, const uint32_t *c_blocks,
                    int32_t scores[4], const uint32_t *h_end, uint32_t fine_shift,
                    const int32_t k_q[3]);
void navhd_m4_score_part(const uint32_t *h_pairs, const uint32_t *h_end,
                         const uint32_t *c_blocks, uint32_t acc[3]);
int32_t navhd_m4_check(const uint32_t acc[3], const int32_t *rec);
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

/* acc[a] += the coarse-style sums over [hp, h_end) (no shift, no K): one stretch of the early
 * exit path. */
static void navhd_m4_score_part(const uint32_t *hp, const uint32_t *h_end, const uint32_t *c,
                                uint32_t acc[3])
{
    for (; hp != h_end; hp += 2, c += 3) {
        for (unsigned a = 0; a < 3u; ++a) {
            acc[a] = navhd_smlad(navhd_sxtb16(c[a]), hp[0], acc[a]);
            acc[a] = navhd_smlad(navhd_sxtb16_ror8(c[a]), hp[1], acc[a]);
        }
    }
}

/* A checkpoint's test for k = 4 (model.h; early_stop for any k): acc_3 = -(the others),
 * u = acc - o, the leader L = argmax u (first on ties) if u_L - u_b > T[L][b] for every b,
 * else -1. */
static int32_t navhd_m4_check(const uint32_t acc[3], const int32_t *rec)
{
    const uint32_t a3 = 0u - acc[0] - acc[1] - acc[2];
    const uint32_t u[4] = {acc[0] - (uint32_t)rec[0], acc[1] - (uint32_t)rec[1],
                           acc[2] - (uint32_t)rec[2], a3 - (uint32_t)rec[3]};
    unsigned best = 0;
    for (unsigned a = 1; a < 4u; ++a) {
        if ((int32_t)u[a] > (int32_t)u[best]) best = a;
    }
    for (unsigned b = 0; b < 4u; ++b) {
        if ((int32_t)(u[best] - u[b]) <= rec[4u + 4u * best + b]) return -1;
    }
    return (int32_t)best;
}
#endif

/* The SMLAD path into a caller's h buffer; inlined into both callers, so navhd_infer runs the
 * very code it ran before navhd_infer_keep existed. */
/* noipa: GCC -Os would otherwise split this function in two (an extra call per inference:
 * 5,270 instructions instead of 5,267). Clang has no such attribute and no such split. */
#if defined(__GNUC__) && !defined(__clang__)
#define NAVHD_NO_SPLIT __attribute__((noipa))
#else
#define NAVHD_NO_SPLIT
#endif

/* d and k in one load (they lie side by side, 4-aligned): the shape check costs what it did
 * before the early-exit test beside it came. */
static inline uint32_t shape_dk(const navhd_model_t *m)
{
    uint32_t dk;
    __builtin_memcpy(&dk, &m->d, 4);
    return dk;
}
_Static_assert(offsetof(navhd_model_t, k) == offsetof(navhd_model_t, d) + 2u &&
               offsetof(navhd_model_t, d) % 4u == 0, "d and k side by side");
#define NAVHD_DK_8_4 (8u | 4u << 16) /* little-endian */

/* The SMLAD path of an early-exit model: encode and sum one stretch [done, checkpoint) at a
 * time (h reused from its start; the coarse sums shifted at fine_start, which no checkpoint
 * passes), the checkpoint's test after it; after the last checkpoint the rest as the full path runs it, in
 * one encoder call and navhd_m4_score (the fine part's shift inside), the prefix's sums folded
 * into its K: K' = K - (prefix << fine_shift), so its scores are the whole sums' (mod 2^32). */
NAVHD_NO_SPLIT navhd_status_t navhd_infer_early(const navhd_model_t *m, const int16_t *s_q15,
                                                int32_t *scores, uint8_t *action,
                                                uint16_t *dims)
{
    if (shape_dk(m) != NAVHD_DK_8_4 || m->n > NAVHD_DSP_MAX_N) return NAVHD_ERR_BAD_LENGTH;
    uint32_t h[NAVHD_DSP_MAX_N / 2u];
    uint32_t args[7] = {
        navhd_pack16(s_q15[0], s_q15[1]), navhd_pack16(s_q15[2], s_q15[3]),
        navhd_pack16(s_q15[4], s_q15[5]), navhd_pack16(s_q15[6], s_q15[7]),
        0, 16u - m->shift, m->shift,
    };
    if ((args[0] | args[1] | args[2] | args[3]) & 0x80008000u) return NAVHD_ERR_BAD_VALUE;
    const int32_t *rec = m->ee_table;
    const unsigned n = m->n, fine = m->fine_start, count = m->ee_count;
    uint32_t acc[3];
    acc[0] = acc[1] = acc[2] = 0; /* (an initializer is a memset call at -Os) */
    unsigned done = 0;
    for (unsigned cp = 0; cp < count; ++cp) {
        /* checkpoints lie in the coarse part or at its end (navhd_model_parse) */
        const unsigned end = m->ee_dims[cp], len = end - done;
        args[4] = 2u * len; /* bytes of h */
        navhd_m4_encode((const uint32_t *)(const void *)m->b_q + 4u * done, m->b_phase + done,
                        h, args);
        navhd_m4_score_part(h, h + len / 2u,
                            (const uint32_t *)(const void *)m->c_q + 3u * (done / 4u), acc);
        done = end;
        if (done == fine) {
            acc[0] <<= m->fine_shift;
            acc[1] <<= m->fine_shift;
            acc[2] <<= m->fine_shift;
        }
        const int32_t lead = navhd_m4_check(acc, rec);
        if (lead >= 0) {
            *action = (uint8_t)lead;
            early_scores(m, acc, done < fine ? m->fine_shift : 0u, scores);
            if (dims != NULL) *dims = (uint16_t)done;
            return NAVHD_OK;
        }
        rec += 4u + 16u;
    }
    const unsigned sc = done < fine ? m->fine_shift : 0u, len = n - done;
    const int32_t k_rest[3] = {(int32_t)((uint32_t)m->k_q[0] - (acc[0] << sc)),
                               (int32_t)((uint32_t)m->k_q[1] - (acc[1] << sc)),
                               (int32_t)((uint32_t)m->k_q[2] - (acc[2] << sc))};
    args[4] = 2u * len;
    navhd_m4_encode((const uint32_t *)(const void *)m->b_q + 4u * done, m->b_phase + done, h,
                    args);
    navhd_m4_score(h, h + (done < fine ? fine - done : 0u) / 2u,
                   (const uint32_t *)(const void *)m->c_q + 3u * (done / 4u), scores,
                   h + len / 2u, m->fine_shift, k_rest);
    if (dims != NULL) *dims = (uint16_t)n;
    return argmax(scores, 4, action);
}

__attribute__((always_inline)) static inline navhd_status_t
infer_dsp_into(const navhd_model_t *m, const int16_t *s_q15, int32_t *scores, uint8_t *action,
               uint32_t *h_pairs)
{
    if (shape_dk(m) != NAVHD_DK_8_4 || m->n > NAVHD_DSP_MAX_N) return NAVHD_ERR_BAD_LENGTH;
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
#if NAVHD_HAVE_DSP
    /* The early-exit test before the input check, where it costs 2 instructions (in
     * navhd_infer_dsp it cost 8: registers; the load shape_dk saves there pays for them):
     * navhd_infer_early checks its input packed, 5 instructions instead of this loop's 48. */
    if (model->ee_count && d == 8u && k == 4u)
        return navhd_infer_early(model, s_q15, scores, action, NULL);
#endif
    for (size_t j = 0; j < d; ++j) {
        if (s_q15[j] < 0) return NAVHD_ERR_BAD_VALUE;
    }
#if NAVHD_HAVE_DSP
    if (d == 8u && k == 4u) return navhd_infer_dsp(model, s_q15, scores, action);
#endif
#if NAVHD_WITH_PORTABLE
    return navhd_infer_portable(model, s_q15, scores, action, NULL);
#else
    return NAVHD_ERR_BAD_LENGTH;
#endif
}
