"""firmware_c/fixedpoint.h against firmware_py.fixedpoint on random and edge inputs (the
kernels the C tick uses). Skips without gcc unless AECOM_REQUIRE_C=1."""

from __future__ import annotations

import ctypes
import os
import shutil
from pathlib import Path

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
