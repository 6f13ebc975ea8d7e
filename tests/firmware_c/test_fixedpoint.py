"""firmware_c/fixedpoint.h against firmware_py.fixedpoint and against CMSIS-DSP (the `cmsisdsp`
package, as tests/firmware/test_fixedpoint.py checks firmware_py's) on random and edge inputs:
the kernels the C tick uses, through the host build. Skips without gcc unless
AECOM_REQUIRE_C=1."""

from __future__ import annotations

import ctypes
import os
import shutil
from pathlib import Path

import cmsisdsp as dsp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_py.fixedpoint import mul_shift_round_sat16, sat_q15, wrap_i32
from tests.firmware_c.harness import FW_DIR, STRICT_CFLAGS, run_cc

REQUIRE_C = os.environ.get("AECOM_REQUIRE_C") == "1"
SHIM_C = r"""
#include "fixedpoint.h"
int32_t t_sat_q15(int64_t x) { return fw_sat_q15(x); }
int64_t t_asr64(int64_t x, unsigned n) { return fw_asr64(x, n); }
int32_t t_msrs16(int64_t a, int64_t b, unsigned s) { return fw_mul_shift_round_sat16(a, b, s); }
int32_t t_wrap_sub(int32_t a, int32_t b) { return fw_wrap_sub_i32(a, b); }
uint32_t t_add_sat(uint32_t a, uint32_t b) { return fw_add_sat_u32(a, b); }
"""
I16 = st.integers(-32768, 32767)
I32 = st.integers(-2**31, 2**31 - 1)
EDGES32 = [-2**31, -2**31 + 1, -32769, -32768, -1, 0, 1, 32767, 32768, 2**31 - 1]


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    cc = shutil.which("gcc")
    if cc is None:
        reason = "gcc not found: firmware_c is not built (AECOM_REQUIRE_C=1 makes this fail)"
        if REQUIRE_C:
            pytest.fail(reason)
        pytest.skip(reason)
    d: Path = tmp_path_factory.mktemp("fixedpoint")
    (d / "shim.c").write_text(SHIM_C)
    so = d / "libfp.so"
    run_cc([cc, "-O2", *STRICT_CFLAGS, "-shared", "-fPIC", "-I", str(FW_DIR), str(d / "shim.c"),
            "-o", str(so)])
    h = ctypes.CDLL(str(so))
    i64, i32, u32, uint = ctypes.c_int64, ctypes.c_int32, ctypes.c_uint32, ctypes.c_uint
    for name, res, args in (("t_sat_q15", i32, [i64]), ("t_asr64", i64, [i64, uint]),
                            ("t_msrs16", i32, [i64, i64, uint]), ("t_wrap_sub", i32, [i32, i32]),
                            ("t_add_sat", u32, [u32, u32])):
        getattr(h, name).restype = res
        getattr(h, name).argtypes = args
    return h


@given(x=st.integers(-2**62, 2**62) | st.sampled_from(EDGES32))
def test_sat_q15(lib: ctypes.CDLL, x: int) -> None:
    assert lib.t_sat_q15(x) == sat_q15(x)


@given(x=st.integers(-2**62, 2**62) | st.sampled_from(EDGES32), n=st.integers(1, 40))
def test_floor_shift_is_pythons(lib: ctypes.CDLL, x: int, n: int) -> None:
    assert lib.t_asr64(x, n) == x >> n


@given(a=st.integers(0, 65535) | I16, b=st.integers(-40000, 40000) | st.sampled_from(EDGES32[2:8]),
       shift=st.integers(1, 15))
def test_mul_shift_round_sat16(lib: ctypes.CDLL, a: int, b: int, shift: int) -> None:
    assert lib.t_msrs16(a, b, shift) == mul_shift_round_sat16(a, b, shift)


@given(a=I32 | st.sampled_from(EDGES32), b=I32 | st.sampled_from(EDGES32))
def test_wrap_sub_i32(lib: ctypes.CDLL, a: int, b: int) -> None:
    assert lib.t_wrap_sub(a, b) == wrap_i32(a - b)


@given(a=st.integers(0, 2**32 - 1), b=st.integers(0, 2**32 - 1))
def test_saturating_counter(lib: ctypes.CDLL, a: int, b: int) -> None:
    assert lib.t_add_sat(a, b) == min(a + b, 2**32 - 1)


# -- against CMSIS-DSP -----------------------------------------------------------------------
Q15_EDGES = [-32768, -32767, -16384, -2, -1, 0, 1, 2, 16384, 32766, 32767]
Q31_EDGES = [-2**31, -2**31 + 1, -2**30, -65536, -32769, -1, 0, 1, 32768, 2**30, 2**31 - 1]


def _dsp(result: object) -> list[int]:
    assert isinstance(result, np.ndarray)
    return [int(v) for v in result.tolist()]


def _sat_via_clip(xs: list[int]) -> list[int]:
    """__SSAT(x, 16) of int32 values: arm_clip_q31 to the int16 range."""
    return _dsp(dsp.arm_clip_q31(np.array(xs, dtype=np.int32), -32768, 32767))


def test_sat_q15_is_cmsis_clip_on_edges(lib: ctypes.CDLL) -> None:
    assert [lib.t_sat_q15(x) for x in Q31_EDGES] == _sat_via_clip(Q31_EDGES)


@given(xs=st.lists(I32, min_size=1, max_size=64))
def test_sat_q15_is_cmsis_clip(lib: ctypes.CDLL, xs: list[int]) -> None:
    assert [lib.t_sat_q15(x) for x in xs] == _sat_via_clip(xs)


def _add_q15(lib: ctypes.CDLL, a: int, b: int) -> int:
    return int(lib.t_sat_q15(a + b))


def _mult_q15(lib: ctypes.CDLL, a: int, b: int) -> int:
    return int(lib.t_sat_q15(lib.t_asr64(a * b, 15)))


@pytest.mark.parametrize("ours, ref", [(_add_q15, dsp.arm_add_q15),
                                       (_mult_q15, dsp.arm_mult_q15)])
def test_q15_saturating_kernels_on_edges(lib: ctypes.CDLL, ours: object, ref: object) -> None:
    """arm_add_q15 = SSAT16(a + b), arm_mult_q15 = SSAT16((a * b) >> 15): the C kernels composed."""
    assert callable(ours) and callable(ref)
    a = [x for x in Q15_EDGES for _ in Q15_EDGES]
    b = [y for _ in Q15_EDGES for y in Q15_EDGES]
    got = [ours(lib, x, y) for x, y in zip(a, b, strict=True)]
    assert got == _dsp(ref(np.array(a, dtype=np.int16), np.array(b, dtype=np.int16)))


@given(pairs=st.lists(st.tuples(I16, I16), min_size=1, max_size=64))
def test_q15_saturating_kernels_random(lib: ctypes.CDLL, pairs: list[tuple[int, int]]) -> None:
    a = np.array([p[0] for p in pairs], dtype=np.int16)
    b = np.array([p[1] for p in pairs], dtype=np.int16)
    assert [_add_q15(lib, x, y) for x, y in pairs] == _dsp(dsp.arm_add_q15(a, b))
    assert [_mult_q15(lib, x, y) for x, y in pairs] == _dsp(dsp.arm_mult_q15(a, b))


@pytest.mark.parametrize("n", [1, 4, 12, 15, 16, 31])
def test_floor_shift_is_cmsis_right_shift_on_edges(lib: ctypes.CDLL, n: int) -> None:
    """fw_asr64 = arm_shift_q31 / arm_shift_q15 with a negative shift (an arithmetic >>)."""
    assert ([lib.t_asr64(x, n) for x in Q31_EDGES]
            == _dsp(dsp.arm_shift_q31(np.array(Q31_EDGES, dtype=np.int32), -n)))
    if n < 16:
        assert ([lib.t_asr64(x, n) for x in Q15_EDGES]
                == _dsp(dsp.arm_shift_q15(np.array(Q15_EDGES, dtype=np.int16), -n)))


@given(xs=st.lists(I32, min_size=1, max_size=64), n=st.integers(1, 31))
def test_floor_shift_is_cmsis_right_shift(lib: ctypes.CDLL, xs: list[int], n: int) -> None:
    assert [lib.t_asr64(x, n) for x in xs] == _dsp(dsp.arm_shift_q31(np.array(xs, dtype=np.int32),
                                                                    -n))


@given(a=I16, b=I16, shift=st.integers(1, 15))
def test_rounded_product_is_cmsis_offset_shift_clip(lib: ctypes.CDLL, a: int, b: int,
                                                    shift: int) -> None:
    """fw_mul_shift_round_sat16(a, b, s) = clip16(shift_q31(offset_q31(a*b, 2^(s-1)), -s)) for
    a*b of two int16 (the tick's Q12 products: inner gain times a saturated error)."""
    p = np.array([a * b], dtype=np.int32)
    ref = dsp.arm_clip_q31(dsp.arm_shift_q31(dsp.arm_offset_q31(p, 1 << (shift - 1)), -shift),
                           -32768, 32767)
    assert [lib.t_msrs16(a, b, shift)] == _dsp(ref)
