"""Builds firmware_c: the host shared library (ctypes) and the Cortex-M4 ELF of the unicorn port,
with the strict flags, into a cache directory keyed by a hash of the sources, the compiler, the
flags and the calibration defines (a second build of the same inputs is a lookup).

    python -m sim_board.fwc_build [--target host|unicorn] [--lockstep]   # prints the path

The cache is `build/firmware_c/` in the source tree (or `$AECOM_FIRMWARE_C_CACHE`). The tests,
the emulated board (`aecom-board --firmware c|c-host`) and the benchmark all build through here.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from firmware_py.config import FIRMWARE_VERSION, FirmwareConfig
from protocol.generate_c import C_DIR, SOURCE
from protocol.messages import CapabilitiesFlag

ROOT = Path(__file__).resolve().parents[1]
FW_DIR = ROOT / "firmware_c"
UNICORN_PORT = FW_DIR / "port" / "unicorn"
#: the firmware's own sources (the board's HAL is separate)
FW_SOURCES = (FW_DIR / "firmware.c",)
MAILBOX_HAL = FW_DIR / "hal_mailbox.c"
STRICT_CFLAGS = ("-Wall", "-Wextra", "-Werror", "-std=c99", "-pedantic")
ARM_CFLAGS = ("-mcpu=cortex-m4", "-mthumb", "-O2", *STRICT_CFLAGS)
#: the unicorn port: sections per function (so the linker drops what is never called) and the
#: mailbox in its own section, placed at a fixed address by port/unicorn/link.ld
UNICORN_CFLAGS = (*ARM_CFLAGS, "-ffunction-sections", "-fdata-sections",
                  '-DFWC_MAILBOX_SECTION=__attribute__((section(".mailbox")))')
UNICORN_LDFLAGS = ("-nostartfiles", "--specs=nano.specs", "-T", str(UNICORN_PORT / "link.ld"),
                   "-Wl,--gc-sections", "-lc", "-lgcc")
TARGETS = ("host", "unicorn")
COMPILERS = {"host": "gcc", "unicorn": "arm-none-eabi-gcc"}
#: C's compile-time calibration (firmware_c/config.h) against firmware_py's FirmwareConfig
C_CAPABILITIES = 0b1111


class FirmwareCUnavailable(RuntimeError):
    """firmware_c cannot be built or run here (a compiler or unicorn missing): one line."""


def run_cc(cmd: list[str]) -> None:
    """Runs a compiler; its output in the error when it fails."""
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}")


def compiler(target: str) -> str:
    """The target's compiler on PATH, or FirmwareCUnavailable naming it."""
    name = COMPILERS[target]
    path = shutil.which(name)
    if path is None:
        raise FirmwareCUnavailable(f"{name} not found: firmware_c's {target} build needs it")
    return path


def calibration_defines(config: FirmwareConfig) -> tuple[str, ...]:
    """The -D options that make config.h the board's calibration page; ValueError for what
    firmware_c keeps fixed (one offset and one gain for all four channels, the defaults)."""
    default = FirmwareConfig()
    if len(set(config.torque_offset_counts)) != 1 or len(set(config.torque_gain_q16)) != 1:
        raise ValueError("firmware_c takes one torque offset and one gain for all channels")
    if (config.capabilities != C_CAPABILITIES or config.firmware_version != FIRMWARE_VERSION
            or config.defaults != default.defaults):
        raise ValueError("firmware_c builds only the default capabilities, version and "
                         "parameter defaults")
    return (f"-DFW_TICK_RATE_HZ={config.tick_rate_hz}u",
            f"-DFW_TORQUE_OFFSET_COUNTS={config.torque_offset_counts[0]}",
            f"-DFW_TORQUE_GAIN_Q16={config.torque_gain_q16[0]}",
            f"-DFW_ENCODER_MRAD_PER_COUNT_Q16={config.encoder_mrad_per_count_q16}",
            f"-DFW_EXTRA_CAPABILITIES={config.extra_capabilities}u")


def sources(target: str) -> list[Path]:
    """Every file a build of `target` reads (what its cache key hashes)."""
    files = [*sorted(FW_DIR.glob("*.[ch]")), SOURCE, *sorted(C_DIR.glob("*.h"))]
    if target == "unicorn":
        files += [*sorted(UNICORN_PORT.glob("*.[ch]")), UNICORN_PORT / "link.ld"]
    return files


def cache_root() -> Path:
    """Where builds are kept: $AECOM_FIRMWARE_C_CACHE, else build/firmware_c in the tree (a
    temporary directory's when the tree is read-only)."""
    env = os.environ.get("AECOM_FIRMWARE_C_CACHE")
    if env:
        return Path(env)
    root = ROOT / "build" / "firmware_c"
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError:
        root = Path(tempfile.gettempdir()) / "aecom-firmware_c"
    return root


def _key(target: str, cc: str, flags: tuple[str, ...]) -> str:
    h = hashlib.sha256()
    version = subprocess.run([cc, "--version"], capture_output=True, text=True,
                             check=False).stdout.splitlines()[:1]
    for part in (target, cc, *version, *flags):
        h.update(part.encode() + b"\0")
    for path in sources(target):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def build(target: str = "unicorn", defines: tuple[str, ...] = ()) -> Path:
    """The built file (libfirmware_c.so for host, firmware_c.elf for unicorn), from the cache
    or compiled now. FirmwareCUnavailable without the compiler, RuntimeError on a compile error."""
    if target not in TARGETS:
        raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
    cc = compiler(target)
    if target == "host":
        flags = ("-O2", *STRICT_CFLAGS, *defines, "-shared", "-fPIC")
        name = "libfirmware_c.so"
    else:
        flags = (*UNICORN_CFLAGS, *defines)
        name = "firmware_c.elf"
    out = cache_root() / _key(target, cc, flags) / name
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{name}.{os.getpid()}")
    srcs = [*(str(s) for s in FW_SOURCES), str(MAILBOX_HAL), str(SOURCE)]
    if target == "unicorn":
        srcs.append(str(UNICORN_PORT / "startup.c"))
    tail = UNICORN_LDFLAGS if target == "unicorn" else ()
    run_cc([cc, *flags, "-I", str(C_DIR), "-I", str(FW_DIR), *srcs, "-o", str(tmp), *tail])
    os.replace(tmp, out)  # atomic: a concurrent build of the same key writes the same file
    return out


def elf_size(elf: Path) -> dict[str, int]:
    """arm-none-eabi-size's text, data and bss of an ELF, and flash (text + data) and RAM
    (data + bss, the mailbox included)."""
    size = shutil.which("arm-none-eabi-size")
    if size is None:
        raise FirmwareCUnavailable("arm-none-eabi-size not found")
    line = subprocess.run([size, str(elf)], capture_output=True, text=True,
                          check=True).stdout.splitlines()[1].split()
    text, data, bss = (int(x) for x in line[:3])
    return {"text": text, "data": data, "bss": bss, "flash": text + data, "ram": data + bss}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_board.fwc_build", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--target", choices=TARGETS, default="unicorn", help="default: unicorn")
    ap.add_argument("--lockstep", action="store_true",
                    help="the lockstep board's build (the LOCKSTEP capability)")
    args = ap.parse_args(argv)
    extra = int(CapabilitiesFlag.LOCKSTEP) if args.lockstep else 0
    try:
        path = build(args.target, calibration_defines(FirmwareConfig(extra_capabilities=extra)))
    except (FirmwareCUnavailable, RuntimeError) as e:
        print(f"fwc_build: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
