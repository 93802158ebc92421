/**
 * @file model.h
 * @brief The fixed-point NavHD model: blob layout, parsing, normalization and inference.
 *
 * Float model (navhd.models "navhd"): h = cos(B s + b) .* sin(B s), score = C h, action =
 * argmax(score). Since cos(x + b) sin(x) = (sin(2x + b) - sin(b)) / 2, the firmware computes
 *
 *     phase_i = (sum_j Bq[i][j] * s_q15[j]) << shift  +  b_phase[i] << 16      (mod 2^32)
 *     score_a = (sum_{i < f} Cq[a][i] * SIN_Q14(phase_i)) << fine_shift
 *               + sum_{i >= f} Cq[a][i] * SIN_Q14(phase_i)  -  K[a]          for a < k - 1
 *     score_{k-1} = -(score_0 + ... + score_{k-2})
 *
 * where a full turn (2 pi) is 2^32, Bq = round(B / pi * 2^(17 - shift)), SIN_Q14 is a linearly
 * interpolated half-turn table (navhd_sin_q14), K[a] folds the sin(b) term (exact integers,
 * computed by `navhd export`), and the float score is score_a * score_scale. C is centred over
 * actions, so its last row is minus the sum of the others and is not stored; the dimensions
 * from f = fine_start on are the ones with small C (export moves them last), so their int8 C
 * has a step 2^fine_shift times finer. Every
 * intermediate is an integer, so navhd.export.fixed_point (the Python reference) gives the same
 * scores bit for bit.
 *
 * Blob (little-endian, 4-byte aligned sections), written by `navhd export`:
 *
 *   off size
 *     0    4  magic "NHD1"
 *     4    2  blob format version (NAVHD_BLOB_FORMAT)
 *     6    2  header size (NAVHD_BLOB_HEADER)
 *     8    4  model_version (ModelUpdate.model_version)
 *    12    2  n, hypervector length, multiple of 4
 *    14    1  d, sensors, even, <= NAVHD_MAX_D
 *    15    1  k, actions, 2..NAVHD_MAX_K
 *    16    2  fine_start, multiple of 4, <= n
 *    18    1  shift (0..16)
 *    19    1  fine_shift (0..NAVHD_MAX_FINE_SHIFT)
 *    20    4  score_scale, float32
 *    24    -  u16 max_range_mm[d] | i16 B[n][d] | u16 b_phase[n] | i8 C[n/4][k-1][4] |
 *             i32 K[k-1]
 *   end-4  4  CRC-32 of all bytes before it
 *
 * C is stored in blocks of 4 dimensions per stored action so one 32-bit load feeds two SMLADs.
 * Format 1 (a 256-bin sine table, one C step, all k rows) is refused: export the model again.
 *
 * Format 3 (early exit, `navhd export --early-exit`) is format 2 with one more section before
 * the CRC:
 *
 *    u8 count (0..NAVHD_EE_MAX) | u8 rule (informative: 1 exact, 2 statistical) |
 *    u16 dims[count] (increasing multiples of 4 in (0, n), <= fine_start) | 0 to 4-align |
 *    i32 table[count][k * k - 1]: per checkpoint o[1..k-1] (o_0 = 0), then T[k][k] without
 *    its diagonal, row L (the leader) in the order T[L][L + 1], ..., T[L][L + k - 1] (indices
 *    mod k)
 *
 * After the first m = dims[c] dimensions the inference has the accumulators acc_a (the stored
 * rows' sums, in coarse units while m < fine_start, shifted once m >= fine_start) and
 * acc_{k-1} = -(the others). With u_a = acc_a - o_a and L = argmax u (first on ties) it stops
 * iff u_L - u_b > T[L][b] for every b != L (int32, wrapping), answering L and
 * the partial scores (acc_a << sc) - K_a (sc = fine_shift while m < fine_start, else 0; the last
 * one minus the others). Both rules (an exact bound on what the remaining dimensions can move,
 * or thresholds fitted on calibration frames) are such tables, written by
 * navhd.export.early_exit. Zero checkpoints run the full path. The dimensions keep the model's
 * own order in such a blob (fixed_point.quantize_navhd, `checkpoints`).
 */
#ifndef NAVHD_MODEL_H
#define NAVHD_MODEL_H

#include <stddef.h>
#include <stdint.h>

#include "navhd/status.h"

#define NAVHD_BLOB_MAGIC 0x3144484Eu /**< "NHD1" little-endian */
#define NAVHD_BLOB_FORMAT 2u
#define NAVHD_BLOB_FORMAT_EARLY 3u /**< format 2 + the early-exit section */
#define NAVHD_EE_MAX 4u            /**< checkpoints a format 3 blob may carry */
/** Bytes of a format 3 blob's early-exit section: count, rule, dims[count], padding, tables */
#define NAVHD_EE_SIZE(count, k) ((((count) * 2u + 5u) & ~3u) + 4u * (count) * ((k) * (k) - 1u))
#define NAVHD_BLOB_HEADER 24u
#define NAVHD_MAX_D 16u /**< sensors a model may read */
#define NAVHD_MAX_K 8u  /**< actions a model may score */
#define NAVHD_MAX_FINE_SHIFT 8u
#define NAVHD_DSP_MAX_N 512u /**< longest hypervector the SMLAD path takes (stack: n * 2 B) */
#define NAVHD_SIN_LERP_BITS 5u /**< pieces per half-turn = 2^5 (infer_m4.S hard-codes it) */
#define NAVHD_SIN_LERP_SIZE (1u << NAVHD_SIN_LERP_BITS)

/** Keeps a function whole under its own name, neither inlined nor cloned (GCC's noipa), also in
 *  the LTO build: on the entry points the unicorn tests and bench/bench_firmware.py call by
 *  symbol in the images. */
#if defined(__GNUC__) && !defined(__clang__)
#define NAVHD_NOIPA __attribute__((noipa))
#else
#define NAVHD_NOIPA
#endif

/** Range sentinels in millimetres (REP 117). */
#define NAVHD_RANGE_TOO_CLOSE 0u     /**< -Inf: nearer than min_range */
#define NAVHD_RANGE_MAX_MM 65533u    /**< largest finite range carried */
#define NAVHD_RANGE_INVALID 65534u   /**< NaN: no valid reading */
#define NAVHD_RANGE_NO_ECHO 65535u   /**< +Inf: nothing within max_range */

/** Pieces of the first half-turn of 16384 sin - 0.5 (generated): value v in the low halfword,
 *  slope dv in the high one, so one load and one SMLAWT interpolate. */
extern const uint32_t navhd_sin_lerp_q14[NAVHD_SIN_LERP_SIZE];

/** SIN_Q14 of a phase (2^32 = one turn), 16384 sin - 0.5 within a few units: bits 30..26 pick a
 *  piece, bits 25..10 interpolate it, bit 31 takes the one's complement (the other half-turn:
 *  ~x = -x - 1 = -(x + 0.5) - 0.5, exact thanks to the -0.5). The offset is the same on every
 *  lookup, so it cancels against the folded sin(b) term. */
static inline int32_t navhd_sin_q14(uint32_t phase)
{
    uint32_t w = navhd_sin_lerp_q14[(phase >> (31u - NAVHD_SIN_LERP_BITS)) &
                                    (NAVHD_SIN_LERP_SIZE - 1u)];
    int32_t frac = (int32_t)((phase >> (15u - NAVHD_SIN_LERP_BITS)) & 0xFFFFu);
    /* SMLAWT: the top 32 bits of the 48-bit product; >> of a negative is arithmetic in GCC and
     * Clang (the only compilers this builds with). */
    int32_t h = (int32_t)(int16_t)(w & 0xFFFFu) + ((frac * (int32_t)(int16_t)(w >> 16)) >> 16);
    return (phase & 0x80000000u) ? ~h : h;
}

/** A parsed model: pointers into the blob it came from (which must outlive it). */
typedef struct {
    /* version .. score_scale: bytes 8..23 of the blob header as they lie there (parse copies
     * them in one go) */
    uint32_t version;
    uint16_t n;
    uint8_t d, k;                 /**< adjacent: the SMLAD path checks both at once */
    uint16_t fine_start;          /**< first dimension of the fine part */
    uint8_t shift;
    uint8_t fine_shift;           /**< the coarse part's sums are shifted left by this */
    float score_scale;            /**< float score = int score * score_scale */
    uint8_t ee_count;             /**< early-exit checkpoints (0: the full path; format 2) */
    const uint16_t *max_range_mm; /**< [d] */
    const int16_t *b_q;           /**< [n][d], B / pi * 2^(17 - shift) */
    const uint16_t *b_phase;      /**< [n], b / 2 pi * 2^16 */
    const int8_t *c_q;            /**< [n/4][k-1][4]: the last action's row is implied */
    const int32_t *k_q;           /**< [k-1] */
    const uint16_t *ee_dims;      /**< [ee_count] checkpoints (format 3) */
    const int32_t *ee_table;      /**< [ee_count][k * k - 1]: o[1..k-1], T[k][k - 1] */
} navhd_model_t;

/** 1: build the portable path too (host, and any target without the DSP extension). The
 *  Cortex-M4 image leaves it out to save flash and takes only d = 8, k = 4 models. */
#ifndef NAVHD_WITH_PORTABLE
#if defined(__ARM_FEATURE_DSP) && __ARM_FEATURE_DSP && !defined(NAVHD_EMULATE_DSP)
#define NAVHD_WITH_PORTABLE 0
#else
#define NAVHD_WITH_PORTABLE 1
#endif
#endif

/** 1 when navhd_infer runs models of this shape in this build. */
int navhd_model_supported(const navhd_model_t *model);

/** Bytes of a format 2 blob for a model of this shape (CRC included); a format 3 blob has
 *  NAVHD_EE_SIZE(count, k) more. */
size_t navhd_blob_size(uint16_t n, uint16_t d, uint16_t k);

/**
 * @brief Check a blob (magic, format, shape, size, CRC) and point a model at it.
 * @param blob 4-byte aligned
 * @return NAVHD_OK or NAVHD_ERR_BAD_MODEL (model left untouched)
 */
NAVHD_NOIPA navhd_status_t navhd_model_parse(navhd_model_t *model, const uint8_t *blob,
                                          size_t len);

/**
 * @brief Range in metres (float32 from RangeArray) to millimetres with REP 117 sentinels.
 * @return +Inf -> NAVHD_RANGE_NO_ECHO, -Inf -> NAVHD_RANGE_TOO_CLOSE, NaN -> NAVHD_RANGE_INVALID,
 *         otherwise (uint16)(m * 1000 + 0.5) in float32, clamped to [0, NAVHD_RANGE_MAX_MM].
 */
uint16_t navhd_range_m_to_mm(float m);

/**
 * @brief s = clip(range / max_range, 0, 1) in Q15 (1.0 -> 32767), as navhd_sim normalizes.
 * @param mm range from navhd_range_m_to_mm or the ADC; NO_ECHO and INVALID read as max_range
 * @param max_mm the sensor's max_range in mm, > 0
 */
int16_t navhd_normalize_q15(uint16_t mm, uint16_t max_mm);

/**
 * @brief NavHD inference: integer scores of every action and the argmax (first on ties).
 * @param s_q15  [d] normalized sensors, each 0..32767
 * @param d      must equal model->d
 * @param scores [k] out: integer scores (multiply by score_scale for floats)
 * @param k      must equal model->k
 * @param action out: index of the highest score
 * @return NAVHD_OK, NAVHD_ERR_BAD_LENGTH on a shape mismatch, NAVHD_ERR_BAD_VALUE on an input
 *         outside 0..32767
 */
NAVHD_NOIPA navhd_status_t navhd_infer(const navhd_model_t *model, const int16_t *s_q15,
                                       size_t d, int32_t *scores, size_t k, uint8_t *action);

/** The portable C path (always built; navhd_infer uses the DSP path when it can), early exit
 *  included. dims: out, the dimensions summed (n, or the checkpoint it stopped at); may be
 *  NULL. */
navhd_status_t navhd_infer_portable(const navhd_model_t *model, const int16_t *s_q15,
                                    int32_t *scores, uint8_t *action, uint16_t *dims);
/** The SMLAD path of a model with early-exit checkpoints (d = 8, k = 4; navhd_infer runs it
 *  for such a model): encodes and sums stretch by stretch up to each checkpoint. dims as
 *  navhd_infer_portable's. NAVHD_ERR_BAD_VALUE on an input outside 0..32767, BAD_LENGTH on
 *  another shape. */
navhd_status_t navhd_infer_early(const navhd_model_t *model, const int16_t *s_q15,
                                 int32_t *scores, uint8_t *action, uint16_t *dims);
/** The SMLAD path for d = 8, k = 4 (real intrinsics on Cortex-M4, C emulation on the host):
 *  the full path, whatever the model's checkpoints. */
navhd_status_t navhd_infer_dsp(const navhd_model_t *model, const int16_t *s_q15,
                               int32_t *scores, uint8_t *action);
/**
 * @brief The SMLAD path (d = 8, k = 4 only) keeping the state hypervector, for on-board
 *        learning (adapt.h): the full path's scores and action (no early exit: learning needs
 *        every dimension of h).
 * @param h_pairs [n/2] out: SIN_Q14(phase_i) as halfword pairs (h0, h2), (h1, h3) per block of
 *        4 dimensions
 * @return as navhd_infer (NAVHD_ERR_BAD_LENGTH for any other shape)
 */
navhd_status_t navhd_infer_keep(const navhd_model_t *model, const int16_t *s_q15,
                                int32_t *scores, uint8_t *action, uint32_t *h_pairs);

#endif /* NAVHD_MODEL_H */
