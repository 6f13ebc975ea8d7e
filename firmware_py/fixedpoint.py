"""Fixed-point arithmetic of the firmware, bit-exact with CMSIS-DSP.

Integers only. Every Q15 and Q31 function here is the scalar kernel of the
CMSIS-DSP function of the same name (``add_q15`` is one element of
``arm_add_q15``), written from the portable C path of CMSIS-DSP 1.x, which is
also what the Cortex-M4 and M7 DSP-extension path computes. The reference the
tests hold it to is the ``cmsisdsp`` package (release 1 point 10).

Conventions:

* Arguments are assumed to be in range for their C type (a Q15 argument is an
  int in [-32768, 32767]); nothing is checked, as in C.
* ``>>`` on a Python int is an arithmetic shift (floor), which is what
  ``>>`` on a negative ``int32_t`` does with GCC, Clang and armcc on ARM.
* Where CMSIS would invoke undefined behaviour (shift counts >= the type
  width), the valid range of each argument is written in its docstring.
"""

from typing import Final

# --- ranges -------------------------------------------------------------------

Q15_MIN: Final = -0x8000
Q15_MAX: Final = 0x7FFF
Q31_MIN: Final = -0x80000000
Q31_MAX: Final = 0x7FFFFFFF
Q63_MIN: Final = -0x8000000000000000
Q63_MAX: Final = 0x7FFFFFFFFFFFFFFF

INT16_MIN: Final = Q15_MIN
INT16_MAX: Final = Q15_MAX
INT32_MIN: Final = Q31_MIN
INT32_MAX: Final = Q31_MAX
INT64_MIN: Final = Q63_MIN
INT64_MAX: Final = Q63_MAX
UINT16_MIN: Final = 0
UINT16_MAX: Final = 0xFFFF
UINT32_MIN: Final = 0
UINT32_MAX: Final = 0xFFFFFFFF

_Q30_MAX: Final = 0x3FFFFFFF  # __SSAT(x, 31) upper bound, used by arm_mult_q31


# --- saturation ---------------------------------------------------------------


def ssat(x: int, bits: int) -> int:
    """ARM ``__SSAT(x, bits)``: clamp to [-2**(bits-1), 2**(bits-1) - 1], bits >= 1."""
    hi = (1 << (bits - 1)) - 1
    if x > hi:
        return hi
    lo = -1 - hi
    if x < lo:
        return lo
    return x


def usat(x: int, bits: int) -> int:
    """ARM ``__USAT(x, bits)``: clamp a signed value to [0, 2**bits - 1], bits >= 0."""
    if x < 0:
        return 0
    hi = (1 << bits) - 1
    if x > hi:
        return hi
    return x


def sat_q15(x: int) -> int:
    """Clamp to Q15 / int16 (``__SSAT(x, 16)``)."""
    if x > Q15_MAX:
        return Q15_MAX
    if x < Q15_MIN:
        return Q15_MIN
    return x


def sat_q31(x: int) -> int:
    """Clamp to Q31 / int32 (``clip_q63_to_q31``)."""
    if x > Q31_MAX:
        return Q31_MAX
    if x < Q31_MIN:
        return Q31_MIN
    return x


# --- two's complement wrap-around ---------------------------------------------


def wrap_i16(x: int) -> int:
    """Reduce to ``int16_t`` as a C cast does (two's complement, modulo 2**16)."""
    return ((x + 0x8000) & 0xFFFF) - 0x8000


def wrap_i32(x: int) -> int:
    """Reduce to ``int32_t`` as C arithmetic on ARM does (modulo 2**32)."""
    return ((x + 0x80000000) & 0xFFFFFFFF) - 0x80000000


def wrap_i64(x: int) -> int:
    """Reduce to ``int64_t`` (modulo 2**64), e.g. a q63 accumulator."""
    return ((x + 0x8000000000000000) & 0xFFFFFFFFFFFFFFFF) - 0x8000000000000000


def wrap_u16(x: int) -> int:
    """Reduce to ``uint16_t`` (modulo 2**16)."""
    return x & 0xFFFF


def wrap_u32(x: int) -> int:
    """Reduce to ``uint32_t`` (modulo 2**32), e.g. a tick counter."""
    return x & 0xFFFFFFFF


# --- C division and shifts ----------------------------------------------------


def div_trunc(a: int, b: int) -> int:
    """C ``a / b`` on integers: quotient truncated toward zero.

    Exact (no width): ``div_trunc(INT32_MIN, -1)`` is 2**31; wrap with
    ``wrap_i32`` to get what SDIV returns. ``b == 0`` raises ZeroDivisionError
    (C leaves it undefined; SDIV returns 0 unless DIV_0_TRP is set).
    """
    q = abs(a) // abs(b)
    return -q if (a < 0) != (b < 0) else q


def rem_trunc(a: int, b: int) -> int:
    """C ``a % b``: remainder with the sign of ``a``, so a == b*div_trunc(a, b) + rem."""
    r = abs(a) % abs(b)
    return -r if a < 0 else r


def shift_right_round(x: int, n: int) -> int:
    """``(x + (1 << (n-1))) >> n``: arithmetic shift rounding half up; n == 0 returns x.

    Ties go toward +inf (rounding -3 >> 1 gives -1, not -2). Exact, no intermediate overflow.
    """
    if n == 0:
        return x
    return (x + (1 << (n - 1))) >> n


def shift_left_sat(x: int, n: int, bits: int) -> int:
    """``x << n`` saturated to a signed ``bits``-wide result (n >= 0)."""
    return ssat(x << n, bits)


# --- Q15 ----------------------------------------------------------------------


def add_q15(a: int, b: int) -> int:
    """``arm_add_q15``: a + b, saturated (``__QADD16``)."""
    s = a + b
    if s > Q15_MAX:
        return Q15_MAX
    if s < Q15_MIN:
        return Q15_MIN
    return s


def sub_q15(a: int, b: int) -> int:
    """``arm_sub_q15``: a - b, saturated (``__QSUB16``)."""
    s = a - b
    if s > Q15_MAX:
        return Q15_MAX
    if s < Q15_MIN:
        return Q15_MIN
    return s


def mult_q15(a: int, b: int) -> int:
    """``arm_mult_q15``: ``__SSAT((a*b) >> 15, 16)``.

    No rounding: the shift floors (toward -inf). Only (-1) * (-1) in Q15 saturates.
    """
    p = (a * b) >> 15
    if p > Q15_MAX:
        return Q15_MAX
    return p


def scale_q15(x: int, scale_fract: int, shift: int) -> int:
    """``arm_scale_q15``: ``__SSAT((x*scale_fract) >> (15 - shift), 16)``, floor shift.

    Valid shift: -16 <= shift <= 15 (so 0 <= 15 - shift <= 31). shift > 15 is a
    negative C shift (undefined; raises ValueError here).
    """
    p = (x * scale_fract) >> (15 - shift)
    if p > Q15_MAX:
        return Q15_MAX
    if p < Q15_MIN:
        return Q15_MIN
    return p


def negate_q15(x: int) -> int:
    """``arm_negate_q15``: -x, with -32768 mapped to 32767."""
    if x == Q15_MIN:
        return Q15_MAX
    return -x


def abs_q15(x: int) -> int:
    """``arm_abs_q15``: |x|, with -32768 mapped to 32767."""
    if x >= 0:
        return x
    if x == Q15_MIN:
        return Q15_MAX
    return -x


def shift_q15(x: int, shift_bits: int) -> int:
    """``arm_shift_q15``: left if shift_bits >= 0, arithmetic right (floor) if negative.

    Left: ``__SSAT((q31_t)x << shift_bits, 16)``. The shift is done in int32 and
    wraps before the saturation, so for shift_bits >= 17 large inputs come out
    wrong in C, and here too (e.g. shift_q15(32767, 17) == -32768). Valid
    shift_bits: -31..31.
    """
    if shift_bits >= 0:
        v = x << shift_bits
        if shift_bits > 16:
            v = ((v + 0x80000000) & 0xFFFFFFFF) - 0x80000000
        if v > Q15_MAX:
            return Q15_MAX
        if v < Q15_MIN:
            return Q15_MIN
        return v
    return x >> -shift_bits


def offset_q15(x: int, offset: int) -> int:
    """``arm_offset_q15``: x + offset, saturated."""
    s = x + offset
    if s > Q15_MAX:
        return Q15_MAX
    if s < Q15_MIN:
        return Q15_MIN
    return s


def clip_q15(x: int, low: int, high: int) -> int:
    """``arm_clip_q15``: high if x > high, else low if x < low, else x (high tested first)."""
    if x > high:
        return high
    if x < low:
        return low
    return x


def dot_prod_q15(a: list[int], b: list[int]) -> int:
    """``arm_dot_prod_q15``: sum of a[i]*b[i], exact, in a q63 (34.30) accumulator.

    No shift and no saturation; the int64 accumulator wraps (after 2**33 terms).
    """
    acc = 0
    for x, y in zip(a, b, strict=True):
        acc += x * y
    return wrap_i64(acc)


# --- Q31 ----------------------------------------------------------------------


def add_q31(a: int, b: int) -> int:
    """``arm_add_q31``: a + b, saturated (``__QADD``)."""
    s = a + b
    if s > Q31_MAX:
        return Q31_MAX
    if s < Q31_MIN:
        return Q31_MIN
    return s


def sub_q31(a: int, b: int) -> int:
    """``arm_sub_q31``: a - b, saturated (``__QSUB``)."""
    s = a - b
    if s > Q31_MAX:
        return Q31_MAX
    if s < Q31_MIN:
        return Q31_MIN
    return s


def mult_q31(a: int, b: int) -> int:
    """``arm_mult_q31``: ``__SSAT(((q63_t)a*b) >> 32, 31) << 1``.

    The LSB is always 0 (the result is floor(a*b * 2**-32) * 2), and
    (-1) * (-1) in Q31 gives 0x7FFFFFFE, not 0x7FFFFFFF.
    """
    p = (a * b) >> 32
    if p > _Q30_MAX:  # only a == b == -2**31 reaches 2**30
        p = _Q30_MAX
    return p << 1


def scale_q31(x: int, scale_fract: int, shift: int) -> int:
    """``arm_scale_q31``: ``t = (x*scale_fract) >> 32``, then shift t by (shift + 1).

    shift + 1 >= 0: ``t << (shift+1)`` saturated to Q31 (so results are even for
    shift >= 0 unless they saturate); shift + 1 < 0: ``t >> -(shift+1)`` (floor).
    Valid shift: -32..30.
    """
    t = (x * scale_fract) >> 32
    k = shift + 1
    if k < 0:
        return t >> -k
    v = t << k
    if v > Q31_MAX:
        return Q31_MAX
    if v < Q31_MIN:
        return Q31_MIN
    return v


def negate_q31(x: int) -> int:
    """``arm_negate_q31``: -x, with -2**31 mapped to 2**31 - 1 (``__QSUB(0, x)``)."""
    if x == Q31_MIN:
        return Q31_MAX
    return -x


def abs_q31(x: int) -> int:
    """``arm_abs_q31``: |x|, with -2**31 mapped to 2**31 - 1."""
    if x >= 0:
        return x
    if x == Q31_MIN:
        return Q31_MAX
    return -x


def shift_q31(x: int, shift_bits: int) -> int:
    """``arm_shift_q31``: left with exact saturation if shift_bits >= 0, else floor right.

    Valid shift_bits: -31..31.
    """
    if shift_bits >= 0:
        v = x << shift_bits
        if v > Q31_MAX:
            return Q31_MAX
        if v < Q31_MIN:
            return Q31_MIN
        return v
    return x >> -shift_bits


def offset_q31(x: int, offset: int) -> int:
    """``arm_offset_q31``: x + offset, saturated."""
    s = x + offset
    if s > Q31_MAX:
        return Q31_MAX
    if s < Q31_MIN:
        return Q31_MIN
    return s


def clip_q31(x: int, low: int, high: int) -> int:
    """``arm_clip_q31``: high if x > high, else low if x < low, else x (high tested first)."""
    if x > high:
        return high
    if x < low:
        return low
    return x


def dot_prod_q31(a: list[int], b: list[int]) -> int:
    """``arm_dot_prod_q31``: sum of (a[i]*b[i]) >> 14 in a q63 (16.48) accumulator.

    Each product is floored to Q2.48 before it is added; the sum wraps in int64.
    """
    acc = 0
    for x, y in zip(a, b, strict=True):
        acc += (x * y) >> 14
    return wrap_i64(acc)


# --- mixed-format products of the firmware's own loops ------------------------


def mul_shift_round_sat16(a: int, b: int, shift: int) -> int:
    """int16 x (int16 or uint16) product, rounded right shift, saturated to int16.

    Returns ``__SSAT((a*b + (1 << (shift-1))) >> shift, 16)`` (ties toward +inf;
    shift == 0: no rounding), e.g. a P term ``v = (k_q12 * e) >> 12`` with
    shift=12. 0 <= shift <= 31. The C code needs an int32 product only for
    shift <= 15; beyond that the rounding add needs int64.
    """
    p = a * b
    if shift:
        p = (p + (1 << (shift - 1))) >> shift
    if p > INT16_MAX:
        return INT16_MAX
    if p < INT16_MIN:
        return INT16_MIN
    return p


def mul_shift_round_sat32(a: int, b: int, shift: int) -> int:
    """int32 x int32 product (int64), rounded right shift, saturated to int32.

    Returns ``clip_q63_to_q31((a*b + (1 << (shift-1))) >> shift)`` (ties toward
    +inf; shift == 0: no rounding). 0 <= shift <= 62 keeps the int64 sum exact.
    """
    p = a * b
    if shift:
        p = (p + (1 << (shift - 1))) >> shift
    if p > INT32_MAX:
        return INT32_MAX
    if p < INT32_MIN:
        return INT32_MIN
    return p
