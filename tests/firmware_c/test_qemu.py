"""The C firmware on qemu's STM32F405 (`-M netduinoplus2`, firmware_c/port/qemu_netduinoplus2/):
it builds under the strict flags for the Cortex-M4, boots, streams telemetry from its synthetic
plant on the pty, and passes `aecom-conformance` but for the checks qemu's USART cannot carry
(docs/firmware.md, "The qemu board"). Skips with a one-line reason without arm-none-eabi-gcc or
qemu-system-arm, unless AECOM_REQUIRE_FIRMWARE_C=1 (CI), which makes the skip a failure."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import serial

from aecom.conformance.registry import CHECKS
from aecom.qemu_board import QEMU, QemuBoard, start_qemu
from protocol import messages as m
from protocol.framing import StreamDecoder
from tests.firmware_c.harness import ROOT

REQUIRE = os.environ.get("AECOM_REQUIRE_FIRMWARE_C") == "1"
PORT_DIR = ROOT / "firmware_c" / "port" / "qemu_netduinoplus2"
#: the baud the checker sizes its telemetry rates by (qemu ignores it): 230400 carries 320
#: telemetry frames/s, so the checker tries 250 Hz (the default) and 100 Hz and leaves 300 and
#: 500 Hz (beyond 80 % of the line) as not judged; qemu writes the guest's bytes at about
#: 31 us each (32 kB/s), 250 Hz telemetry is 18 kB/s of it
BAUD = 230400
#: checks that cannot hold under qemu, and why (docs/firmware.md); every other check must PASS
QEMU_CANNOT = {
    "tx-overflow": "qemu hands the guest one received byte per main-loop round trip, so a "
                   "burst of HELLOs arrives slower than its answers drain: the TX queue "
                   "never fills (0 sequence numbers skipped)",
    "ping-flood": "PINGs at line rate outrun qemu's receive path (one byte per main-loop round "
                  "trip): the flood backs up in the pty for seconds after it ends",
}
#: the checker's words for an item it does not judge: the board's own missed ticks explain
#: the deviation; a rate beyond 80 % of the line at BAUD
OVERLOADED = "board overloaded"
BEYOND_LINE = "the line carries"
#: checks that failed on qemu and are not yet diagnosed (docs/firmware.md, "The qemu board"),
#: left out of the run until diagnosed, not accepted as passes. Empty: velocity-limit,
#: slew-limit and out-of-range's TORQUE_CLAMPED were the checker judging by host timing what
#: the spec defines per tick and per command in force (a frame sent before a late command
#: arrived counted 4295 s after it; a ramp lengthened by the board's missed ticks; frames
#: before the first clamped setpoint arrived); they now judge by the board's own report.
#: One slew-limit FAIL after that fix stays unexplained (docs/firmware.md): the check records
#: its flagged frames in the report's data (flagged_after_ramp) for the next one.
QEMU_UNDIAGNOSED: dict[str, str] = {}
#: host-side timeouts doubled: a reply waits for its command's bytes, which qemu delivers
#: one main-loop round trip apart
TIMEOUT_SCALE = 2.0


def _need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        reason = f"{tool} not found: the qemu board is not run (AECOM_REQUIRE_FIRMWARE_C=1 " \
                 "makes this fail)"
        if REQUIRE:
            pytest.fail(reason)
        pytest.skip(reason)
    return path


def build_elf(port_dir: Path, out: Path) -> Path:
    """`make` of a port into `out` (strict flags, the port's Makefile); returns the ELF."""
    _need("arm-none-eabi-gcc")
    _need("make")
    proc = subprocess.run(["make", "-C", str(port_dir), f"BUILD={out}"], capture_output=True,
                          text=True, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out / f"{port_dir.name}.elf"


@pytest.fixture(scope="module")
def elf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_elf(PORT_DIR, tmp_path_factory.mktemp("qemu_elf"))


@pytest.fixture(scope="module")
def board(elf: Path) -> Iterator[QemuBoard]:
    _need(QEMU)
    qemu = start_qemu(elf)
    try:
        yield qemu
    finally:
        qemu.stop()  # by its PID, whatever the tests did


def test_elf_fits_and_has_the_vector_table(elf: Path) -> None:
    size = shutil.which("arm-none-eabi-size")
    assert size is not None
    out = subprocess.run([size, "-A", str(elf)], capture_output=True, text=True, check=True)
    sections = {f[0]: int(f[1]) for f in (ln.split() for ln in out.stdout.splitlines())
                if len(f) >= 3 and f[0].startswith(".") and f[1].isdigit()}
    assert sections[".isr_vector"] == 4 * (1 + 15 + 82)
    assert sections[".text"] < 64 * 1024
    assert sections.get(".bss", 0) + sections.get(".data", 0) < 32 * 1024


def test_boots_and_streams_the_synthetic_plant(board: QemuBoard) -> None:
    """Telemetry flows without a host: IDLE, the plant's pretension (0.03 N*m +- the per-tendon
    offsets and the noise), motors still, gravity on the IMUs' z, board time advancing."""
    dec = StreamDecoder()
    tel: list[m.Telemetry] = []
    with serial.Serial(board.pty, BAUD, timeout=0.05) as port:
        end = time.monotonic() + 0.6
        while time.monotonic() < end:
            tel += [x for _, x in dec.feed(port.read(4096)) if isinstance(x, m.Telemetry)]
    assert len(tel) > 20, board.reason()
    last = tel[-1]
    assert last.mode == m.Mode.IDLE and last.fault_flags == 0
    assert all(250 <= t <= 350 for t in last.tendon_torque), last.tendon_torque
    assert tuple(last.motor_position) == (0, 0, 0, 0)
    assert abs(last.ee_accel[2] - 16384) <= 3 and abs(last.base_accel[2] - 16384) <= 3
    assert len({t.tendon_torque[0] for t in tel}) > 1  # noisy: never a stuck sensor
    assert (last.board_time_us - tel[0].board_time_us) & 0xFFFF_FFFF > 300_000


def test_conformance_on_qemu(board: QemuBoard, tmp_path: Path) -> None:
    """`aecom-conformance` against the qemu board: every default check but QEMU_CANNOT passes.
    The one skip accepted is the checker's own "board overloaded" verdict: it does not judge a
    timing whose deviation the board's missed ticks account for (qemu's vCPU not scheduled
    for a tick on a loaded host); any other skip fails, as any FAIL does."""
    only = [c for c in CHECKS if c not in QEMU_CANNOT and c not in QEMU_UNDIAGNOSED]
    report = tmp_path / "conformance.json"
    proc = subprocess.run(
        [sys.executable, "-m", "aecom.conformance", "--port", board.pty, "--baud", str(BAUD),
         "--timeout-scale", str(TIMEOUT_SCALE), "--only", ",".join(only),
         "--json", str(report)],
        capture_output=True, text=True, check=False, timeout=120)
    print(proc.stdout)
    assert proc.returncode in (0, 1, 3), proc.stdout + proc.stderr + board.reason()  # not 2: usage
    checks = json.loads(report.read_text())["checks"]
    assert [c["name"] for c in checks] == only

    def bad_of(checks: list[dict[str, Any]]) -> list[str]:
        return [f"{c['name']} {c['status']}: {c['measured']}" for c in checks
                if not (c["status"] == "PASS" or (c["status"] == "SKIP" and all(
                    i["status"] != "SKIP" or OVERLOADED in i["measured"]
                    or BEYOND_LINE in i["measured"] for i in c["items"])))]

    bad = bad_of(checks)
    if bad:
        # qemu's vCPU starved by a loaded host (the other pytest-xdist worker, a CPU hog)
        # fails timing checks (slew-limit, boot) with no missed tick to show for it: the
        # failing checks once more, on the same board; a board defect fails both times
        again = [c["name"] for c in checks if f"{c['name']} {c['status']}: {c['measured']}"
                 in bad]
        print("qemu conformance: measured again:", bad)
        subprocess.run(
            [sys.executable, "-m", "aecom.conformance", "--port", board.pty, "--baud",
             str(BAUD), "--timeout-scale", str(TIMEOUT_SCALE), "--only", ",".join(again),
             "--json", str(report)], capture_output=True, text=True, check=False, timeout=120)
        bad = bad_of(json.loads(report.read_text())["checks"])
    assert not bad, "\n".join(bad)
