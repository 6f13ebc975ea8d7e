"""firmware_py.fixedpoint against CMSIS-DSP (the cmsisdsp package) and C semantics.

Every Q15/Q31 op is compared bit for bit with the cmsisdsp kernel of the same
name, on an exhaustive grid of edge values and on hypothesis-drawn vectors.
The C helpers (wrap, ssat, div_trunc, rounding shifts) are compared with
references built independently from ctypes, numpy fixed-width arithmetic and
exact rationals.
"""

import ast
import ctypes
import inspect
import itertools
import math
from collections.abc import Callable
from fractions import Fraction

import cmsisdsp as dsp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import firmware_py.fixedpoint as fp
from tests import safe_ast

FAST = settings(max_examples=120, deadline=None)

Q15_EDGES = [-32768, -32767, -16384, -2, -1, 0, 1, 2, 16384, 32766, 32767]
Q31_EDGES = [
    -(2**31),
    -(2**31) + 1,
    -(2**30),
    -3,
    -2,
    -1,
    0,
    1,
    2,
    3,
    2**30,
    2**31 - 2,
    2**31 - 1,
]

q15 = st.integers(-(2**15), 2**15 - 1)
q31 = st.integers(-(2**31), 2**31 - 1)
q15_pairs = st.lists(st.tuples(q15, q15), min_size=1, max_size=32)
q31_pairs = st.lists(st.tuples(q31, q31), min_size=1, max_size=32)
q15_vec = st.lists(q15, min_size=1, max_size=32)
q31_vec = st.lists(q31, min_size=1, max_size=32)


def _i16(xs: list[int]) -> np.ndarray:
    return np.array(xs, dtype=np.int16)


def _i32(xs: list[int]) -> np.ndarray:
    return np.array(xs, dtype=np.int32)


def _edge_pairs(edges: list[int]) -> tuple[list[int], list[int]]:
    pairs = list(itertools.product(edges, repeat=2))
    return [a for a, _ in pairs], [b for _, b in pairs]


def _as_list(result: object) -> list[int]:
    assert isinstance(result, np.ndarray)
    return [int(v) for v in result.tolist()]


# --- the firmware rules -------------------------------------------------------


def test_module_is_integer_only_and_stdlib_typing_only() -> None:
    tree = safe_ast.parse(inspect.getsource(fp))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant):
            assert not isinstance(node.value, float | complex), ast.dump(node)
        if isinstance(node, ast.BinOp | ast.AugAssign):
            assert not isinstance(node.op, ast.Div), ast.unparse(node)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            assert node.func.id != "float"
        if isinstance(node, ast.Import):
            pytest.fail(f"import of {[a.name for a in node.names]}")
        if isinstance(node, ast.ImportFrom):
            assert node.module == "typing"


# --- binary Q15 ops -----------------------------------------------------------

Q15_BINARY: list[tuple[Callable[[int, int], int], Callable[..., object]]] = [
    (fp.add_q15, dsp.arm_add_q15),
    (fp.sub_q15, dsp.arm_sub_q15),
    (fp.mult_q15, dsp.arm_mult_q15),
]
Q31_BINARY: list[tuple[Callable[[int, int], int], Callable[..., object]]] = [
    (fp.add_q31, dsp.arm_add_q31),
    (fp.sub_q31, dsp.arm_sub_q31),
    (fp.mult_q31, dsp.arm_mult_q31),
]


def _ids(ops: list[tuple[Callable[[int, int], int], Callable[..., object]]]) -> list[str]:
    return [ours.__name__ for ours, _ in ops]


@pytest.mark.parametrize(("ours", "ref"), Q15_BINARY, ids=_ids(Q15_BINARY))
def test_q15_binary_edges(ours: Callable[[int, int], int], ref: Callable[..., object]) -> None:
    a, b = _edge_pairs(Q15_EDGES)
    assert [ours(x, y) for x, y in zip(a, b, strict=True)] == _as_list(ref(_i16(a), _i16(b)))


@pytest.mark.parametrize(("ours", "ref"), Q15_BINARY, ids=_ids(Q15_BINARY))
@FAST
@given(pairs=q15_pairs)
def test_q15_binary_random(
    ours: Callable[[int, int], int], ref: Callable[..., object], pairs: list[tuple[int, int]]
) -> None:
    a = [x for x, _ in pairs]
    b = [y for _, y in pairs]
    assert [ours(x, y) for x, y in pairs] == _as_list(ref(_i16(a), _i16(b)))


@pytest.mark.parametrize(("ours", "ref"), Q31_BINARY, ids=_ids(Q31_BINARY))
def test_q31_binary_edges(ours: Callable[[int, int], int], ref: Callable[..., object]) -> None:
    a, b = _edge_pairs(Q31_EDGES)
    assert [ours(x, y) for x, y in zip(a, b, strict=True)] == _as_list(ref(_i32(a), _i32(b)))


@pytest.mark.parametrize(("ours", "ref"), Q31_BINARY, ids=_ids(Q31_BINARY))
@FAST
@given(pairs=q31_pairs)
def test_q31_binary_random(
    ours: Callable[[int, int], int], ref: Callable[..., object], pairs: list[tuple[int, int]]
) -> None:
    a = [x for x, _ in pairs]
    b = [y for _, y in pairs]
    assert [ours(x, y) for x, y in pairs] == _as_list(ref(_i32(a), _i32(b)))


def test_saturation_corner_values() -> None:
    """The documented corners, spelled out (these are what surprised)."""
    assert fp.add_q15(32767, 1) == 32767
    assert fp.sub_q15(-32768, 1) == -32768
    assert fp.mult_q15(-32768, -32768) == 32767
    assert fp.mult_q15(32767, 32767) == 32766
    assert fp.mult_q15(-1, 1) == -1  # floor, not round and not truncation toward 0
    assert fp.mult_q31(-(2**31), -(2**31)) == 2**31 - 2  # SSAT to 31 bits, then << 1
    assert fp.mult_q31(3, -1) == -2  # floor(-3 / 2**32) * 2
    assert fp.scale_q31(-(2**31), -(2**31), 0) == 2**31 - 1  # scale does reach MAX
    assert fp.negate_q15(-32768) == 32767
    assert fp.abs_q31(-(2**31)) == 2**31 - 1
    assert fp.shift_q15(32767, 17) == -32768  # int32 wrap before __SSAT
    assert fp.clip_q15(0, 100, -100) == -100  # inverted bounds: high is tested first,
    assert fp.clip_q15(-200, 100, -100) == 100  # so low only wins when x <= high


# --- unary ops ----------------------------------------------------------------

Q15_UNARY: list[tuple[Callable[[int], int], Callable[..., object]]] = [
    (fp.negate_q15, dsp.arm_negate_q15),
    (fp.abs_q15, dsp.arm_abs_q15),
]
Q31_UNARY: list[tuple[Callable[[int], int], Callable[..., object]]] = [
    (fp.negate_q31, dsp.arm_negate_q31),
    (fp.abs_q31, dsp.arm_abs_q31),
]


@pytest.mark.parametrize(("ours", "ref"), Q15_UNARY, ids=[f.__name__ for f, _ in Q15_UNARY])
@FAST
@given(xs=q15_vec)
def test_q15_unary(ours: Callable[[int], int], ref: Callable[..., object], xs: list[int]) -> None:
    xs = xs + Q15_EDGES
    assert [ours(x) for x in xs] == _as_list(ref(_i16(xs)))


@pytest.mark.parametrize(("ours", "ref"), Q31_UNARY, ids=[f.__name__ for f, _ in Q31_UNARY])
@FAST
@given(xs=q31_vec)
def test_q31_unary(ours: Callable[[int], int], ref: Callable[..., object], xs: list[int]) -> None:
    xs = xs + Q31_EDGES
    assert [ours(x) for x in xs] == _as_list(ref(_i32(xs)))


# --- scale --------------------------------------------------------------------

SCALE_Q15_SHIFTS = list(range(-16, 16))  # kShift = 15 - shift in 0..31
SCALE_Q31_SHIFTS = list(range(-32, 31))  # kShift = shift + 1 in -31..31


@pytest.mark.parametrize("shift", SCALE_Q15_SHIFTS)
def test_scale_q15_edges(shift: int) -> None:
    for scale in Q15_EDGES:
        got = [fp.scale_q15(x, scale, shift) for x in Q15_EDGES]
        assert got == _as_list(dsp.arm_scale_q15(_i16(Q15_EDGES), scale, shift)), scale


@FAST
@given(xs=q15_vec, scale=q15, shift=st.sampled_from(SCALE_Q15_SHIFTS))
def test_scale_q15_random(xs: list[int], scale: int, shift: int) -> None:
    got = [fp.scale_q15(x, scale, shift) for x in xs]
    assert got == _as_list(dsp.arm_scale_q15(_i16(xs), scale, shift))


def test_scale_q15_rejects_negative_c_shift() -> None:
    with pytest.raises(ValueError):
        fp.scale_q15(1, 1, 16)


@pytest.mark.parametrize("shift", SCALE_Q31_SHIFTS)
def test_scale_q31_edges(shift: int) -> None:
    for scale in Q31_EDGES:
        got = [fp.scale_q31(x, scale, shift) for x in Q31_EDGES]
        assert got == _as_list(dsp.arm_scale_q31(_i32(Q31_EDGES), scale, shift)), scale


@FAST
@given(xs=q31_vec, scale=q31, shift=st.sampled_from(SCALE_Q31_SHIFTS))
def test_scale_q31_random(xs: list[int], scale: int, shift: int) -> None:
    got = [fp.scale_q31(x, scale, shift) for x in xs]
    assert got == _as_list(dsp.arm_scale_q31(_i32(xs), scale, shift))


# --- shift --------------------------------------------------------------------

SHIFT_BITS = list(range(-31, 32))


@pytest.mark.parametrize("shift", SHIFT_BITS)
def test_shift_q15_edges(shift: int) -> None:
    got = [fp.shift_q15(x, shift) for x in Q15_EDGES]
    assert got == _as_list(dsp.arm_shift_q15(_i16(Q15_EDGES), shift))


@FAST
@given(xs=q15_vec, shift=st.sampled_from(SHIFT_BITS))
def test_shift_q15_random(xs: list[int], shift: int) -> None:
    assert [fp.shift_q15(x, shift) for x in xs] == _as_list(dsp.arm_shift_q15(_i16(xs), shift))


@pytest.mark.parametrize("shift", SHIFT_BITS)
def test_shift_q31_edges(shift: int) -> None:
    got = [fp.shift_q31(x, shift) for x in Q31_EDGES]
    assert got == _as_list(dsp.arm_shift_q31(_i32(Q31_EDGES), shift))


@FAST
@given(xs=q31_vec, shift=st.sampled_from(SHIFT_BITS))
def test_shift_q31_random(xs: list[int], shift: int) -> None:
    assert [fp.shift_q31(x, shift) for x in xs] == _as_list(dsp.arm_shift_q31(_i32(xs), shift))


# --- offset and clip ----------------------------------------------------------


def test_offset_edges() -> None:
    for off in Q15_EDGES:
        got = [fp.offset_q15(x, off) for x in Q15_EDGES]
        assert got == _as_list(dsp.arm_offset_q15(_i16(Q15_EDGES), off)), off
    for off in Q31_EDGES:
        got = [fp.offset_q31(x, off) for x in Q31_EDGES]
        assert got == _as_list(dsp.arm_offset_q31(_i32(Q31_EDGES), off)), off


@FAST
@given(xs=q15_vec, off15=q15, ys=q31_vec, off31=q31)
def test_offset_random(xs: list[int], off15: int, ys: list[int], off31: int) -> None:
    assert [fp.offset_q15(x, off15) for x in xs] == _as_list(dsp.arm_offset_q15(_i16(xs), off15))
    assert [fp.offset_q31(y, off31) for y in ys] == _as_list(dsp.arm_offset_q31(_i32(ys), off31))


def test_clip_edges_including_inverted_bounds() -> None:
    for low, high in itertools.product(Q15_EDGES, repeat=2):
        got = [fp.clip_q15(x, low, high) for x in Q15_EDGES]
        assert got == _as_list(dsp.arm_clip_q15(_i16(Q15_EDGES), low, high)), (low, high)
    for low, high in itertools.product(Q31_EDGES, repeat=2):
        got = [fp.clip_q31(x, low, high) for x in Q31_EDGES]
        assert got == _as_list(dsp.arm_clip_q31(_i32(Q31_EDGES), low, high)), (low, high)


@FAST
@given(xs=q15_vec, b15=st.tuples(q15, q15), ys=q31_vec, b31=st.tuples(q31, q31))
def test_clip_random(
    xs: list[int], b15: tuple[int, int], ys: list[int], b31: tuple[int, int]
) -> None:
    got15 = [fp.clip_q15(x, *b15) for x in xs]
    assert got15 == _as_list(dsp.arm_clip_q15(_i16(xs), *b15))
    got31 = [fp.clip_q31(y, *b31) for y in ys]
    assert got31 == _as_list(dsp.arm_clip_q31(_i32(ys), *b31))


# --- dot products -------------------------------------------------------------


def test_dot_prod_edges() -> None:
    a, b = _edge_pairs(Q15_EDGES)
    assert fp.dot_prod_q15(a, b) == int(dsp.arm_dot_prod_q15(_i16(a), _i16(b)))
    a, b = _edge_pairs(Q31_EDGES)
    assert fp.dot_prod_q31(a, b) == int(dsp.arm_dot_prod_q31(_i32(a), _i32(b)))
    full15 = [-32768] * 64
    assert fp.dot_prod_q15(full15, full15) == int(dsp.arm_dot_prod_q15(_i16(full15), _i16(full15)))
    full31 = [-(2**31)] * 64
    assert fp.dot_prod_q31(full31, full31) == int(dsp.arm_dot_prod_q31(_i32(full31), _i32(full31)))


@FAST
@given(p15=q15_pairs, p31=q31_pairs)
def test_dot_prod_random(p15: list[tuple[int, int]], p31: list[tuple[int, int]]) -> None:
    a = [x for x, _ in p15]
    b = [y for _, y in p15]
    assert fp.dot_prod_q15(a, b) == int(dsp.arm_dot_prod_q15(_i16(a), _i16(b)))
    a = [x for x, _ in p31]
    b = [y for _, y in p31]
    assert fp.dot_prod_q31(a, b) == int(dsp.arm_dot_prod_q31(_i32(a), _i32(b)))


def test_dot_prod_length_mismatch_raises() -> None:
    with pytest.raises(ValueError):
        fp.dot_prod_q15([1, 2], [1])


# --- C semantics: wrap-around -------------------------------------------------

any_int = st.integers(-(2**70), 2**70)
WRAP_EDGES = [
    -(2**64),
    -(2**63) - 1,
    -(2**63),
    -(2**32),
    -(2**31) - 1,
    -(2**31),
    -(2**16),
    -32769,
    -32768,
    -1,
    0,
    1,
    32767,
    32768,
    65535,
    65536,
    2**31 - 1,
    2**31,
    2**32 - 1,
    2**32,
    2**63 - 1,
    2**63,
    2**64,
]


def _check_wraps(x: int) -> None:
    assert fp.wrap_i16(x) == ctypes.c_int16(x).value
    assert fp.wrap_i32(x) == ctypes.c_int32(x).value
    assert fp.wrap_i64(x) == ctypes.c_int64(x).value
    assert fp.wrap_u16(x) == ctypes.c_uint16(x).value
    assert fp.wrap_u32(x) == ctypes.c_uint32(x).value


@pytest.mark.parametrize("x", WRAP_EDGES)
def test_wrap_edges_match_ctypes(x: int) -> None:
    _check_wraps(x)


@FAST
@given(x=any_int)
def test_wrap_random_match_ctypes(x: int) -> None:
    _check_wraps(x)


@FAST
@given(pairs=q31_pairs)
def test_wrap_i32_matches_numpy_int32_overflow(pairs: list[tuple[int, int]]) -> None:
    a = _i32([x for x, _ in pairs])
    b = _i32([y for _, y in pairs])
    with np.errstate(over="ignore"):
        sums = (a + b).tolist()
        prods = (a * b).tolist()
        diffs = (a - b).tolist()
    assert [fp.wrap_i32(x + y) for x, y in pairs] == sums
    assert [fp.wrap_i32(x * y) for x, y in pairs] == prods
    assert [fp.wrap_i32(x - y) for x, y in pairs] == diffs


def test_wrap_u32_tick_counter_rollover() -> None:
    assert fp.wrap_u32(fp.UINT32_MAX + 1) == 0
    assert fp.wrap_u32(0 - 1) == fp.UINT32_MAX
    assert fp.wrap_i32(fp.wrap_u32(5) - fp.wrap_u32(fp.UINT32_MAX - 2)) == 8  # elapsed ticks


# --- C semantics: saturation --------------------------------------------------


@FAST
@given(x=st.integers(-(2**40), 2**40), bits=st.integers(1, 32))
def test_ssat_matches_numpy_clip(x: int, bits: int) -> None:
    lo, hi = -(2 ** (bits - 1)), 2 ** (bits - 1) - 1
    assert fp.ssat(x, bits) == int(np.clip(np.int64(x), lo, hi))
    assert fp.usat(x, bits - 1) == int(np.clip(np.int64(x), 0, 2 ** (bits - 1) - 1))


@pytest.mark.parametrize("bits", [1, 8, 16, 31, 32])
def test_ssat_edges(bits: int) -> None:
    hi = 2 ** (bits - 1) - 1
    lo = -hi - 1
    assert [fp.ssat(v, bits) for v in (lo - 1, lo, 0, hi, hi + 1)] == [lo, lo, 0, hi, hi]
    assert fp.usat(-1, bits) == 0
    assert fp.usat(2**bits, bits) == 2**bits - 1


@FAST
@given(x=st.integers(-(2**40), 2**40))
def test_sat_q15_q31_match_ssat_and_cmsis_clip(x: int) -> None:
    assert fp.sat_q15(x) == fp.ssat(x, 16)
    assert fp.sat_q31(x) == fp.ssat(x, 32)
    y = max(-(2**31), min(2**31 - 1, x))  # in int32 range: compare with arm_clip_q31
    clipped = _as_list(dsp.arm_clip_q31(_i32([y]), -32768, 32767))
    assert [fp.sat_q15(y)] == clipped


@FAST
@given(x=st.integers(-(2**33), 2**33), n=st.integers(0, 40), bits=st.integers(1, 64))
def test_shift_left_sat_matches_exact(x: int, n: int, bits: int) -> None:
    exact = x * 2**n
    lo, hi = -(2 ** (bits - 1)), 2 ** (bits - 1) - 1
    assert fp.shift_left_sat(x, n, bits) == min(hi, max(lo, exact))


# --- C semantics: division and rounding shift ---------------------------------

DIV_EDGES = [-(2**31), -(2**31) + 1, -7, -2, -1, 1, 2, 7, 2**31 - 1]


def _c_div(a: int, b: int) -> int:
    return math.trunc(Fraction(a, b))


@pytest.mark.parametrize(("a", "b"), list(itertools.product([0, *DIV_EDGES], DIV_EDGES)))
def test_div_trunc_edges(a: int, b: int) -> None:
    assert fp.div_trunc(a, b) == _c_div(a, b)
    assert fp.rem_trunc(a, b) == a - b * _c_div(a, b)


def test_div_trunc_known_c_results() -> None:
    assert (fp.div_trunc(-7, 2), fp.rem_trunc(-7, 2)) == (-3, -1)
    assert (fp.div_trunc(7, -2), fp.rem_trunc(7, -2)) == (-3, 1)
    assert (fp.div_trunc(-7, -2), fp.rem_trunc(-7, -2)) == (3, -1)
    assert fp.wrap_i32(fp.div_trunc(fp.INT32_MIN, -1)) == fp.INT32_MIN  # what SDIV returns
    with pytest.raises(ZeroDivisionError):
        fp.div_trunc(1, 0)


@FAST
@given(a=st.integers(-(2**40), 2**40), b=st.integers(-(2**40), 2**40).filter(bool))
def test_div_trunc_random(a: int, b: int) -> None:
    q = fp.div_trunc(a, b)
    assert q == _c_div(a, b)
    assert fp.rem_trunc(a, b) == a - b * q
    if -(2**31) <= a < 2**31 and -(2**31) <= b < 2**31 and not (a == -(2**31) and b == -1):
        # numpy's int32 floor division corrected to truncation, as an independent check
        fl = int(np.int32(a) // np.int32(b))
        assert q == (fl + 1 if fl * b != a and (a < 0) != (b < 0) else fl)


def _round_half_up(num: int, den: int) -> int:
    return math.floor(Fraction(num, den) + Fraction(1, 2))


@FAST
@given(x=st.integers(-(2**63), 2**63 - 1), n=st.integers(0, 62))
def test_shift_right_round_matches_exact(x: int, n: int) -> None:
    assert fp.shift_right_round(x, n) == _round_half_up(x, 2**n)


def test_shift_right_round_ties() -> None:
    assert [fp.shift_right_round(v, 1) for v in (-3, -2, -1, 1, 3)] == [-1, -1, 0, 1, 2]
    assert fp.shift_right_round(2047, 12) == 0
    assert fp.shift_right_round(2048, 12) == 1
    assert fp.shift_right_round(-2048, 12) == 0
    assert fp.shift_right_round(-2049, 12) == -1
    assert fp.shift_right_round(5, 0) == 5


# --- mixed-format products ----------------------------------------------------

u16 = st.integers(0, 2**16 - 1)


def _ref_msrs(a: int, b: int, shift: int, lo: int, hi: int) -> int:
    """numpy int64 C expression: clamp((a*b + (1 << (shift-1))) >> shift)."""
    p = np.int64(a) * np.int64(b)
    if shift:
        p = (p + np.int64(1 << (shift - 1))) >> np.int64(shift)
    return int(np.clip(p, lo, hi))


@FAST
@given(a=q15, b=st.one_of(q15, u16), shift=st.integers(0, 31))
def test_mul_shift_round_sat16_random(a: int, b: int, shift: int) -> None:
    got = fp.mul_shift_round_sat16(a, b, shift)
    assert got == _ref_msrs(a, b, shift, -32768, 32767)
    exact = max(-32768, min(32767, _round_half_up(a * b, 2**shift)))
    assert got == exact


@pytest.mark.parametrize("shift", [0, 1, 12, 15, 16, 31])
def test_mul_shift_round_sat16_edges(shift: int) -> None:
    for a, b in itertools.product(Q15_EDGES, [*Q15_EDGES, 65535, 32768]):
        assert fp.mul_shift_round_sat16(a, b, shift) == _ref_msrs(a, b, shift, -32768, 32767)


def test_mul_shift_round_sat16_p_loop_example() -> None:
    k_q12 = 6144  # gain 1.5 in Q12
    assert fp.mul_shift_round_sat16(k_q12, 3, 12) == 5  # 4.5 rounds half up
    assert fp.mul_shift_round_sat16(k_q12, -3, 12) == -4  # -4.5 rounds toward +inf
    assert fp.mul_shift_round_sat16(k_q12, 30000, 12) == 32767


@FAST
@given(a=q31, b=q31, shift=st.integers(0, 62))
def test_mul_shift_round_sat32_random(a: int, b: int, shift: int) -> None:
    got = fp.mul_shift_round_sat32(a, b, shift)
    assert got == _ref_msrs(a, b, shift, -(2**31), 2**31 - 1)
    assert got == max(-(2**31), min(2**31 - 1, _round_half_up(a * b, 2**shift)))


@pytest.mark.parametrize("shift", [0, 1, 31, 32, 62])
def test_mul_shift_round_sat32_edges(shift: int) -> None:
    for a, b in itertools.product(Q31_EDGES, repeat=2):
        got = fp.mul_shift_round_sat32(a, b, shift)
        assert got == _ref_msrs(a, b, shift, -(2**31), 2**31 - 1)
