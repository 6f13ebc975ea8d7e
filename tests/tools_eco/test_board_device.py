"""`aecom-board --device PATH`: the emulated board on an existing serial device, as on a
null-modem cable to a second machine: a pty pair stands in for the cable (os.openpty, and
socat's two linked ptys when socat is installed)."""

from __future__ import annotations

import os
import select
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aecom.boardproc import launch_board
from protocol import messages as m
from protocol.framing import FrameEncoder, StreamDecoder
from protocol.handshake import own_hello


def _frames_until(fd: int, want: type[m.Message], timeout_s: float,
                  also: type[m.Message] | None = None) -> list[m.Message]:
    """Frames read until one of type `want` (and one of type `also`) came, or the timeout."""
    dec = StreamDecoder()
    got: list[m.Message] = []
    deadline = time.monotonic() + timeout_s
    wanted = (want,) if also is None else (want, also)
    while time.monotonic() < deadline and \
            not all(any(isinstance(x, w) for x in got) for w in wanted):
        ready, _, _ = select.select([fd], [], [], 0.2)
        if ready:
            got += [msg for _, msg in dec.feed(os.read(fd, 4096))]
    return got


def test_the_board_answers_hello_on_an_existing_device() -> None:
    """The board opens the device by its path (the pty's slave end, which the test's side
    of the 'cable', the master, talks through)."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    with launch_board("--device", path, "--clock", "realtime") as board:
        assert board.url == path  # what it prints first: the device itself
        os.write(master, FrameEncoder().encode(own_hello()))
        # (the ACK and BOARD_INFO may come in separate reads, in either order)
        got = _frames_until(master, m.BoardInfo, 30, also=m.Ack)
        assert any(isinstance(x, m.BoardInfo) and x.schema_hash == m.SCHEMA_HASH for x in got)
        assert any(isinstance(x, m.Ack) and x.command_id == m.Hello.MSG_ID for x in got)
    os.close(master)
    os.close(slave)
    assert board.stats is not None and board.stats["ticks"] > 0


@pytest.mark.skipif(shutil.which("socat") is None, reason="socat is not installed")
def test_daemon_and_board_over_a_socat_null_modem(tmp_path: Path) -> None:
    """Two linked ptys (socat), the board on one end with --device, the daemon on the
    other: the loop closes and the arm initializes."""
    a, b = tmp_path / "board-end", tmp_path / "host-end"
    socat = subprocess.Popen(["socat", f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"],
                             stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 20
        while not (a.exists() and b.exists()):
            assert time.monotonic() < deadline, "socat made no ptys"
            time.sleep(0.05)
        with launch_board("--device", str(a), "--clock", "lockstep", "--seed", "2"):
            run = subprocess.run([sys.executable, "-m", "host_daemon.cli", "--port", str(b),
                                  "--init", "--duration-s", "4", "--log-format", "json"],
                                 capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr[-2000:]
        assert '"event": "session_ready"' in run.stderr
        assert '"event": "initialized"' in run.stderr
    finally:
        socat.terminate()
        socat.wait(timeout=10)


def test_device_that_is_not_a_tty_is_one_line_exit_2() -> None:
    run = subprocess.run([sys.executable, "-m", "sim_board.cli", "--device", "/dev/null",
                          "--clock", "fast", "--duration", "0.01"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert run.stderr.count("\n") == 1 and "not a serial device" in run.stderr
