"""The C firmware on qemu's STM32F405 (`-M netduinoplus2`), its USART1 on a pty: the one way
the tests and a developer boot the ELF of `firmware_c/port/qemu_netduinoplus2/` and learn
where to reach it (docs/firmware.md, "The qemu board").

    with start_qemu(elf) as board:
        run_host(board.pty)       # /dev/pts/N, the board's UART (any baud: qemu ignores it)

    python -m aecom.qemu_board --elf build/qemu_netduinoplus2.elf   # prints the pty, runs

qemu prints the pty it made ("char device redirected to /dev/pts/N"); `start_qemu` waits for
that line, then for the firmware's first valid frame on the pty (the proof that it booted),
and keeps a slave descriptor of the pty open without reading it: without any open slave
qemu's pty backend drops the guest's bytes and looks for a reader only once a second, so a
host opening the port would miss the first second of it. `stop` ends qemu by its PID
(SIGTERM, then SIGKILL). Only the process is started here: nothing of sim_board or
firmware_py is imported (aecom's room).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path
from types import TracebackType

from protocol import argtypes
from protocol.framing import StreamDecoder

QEMU = "qemu-system-arm"
MACHINE = "netduinoplus2"
#: where `make -C firmware_c/port/qemu_netduinoplus2` puts the ELF
DEFAULT_ELF = Path(__file__).resolve().parents[1] / "firmware_c" / "port" / \
    "qemu_netduinoplus2" / "build" / "qemu_netduinoplus2.elf"
PTY_LINE = re.compile(r"char device redirected to (/dev/pts/\d+) \(label serial0\)")
#: how long qemu may take to print its pty, and the firmware to send its first frame
START_TIMEOUT_S = 10.0
FIRST_FRAME_TIMEOUT_S = 5.0
STOP_TIMEOUT_S = 3.0


class QemuStartError(RuntimeError):
    """qemu did not start, printed no pty, or the firmware sent nothing valid."""


def qemu_command(elf: Path, qemu: str = QEMU) -> list[str]:
    """The command line: the machine, no display or monitor, USART1 on a new pty."""
    return [qemu, "-M", MACHINE, "-nographic", "-monitor", "none", "-serial", "pty",
            "-kernel", str(elf)]


class QemuBoard:
    """A running qemu: its `pty`, its `pid`, the last lines it printed (`log`)."""

    def __init__(self, proc: subprocess.Popen[bytes], pty: str, log: deque[str]) -> None:
        self.proc = proc
        self.pty = pty
        self.pid = proc.pid
        self.log = log
        self._hold: int | None = None

    def hold_pty(self, timeout_s: float = FIRST_FRAME_TIMEOUT_S) -> int:
        """Opens the pty, reads until the firmware's first valid frame (or raises), and keeps
        the descriptor open unread; returns the bytes read."""
        fd = os.open(self.pty, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self._hold = fd
        dec = StreamDecoder()
        deadline = time.monotonic() + timeout_s
        n = 0
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                break
            ready, _, _ = select.select([fd], [], [], 0.05)
            if not ready:
                continue
            with contextlib.suppress(BlockingIOError):
                data = os.read(fd, 4096)
                n += len(data)
                if dec.feed(data):
                    return n
        raise QemuStartError(f"no valid frame on {self.pty} within {timeout_s:.0f} s "
                             f"({n} bytes): {self.reason()}")

    def reason(self) -> str:
        """Why it stopped (or that it runs), with its last line."""
        code = self.proc.poll()
        last = self.log[-1] if self.log else "(no output)"
        state = "running" if code is None else f"exited with status {code}"
        return f"qemu {state}; last line: {last}"

    def stop(self) -> int | None:
        """Ends qemu by its PID: SIGTERM, then SIGKILL; returns its exit status."""
        if self._hold is not None:
            with contextlib.suppress(OSError):
                os.close(self._hold)
            self._hold = None
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGTERM)
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.pid, signal.SIGKILL)
                self.proc.wait(STOP_TIMEOUT_S)
        return self.proc.returncode

    def __enter__(self) -> QemuBoard:
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()


def _pump(stream: object, log: deque[str], found: threading.Event,
          pty: list[str]) -> None:
    """Reads qemu's output lines (so its pipe never fills), noting the pty line."""
    for raw in iter(stream.readline, b""):  # type: ignore[attr-defined]
        line = raw.decode(errors="replace").rstrip()
        log.append(line)
        m = PTY_LINE.search(line)
        if m and not pty:
            pty.append(m.group(1))
            found.set()
    found.set()


def start_qemu(elf: Path, *, qemu: str = QEMU, timeout_s: float = START_TIMEOUT_S,
               wait_frame: bool = True) -> QemuBoard:
    """Boots `elf` on qemu's netduinoplus2; returns once its pty is known (and, with
    `wait_frame`, once the firmware's first frame came and the pty is held open)."""
    exe = shutil.which(qemu)
    if exe is None:
        raise QemuStartError(f"{qemu} not found (Debian: apt-get install qemu-system-arm)")
    if not elf.is_file():
        raise QemuStartError(f"{elf}: no such file (make -C firmware_c/port/qemu_netduinoplus2)")
    proc = subprocess.Popen(qemu_command(elf, exe), stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    log: deque[str] = deque(maxlen=20)
    found = threading.Event()
    pty: list[str] = []
    threading.Thread(target=_pump, args=(proc.stdout, log, found, pty), daemon=True,
                     name="qemu-output").start()
    found.wait(timeout_s)
    board = QemuBoard(proc, pty[0] if pty else "", log)
    try:
        if not pty:
            raise QemuStartError(f"no pty within {timeout_s:.0f} s: {board.reason()} "
                                 f"({' '.join(qemu_command(elf, exe))})")
        if wait_frame:
            board.hold_pty()
    except BaseException:
        board.stop()
        raise
    return board


@argtypes.validator("an executable (a path, or a name on PATH)")
def executable(text: str) -> str:
    """A program that can be run: its path."""
    found = shutil.which(text)
    if found is None:
        raise argparse.ArgumentTypeError(f"{text}: no such executable (on PATH or as a path)")
    return found


def build_parser() -> argparse.ArgumentParser:
    ap = argtypes.ArgumentParser(
        prog="python -m aecom.qemu_board",
        description="Boots the C firmware on qemu's netduinoplus2 (STM32F405) and prints the "
        "pty of its UART (USART1) as the first line; runs until interrupted or --duration.")
    ap.add_argument("--elf", type=argtypes.existing_file, default=None,
                    help="the firmware ELF (default: firmware_c/port/qemu_netduinoplus2/"
                    "build/qemu_netduinoplus2.elf, made by make -C that folder)")
    ap.add_argument("--qemu", type=executable, default=QEMU,
                    help=f"the qemu binary (default {QEMU}, found on PATH)")
    ap.add_argument("--duration", type=argtypes.finite_float(0, 1e6, lo_open=True),
                    default=None, metavar="S", help="stop after S seconds (default: never)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    elf: Path = args.elf if args.elf is not None else DEFAULT_ELF
    try:
        board = start_qemu(elf, qemu=args.qemu)
    except QemuStartError as e:
        print(f"aecom.qemu_board: {e}", file=sys.stderr)
        return 2
    print(board.pty, flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stop.wait(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        board.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
