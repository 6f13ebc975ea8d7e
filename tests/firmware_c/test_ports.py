"""The STM32F4 ports (firmware_c/port/): the STM32F4DISCOVERY port builds and links under the
strict flags (build only: not verified on hardware), and every register address, bit and IRQ
number of firmware_c/port/stm32f4/stm32f4.h is the vendor's, from the STM32F40x SVD that the
`cmsis-svd` package (0.4, the last release that ships the SVD files) carries. Skips without
arm-none-eabi-gcc or cmsis-svd unless AECOM_REQUIRE_FIRMWARE_C=1."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from functools import cache
from pathlib import Path
from typing import Any

import pytest

from tests.firmware_c.harness import ROOT
from tests.firmware_c.test_qemu import build_elf

REQUIRE = os.environ.get("AECOM_REQUIRE_FIRMWARE_C") == "1"
PORTS = ROOT / "firmware_c" / "port"
HEADER = PORTS / "stm32f4" / "stm32f4.h"
SVD_VENDOR, SVD_FILE = "STMicro", "STM32F40x.svd"
#: the header's register groups -> the SVD peripheral whose registers they name (longest
#: prefix first: ADC_COMMON before ADC)
GROUPS = {"ADC_COMMON": "C_ADC", "ADC": "ADC1", "TIM": "TIM1", "USART": "USART1",
          "RCC": "RCC", "PWR": "PWR", "FLASH": "FLASH", "IWDG": "IWDG", "GPIO": "GPIOA",
          "I2C": "I2C3"}
#: header peripheral names the SVD spells otherwise
PERIPHERAL_ALIASES = {"ADC_COMMON": "C_ADC"}
#: header register names the SVD spells otherwise
ALIASES = {"CCMR1": "CCMR1_OUTPUT", "CCMR2": "CCMR2_OUTPUT"}  # the SVD names, upper case
#: bits the SVD leaves out, by the reference manual (each must fall on no field of the SVD)
NOT_IN_SVD = {"PWR_CR_VOS": "RM0090 5.4.1: PWR_CR bit 14, regulator voltage scale (STM32F405/"
                            "407), absent from STM32F40x.svd"}
DEFINE = re.compile(r"^#define (\w+) \(?(0x[0-9A-Fa-f]+|\d+)u?(?: << (\d+)\))?", re.M)


def header_defines() -> dict[str, int]:
    """name -> value of every plain numeric #define ((1u << n) as 1 << n)."""
    out: dict[str, int] = {}
    for name, value, shift in DEFINE.findall(HEADER.read_text()):
        v = int(value, 0)
        out[name] = v << int(shift) if shift else v
    return out


@cache
def svd_device() -> Any:
    try:
        from cmsis_svd.parser import SVDParser  # type: ignore[import-untyped]
    except ImportError:
        reason = "cmsis-svd not installed (pip install -e '.[dev]'): the register map is " \
                 "not checked (AECOM_REQUIRE_FIRMWARE_C=1 makes this fail)"
        if REQUIRE:
            pytest.fail(reason)
        pytest.skip(reason)
    return SVDParser.for_packaged_svd(SVD_VENDOR, SVD_FILE).get_device()


def _peripherals() -> dict[str, Any]:
    return {p.name.upper(): p for p in svd_device().peripherals}


def test_base_addresses_are_the_svds() -> None:
    periph = _peripherals()
    bases = {k[len("STM32_"):-len("_BASE")]: v for k, v in header_defines().items()
             if k.startswith("STM32_") and k.endswith("_BASE")}
    assert len(bases) >= 20
    bases = {PERIPHERAL_ALIASES.get(n, n): v for n, v in bases.items()}
    wrong = {n: (hex(v), hex(periph[n].base_address) if n in periph else "not in the SVD")
             for n, v in bases.items() if n not in periph or periph[n].base_address != v}
    assert not wrong


def test_interrupt_numbers_are_the_svds() -> None:
    irqs = {i.name.upper().removesuffix("_IRQ"): i.value for p in svd_device().peripherals
            for i in (p.interrupts or [])}
    ours = {k[len("STM32_IRQ_"):]: v for k, v in header_defines().items()
            if k.startswith("STM32_IRQ_") and k != "STM32_IRQ_COUNT"}
    assert len(ours) >= 6
    assert {n: v for n, v in ours.items() if irqs.get(n) != v} == {}
    assert max(irqs.values()) < header_defines()["STM32_IRQ_COUNT"]


def _field(reg: Any, name: str) -> tuple[int, int] | None:
    """(bit offset, width) of field `name`, or of a field split into name0, name1, ..."""
    fields = {f.name.upper(): f for f in reg.fields}
    if name in fields:
        return fields[name].bit_offset, fields[name].bit_width
    if name + "0" in fields:
        return fields[name + "0"].bit_offset, 0
    return None


def test_register_offsets_and_bits_are_the_svds() -> None:
    periph = _peripherals()
    checked, wrong = 0, []
    for name, value in header_defines().items():
        group = next((g for g in GROUPS if name.startswith(g + "_")), None)
        if group is None or name.startswith(("STM32_", "CORE_")):
            continue
        regs = {r.name.upper(): r for r in periph[GROUPS[group].upper()].registers}
        rest = name[len(group) + 1:].split("_")
        reg_name, field = rest[0], rest[1:]
        reg = regs.get(ALIASES.get(reg_name, reg_name))
        if reg is None:
            wrong.append(f"{name}: no register {reg_name} in {GROUPS[group]}")
            continue
        checked += 1
        if not field:
            if reg.address_offset != value:
                wrong.append(f"{name}: offset 0x{value:X}, SVD 0x{reg.address_offset:X}")
            continue
        pos = field[-1] == "Pos"
        fname = "_".join(field[:-1] if pos else field)
        got = _field(reg, fname)
        if got is None and name in NOT_IN_SVD:
            bit = value.bit_length() - 1
            if any(f.bit_offset <= bit < f.bit_offset + f.bit_width for f in reg.fields):
                wrong.append(f"{name}: bit {bit} is a field of {reg.name} in the SVD")
        elif got is None:
            wrong.append(f"{name}: no field {fname} in {reg.name}")
        elif pos and got[0] != value:
            wrong.append(f"{name}: bit {value}, SVD {got[0]}")
        elif not pos and (value != 1 << got[0] or got[1] != 1):
            wrong.append(f"{name}: 0x{value:X}, SVD bit {got[0]} width {got[1]}")
    assert checked >= 100 and not wrong, wrong


def test_stm32f4discovery_builds_and_links(tmp_path: Path) -> None:
    elf = build_elf(PORTS / "stm32f4discovery", tmp_path)
    size = shutil.which("arm-none-eabi-size")
    assert size is not None
    out = subprocess.run([size, str(elf)], capture_output=True, text=True, check=True).stdout
    text, data, bss = (int(x) for x in out.splitlines()[1].split()[:3])
    print(f"stm32f4discovery.elf: flash {text + data} B, RAM {data + bss} B")
    assert text + data < 64 * 1024 and data + bss < 32 * 1024
    nm = shutil.which("arm-none-eabi-nm")
    assert nm is not None
    syms = subprocess.run([nm, str(elf)], capture_output=True, text=True, check=True).stdout
    for handler in ("tim6_dac_irq_handler", "usart2_irq_handler", "reset_handler", "fw_tick"):
        assert re.search(rf" T {handler}$", syms, re.M), handler
