"""`aecom.boardproc`: the one way to start the emulated board as a process."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import serial

from aecom.boardproc import BoardProcess, BoardStartError, launch_board, parse_board_stats


def test_a_board_that_exits_at_once_is_one_clear_error() -> None:
    with pytest.raises(BoardStartError) as info:
        launch_board("--fault", "corrupt:q=1")
    msg = str(info.value)
    assert "did not start" in msg and "exit code 2" in msg and "unknown argument 'q'" in msg
    assert "sim_board.cli" in msg  # the command, to run by hand


def test_a_board_that_prints_no_url_in_time_is_killed_and_named() -> None:
    cmd = [sys.executable, "-c", "import time; time.sleep(60)"]
    with pytest.raises(BoardStartError) as info:
        BoardProcess(cmd, start_timeout_s=0.5)
    assert "no URL within 0.5 s" in str(info.value)


def test_stop_ends_the_board_by_pid_and_returns_its_counters(tmp_path: Path) -> None:
    truth = tmp_path / "truth.jsonl"
    with launch_board("--clock", "fast", truth=truth) as board:
        assert board.url.startswith("/dev/pts/") and board.pid == board.proc.pid
        assert board.truth_path == truth
        # its telemetry: the board has ticked (a stop at once may come before its first tick)
        with serial.serial_for_url(board.url, timeout=10) as port:
            assert port.read(1)
    assert board.proc.returncode is not None and not board.died
    assert board.stats is not None and board.stats["ticks"] > 0
    assert not board.dir.exists()


def test_a_stop_right_after_the_url_still_gives_the_counters() -> None:
    """The board's SIGTERM handler is in place before it prints its URL: a launcher that stops
    it at once gets its BOARD_STATS, not a board killed by the default action (7 of 20 such
    stops were, under two CPU hogs, when the handler came after the URL)."""
    for _ in range(3):
        with launch_board("--clock", "fast") as board:
            pass
        assert board.proc.returncode == 0 and board.stats is not None, board.proc.returncode


def test_board_stats_are_the_last_stats_line() -> None:
    text = 'x\nBOARD_STATS {"t_s": 1}\n{"event": "unplug"}\nBOARD_STATS {"t_s": 2}\n'
    assert parse_board_stats(text) == {"t_s": 2}
    assert parse_board_stats("nothing") is None
