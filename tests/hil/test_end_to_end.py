"""The end-to-end suite: one set of tests for the emulated board and a real one.

Nothing here imports the board's code: the daemon reaches it through pyserial, whatever the
port is. With `--board-port /dev/ttyACM0` the same tests run against a real STM32 board.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

import pytest
import structlog

from host_daemon.config import load_config
from host_daemon.daemon import Daemon
from host_daemon.session import BoardSession
from host_daemon.trajectory import Hold
from protocol import messages as m
from tests.hil.conftest import Board


@pytest.fixture
def log() -> Any:
    return structlog.get_logger("hil")


async def test_handshake_and_telemetry(board: Board, log: Any) -> None:
    session = BoardSession(board.url, logger=log)
    got: list[m.Telemetry] = []
    session.on_telemetry = lambda seq, t, rx: got.append(t)
    info = await session.connect()
    try:
        assert info.schema_hash == m.SCHEMA_HASH
        assert info.capabilities & m.CapabilitiesFlag.TORQUE_SENSING
        await asyncio.sleep(0.5)
        assert len(got) > 20
        assert session.counters()["bad_crc"] == 0
    finally:
        session.close()


async def test_initialization_and_a_held_bend(board: Board, log: Any) -> None:
    daemon = Daemon(board.url, load_config(), logger=log)
    await daemon.start()
    try:
        await daemon.set_run_mode("init")
        assert await daemon.wait_for(lambda: daemon.initialized, 30)
        slack = daemon.stats.slack_events
        daemon.set_target(Hold(math.radians(25), 0.0))
        await asyncio.sleep(4.0)
        assert math.degrees(daemon.state.theta_rad) == pytest.approx(25, abs=3)
        assert daemon.stats.slack_events == slack
    finally:
        await daemon.stop()


async def test_the_board_holds_when_the_host_goes_quiet(board: Board, log: Any) -> None:
    session = BoardSession(board.url, logger=log)
    events: list[Any] = []
    session.on_message = events.append
    await session.connect()
    try:
        await session.request(m.SetMode(mode=m.Mode.TORQUE))
        await asyncio.sleep(0.5)  # no setpoints, no heartbeats
        watchdog = [e for e in events if isinstance(e, m.FaultEvent)
                    and e.fault_code == m.FaultCode.WATCHDOG]
        assert watchdog and watchdog[0].mode_after == m.Mode.HOLD
        await session.request(m.SetMode(mode=m.Mode.IDLE))
    finally:
        session.close()
