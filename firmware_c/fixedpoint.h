/* The integer kernels the tick uses (firmware_py/fixedpoint.py), exact on any C99 target. */
#ifndef AECOM_FW_FIXEDPOINT_H
#define AECOM_FW_FIXEDPOINT_H

#include <stdint.h>

/* __SSAT(x, 16) */
static inline int32_t fw_sat_q15(int64_t x)
{
    return x > 32767 ? 32767 : (x < -32768 ? -32768 : (int32_t)x);
}

/* Arithmetic shift right of a signed value (floor, as Python's >>), portable: C99 leaves >> of
 * a negative value implementation-defined, so the shift is done on the magnitude. */
static inline int64_t fw_asr64(int64_t x, unsigned n)
{
    return x >= 0 ? (int64_t)((uint64_t)x >> n) : -(int64_t)((uint64_t)(-(x + 1)) >> n) - 1;
}

/* mul_shift_round_sat16: __SSAT((a*b + (1 << (shift-1))) >> shift, 16), 1 <= shift <= 31. */
static inline int32_t fw_mul_shift_round_sat16(int64_t a, int64_t b, unsigned shift)
{
    return fw_sat_q15(fw_asr64(a * b + ((int64_t)1 << (shift - 1)), shift));
}

/* wrap_i32(a - b) of two int32 values */
static inline int32_t fw_wrap_sub_i32(int32_t a, int32_t b)
{
    uint32_t d = (uint32_t)a - (uint32_t)b;
    return d >= 0x80000000u ? -(int32_t)(0xFFFFFFFFu - d) - 1 : (int32_t)d;
}

/* a saturating uint32 add (firmware_py's counters are unbounded ints) */
static inline uint32_t fw_add_sat_u32(uint32_t a, uint32_t b)
{
    return a > 0xFFFFFFFFu - b ? 0xFFFFFFFFu : a + b;
}

#endif
