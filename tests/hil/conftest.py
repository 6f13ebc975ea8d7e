"""The board for the end-to-end suite: a real one (--board-port) or the emulated one, over
each way a cable can look: the board's own pty, a socat-linked pty pair (a null-modem cable),
and socket://."""

from __future__ import annotations

import shutil
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from aecom.boardproc import BoardProcess, launch_board


@dataclass
class Board:
    url: str
    emulated: bool
    truth: Path | None


def _start(tmp_path: Path, *extra: str) -> tuple[BoardProcess, str]:
    proc = launch_board(*extra, truth=tmp_path / "truth.jsonl")
    return proc, proc.url


def _stop(*procs: subprocess.Popen[str] | BoardProcess | None) -> None:
    for p in procs:
        if isinstance(p, BoardProcess):
            p.stop()
        elif p is not None and p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


TRANSPORTS = ["pty", "socat", "socket"]


@pytest.fixture(params=TRANSPORTS)
def board(request: pytest.FixtureRequest, tmp_path: Path,
          real_board_port: str | None) -> Iterator[Board]:
    if real_board_port:
        if request.param != "pty":
            pytest.skip("a real board is reached through its own port only")
        yield Board(real_board_port, emulated=False, truth=None)
        return
    cable: subprocess.Popen[str] | None = None
    if request.param == "socket":
        proc, url = _start(tmp_path, "--tcp", "127.0.0.1:0")
    else:
        proc, url = _start(tmp_path)
        if request.param == "socat":
            if shutil.which("socat") is None:
                _stop(proc)
                pytest.skip("socat is not installed")
            link = tmp_path / "cable"
            cable = subprocess.Popen(["socat", f"{url},raw,echo=0",
                                      f"pty,raw,echo=0,link={link}"], text=True)
            for _ in range(200):
                if link.exists():
                    break
                time.sleep(0.01)
            url = str(link)
    try:
        yield Board(url, emulated=True, truth=tmp_path / "truth.jsonl")
    finally:
        _stop(cable, proc)
