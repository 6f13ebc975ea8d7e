"""Fixtures: an emulated board in its own process, reached only through its port."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import structlog


@dataclass
class BoardProcess:
    url: str
    truth: Path
    proc: subprocess.Popen[str]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def start_board(tmp_path: Path, *args: str, name: str = "truth.jsonl") -> BoardProcess:
    truth = tmp_path / name
    proc = subprocess.Popen([sys.executable, "-m", "sim_board.cli", "--truth", str(truth),
                             *args], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    url = proc.stdout.readline().strip()
    assert url, "the board printed no port"
    return BoardProcess(url, truth, proc)


@pytest.fixture
def board_factory(tmp_path: Path) -> Iterator[list[BoardProcess]]:
    boards: list[BoardProcess] = []
    yield boards
    for b in boards:
        b.stop()


@pytest.fixture
def log() -> structlog.types.FilteringBoundLogger:
    return structlog.get_logger("test")
