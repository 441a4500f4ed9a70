/* bx_case_calib.c — calibration of the instruction counter (tools/qemu-insn-count).
 *
 * Two hand-written Thumb-2 routines in the counted range whose executed-instruction counts are
 * known exactly from the architecture:
 *   calib_it(x)   8 instructions for every x: cmp, ite, moveq, movne, it, addgt, mov, bx. For
 *                 any x at least one instruction of the IT blocks fails its condition (x = 0:
 *                 movne and addgt; x > 0: moveq; x < 0: moveq and addgt), so a counter that
 *                 skips failed IT-block instructions (as some emulators' hooks do) reports 6 or 7.
 *   calib_loop(n) 2n + 2 instructions for n >= 1 (mov, then subs/bne per iteration, bx).
 * One step runs both, so the expected count of a step is 10 + 2n. `make insn-count-check`
 * requires every measured step to match exactly. Natively (for the bit-exactness comparison of
 * the results) the same functions are plain C.
 *
 * params: none
 * in (2):  x, n (1 .. 1000)
 * out (2): calib_it(x), calib_loop(n)
 */
#include "bx_case.h"

int32_t calib_it(int32_t x);
int32_t calib_loop(int32_t n);

#if defined(__arm__) && defined(__thumb2__)
__asm__(".syntax unified\n"
        ".thumb\n"
        ".section .text.counted.calib,\"ax\",%progbits\n"
        ".global calib_it\n"
        ".type calib_it, %function\n"
        ".thumb_func\n"
        "calib_it:\n"
        "    cmp   r0, #0\n"
        "    ite   eq\n"
        "    moveq r1, #1\n"
        "    movne r1, #2\n"
        "    it    gt\n"
        "    addgt r1, r1, #5\n"
        "    mov   r0, r1\n"
        "    bx    lr\n"
        ".size calib_it, . - calib_it\n"
        ".global calib_loop\n"
        ".type calib_loop, %function\n"
        ".thumb_func\n"
        "calib_loop:\n"
        "    mov   r1, r0\n"
        "1:  subs  r1, r1, #1\n"
        "    bne   1b\n"
        "    bx    lr\n"
        ".size calib_loop, . - calib_loop\n"
        ".text\n");
#else
int32_t calib_it(int32_t x)
{
    int32_t r = (x == 0) ? 1 : 2;
    return (x > 0) ? r + 5 : r;
}

int32_t calib_loop(int32_t n)
{
    return n;
}
#endif

static tau_err_t calib_init(void *state, const int32_t *p, uint32_t *state_bytes)
{
    (void)state;
    (void)p;
    *state_bytes = 0;
    return TAU_OK;
}

static void calib_step(void *state, const int32_t *in, int32_t *out)
{
    (void)state;
    out[0] = calib_it(in[0]);
    out[1] = calib_loop(in[1] < 1 ? 1 : in[1]);
}

const bx_case_t bx_case_calib = {"calib", 0, 2, 2, calib_init, calib_step};
