#include "navhd/adapt.h"

#include <string.h>

#include "navhd/crc32.h"

int navhd_adapt_supported(const navhd_model_t *model)
{
    return model->d == 8u && model->k == 4u && model->n <= NAVHD_ADAPT_MAX_N;
}

static int32_t abs32(int32_t x) { return x < 0 ? -x : x; }

static int8_t sat8(int32_t x) { return (int8_t)(x > 127 ? 127 : x < -127 ? -127 : x); }

/* Byte index of C[a][i] in the blocked layout [n/4][rows][4]. */
static uint32_t c_index(uint32_t i, uint32_t a, uint32_t rows)
{
    return (i >> 2) * 4u * rows + a * 4u + (i & 3u);
}

/* SIN_Q14(phase_i) from the pairs (h0, h2), (h1, h3) of its block. */
static int32_t h_at(const uint32_t *h_pairs, uint32_t i)
{
    uint32_t w = h_pairs[(i >> 2) * 2u + (i & 1u)];
    return (int32_t)(int16_t)(((i >> 1) & 1u) ? (w >> 16) : (w & 0xFFFFu));
}

/* Row `row` of the dimension whose stored C starts at blk moves by d (saturated); what that
 * does to K and l1 is added up. Returns the change. */
static inline int32_t move(int8_t *blk, uint32_t row, int32_t d, int32_t w, int32_t sb,
                           int commit, int32_t *dk, int32_t *dl1)
{
    int8_t *c = &blk[4u * row];
    const int32_t old = *c, nu = sat8(old + d), diff = nu - old;
    dk[row] += w * diff * sb;
    dl1[row] += w * (abs32(nu) - abs32(old));
    if (commit) *c = (int8_t)nu;
    return diff;
}

/* One sweep of the update: with commit 0 it only sums how l1 and K would change, with commit 1
 * it also writes C. Both compute the same numbers, so a refused update writes nothing. |dk|
 * stays below n * 2^fine_shift * MAX_STEP * SIN_PEAK < 2^31. NAVHD_NOIPA: the LTO build's
 * clone of it for the model's known address took 213 instructions more per update (31,546 ->
 * 31,759 mean, bench_adapt); kept whole it takes 31,514, for 20 B of navhd_fw. */
static NAVHD_NOIPA void sweep(const navhd_model_t *m, int8_t *c_q, const uint32_t *h_pairs, uint8_t up,
                  uint8_t down, uint8_t rate, uint8_t max_step, int commit, int32_t *dk,
                  int32_t *dl1)
{
    const uint32_t rows = m->k - 1u;
    for (uint32_t i = 0; i < m->n; ++i) {
        const int32_t sb = navhd_sin_q14((uint32_t)m->b_phase[i] << 16);
        const int32_t f = h_at(h_pairs, i) - sb;
        const int coarse = i < m->fine_start;
        const uint32_t s = NAVHD_ADAPT_RATE_SHIFT + (coarse ? m->fine_shift : 0u);
        int32_t d = (f * (int32_t)rate + (int32_t)(1u << (s - 1u))) >> s;
        if (d > (int32_t)max_step) d = max_step;
        if (d < -(int32_t)max_step) d = -(int32_t)max_step;
        if (d == 0) continue;
        const int32_t w = coarse ? (int32_t)(1u << m->fine_shift) : 1;
        int8_t *blk = &c_q[c_index(i, 0, rows)];
        int32_t sum = 0, change = 0; /* the implied row is -sum; it moves by -change */
        for (uint32_t a = 0; a < rows; ++a) sum += blk[4u * a];
        if (up < rows) change += move(blk, up, d, w, sb, commit, dk, dl1);
        if (down < rows) change += move(blk, down, -d, w, sb, commit, dk, dl1);
        dl1[rows] += w * (abs32(sum + change) - abs32(sum));
    }
}

/* The largest |score| row a could reach, with l1 and K changed by dl1 and dk. */
static int fits(uint32_t l1, int64_t dl1, int64_t k)
{
    return (int64_t)NAVHD_SIN_PEAK * ((int64_t)l1 + dl1) + (k < 0 ? -k : k) <
           ((int64_t)1 << 31);
}

navhd_status_t navhd_adapt_update(const navhd_model_t *model, int8_t *c_q, int32_t *k_q,
                                  uint32_t *l1, const uint32_t *h_pairs, uint8_t up,
                                  uint8_t down, uint8_t rate, uint8_t max_step)
{
    const uint32_t rows = model->k - 1u;
    if (up == down || up > rows || down > rows || max_step == 0 ||
        max_step > NAVHD_ADAPT_MAX_STEP)
        return NAVHD_ERR_BAD_VALUE;
    int32_t dk[NAVHD_MAX_K] = {0}, dl1[NAVHD_MAX_K] = {0};
    /* No row can move by more than 2 max_step per dimension (l1) and SIN_PEAK as much (K):
     * when even that fits, one sweep writes at once; else a dry sweep checks first. */
    const int64_t w_sum = (int64_t)model->fine_start << model->fine_shift;
    const int64_t bound = 2 * (int64_t)max_step * (w_sum + model->n - model->fine_start);
    int64_t k_sum = 0;
    int sure = 1;
    for (uint32_t a = 0; a <= rows; ++a) {
        int64_t k = a < rows ? (int64_t)k_q[a] : -k_sum;
        k_sum += k;
        sure &= fits(l1[a], 2 * bound, (k < 0 ? -k : k));
    }
    if (!sure) {
        sweep(model, c_q, h_pairs, up, down, rate, max_step, 0, dk, dl1);
        k_sum = 0;
        for (uint32_t a = 0; a <= rows; ++a) {
            int64_t k = a < rows ? (int64_t)k_q[a] + dk[a] : -k_sum;
            k_sum += k;
            if (!fits(l1[a], dl1[a], k)) return NAVHD_ERR_BAD_VALUE;
        }
        memset(dk, 0, sizeof dk);
        memset(dl1, 0, sizeof dl1);
    }
    sweep(model, c_q, h_pairs, up, down, rate, max_step, 1, dk, dl1);
    for (uint32_t a = 0; a <= rows; ++a) {
        if (a < rows) k_q[a] += dk[a];
        l1[a] = (uint32_t)((int32_t)l1[a] + dl1[a]);
    }
    return NAVHD_OK;
}

static void recount_l1(navhd_adapt_t *ad, const navhd_model_t *m)
{
    const uint32_t rows = m->k - 1u;
    memset(ad->l1, 0, sizeof ad->l1);
    for (uint32_t i = 0; i < m->n; ++i) {
        const uint32_t w = i < m->fine_start ? (1u << m->fine_shift) : 1u;
        int32_t sum = 0;
        for (uint32_t a = 0; a < rows; ++a) {
            int32_t c = ad->c_q[c_index(i, a, rows)];
            sum += c;
            ad->l1[a] += w * (uint32_t)abs32(c);
        }
        ad->l1[rows] += w * (uint32_t)abs32(sum);
    }
}

navhd_status_t navhd_adapt_start(navhd_adapt_t *ad, navhd_model_t *model,
                                 const navhd_adapt_config_t *cfg)
{
    if (!navhd_adapt_supported(model)) return NAVHD_ERR_BAD_LENGTH;
    if (cfg->max_step == 0 || cfg->max_step > NAVHD_ADAPT_MAX_STEP) return NAVHD_ERR_BAD_VALUE;
    const uint32_t rows = model->k - 1u;
    if (!ad->active) {
        ad->base_c = model->c_q;
        ad->base_k = model->k_q;
        memcpy(ad->c_q, model->c_q, (size_t)model->n * rows);
        memcpy(ad->k_q, model->k_q, rows * sizeof ad->k_q[0]);
        model->c_q = ad->c_q;
        model->k_q = ad->k_q;
        /* the early-exit tables were fitted to the flashed C: an adapted C runs the full path */
        ad->base_ee = model->ee_count;
        model->ee_count = 0;
        ad->active = 1;
    }
    recount_l1(ad, model);
    ad->cfg = *cfg;
    ad->reward_avg_q8 = NAVHD_ADAPT_REWARD_ALIVE * 256;
    ad->frames = ad->updates = ad->refused = 0;
    ad->rolled_back = 0;
    ad->dec[0].valid = ad->dec[1].valid = 0;
    return NAVHD_OK;
}

void navhd_adapt_stop(navhd_adapt_t *ad) { ad->cfg.mode = 0; }

void navhd_adapt_rollback(navhd_adapt_t *ad, navhd_model_t *model)
{
    if (ad->active) {
        model->c_q = ad->base_c;
        model->k_q = ad->base_k;
        model->ee_count = ad->base_ee;
    }
    navhd_adapt_forget(ad);
}

void navhd_adapt_forget(navhd_adapt_t *ad)
{
    ad->active = 0;
    ad->cfg.mode = 0;
    ad->dec[0].valid = ad->dec[1].valid = 0;
}

uint32_t *navhd_adapt_next_h(navhd_adapt_t *ad) { return ad->h[ad->latest ^ 1u]; }

void navhd_adapt_decided(navhd_adapt_t *ad, int32_t sec, uint32_t nanosec,
                         const int32_t *scores, uint8_t action)
{
    ad->latest ^= 1u;
    navhd_adapt_decision_t *d = &ad->dec[ad->latest];
    uint8_t second = action == 0u ? 1u : 0u;
    for (uint8_t a = 0; a < 4u; ++a) {
        if (a != action && scores[a] > scores[second]) second = a;
    }
    d->sec = sec;
    d->nanosec = nanosec;
    d->action = action;
    d->runner_up = second;
    d->valid = 1;
}

static navhd_status_t step(navhd_adapt_t *ad, const navhd_model_t *m, unsigned which,
                           uint8_t up, uint8_t down)
{
    navhd_status_t st = navhd_adapt_update(m, ad->c_q, ad->k_q, ad->l1, ad->h[which], up, down,
                                           ad->cfg.rate, ad->cfg.max_step);
    if (st == NAVHD_OK) ad->updates++;
    else ad->refused++;
    return st;
}

int navhd_adapt_observe(navhd_adapt_t *ad, navhd_model_t *model, uint16_t min_mm)
{
    if (!ad->active || ad->cfg.mode == 0) return 0;
    const int32_t r =
        min_mm < ad->cfg.close_mm ? NAVHD_ADAPT_REWARD_CLOSE : NAVHD_ADAPT_REWARD_ALIVE;
    ad->frames++;
    ad->reward_avg_q8 += (r * 256 - ad->reward_avg_q8) >> NAVHD_ADAPT_AVG_SHIFT;
    const unsigned prev = ad->latest ^ 1u;
    if ((ad->cfg.mode & NAVHD_ADAPT_REINFORCE) && r == NAVHD_ADAPT_REWARD_CLOSE &&
        ad->dec[prev].valid && ad->dec[ad->latest].valid) {
        (void)step(ad, model, prev, ad->dec[prev].runner_up, ad->dec[prev].action);
    }
    if (ad->frames >= NAVHD_ADAPT_WARMUP && ad->reward_avg_q8 < ad->cfg.rollback_below_q8) {
        navhd_adapt_rollback(ad, model);
        ad->rolled_back = 1;
        return 1;
    }
    return 0;
}

navhd_status_t navhd_adapt_label(navhd_adapt_t *ad, const navhd_model_t *model, int32_t sec,
                                 uint32_t nanosec, uint8_t action)
{
    if (!ad->active || !(ad->cfg.mode & NAVHD_ADAPT_IMITATION) || action >= model->k)
        return NAVHD_ERR_BAD_VALUE;
    unsigned which = ad->latest;
    if (sec != 0 || nanosec != 0) {
        if (!(ad->dec[which].sec == sec && ad->dec[which].nanosec == nanosec)) which ^= 1u;
        if (!(ad->dec[which].sec == sec && ad->dec[which].nanosec == nanosec))
            return NAVHD_ERR_BAD_VALUE;
    }
    const navhd_adapt_decision_t *d = &ad->dec[which];
    if (!d->valid || d->action == action) return NAVHD_ERR_BAD_VALUE;
    return step(ad, model, which, action, d->action);
}

navhd_status_t navhd_adapt_snapshot(const navhd_model_t *model, const uint8_t *blob,
                                    size_t len, uint8_t *out)
{
    const uint32_t rows = model->k - 1u;
    const size_t c_bytes = (size_t)model->n * rows, k_bytes = rows * 4u;
    if (len < NAVHD_BLOB_HEADER + c_bytes + k_bytes + 4u || ((uintptr_t)out & 3u) != 0)
        return NAVHD_ERR_NO_SPACE;
    const size_t c_off = len - 4u - k_bytes - c_bytes;
    memcpy(out, blob, c_off);
    out[4] = NAVHD_BLOB_FORMAT; /* a format 3 blob's early exit was fitted to the flashed C */
    memcpy(out + c_off, model->c_q, c_bytes);
    memcpy(out + c_off + c_bytes, model->k_q, k_bytes);
    uint32_t crc = navhd_crc32_update(0, out, len - 4u);
    __builtin_memcpy(out + len - 4u, &crc, 4);
    return NAVHD_OK;
}
