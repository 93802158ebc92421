/* The Cortex-M4 inner loops of navhd_infer_dsp (see infer.c for the algorithm and the C model
 * of these two loops that the host tests check against the Python reference). Written by hand
 * because GCC spills in pass 1 and shuffles accumulators in pass 2: this is 15.75 instructions
 * per dimension for the encoder and 4 for the similarity (3 stored rows of C). */
    .syntax unified
    .thumb

/* void navhd_m4_encode(const uint32_t *b_rows, const uint16_t *b_phase, uint32_t *h_pairs,
 *                      const uint32_t args[7]);
 * args: s01, s23, s45, s67, bytes of h_pairs (2 n), offset_shift (16 - shift), shift.
 * For each dimension i: acc = b_phase[i] << offset_shift; acc += B_i . s (4 SMLADs);
 * h = navhd_sin_q14(acc << shift) (model.h: piece = bits 30..26, fraction = bits 25..10,
 * interpolated by SMLAWT, one's complement when bit 31 is set); stored as (h0, h2), (h1, h3)
 * per block. */
    .section .text.navhd_m4_encode,"ax",%progbits  /* one section each: --gc-sections drops unused */
    .global navhd_m4_encode
    .type navhd_m4_encode, %function
    .thumb_func
navhd_m4_encode:
    push    {r4-r11, lr}
    ldm     r3, {r4, r5, r6, r7}
    ldr     r9, [r3, #20]
    ldr     r10, [r3, #24]
    ldr     r3, [r3, #16]
    add     r3, r3, r2
    ldr     r8, =navhd_sin_lerp_q14
    cmp     r2, r3
    beq     2f
1:
    .irp off, 0, 4, 2, 6
    ldrh    r11, [r1], #2
    lsl     r11, r11, r9
    ldrd    r12, lr, [r0], #8
    smlad   r11, r12, r4, r11
    smlad   r11, lr, r5, r11
    ldrd    r12, lr, [r0], #8
    smlad   r11, r12, r6, r11
    smlad   r11, lr, r7, r11
    lsl     r11, r11, r10           /* the phase */
    ubfx    r12, r11, #26, #5       /* piece (NAVHD_SIN_LERP_BITS = 5) */
    ldr     r12, [r8, r12, lsl #2]  /* v | dv << 16 */
    ubfx    lr, r11, #10, #16       /* fraction within the piece */
    smlawt  r12, lr, r12, r12       /* low halfword: v + (frac * dv) >> 16 */
    eor     r12, r12, r11, asr #31  /* one's complement in the second half-turn */
    strh    r12, [r2, #\off]
    .endr
    adds    r2, r2, #8
    cmp     r2, r3
    bne     1b
2:
    pop     {r4-r11, pc}
    .ltorg
    .size navhd_m4_encode, . - navhd_m4_encode

/* One block of 4 dimensions of the similarity: h pairs from r0, 3 words of C from r2 (both
 * post-incremented), acc in r4-r6, r8-r12 and \t scratch. */
    .macro score_block t
    ldrd    r8, r9, [r0], #8
    ldm     r2!, {r10, r11, r12}
    sxtb16  \t, r10
    smlad   r4, \t, r8, r4
    sxtb16  \t, r10, ror #8
    smlad   r4, \t, r9, r4
    sxtb16  \t, r11
    smlad   r5, \t, r8, r5
    sxtb16  \t, r11, ror #8
    smlad   r5, \t, r9, r5
    sxtb16  \t, r12
    smlad   r6, \t, r8, r6
    sxtb16  \t, r12, ror #8
    smlad   r6, \t, r9, r6
    .endm

/* void navhd_m4_score(const uint32_t *h_pairs, const uint32_t *h_fine, const uint32_t *c_blocks,
 *                     int32_t scores[4], const uint32_t *h_end, uint32_t fine_shift,
 *                     const int32_t k_q[3]);
 * acc[a] = sum over blocks of SMLAD(SXTB16(c_a), h02) + SMLAD(SXTB16(c_a ror 8), h13), for the
 * 3 stored rows (12-byte blocks): the coarse blocks up to h_fine, the sums shifted left by
 * fine_shift, then the fine blocks up to h_end; scores[a] = acc[a] - k_q[a], and the 4th
 * action's score is minus the sum of the three (the implied row of C). */
    .section .text.navhd_m4_score,"ax",%progbits  /* one section each: --gc-sections drops unused */
    .global navhd_m4_score
    .type navhd_m4_score, %function
    .thumb_func
navhd_m4_score:
    push    {r3-r11, lr}
    ldrd    lr, r7, [sp, #40]       /* h_end, fine_shift (stack arguments) */
    movs    r4, #0
    movs    r5, #0
    movs    r6, #0
0:
    cmp     r0, r1
    beq     2f
1:
    score_block r3
    cmp     r0, r1
    bne     1b
2:  /* after the coarse part: shift, run on to h_end; after the fine part: shift by 0, stop.
     * Low registers and flag-setting forms from here on: 16-bit encodings (flash). */
    lsls    r4, r7
    lsls    r5, r7
    lsls    r6, r7
    movs    r7, #0
    mov     r1, lr
    mov     lr, r7
    cmp     r1, #0
    bne     0b
    ldr     r0, [sp, #48]           /* k_q */
    ldm     r0, {r0, r1, r2}
    subs    r4, r4, r0
    subs    r5, r5, r1
    subs    r6, r6, r2
    adds    r7, r4, r5
    adds    r7, r7, r6
    negs    r7, r7
    pop     {r3}
    stm     r3, {r4, r5, r6, r7}
    pop     {r4-r11, pc}
    .size navhd_m4_score, . - navhd_m4_score
    .ltorg

/* void navhd_m4_score_part(const uint32_t *h_pairs, const uint32_t *h_end,
 *                          const uint32_t *c_blocks, uint32_t acc[3]);
 * acc[a] += the sums of navhd_m4_score's loop over [h_pairs, h_end), no shift, no K: one stretch
 * of the early-exit path (infer.c, navhd_infer_early), 4 instructions per dimension as there and
 * 6 around. */
    .section .text.navhd_m4_score_part,"ax",%progbits
    .global navhd_m4_score_part
    .type navhd_m4_score_part, %function
    .thumb_func
navhd_m4_score_part:
    push    {r4-r11, lr}
    ldm     r3, {r4, r5, r6}
    cmp     r0, r1
    beq     2f
1:
    score_block r7
    cmp     r0, r1
    bne     1b
2:
    stm     r3, {r4, r5, r6}
    pop     {r4-r11, pc}
    .size navhd_m4_score_part, . - navhd_m4_score_part

/* int32_t navhd_m4_check(const uint32_t acc[3], const int32_t rec[20]);
 * One early-exit checkpoint's test (model.h, format 3; infer.c has its C model): acc_3 =
 * -(acc_0 + acc_1 + acc_2), u = acc - o, L = argmax u (first on ties); returns L when
 * u_L - u_b > T[L][b] for every b (T[L][L] = INT32_MIN), else -1. 31 instructions when the first
 * pair fails, 40 on a stop. */
    .section .text.navhd_m4_check,"ax",%progbits
    .global navhd_m4_check
    .type navhd_m4_check, %function
    .thumb_func
navhd_m4_check:
    push    {r4-r7, lr}
    ldm     r0, {r2, r3, r4}        /* acc_0..2 */
    adds    r5, r2, r3
    adds    r5, r5, r4
    rsbs    r5, r5, #0              /* acc_3 */
    ldm     r1!, {r0, r6, r7, r12}  /* o; r1 -> T */
    subs    r2, r2, r0              /* u_0..3 */
    subs    r3, r3, r6
    subs    r4, r4, r7
    sub     r5, r5, r12
    mov     r6, r2                  /* u_L */
    movs    r7, #0                  /* 16 L: T's row */
    cmp     r3, r6
    itt     gt
    movgt   r6, r3
    movgt   r7, #16
    cmp     r4, r6
    itt     gt
    movgt   r6, r4
    movgt   r7, #32
    cmp     r5, r6
    itt     gt
    movgt   r6, r5
    movgt   r7, #48
    add     r1, r1, r7
    ldm     r1, {r0, r1, r12, lr}   /* T[L][0..3] (lr is on the stack) */
    subs    r2, r6, r2
    cmp     r2, r0
    ble     1f
    subs    r3, r6, r3
    cmp     r3, r1
    ble     1f
    subs    r4, r6, r4
    cmp     r4, r12
    ble     1f
    subs    r5, r6, r5
    cmp     r5, lr
    ble     1f
    lsrs    r0, r7, #4
    pop     {r4-r7, pc}
1:
    mov     r0, #-1
    pop     {r4-r7, pc}
    .size navhd_m4_check, . - navhd_m4_check

/* void navhd_m4_score64(const uint32_t *h_pairs, const uint32_t *h_end, const uint32_t *c_blocks,
 *                       int64_t acc[4]);
 * The same similarity with 64-bit SMLALD accumulators (ReactHD's n = 5000 overflows 32 bits):
 * two sweeps over h of two actions each, so every accumulator stays in registers. */
    .section .text.navhd_m4_score64,"ax",%progbits  /* one section each: --gc-sections drops unused */
    .global navhd_m4_score64
    .type navhd_m4_score64, %function
    .thumb_func
navhd_m4_score64:
    push    {r0-r11, lr}
    sub     sp, sp, #4
    /* sweep 0: actions 0, 1 (words 0, 1 of each 16-byte block); sweep 1: actions 2, 3 */
    movs    r12, #0
    str     r12, [sp]
3:
    ldr     r0, [sp, #4]
    ldr     r1, [sp, #8]
    ldr     r2, [sp, #12]
    ldr     r12, [sp]
    add     r2, r2, r12, lsl #3
    movs    r4, #0
    movs    r5, #0
    movs    r6, #0
    movs    r7, #0
    cmp     r0, r1
    beq     2f
1:
    ldrd    r8, r9, [r0], #8
    ldrd    r10, r11, [r2], #16
    sxtb16  r12, r10
    smlald  r4, r5, r12, r8
    sxtb16  r12, r10, ror #8
    smlald  r4, r5, r12, r9
    sxtb16  r12, r11
    smlald  r6, r7, r12, r8
    sxtb16  r12, r11, ror #8
    smlald  r6, r7, r12, r9
    cmp     r0, r1
    bne     1b
2:
    ldr     r3, [sp, #16]
    ldr     r12, [sp]
    add     r3, r3, r12, lsl #4
    strd    r4, r5, [r3]
    strd    r6, r7, [r3, #8]
    adds    r12, r12, #1
    str     r12, [sp]
    cmp     r12, #2
    bne     3b
    add     sp, sp, #4
    pop     {r0-r11, pc}
    .size navhd_m4_score64, . - navhd_m4_score64
