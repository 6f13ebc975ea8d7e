"""A sample UDP transport (tests/fixtures/urlhandler/protocol_udpsample.py) proves that adding a
byte-stream transport is one handler file plus at most one registration line: a daemon session
completes its handshake over it against a scripted board, through the generic pyserial path."""

from __future__ import annotations

import subprocess
from pathlib import Path

from host_daemon.config import load_config
from host_daemon.daemon import Daemon
from host_daemon.session import BoardSession
from host_daemon.transport import SerialTransport
from host_daemon.urlhandlers import register
from host_daemon.urlhandlers.peer import ScriptedBoard, telemetry
from protocol import argtypes
from protocol import messages as m
from tests.host_mqtt.helpers import RecordingLogger

ROOT = Path(__file__).resolve().parents[2]
FIXTURE = Path("tests/fixtures/urlhandler/protocol_udpsample.py")
REGISTRATION = 'register("tests.fixtures.urlhandler")'


def _register() -> None:
    register("tests.fixtures.urlhandler")  # the one registration line


async def _board() -> tuple[ScriptedBoard, str]:
    """A scripted board listening on a free UDP port; the URL the host opens."""
    board = ScriptedBoard("udpsample://127.0.0.1:0?listen").open()
    host, port = board.port.local_address
    return board, f"udpsample://{host}:{port}"


async def test_a_session_completes_its_handshake_over_the_sample_udp_transport() -> None:
    _register()
    assert "udpsample" in argtypes.PORT_SCHEMES
    board, url = await _board()
    s = BoardSession(url, logger=RecordingLogger(), handshake_timeout_s=0.5)
    try:
        info = await s.connect()
        assert s.ready and info.board_id == board.info.board_id
        transport = s._transport
        assert isinstance(transport, SerialTransport) and not transport._direct  # generic path
        assert isinstance(await s.request(m.SetMode(mode=m.Mode.TORQUE)), m.Ack)
        assert board.mode == m.Mode.TORQUE
    finally:
        s.close()
        board.close()


async def test_the_daemon_runs_its_loop_over_the_sample_udp_transport() -> None:
    _register()
    board, url = await _board()
    d = Daemon(url, load_config(), logger=RecordingLogger(), rate_hz=250, clock="telemetry")
    try:
        await d.start()
        for k in range(20):
            board.send(telemetry(1_000_000 + 4000 * k, m.Mode.IDLE))
        assert await d.wait_for(lambda: d.stats.cycles >= 20, 2.0)
        assert await d.wait_for(lambda: len(board.messages(m.Heartbeat)) >= 20, 2.0)
    finally:
        await d.stop()
        board.close()


def test_adding_the_udp_transport_touched_one_source_file_and_one_registration_line() -> None:
    """The scheme appears in no hand-written source file but the handler and this test, and the
    handler's folder holds nothing else (no __init__.py: a namespace package)."""
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                           cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    sources = [f for f in files if f.endswith((".py", ".toml", ".c", ".h", ".cfg", ".ini"))]
    mention = sorted(f for f in sources if "udpsample" in (ROOT / f).read_text(errors="ignore"))
    this = str(Path(__file__).resolve().relative_to(ROOT))
    assert mention == sorted([str(FIXTURE), this])
    folder = sorted(p.name for p in (ROOT / FIXTURE).parent.iterdir() if p.name != "__pycache__")
    assert folder == [FIXTURE.name]
    lines = [ln for ln in (ROOT / this).read_text().splitlines() if REGISTRATION in ln]
    assert len(lines) == 2  # the call in _register() and this constant's definition
