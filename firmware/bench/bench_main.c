/* Bench image: one model's inference, linked exactly like the firmware (same startup, linker
 * script, flags). bench/bench_firmware.py runs bench_infer_once under unicorn and counts every
 * instruction; `main` makes the image complete and runnable on a board. */
#include <stdint.h>

#if NAVHD_BENCH_NAVHD
#include "navhd/model.h"
#include "navhd_model_blob.h"
static navhd_model_t model;
#if NAVHD_BENCH_ADAPT
#include "navhd/adapt.h"
__attribute__((used)) navhd_adapt_t bench_ad; /* its size is the learner's RAM */
/* where the harness reads the adapted C (set by bench_setup), and the update's arguments it
 * writes (`used`: as the harness variables below) */
__attribute__((used)) int8_t *bench_c;
__attribute__((used)) uint8_t bench_up = 1, bench_down = 0, bench_rate = 16, bench_max_step = 2;
#endif
#else
#include "bench_models.h"
#include "navhd/baselines.h"
#endif

/* The harness writes the input and reads the result through these symbols. `used`: in the LTO
 * build GCC would otherwise fold the input's reads into its initial values (nothing in the
 * program writes it) and drop the results (nothing reads them). */
#define BENCH_IO __attribute__((used))
BENCH_IO int16_t bench_input[16] = {1200, 30000, 32767, 500, 8000, 16000, 24000, 4000};
BENCH_IO int32_t bench_scores[8];
BENCH_IO uint8_t bench_action;
BENCH_IO int32_t bench_status;

__attribute__((noinline, used)) void bench_setup(void)
{
#if NAVHD_BENCH_NAVHD
    bench_status = navhd_model_parse(&model, navhd_model_blob, sizeof navhd_model_blob);
#if NAVHD_BENCH_ADAPT
    const navhd_adapt_config_t cfg = {NAVHD_ADAPT_IMITATION, 16, 2, 160, -20 * 256};
    if (bench_status == NAVHD_OK) bench_status = navhd_adapt_start(&bench_ad, &model, &cfg);
    bench_c = bench_ad.c_q;
#endif
#endif
}

__attribute__((noinline, used)) void bench_infer_once(void)
{
#if NAVHD_BENCH_ADAPT
    bench_status = navhd_infer_keep(&model, bench_input, bench_scores, &bench_action,
                                    bench_ad.h[0]);
#elif NAVHD_BENCH_NAVHD
    bench_status = navhd_infer(&model, bench_input, 8, bench_scores, 4, &bench_action);
#elif NAVHD_BENCH_DNN
    bench_status = navhd_dnn_infer(&bench_dnn, bench_input, 8, bench_scores, 4, &bench_action);
#elif NAVHD_BENCH_REACTHD
    bench_status = navhd_reacthd_infer(&bench_reacthd, bench_input, 8, bench_scores, 4,
                                       &bench_action);
#endif
}

#if NAVHD_BENCH_ADAPT
/* One update on the h of the last bench_infer_once. */
__attribute__((noinline, used)) void bench_adapt_once(void)
{
    bench_status = navhd_adapt_update(&model, bench_ad.c_q, bench_ad.k_q, bench_ad.l1,
                                      bench_ad.h[0], bench_up, bench_down, bench_rate,
                                      bench_max_step);
}
#endif

int main(void)
{
    bench_setup();
    for (;;) {
        bench_infer_once();
#if NAVHD_BENCH_ADAPT
        bench_adapt_once();
#endif
    }
}
