"""`mem://NAME` (host_daemon.urlhandlers.protocol_mem): a connected pair, pyserial's read and
write semantics, the end of the link, and the daemon, the session and the conformance checker
on it."""

from __future__ import annotations

import asyncio
import json
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import serial

from aecom.conformance import cli as conformance_cli
from host_daemon import cli as daemon_cli
from host_daemon.config import load_config
from host_daemon.daemon import Daemon
from host_daemon.session import BoardSession
from host_daemon.transport import SerialTransport, Transport, TransportError, open_port
from host_daemon.urlhandlers import SCHEMES
from host_daemon.urlhandlers.peer import ScriptedBoard
from host_daemon.urlhandlers.protocol_mem import fresh_url
from protocol import argtypes
from protocol import messages as m
from tests.host_daemon.fakeboard import FakeBoard, board_info
from tests.host_mqtt.helpers import RecordingLogger


def _pair(**kw: Any) -> tuple[Any, Any]:
    url = fresh_url("t")
    return serial.serial_for_url(url, **kw), serial.serial_for_url(url, **kw)


def test_two_opens_of_a_name_are_the_two_ends_of_a_pair_not_an_echo() -> None:
    a, b = _pair(timeout=0.2)
    try:
        a.write(b"to b")
        b.write(b"to a")
        assert b.read(4) == b"to b" and a.read(4) == b"to a"
        assert a.read(1) == b""  # nothing of its own came back (loop:// would echo)
        a.write(b"xyz")
        time.sleep(0.01)
        assert b.in_waiting == 3
        b.reset_input_buffer()
        assert b.in_waiting == 0
    finally:
        a.close()
        b.close()


def test_a_third_open_starts_a_new_pair() -> None:
    url = fresh_url("three")
    a, b = serial.serial_for_url(url, timeout=0.1), serial.serial_for_url(url, timeout=0.1)
    c, d = serial.serial_for_url(url, timeout=0.1), serial.serial_for_url(url, timeout=0.1)
    try:
        a.write(b"1")
        c.write(b"2")
        assert b.read(1) == b"1" and d.read(1) == b"2" and b.read(1) == b""
    finally:
        for p in (a, b, c, d):
            p.close()


def test_reads_honour_pyserial_timeouts() -> None:
    a, b = _pair(timeout=0)
    try:
        assert b.read(10) == b""  # timeout 0: what is there now, at once
        a.write(b"abc")
        time.sleep(0.01)
        assert b.read(10) == b"abc"
        b.timeout = 0.05
        t0 = time.monotonic()
        assert b.read(10) == b""
        assert time.monotonic() - t0 >= 0.04  # waited for its timeout, then gave up
        b.timeout = None  # blocks until the bytes come (from another thread)
        threading.Timer(0.05, a.write, (b"late",)).start()
        assert b.read(4) == b"late"
    finally:
        a.close()
        b.close()


def test_many_threads_write_whole_chunks_to_one_end() -> None:
    a, b = _pair(timeout=1.0, write_timeout=None)
    try:
        def writer(tag: int) -> None:
            for _ in range(200):
                a.write(bytes([tag]) * 8)

        threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        got = b.read(4 * 200 * 8)
        for t in threads:
            t.join()
        assert len(got) == 6400 and sorted(set(got)) == [0, 1, 2, 3]
        assert all(len(set(got[i:i + 8])) == 1 for i in range(0, len(got), 8))
    finally:
        a.close()
        b.close()


def test_closing_an_end_ends_the_link_and_a_lone_end_frees_its_name() -> None:
    a, b = _pair(timeout=0.1)
    a.write(b"last")
    a.close()
    assert b.read(10) == b"last"  # what was sent still arrives, then the end
    with pytest.raises(serial.SerialException, match="other end closed"):
        b.read(1)
    b.close()
    url = fresh_url("lone")
    lone = serial.serial_for_url(url)
    lone.close()  # nobody came: the next two opens are a new pair
    c, d = serial.serial_for_url(url, timeout=0.1), serial.serial_for_url(url, timeout=0.1)
    c.write(b"ok")
    assert d.read(2) == b"ok"
    c.close()
    d.close()


@pytest.mark.parametrize("url", ["mem://", "mem://x?opt=1"])
def test_a_bad_mem_url_is_one_clear_error(url: str) -> None:
    with pytest.raises(TransportError, match="expected mem://NAME"):
        open_port(url, 921600)


def test_the_command_lines_accept_mem_urls() -> None:
    assert "mem" in SCHEMES and "mem" in argtypes.PORT_SCHEMES
    assert argtypes.port_url("mem://bench") == "mem://bench"
    assert daemon_cli.build_parser().parse_args(["--port", "mem://x"]).port == "mem://x"


async def test_the_transport_reads_and_writes_a_mem_end_through_its_descriptor() -> None:
    url = fresh_url("direct")
    peer = serial.serial_for_url(url, timeout=1.0)
    got: list[bytes] = []
    lost: list[Exception | None] = []
    transport: Transport = SerialTransport(url, 921600, got.append, lost.append)
    transport.open()
    try:
        assert isinstance(transport, SerialTransport) and transport._direct
        transport.write(b"to the board")
        assert peer.read(12) == b"to the board"
        peer.write(b"from the board")
        await _until(lambda: got)
        assert b"".join(got) == b"from the board"
        peer.close()
        await _until(lambda: lost)
        assert len(lost) == 1 and not transport.is_open
    finally:
        transport.close()


async def _until(done: Any, timeout_s: float = 2.0) -> None:
    end = time.monotonic() + timeout_s
    while not done() and time.monotonic() < end:
        await asyncio.sleep(0.005)


async def test_the_session_takes_its_transport_from_the_factory() -> None:
    url = fresh_url("factory")
    made: list[tuple[str, int]] = []

    def factory(u: str, baud: int, on_bytes: Any, on_lost: Any) -> Transport:
        made.append((u, baud))
        return SerialTransport(u, baud, on_bytes, on_lost)

    board = ScriptedBoard(url).open()
    s = BoardSession(url, 115200, logger=RecordingLogger(), transport_factory=factory)
    try:
        info = await s.connect()
        assert made == [(url, 115200)] and s.ready and info.board_id == board.info.board_id
        ack = await s.request(m.SetMode(mode=m.Mode.TORQUE))
        assert isinstance(ack, m.Ack) and board.mode == m.Mode.TORQUE
        assert [type(x) for x in board.messages()][:2] == [m.Hello, m.SetMode]
    finally:
        s.close()
        board.close()


async def test_the_daemon_reconnects_when_the_far_end_of_a_mem_link_comes_back() -> None:
    url = fresh_url("reconnect")
    log = RecordingLogger()
    with FakeBoard(url=url) as first:
        d = Daemon(url, load_config(), logger=log, rate_hz=250, clock="telemetry")
        await d.start()
        try:
            assert await d.wait_for(lambda: d.stats.cycles > 5, 2.0)
            first.close()  # the board goes away: the daemon loses the port, reopens mem://
            assert await d.wait_for(lambda: d.session.stats.port_losses == 1, 2.0)
            with FakeBoard(url=url):
                assert await d.wait_for(lambda: d.session.stats.reconnects == 1, 5.0)
                cycles = d.stats.cycles
                assert await d.wait_for(lambda: d.stats.cycles > cycles + 5, 2.0)
        finally:
            await d.stop()


def test_aecom_daemon_runs_on_a_mem_port(tmp_path: Path) -> None:
    url = fresh_url("cli")
    stats = tmp_path / "stats.json"
    with FakeBoard(url=url) as board:
        code = daemon_cli.main(["--port", url, "--clock", "telemetry", "--duration", "0.5",
                                "--stats-json", str(stats), "--log-level", "warning"])
    assert code == 0
    summary = json.loads(stats.read_text())
    assert summary["link"]["handshakes"] == 1 and summary["link"]["bad_crc"] == 0
    assert any(isinstance(x, m.Hello) for x in board.received)


def test_aecom_daemon_on_a_mem_port_with_nobody_there_exits_2(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert daemon_cli.main(["--port", fresh_url("nobody"), "--log-level", "error"]) == 2
    assert "no answer to HELLO" in capsys.readouterr().err


def test_the_conformance_checker_runs_on_a_mem_port(tmp_path: Path) -> None:
    url = fresh_url("conformance")
    report = tmp_path / "report.json"
    with FakeBoard(url=url, info=board_info(board_id=0xC0FFEE)) as board:
        code = conformance_cli.main(["--port", url, "--only", "ping", "--json", str(report)])
    assert code in (0, 1)  # the fake board is no conforming board; the link worked
    data = json.loads(report.read_text())
    assert data["board_info"]["board_id"] == 0xC0FFEE and data["checks"][0]["name"] == "ping"
    assert any(isinstance(x, m.Hello) for x in board.received)


def test_the_direct_descriptor_path_is_claimed_by_a_handler_class_itself_only() -> None:
    from host_daemon.transport import _is_direct
    from host_daemon.urlhandlers import protocol_mem

    class Wrapped(protocol_mem.Serial):  # type: ignore[misc]
        """A subclass may change what read does: it goes through pyserial."""

    a, b = _pair()
    try:
        assert _is_direct(a)
        assert not _is_direct(Wrapped.__new__(Wrapped))
        assert not _is_direct(serial.serial_for_url("loop://"))
    finally:
        a.close()
        b.close()
