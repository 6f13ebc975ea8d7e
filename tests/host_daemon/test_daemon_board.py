"""The daemon against the emulated board over a pty (lockstep where timing matters)."""

from __future__ import annotations

import asyncio
import json
import math
import os
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest

from host_daemon.config import load_config
from host_daemon.daemon import Daemon
from host_daemon.session import BoardSession, NoAnswerError, VersionMismatchError
from host_daemon.trajectory import Hold
from host_daemon.transport import TransportError
from protocol import messages as m
from protocol.framing import FrameEncoder, StreamDecoder
from tests.host_daemon.conftest import BoardProcess, start_board


async def test_handshake_over_the_pty(tmp_path: Path, board_factory: list[BoardProcess],
                                      log: Any) -> None:
    board = start_board(tmp_path)
    board_factory.append(board)
    session = BoardSession(board.url, logger=log)
    info = await session.connect()
    assert info.schema_hash == m.SCHEMA_HASH and session.ready
    assert session.parameters is not None
    await asyncio.sleep(0.2)
    assert session.counters()["frames_ok"] > 20
    session.close()


async def test_cascaded_reaches_the_target_with_260_g_and_no_slack(
        tmp_path: Path, board_factory: list[BoardProcess], log: Any) -> None:
    board = start_board(tmp_path, "--clock", "lockstep", "--payload-kg", "0.26", "--seed", "4")
    board_factory.append(board)
    daemon = Daemon(board.url, load_config(), logger=log)
    await daemon.start()
    try:
        await daemon.set_run_mode("init")
        assert await daemon.wait_for(lambda: daemon.initialized, 60)
        slack_before = daemon.stats.slack_events
        daemon.set_target(Hold(math.radians(45), math.radians(90)))
        assert await daemon.wait_for(lambda: daemon.state.time_s - daemon.target_t0 > 8, 120)
        st = daemon.state
        assert math.degrees(st.theta_rad) == pytest.approx(45, abs=1.5)
        assert math.degrees(st.phi_rad) == pytest.approx(90, abs=3)
        assert daemon.stats.slack_events == slack_before
        assert not st.slack
    finally:
        await daemon.stop()
        board.stop()
    truth = json.loads(board.truth.read_text().splitlines()[-1])
    assert math.degrees(truth["theta_rad"]) == pytest.approx(45, abs=3)
    assert min(truth["tension_n"]) > 1.0


async def test_reconnects_when_the_port_disappears_and_comes_back(
        tmp_path: Path, board_factory: list[BoardProcess], log: Any) -> None:
    link = str(tmp_path / "board-port")
    first = start_board(tmp_path, "--link", link)
    board_factory.append(first)
    daemon = Daemon(link, load_config(), logger=log)
    await daemon.start()
    try:
        await daemon.set_run_mode("init")
        await asyncio.sleep(0.3)
        first.stop()
        assert await daemon.wait_for(lambda: not daemon.session.ready, 5)
        second = start_board(tmp_path, "--link", link, name="truth2.jsonl")
        board_factory.append(second)
        assert await daemon.wait_for(lambda: daemon.session.stats.reconnects == 1, 5)
        assert await daemon.wait_for(lambda: daemon.session.ready, 2)
        assert daemon.session.stats.resets_detected == 0  # a new board, not a reset
        # the daemon re-initializes the new board and keeps its own state
        assert await daemon.wait_for(lambda: daemon.state.mode == m.Mode.TORQUE, 5)
        assert daemon.stats.cycles > 0
    finally:
        await daemon.stop()


async def test_an_initialized_arm_behind_a_new_board_is_initialized_again(
        tmp_path: Path, board_factory: list[BoardProcess], log: Any) -> None:
    """The port comes back with another boot behind it (its clock restarted, IDLE): the first
    telemetry tells, and the daemon starts over from INIT rather than resuming."""
    link = str(tmp_path / "board-port")
    first = start_board(tmp_path, "--link", link)
    board_factory.append(first)
    daemon = Daemon(link, load_config(), logger=log)
    events: list[str] = []
    daemon.event_listeners.append(lambda name, payload: events.append(name))
    await daemon.start()
    try:
        await daemon.set_run_mode("init")
        assert await daemon.wait_for(lambda: daemon.initialized, 20)
        await asyncio.sleep(1.0)  # the new board's clock starts below this one's
        first.stop()
        assert await daemon.wait_for(lambda: not daemon.session.ready, 5)
        second = start_board(tmp_path, "--link", link, name="truth2.jsonl")
        board_factory.append(second)
        assert await daemon.wait_for(lambda: "reinitializing" in events, 5)
        assert "resuming_after_reconnect" not in events
        assert await daemon.wait_for(lambda: daemon.initialized, 20)
        assert daemon.state.mode == m.Mode.TORQUE
    finally:
        await daemon.stop()


def fake_board(fd: int, schema_hash: int, stop: threading.Event) -> None:
    """A board built from another catalogue: answers HELLO with NACK + its BOARD_INFO."""
    enc, dec = FrameEncoder(), StreamDecoder()
    os.set_blocking(fd, False)
    while not stop.is_set():
        try:
            data = os.read(fd, 4096)
        except BlockingIOError:
            stop.wait(0.005)
            continue
        except OSError:
            return
        for seq, msg in dec.feed(data):
            if isinstance(msg, m.Hello):
                os.write(fd, enc.encode(m.Nack(command_id=msg.MSG_ID, command_seq=seq,
                                               error=m.Error.SCHEMA_MISMATCH, detail=0x0107)))
                os.write(fd, enc.encode(m.BoardInfo(
                    protocol_major=1, protocol_minor=7, schema_hash=schema_hash,
                    firmware_version=0x020000, board_id=7, capabilities=0, tick_rate_hz=1000,
                    telemetry_rate_hz=250, watchdog_timeout_ms=100, reset_cause=0)))


def pty_pair() -> tuple[int, str]:
    import tty
    master, slave = os.openpty()
    tty.setraw(slave)
    return master, os.ttyname(slave)


async def test_version_mismatch_is_refused_naming_both_versions(log: Any) -> None:
    master, path = pty_pair()
    stop = threading.Event()
    t = threading.Thread(target=fake_board, args=(master, 0xDEADBEEF, stop), daemon=True)
    t.start()
    try:
        with pytest.raises(VersionMismatchError) as e:
            await BoardSession(path, logger=log).connect()
        text = str(e.value)
        assert "protocol 1.7 (schema 0xDEADBEEF)" in text
        assert f"schema 0x{m.SCHEMA_HASH:08X}" in text
    finally:
        stop.set()
        t.join()


async def test_silent_board_and_busy_port_are_clear_errors(log: Any) -> None:
    master, path = pty_pair()
    silent = BoardSession(path, logger=log, handshake_timeout_s=0.05, handshake_attempts=2)
    with pytest.raises(NoAnswerError, match="no answer to HELLO"):
        await silent.connect()
    holder = BoardSession(path, logger=log)
    holder._open()
    try:
        with pytest.raises(TransportError, match="busy"):
            await BoardSession(path, logger=log).connect()
    finally:
        holder.close()
        os.close(master)


def test_cli_reports_a_missing_port() -> None:
    proc = subprocess.run([sys.executable, "-m", "host_daemon.cli", "--port", "/dev/nope"],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and "no such port" in proc.stderr


async def test_wall_clock_cycles_answer_telemetry_and_deadlines_cover_a_silent_link(
        tmp_path: Path, board_factory: list[BoardProcess], log: Any) -> None:
    """Real time at 250 Hz: each period's cycle runs as its telemetry is read (one answer
    per telemetry frame, none twice); while the board's link is stalled (300 ms from board
    second 2) no telemetry comes, and the deadlines run the cycles instead."""
    board = start_board(tmp_path, "--fault", "stall_link:s=0.3@2.0")
    board_factory.append(board)
    daemon = Daemon(board.url, load_config(), logger=log, rate_hz=250, clock="wall")
    await daemon.start()
    try:
        assert await daemon.wait_for(lambda: daemon.state.time_s > 1.5, 10)
        before = (daemon.stats.arrival_cycles, daemon.stats.deadline_cycles,
                  daemon.state.samples)
        assert before[0] > 0.8 * daemon.stats.cycles
        assert await daemon.wait_for(lambda: daemon.state.time_s > 3.0, 10)
        arrival = daemon.stats.arrival_cycles - before[0]
        deadline = daemon.stats.deadline_cycles - before[1]
        samples = daemon.state.samples - before[2]
        assert arrival <= samples  # one answer per telemetry frame at most
        assert deadline >= 0.3 * 250 * 0.8  # the stall's periods were covered by deadlines
        assert daemon.stats.cycles == daemon.stats.arrival_cycles + daemon.stats.deadline_cycles
        assert daemon.stats.answer_us and sorted(daemon.stats.answer_us)[
            len(daemon.stats.answer_us) // 2] < 4000  # answered within the period it came
    finally:
        await daemon.stop()
