"""firmware_c builds clean under -Wall -Wextra -Werror -std=c99 -pedantic (gcc; and compile-only
for the Cortex-M4 when arm-none-eabi-gcc is installed), references nothing but the HAL, the
generated codec and memcpy/memset/memcmp (plus libgcc's 64-bit division on ARM), uses no
floating point, and keeps the catalogue's mode table. Skips without gcc unless
AECOM_REQUIRE_C=1; the ARM build skips without its compiler unless AECOM_REQUIRE_FIRMWARE_C=1."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_py import modes
from protocol.c_harness import undefined_symbols
from protocol.generate_c import C_DIR
from tests.firmware_c.harness import ARM_CFLAGS, FW_DIR, ROOT, STRICT_CFLAGS, run_cc

REQUIRE_C = os.environ.get("AECOM_REQUIRE_C") == "1"
REQUIRE_ARM = os.environ.get("AECOM_REQUIRE_FIRMWARE_C") == "1"
SOURCES = sorted(FW_DIR.glob("*.[ch]"))
ALLOWED = re.compile(r"^(hal_\w+|aecom_\w+|memcpy|memset|memcmp|__aeabi_u?ldivmod)$")

MODES_C = r"""
#include <stdio.h>
#include "modes.h"
static const uint16_t t[FW_MODE_COUNT] = FW_ALLOWED_TRANSITIONS_INIT;
int main(void)
{
    unsigned i;
    for (i = 0; i < FW_MODE_COUNT; i++) {
        printf("%u ", (unsigned)t[i]);
    }
    printf("%u %u %u %u\n", (unsigned)FW_STICKY_MODES, (unsigned)FW_LATCHED_MODES,
           (unsigned)FW_WATCHDOG_MODES, (unsigned)FW_PARAMETER_MODES);
    return 0;
}
"""


def _need(tool: str, required: bool, env: str) -> str:
    path = shutil.which(tool)
    if path is None:
        reason = f"{tool} not found: firmware_c is not built ({env}=1 makes this fail)"
        if required:
            pytest.fail(reason)
        pytest.skip(reason)
    return path


def _mask(ms: frozenset[int]) -> int:
    return sum(1 << x for x in ms)


def test_gcc_strict_compile_references_only_the_hal_and_codec(tmp_path: Path) -> None:
    cc = _need("gcc", REQUIRE_C, "AECOM_REQUIRE_C")
    obj = tmp_path / "firmware.o"
    run_cc([cc, "-O2", *STRICT_CFLAGS, "-I", str(C_DIR), "-I", str(FW_DIR), "-c",
            str(FW_DIR / "firmware.c"), "-o", str(obj)])
    syms = undefined_symbols(obj)
    if syms is not None:
        assert {s for s in syms if not ALLOWED.match(s)} == set()


def test_cortex_m4_compile(tmp_path: Path) -> None:
    cc = _need("arm-none-eabi-gcc", REQUIRE_ARM, "AECOM_REQUIRE_FIRMWARE_C")
    for src in (FW_DIR / "firmware.c", FW_DIR / "hal_mailbox.c"):
        obj = tmp_path / (src.stem + ".o")
        run_cc([cc, *ARM_CFLAGS, "-I", str(C_DIR), "-I", str(FW_DIR), "-c", str(src),
                "-o", str(obj)])
        assert obj.stat().st_size > 0


def test_mode_table_is_the_catalogues(tmp_path: Path) -> None:
    cc = _need("gcc", REQUIRE_C, "AECOM_REQUIRE_C")
    src = tmp_path / "modes.c"
    src.write_text(MODES_C)
    exe = tmp_path / "modes"
    run_cc([cc, *STRICT_CFLAGS, "-I", str(C_DIR), "-I", str(FW_DIR), str(src), "-o", str(exe)])
    got = [int(x) for x in subprocess.run([str(exe)], capture_output=True, text=True,
                                          check=True).stdout.split()]
    want = [_mask(modes.ALLOWED_TRANSITIONS[i]) for i in range(9)]
    want += [_mask(modes.STICKY_MODES), _mask(modes.LATCHED_MODES),
             _mask(modes.WATCHDOG_MODES), _mask(modes.PARAMETER_MODES)]
    assert got == want


def test_no_floating_point_and_no_heap() -> None:
    pattern = re.compile(r"\b(float|double|malloc|calloc|realloc|free)\b")
    for path in SOURCES:
        code = re.sub(r"/\*.*?\*/", "", path.read_text(), flags=re.S)
        assert not pattern.search(code), path.name


def test_generated_codec_is_current() -> None:
    proc = subprocess.run([sys.executable, "-m", "protocol.generate", "--check"], cwd=ROOT,
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
