"""Fixtures: an emulated board in its own process, reached only through its port."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import structlog

from aecom import boardproc


class BoardProcess(boardproc.BoardProcess):
    """`aecom.boardproc.BoardProcess` that always writes a truth file."""

    @property
    def truth(self) -> Path:
        assert self.truth_path is not None
        return self.truth_path


def start_board(tmp_path: Path, *args: str, name: str = "truth.jsonl") -> BoardProcess:
    """The emulated board with the truth file `tmp_path/name`."""
    return BoardProcess(boardproc.board_command("--truth", str(tmp_path / name), *args))


@pytest.fixture
def board_factory(tmp_path: Path) -> Iterator[list[BoardProcess]]:
    boards: list[BoardProcess] = []
    yield boards
    for b in boards:
        b.stop()


@pytest.fixture
def log() -> structlog.types.FilteringBoundLogger:
    return structlog.get_logger("test")
