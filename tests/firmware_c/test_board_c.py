"""firmware_c inside the emulated board (`EmulatedBoard(firmware="c"|"c-host")`,
`aecom-board --firmware`): the same TX bytes, motor commands and truth as firmware_py tick for
tick; an emulator error is a board fault, never a traceback; `aecom run --firmware c` gives
the same series, truth and result.json as `--firmware py`; `aecom-conformance` passes a fast
subset against the board running the ELF. Skips with a one-line reason without unicorn or
arm-none-eabi-gcc (gcc for c-host), unless AECOM_REQUIRE_FIRMWARE_C=1."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from aecom import boardproc
from aecom.boardproc import launch_board
from aecom.conformance.registry import CHECKS as DEFAULT_CHECKS
from protocol import messages as m
from protocol.framing import FrameEncoder, StreamDecoder
from sim_board import firmware_c
from sim_board.board import EmulatedBoard
from tests.firmware_c.harness import need

ROOT = Path(__file__).resolve().parents[2]


def _host_script(enc: FrameEncoder, t: int, last_seq: int) -> bytes:
    """A host: handshake, TORQUE with streamed setpoints, a PING, a pause (watchdog HOLD),
    a RESET, VELOCITY."""
    if t == 3:
        return enc.encode(m.Hello(protocol_major=m.PROTOCOL_VERSION_MAJOR,
                                  protocol_minor=m.PROTOCOL_VERSION_MINOR,
                                  schema_hash=m.SCHEMA_HASH))
    if t == 10:
        return enc.encode(m.SetMode(mode=m.Mode.TORQUE))
    if 10 < t < 500 and t % 4 == 1:
        return enc.encode(m.TorqueSetpoint(telemetry_seq=last_seq,
                                           tendon_torque=[200 + t % 300, 300, 250, 400]))
    if t == 300:
        return enc.encode(m.Ping(token=t))
    if t == 800:
        return enc.encode(m.Reset(magic=m.RESET_MAGIC))
    if t == 820:
        return enc.encode(m.Hello(protocol_major=m.PROTOCOL_VERSION_MAJOR,
                                  protocol_minor=m.PROTOCOL_VERSION_MINOR,
                                  schema_hash=m.SCHEMA_HASH))
    if t == 830:
        return enc.encode(m.SetMode(mode=m.Mode.VELOCITY))
    if 830 < t < 1100 and t % 4 == 3:
        return enc.encode(m.VelocityCommand(telemetry_seq=last_seq,
                                            motor_velocity=[900, -900, 400, -400]))
    return b""


@pytest.mark.parametrize("kind", ["c", "c-host"])
def test_board_with_firmware_c_is_the_python_boards(kind: str) -> None:
    """Two lockstep boards, one seed, one host script: identical TX bytes, motor commands and
    tendon tensions every tick, through a RESET."""
    need("unicorn" if kind == "c" else "host")
    boards = [EmulatedBoard(seed=5, lockstep=True, firmware=f) for f in ("py", kind)]
    encs = [FrameEncoder(9), FrameEncoder(9)]
    dec = StreamDecoder()
    last_seq = 0
    for t in range(1200):
        for b, enc in zip(boards, encs, strict=True):
            b.feed_rx(_host_script(enc, t, last_seq))
            b.step(1)
        tx = [b.take_tx() for b in boards]
        assert tx[0] == tx[1], f"tick {t}"
        assert boards[0].hal.motor_velocity_mrad_s == boards[1].hal.motor_velocity_mrad_s
        assert boards[0].hal.motors_enabled == boards[1].hal.motors_enabled
        assert boards[0].firmware.mode == boards[1].firmware.mode
        for seq, msg in dec.feed(tx[0]):
            if isinstance(msg, m.Telemetry):
                last_seq = seq
    assert boards[0].resets == boards[1].resets == 1
    assert list(boards[0].truth().tension_n) == list(boards[1].truth().tension_n)
    assert (boards[0].firmware.decoder.stats.as_dict()
            == boards[1].firmware.decoder.stats.as_dict())


def test_an_emulator_error_is_a_board_fault(capsys: pytest.CaptureFixture[str]) -> None:
    """An unmapped fetch and a runaway call stop the emulated MCU: motors cut and stopped, one
    JSON line on stderr, the board keeps stepping (silent), no traceback."""
    need("unicorn")
    board = EmulatedBoard(seed=1, firmware="c")
    board.step(5)
    target = board._c_target
    assert isinstance(target, firmware_c.UnicornTarget)
    target.entry = 0x4000_0000  # a peripheral address: not mapped
    board.step(3)
    fw = board.firmware
    assert isinstance(fw, firmware_c.CFirmware)
    assert fw.fault_reason is not None and "emulator error" in fw.fault_reason
    assert not board.hal.motors_enabled and board.hal.motor_velocity_mrad_s == [0, 0, 0, 0]
    event = json.loads(capsys.readouterr().err.strip().splitlines()[-1])
    assert event["event"] == "firmware_fault"
    board.take_tx()
    board.step(10)
    assert board.take_tx() == b""
    # a runaway: an instruction budget no tick fits in
    board2 = EmulatedBoard(seed=1, firmware="c")
    t2 = board2._c_target
    assert isinstance(t2, firmware_c.UnicornTarget)
    t2.max_instructions = 50
    board2.step(2)
    fw2 = board2.firmware
    assert isinstance(fw2, firmware_c.CFirmware)
    assert fw2.fault_reason is not None and fw2.fault_reason.startswith("runaway")


def test_aecom_and_the_board_name_the_same_firmwares() -> None:
    assert boardproc.FIRMWARES == firmware_c.FIRMWARES


def _run(out: Path, firmware: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "aecom.cli", "run", "determinism", "--seed",
                             "1", "--jobs", "1", "--no-recording", "--no-figures",
                             "--firmware", firmware, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)


def test_aecom_run_with_firmware_c_gives_the_pythons_results(tmp_path: Path) -> None:
    """`aecom run determinism --seed 1` (lockstep, 4.2 board seconds) with --firmware c and
    --firmware py, side by side: the same series.json, truth.jsonl and result.json, byte for
    byte."""
    need("unicorn")
    procs = {fw: _run(tmp_path / fw, fw) for fw in ("py", "c")}
    digests = {}
    for fw, proc in procs.items():
        out, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, out
        folder = tmp_path / fw / "determinism"
        digests[fw] = {f: hashlib.sha256((folder / f).read_bytes()).hexdigest()
                       for f in ("series.json", "truth.jsonl", "result.json")}
    assert digests["c"] == digests["py"]


def test_the_full_conformance_run_passes_on_the_elf(tmp_path: Path) -> None:
    """`aecom-conformance` (every default check) against `aecom-board --firmware c` in real
    time: every check passes; the one skip accepted is the checker's own "board overloaded"
    verdict on a timing its missed ticks account for (unicorn costs more per tick than
    firmware_py, so a loaded host shows it first), as for the qemu board."""
    need("unicorn")
    report = tmp_path / "conformance.json"
    with launch_board("--firmware", "c", cwd=ROOT) as proc:
        res = subprocess.run([sys.executable, "-m", "aecom.conformance", "--json", str(report),
                              "--port", proc.url, "--timeout-scale", "3"],
                             capture_output=True, text=True, timeout=300, cwd=ROOT)
    checks = json.loads(report.read_text())["checks"]
    assert [c["name"] for c in checks] == list(DEFAULT_CHECKS), res.stdout
    bad = [f"{c['name']} {c['status']}: {c['measured']}" for c in checks
           if not (c["status"] == "PASS" or (c["status"] == "SKIP" and all(
               i["status"] != "SKIP" or "board overloaded" in i["measured"]
               for i in c["items"])))]
    assert not bad, "\n".join(bad) + res.stderr
