/* The Cortex-M4 inner loops of navhd_infer_dsp (see infer.c for the algorithm and the C model
 * of these two loops that the host tests check against the Python reference). Written by hand
 * because GCC spills in pass 1 and shuffles accumulators in pass 2: this is 15.75 instructions
 * per dimension for the encoder and 4 for the similarity (3 stored rows of C). */
    .syntax unified
    .thumb

/* void navhd_m4_encode(const uint32_t *b_rows, const uint16_t *b_phase, uint32_t *h_pairs,
 *                      const uint32_t args[7]);
 * args: s01, s23, s45, s67, bytes of h_pairs (2 n), offset_shift (16 - shift), shift.
 * Returns with r2 = h_pairs + those bytes (navhd_m4_infer uses it).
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

/* navhd_m4_sum (local calling convention, only navhd_m4_infer calls it):
 *   r0 h_pairs, r1 h_fine, r2 c_blocks, r3 shift, r12 h_end or 0, r7 acc[3] (the caller's r7)
 * acc[a] += sum over blocks of SMLAD(SXTB16(c_a), h02) + SMLAD(SXTB16(c_a ror 8), h13) for the
 * 3 stored rows (12-byte blocks) over [h_pairs, h_fine); acc <<= shift; then, unless h_end is 0,
 * the same over [h_fine, h_end) with no shift. One routine for a checkpoint's stretch (h_end 0)
 * and for the rest of the sum (coarse blocks, the fine shift, fine blocks). Keeps r4-r11. */
    .section .text.navhd_m4_sum,"ax",%progbits
    .type navhd_m4_sum, %function
    .thumb_func
navhd_m4_sum:
    push    {r4-r11, lr}
    mov     lr, r12
    ldm     r7, {r4, r5, r6}
    mov     r7, r3
0:
    cmp     r0, r1
    beq     2f
1:
    score_block r3
    cmp     r0, r1
    bne     1b
2:  /* low registers and flag-setting forms: 16-bit encodings (flash) */
    lsls    r4, r7
    lsls    r5, r7
    lsls    r6, r7
    cmp     lr, #0
    beq     3f
    mov     r1, lr                  /* the second sweep, to h_end, then no shift */
    movs    r7, #0
    mov     lr, r7
    b       0b
3:
    ldr     r7, [sp, #12]           /* acc (r7 as pushed) */
    stm     r7, {r4, r5, r6}
    pop     {r4-r11, pc}
    .size navhd_m4_sum, . - navhd_m4_sum

/* navhd_model_t offsets the driver reads (infer.c checks them with _Static_assert) */
    .equ    M_N, 4
    .equ    M_FINE, 8
    .equ    M_FINE_SHIFT, 11
    .equ    M_B_Q, 24
    .equ    M_B_PHASE, 28
    .equ    M_C_Q, 32
    .equ    M_K_Q, 36
    .equ    M_EE_DIMS, 40
    .equ    M_EE_TABLE, 44

/* uint64_t navhd_m4_infer(const navhd_model_t *m, uint32_t args[7], uint32_t *h_pairs,
 *                         int32_t scores[4]);
 * The SMLAD path of navhd_infer (infer.c has its C model and the algorithm): m shape-checked
 * (d = 8, k = 4, n <= NAVHD_DSP_MAX_N); args as navhd_m4_encode's, except that args[4] holds the
 * checkpoints to test on entry (0: the full path) and is then overwritten; h_pairs n/2 words,
 * at least 8 when checkpoints are tested (the test's scratch).
 * Stretch by stretch [done, end): encode into h_pairs from its start, sum into scores[0..2] (the
 * sums, wrapping), test the checkpoint (navhd_m4_check); after the last one the rest in one
 * stretch (the fine part's shift inside). scores = (sums << sc) - K, scores[3] minus the others
 * (sc = fine_shift at a stop before fine_start, else 0). Returns the action (a stop's leader, or
 * the argmax, first on ties) in r0 and the dimensions summed in r1.
 * r4 m, r5 args, r6 the checkpoint's table, r7 scores, r8 done, r9 checkpoint, r10 checkpoints,
 * r11 h_pairs */
    .section .text.navhd_m4_infer,"ax",%progbits
    .global navhd_m4_infer
    .type navhd_m4_infer, %function
    .thumb_func
navhd_m4_infer:
    push    {r3-r11, lr}             /* r3: sp stays 8-aligned */
    mov     r4, r0
    mov     r5, r1
    mov     r11, r2
    mov     r7, r3
    ldr     r10, [r5, #16]
    movs    r0, #0
    movs    r1, #0
    movs    r2, #0
    stm     r7, {r0, r1, r2}
    mov     r8, r0
    mov     r9, r0
    ldr     r6, [r4, #M_EE_TABLE]
1:  /* end = ee_dims[checkpoint], or n after the last */
    ldrh    r0, [r4, #M_N]
    cmp     r9, r10
    itt     lo
    ldrlo   r1, [r4, #M_EE_DIMS]
    ldrhlo  r0, [r1, r9, lsl #1]
    subs    r0, r0, r8
    lsls    r0, r0, #1              /* bytes of h for the stretch (2 a dimension) */
    str     r0, [r5, #16]
    ldr     r0, [r4, #M_B_Q]
    add     r0, r0, r8, lsl #4
    ldr     r1, [r4, #M_B_PHASE]
    add     r1, r1, r8, lsl #1
    mov     r2, r11
    mov     r3, r5
    bl      navhd_m4_encode         /* returns r2 = h_end (h + 2 len bytes) */
    /* h_fine = h + 2 min(f, len) bytes with f = fine_start - done (>= 0: checkpoints lie in the
     * coarse part or at its end); shifted there if it is fine_start and f > 0 (a prefix that
     * reached fine_start was shifted at its checkpoint) */
    ldrh    r1, [r4, #M_FINE]
    subs    r1, r1, r8
    lsls    r1, r1, #1              /* 2 f */
    mov     r3, #0
    add     r1, r1, r11             /* h + 2 f (the flags stay) */
    beq     2f
    cmp     r1, r2
    ite     ls
    ldrbls  r3, [r4, #M_FINE_SHIFT]
    movhi   r1, r2                  /* h_fine */
2:
    cmp     r9, r10                 /* a checkpoint's stretch: one sweep; the rest: two */
    ite     lo
    movlo   r12, #0
    movhs   r12, r2
    ldr     r2, [r4, #M_C_Q]
    add     r2, r2, r8
    add     r2, r2, r8, lsl #1      /* C of the stretch: 3 bytes a dimension */
    mov     r0, r11
    bl      navhd_m4_sum
    ldr     r0, [r5, #16]
    add     r8, r8, r0, lsr #1      /* done = end */
    cmp     r9, r10
    bhs     4f
    bl      navhd_m4_check          /* h (r11) its scratch */
    add     r9, r9, #1
    add     r6, r6, #60             /* o_1..o_3, T[4][3] (add.w: keeps the flags) */
    bmi     1b                      /* no stop (the flags as the test's r0) */
    /* a stop: the partial scores, in fine units (sc = fine_shift) while done < fine_start */
    ldrh    r1, [r4, #M_FINE]
    ldrb    r2, [r4, #M_FINE_SHIFT]
    cmp     r8, r1
    it      hs
    movhs   r2, #0
    b       5f
4:
    movs    r2, #0
    mov     r0, #-1                 /* the argmax below */
5:
    ldr     r3, [r4, #M_K_Q]
    ldm     r7, {r4, r5, r6}
    lsls    r4, r2
    lsls    r5, r2
    lsls    r6, r2
    ldm     r3, {r1, r2, r3}
    subs    r4, r4, r1
    subs    r5, r5, r2
    subs    r6, r6, r3
    adds    r3, r4, r5
    adds    r3, r3, r6
    rsb     r9, r3, #0              /* the implied row's score */
    stm     r7, {r4, r5, r6, r9}
    cmp     r0, #0
    bge     6f
    movs    r0, #0                  /* argmax, first on ties */
    mov     r1, r4
    cmp     r5, r1
    itt     gt
    movgt   r1, r5
    movgt   r0, #1
    cmp     r6, r1
    itt     gt
    movgt   r1, r6
    movgt   r0, #2
    cmp     r9, r1
    it      gt
    movgt   r0, #3
6:
    mov     r1, r8
    pop     {r3-r11, pc}
    .size navhd_m4_infer, . - navhd_m4_infer

/* navhd_m4_check (local calling convention, only navhd_m4_infer calls it):
 *   r7 acc[3], r6 the checkpoint's record (o_1..o_3 (o_0 = 0), then T[4][3]: row L holds
 *   T[L][L + 1], T[L][L + 2], T[L][L + 3], indices mod 4), r11 scratch of 8 words (h_pairs)
 * One early-exit checkpoint's test (model.h, format 3; infer.c has its C model): acc_3 =
 * -(acc_0 + acc_1 + acc_2), u = acc - o, L = argmax u (first on ties); returns L when
 * u_L - u_b > T[L][b] for every other b, else a negative r0; the flags as r0 (N set: no stop).
 * u is written twice into the scratch, so u_{L+1}, u_{L+2}, u_{L+3} are one load. Keeps r4-r11.
 * 38 instructions when the first pair fails, 44 on a stop (its call 3 fewer than before). */
    .section .text.navhd_m4_check,"ax",%progbits
    .type navhd_m4_check, %function
    .thumb_func
navhd_m4_check:
    push    {r4-r7, lr}
    ldm     r7!, {r0, r1, r2}       /* acc_0..2 */
    adds    r3, r0, r1
    adds    r3, r3, r2
    rsbs    r3, r3, #0              /* acc_3 */
    ldm     r6!, {r4, r5}           /* o_1, o_2 */
    subs    r1, r1, r4
    subs    r2, r2, r5
    ldm     r6!, {r4}               /* o_3; r6 -> T */
    subs    r3, r3, r4              /* u_0..3 (u_0 = acc_0) */
    mov     r7, r11
    stm     r7!, {r0, r1, r2, r3}
    stm     r7!, {r0, r1, r2, r3}
    subs    r7, r7, #28             /* u_1 of the first copy */
    mov     r4, r0                  /* u_L */
    movs    r5, #0                  /* 4 L */
    cmp     r1, r4
    itt     gt
    movgt   r4, r1
    movgt   r5, #4
    cmp     r2, r4
    itt     gt
    movgt   r4, r2
    movgt   r5, #8
    cmp     r3, r4
    itt     gt
    movgt   r4, r3
    movgt   r5, #12
    add     r7, r7, r5
    ldm     r7!, {r0, r1, r2}       /* u_{L+1}, u_{L+2}, u_{L+3} */
    add     r6, r6, r5
    add     r6, r6, r5, lsl #1      /* T's row L, 12 L bytes on */
    ldm     r6, {r3, r6, r7}
    subs    r0, r4, r0
    cmp     r0, r3
    ble     1f
    subs    r1, r4, r1
    cmp     r1, r6
    ble     1f
    subs    r2, r4, r2
    cmp     r2, r7
    ble     1f
    lsrs    r0, r5, #2              /* L; N clear */
    pop     {r4-r7, pc}
1:
    mvns    r0, r5                  /* -(4 L + 1); N set */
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
