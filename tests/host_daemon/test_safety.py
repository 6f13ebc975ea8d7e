"""The daemon's side of issue 10, against a scripted fake board on a pty: the latch is never
cleared implicitly, the estop goes first, foreign boards are refused, resets follow
PROTOCOL.md section 4.5, implausible telemetry holds the arm, the statistics stay bounded."""

from __future__ import annotations

import asyncio
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from host_daemon import cli
from host_daemon.commands import Mode, ModeCommand
from host_daemon.config import load_config
from host_daemon.daemon import (
    STATS_WINDOW,
    BoardLatchedError,
    BoardLostError,
    Daemon,
    FaultPersistsError,
    implausible,
)
from host_daemon.integration import apply_command
from host_daemon.mqtt import MqttBridge, MqttSettings
from host_daemon.plausibility import IMPLAUSIBLE_RESUME_INIT_S
from host_daemon.session import BoardChangedError, BoardSession, VersionMismatchError
from host_daemon.trajectory import Hold
from protocol import messages as m
from protocol.framing import FrameEncoder
from tests.host_daemon.fakeboard import ONE_G, FakeBoard, board_info, telemetry

F = m.FaultFlag
T1 = int(F.TORQUE_SENSOR_T1)


async def started(board: FakeBoard, log: Any, **kw: Any) -> Daemon:
    daemon = Daemon(board.path, load_config(), logger=log, clock="telemetry", **kw)
    await daemon.start()
    assert await daemon.wait_for(lambda: daemon.state.samples > 3, 5)
    return daemon


# ---------------------------------------------------------------------------------- latch


@pytest.mark.parametrize("mode", ["run", "init", "hold", "idle"])
async def test_a_faulted_board_refuses_every_start_and_no_idle_is_sent(mode: str,
                                                                       log: Any) -> None:
    with FakeBoard(mode=m.Mode.FAULT, fault_flags=T1) as board:
        daemon = await started(board, log)
        try:
            with pytest.raises(BoardLatchedError) as e:
                await daemon.set_run_mode(mode)
            text = str(e.value)
            assert "FAULT" in text and "TORQUE_SENSOR_T1" in text and "clear_fault" in text
            await asyncio.sleep(0.05)
            assert board.set_modes() == []  # nothing, above all no implicit SET_MODE IDLE
            assert board.mode == m.Mode.FAULT
        finally:
            await daemon.stop()


async def test_an_estopped_board_stays_estopped_until_clear_fault(log: Any) -> None:
    with FakeBoard(mode=m.Mode.ESTOP) as board:
        daemon = await started(board, log)
        try:
            daemon.set_target(Hold(math.radians(30), 0.0))
            with pytest.raises(BoardLatchedError, match=r"ESTOP.*send clear_fault first"):
                await daemon.set_run_mode("run")
            assert board.set_modes() == []
            await daemon.set_run_mode("clear_fault")
            assert board.set_modes() == [m.Mode.IDLE] and daemon.run_mode == "idle"
            await daemon.set_run_mode("run")
            assert board.set_modes() == [m.Mode.IDLE, m.Mode.TORQUE]
        finally:
            await daemon.stop()


@pytest.mark.parametrize("mode", [m.Mode.ESTOP, m.Mode.FAULT, m.Mode.LOCKOUT])
async def test_stopping_the_daemon_never_clears_a_latch(log: Any, mode: m.Mode) -> None:
    """The daemon's polite shutdown sends SET_MODE IDLE to a moving board only: to a latched
    one it would be the operator's clear (a daemon restart must not lift an estop)."""
    with FakeBoard(mode=mode, fault_flags=T1 if mode != m.Mode.ESTOP else 0) as board:
        daemon = await started(board, log)
        await daemon.wait_for(lambda: daemon.session.last_board_mode == mode, 2.0)
        await daemon.stop()
        assert board.set_modes() == []


async def test_stopping_the_daemon_idles_a_moving_board(log: Any) -> None:
    with FakeBoard(mode=m.Mode.TORQUE) as board:
        daemon = await started(board, log)
        await daemon.wait_for(lambda: daemon.session.last_board_mode == m.Mode.TORQUE, 2.0)
        await daemon.stop()
        assert board.set_modes() == [m.Mode.IDLE]


async def test_lockout_says_power_cycle(log: Any) -> None:
    with FakeBoard(mode=m.Mode.LOCKOUT, fault_flags=T1) as board:
        daemon = await started(board, log)
        try:
            for mode in ("run", "clear_fault"):
                with pytest.raises(BoardLatchedError, match=r"LOCKOUT.*power-cycle the board"):
                    await daemon.set_run_mode(mode)
            assert board.set_modes() == []
        finally:
            await daemon.stop()


async def test_clear_fault_refused_names_the_persisting_flags(log: Any) -> None:
    persisting = T1 | int(F.OVER_TENSION)
    with FakeBoard(mode=m.Mode.FAULT, fault_flags=persisting,
                   refuse={m.Mode.IDLE: (m.Error.FAULT_PERSISTS, persisting)}) as board:
        daemon = await started(board, log)
        try:
            with pytest.raises(FaultPersistsError) as e:
                await daemon.set_run_mode("clear_fault")
            assert "TORQUE_SENSOR_T1+OVER_TENSION persists" in str(e.value)
            # the MQTT reply carries the same line
            from host_daemon.commands import CommandError
            with pytest.raises(CommandError, match="OVER_TENSION persists"):
                await apply_command(daemon, ModeCommand(Mode.CLEAR_FAULT))
        finally:
            await daemon.stop()


async def test_estop_from_fault_goes_straight_to_estop(log: Any) -> None:
    with FakeBoard(mode=m.Mode.FAULT, fault_flags=T1) as board:
        daemon = await started(board, log)
        try:
            await daemon.set_run_mode("estop")
            assert board.set_modes() == [m.Mode.ESTOP]
        finally:
            await daemon.stop()


async def test_watchdog_hold_resumes_but_a_latch_is_never_resumed(log: Any) -> None:
    with FakeBoard(mode=m.Mode.IDLE) as board:
        daemon = await started(board, log)
        try:
            await daemon.set_run_mode("run")
            board.mode = m.Mode.HOLD  # the watchdog
            assert await daemon.wait_for(lambda: board.set_modes().count(m.Mode.TORQUE) == 2, 5)
            board.mode, board.fault_flags = m.Mode.FAULT, T1  # a stuck sensor
            assert await daemon.wait_for(lambda: daemon.run_mode == "idle", 5)
            # even a daemon that still believed it runs (a stale WATCHDOG event, a reconnect)
            # never resumes or re-initializes a latched board
            daemon.run_mode = "run"
            board.write(m.FaultEvent(board_time_us=board.board_time_us,
                                     fault_code=m.FaultCode.WATCHDOG, mode_before=3,
                                     mode_after=m.Mode.HOLD, detail=0))
            daemon._resume_if_held(m.Mode.HOLD)
            daemon.run_mode = "run"
            daemon._start_over("board_restarted_while_away")
            await asyncio.sleep(0.2)
            assert board.set_modes() == [m.Mode.TORQUE, m.Mode.TORQUE]
        finally:
            await daemon.stop()


# ------------------------------------------------------------------------------ priorities


async def test_estop_is_the_next_frame_written_after_it_is_read(log: Any) -> None:
    """N commands queued through the MQTT bridge (no broker: its receive path is called as
    the receive loop would), then an estop: the very next frame written to the board is
    SET_MODE ESTOP, and none of the queued commands is applied after it."""
    with FakeBoard(mode=m.Mode.IDLE) as board:
        daemon = await started(board, log)
        written: list[Any] = []
        send = daemon.session.send

        def recording_send(msg: Any) -> int:
            written.append(msg)
            return send(msg)

        daemon.session.send = recording_send  # type: ignore[method-assign]
        bridge = MqttBridge(MqttSettings(commands_enabled=True, command_queue_size=64,
                                         command_burst=64),
                            log, on_command=lambda c: apply_command(daemon, c),
                            on_estop=lambda: daemon.estop_now("mqtt"))
        worker = asyncio.create_task(bridge._command_worker())
        try:
            for i in range(20):
                bridge._on_command_message("mode", b'{"mode": "run"}' if i % 2 else
                                           b'{"mode": "init"}', False, "topic:mode")
            await asyncio.sleep(0)  # the worker takes the first one
            mark = len(written)
            bridge._on_command_message("mode", b'{"mode": "estop"}', False, "topic:mode")
            assert isinstance(written[mark], m.SetMode) and written[mark].mode == m.Mode.ESTOP
            assert bridge.stats.estops == 1 and bridge.stats.commands_dropped >= 19
            await asyncio.sleep(0.3)
            later = [w.mode for w in written[mark + 1:] if isinstance(w, m.SetMode)]
            assert later == []
            assert board.mode == m.Mode.ESTOP and daemon.run_mode == "estop"
        finally:
            worker.cancel()
            await daemon.stop()


def test_command_queue_is_bounded_and_rate_limited(log: Any) -> None:
    got: list[object] = []
    bridge = MqttBridge(MqttSettings(commands_enabled=True, command_queue_size=4,
                                     command_burst=10, command_rate_per_s=1.0), log,
                        on_command=got.append)
    for _ in range(30):
        bridge._on_command_message("mode", b'{"mode": "hold"}', False, "client:a")
    s = bridge.stats
    assert len(bridge._commands) == 4  # the bound
    assert s.commands_dropped == 6 and s.commands_rate_limited == 20
    # another client has its own budget; estops are never limited nor queued behind
    bridge._on_command_message("mode", b'{"mode": "hold"}', False, "client:b")
    assert s.commands_dropped == 7
    bridge._on_command_message("mode", b'{"mode": "estop"}', False, "client:a")
    assert list(bridge._commands) == [ModeCommand(Mode.ESTOP)]  # first, the rest dropped


# -------------------------------------------------------------------------------- identity


@pytest.mark.parametrize("info", [board_info(schema_hash=0xDEADBEEF), board_info(major=7)])
async def test_a_board_that_acks_hello_with_another_schema_is_refused(info: m.BoardInfo,
                                                                      log: Any) -> None:
    with FakeBoard(info=info) as board, pytest.raises(VersionMismatchError) as e:
        await BoardSession(board.path, logger=log).connect()
    text = str(e.value)
    assert f"schema 0x{info.schema_hash:08X}" in text and f"schema 0x{m.SCHEMA_HASH:08X}" in text
    assert f"protocol {info.protocol_major}." in text


async def test_an_unsolicited_foreign_board_info_ends_the_session(log: Any) -> None:
    with FakeBoard() as board:
        daemon = await started(board, log)
        try:
            board.write(board_info(schema_hash=0xDEADBEEF))
            exc = await asyncio.wait_for(daemon.wait_failed(), 5)
            assert isinstance(exc, VersionMismatchError) and "0xDEADBEEF" in str(exc)
            assert not daemon.session.ready
        finally:
            await daemon.stop()


@pytest.mark.parametrize("fatal", [False, True])
async def test_another_board_id_is_a_new_board(fatal: bool, log: Any) -> None:
    events: list[str] = []
    with FakeBoard() as board:
        daemon = await started(board, log, fatal_board_change=fatal)
        daemon.event_listeners.append(lambda name, payload: events.append(name))
        try:
            await daemon.set_run_mode("run")
            board.info = board_info(board_id=0x9999)
            board.write(board.info)  # the board "restarted" as another one
            if fatal:
                exc = await asyncio.wait_for(daemon.wait_failed(), 5)
                assert isinstance(exc, BoardChangedError)
                assert "0x00009999" in str(exc) and "0x00001234" in str(exc)
            else:
                assert await daemon.wait_for(lambda: "reinitializing" in events, 5)
                assert daemon.session.stats.board_changes == 1
                assert daemon.session.board_id == 0x9999 and daemon.failure is not None
                assert not daemon.failure.done()
        finally:
            await daemon.stop()


def _feed(session: BoardSession, enc: FrameEncoder, t: m.Telemetry) -> None:
    session._on_bytes(enc.encode(t))


def test_reset_detection_follows_section_4_5(log: Any) -> None:
    s = BoardSession("/dev/null", logger=log)
    s.ready = True
    enc = FrameEncoder()
    for i in range(40):
        _feed(s, enc, telemetry(10_000_000 + 4000 * i))
    _feed(s, enc, telemetry(5_000_000))  # time back, the sequence continues
    assert s.stats.clock_anomalies == 1 and s.stats.resets_detected == 0 and s.ready
    _feed(s, enc, telemetry(5_004_000))
    enc.seq = 1  # the counter restarts (its BOARD_INFO was lost) and the clock with it
    _feed(s, enc, telemetry(4000))
    assert s.stats.resets_detected == 1 and not s.ready


# ---------------------------------------------------------------------------- plausibility


def test_implausible_frames() -> None:
    assert implausible(telemetry(0)) is None
    assert implausible(telemetry(0, ee_gyro=(0, 32767, 0))) == "ee_imu_saturated"
    assert implausible(telemetry(0, ee_accel=(0, 0, 0))) == "ee_accel_norm"  # 0 g
    assert implausible(telemetry(0, ee_accel=(0, 0, -int(0.25 * ONE_G)))) is None  # 0.25 g
    assert implausible(telemetry(0, ee_accel=(0, 25000, 25000))) == "ee_accel_norm"  # 4.3 g
    assert implausible(telemetry(0, status_flags=0x8000)) == "flags"
    assert implausible(telemetry(0, fault_flags=0x4000)) == "flags"


def _fake_link(daemon: Daemon) -> list[bytes]:
    sent: list[bytes] = []

    class Sink:
        tx_dropped_bytes = 0

        def write(self, data: bytes) -> None:
            sent.append(data)
            if len(sent) > 1000:
                del sent[:500]

        def close(self) -> None:
            pass

    daemon._telemetry_driven = True
    daemon.session._transport = Sink()  # type: ignore[assignment]
    daemon.session.ready = True
    return sent


async def test_sustained_implausible_imu_puts_the_arm_in_hold(log: Any) -> None:
    daemon = Daemon("/dev/null", load_config(), logger=log)
    _fake_link(daemon)
    daemon.run_mode = "run"
    daemon.state.mode = m.Mode.TORQUE
    held: list[int] = []
    send = daemon.session.send
    daemon.session.send = lambda msg: (held.append(msg.mode)  # type: ignore[method-assign]
                                       if isinstance(msg, m.SetMode) else None, send(msg))[1]
    t = 1_000_000
    for i in range(10):  # plausible
        daemon._on_telemetry(i, telemetry(t, mode=m.Mode.TORQUE), 0.0)
        t += 4000
    for i in range(20):  # 80 ms of a stuck-at-rail gyro: counted, not yet held
        daemon._on_telemetry(i, telemetry(t, mode=m.Mode.TORQUE, ee_gyro=(-32768, 0, 0)), 0.0)
        t += 4000
    await asyncio.sleep(0)
    assert daemon.stats.implausible_frames == 20 and held == []
    for i in range(10):  # past 100 ms
        daemon._on_telemetry(i, telemetry(t, mode=m.Mode.TORQUE, ee_gyro=(-32768, 0, 0)), 0.0)
        t += 4000
    await asyncio.sleep(0.01)
    assert held == [m.Mode.HOLD] and daemon.stats.implausible_holds >= 1
    assert daemon.stats.implausible_by_reason == {"ee_imu_saturated": 30}
    await daemon.stop()


@pytest.mark.parametrize("start", ["init", "run"])
async def test_an_implausible_hold_stops_a_run_for_good_but_an_initialization_carries_on(
        start: str, log: Any) -> None:
    """Sec. V-A: a push that shakes the EE IMU past its range HOLDs the arm; once the frames
    are plausible again for IMPLAUSIBLE_RESUME_INIT_S an initialization carries on (issue 13:
    init seeds 15 and 19 stayed held to the end), a RUN waits for the operator."""
    shaking = [False]

    def frames(b: FakeBoard, t_us: int) -> m.Telemetry:  # board time at 5x the wall's
        gyro = (-32768, 0, 0) if shaking[0] else (0, 0, 0)
        return telemetry(1_000_000 + 5 * (t_us - 1_000_000), b.mode, ee_gyro=gyro)

    async def until(pred: Any, wall_s: float) -> bool:
        end = time.monotonic() + wall_s
        while not pred() and time.monotonic() < end:
            await asyncio.sleep(0.005)
        return bool(pred())

    board = FakeBoard(telemetry_fn=frames)
    with board:
        daemon = await started(board, log)
        try:
            shaking[0] = True
            await daemon.set_run_mode(start)
            assert await until(lambda: daemon.run_mode == "hold" and board.mode == m.Mode.HOLD,
                               3)
            shaking[0] = False
            t_plausible = daemon.state.time_s
            assert await until(lambda: daemon.state.time_s - t_plausible >
                               IMPLAUSIBLE_RESUME_INIT_S + 0.5, 3)
            await asyncio.sleep(0.05)
            modes = board.set_modes()
            if start == "init":
                assert modes[-2:] == [m.Mode.HOLD, m.Mode.TORQUE]
                assert daemon.run_mode in ("init", "run") and board.mode == m.Mode.TORQUE
            else:
                assert modes[-1] == m.Mode.HOLD and daemon.run_mode == "hold"
        finally:
            await daemon.stop()


# ---------------------------------------------------------------------------------- memory


async def test_100k_cycles_keep_every_container_at_its_bound(log: Any) -> None:
    daemon = Daemon("/dev/null", load_config(), logger=log)
    _fake_link(daemon)
    daemon.run_mode = "run"
    daemon.set_target(Hold(math.radians(30), 0.0))
    for i in range(100_000):
        daemon._on_telemetry(i & 0xFF, telemetry(4000 * i, mode=m.Mode.TORQUE), 0.0)
        daemon.stats.round_trip_us.append(900)
        daemon.stats.answer_us.append(100.0)
    assert daemon.stats.cycles == 100_000
    for name, ring in daemon.stats.rings().items():
        assert len(ring) == STATS_WINDOW, name
    assert len(daemon._tasks) <= 2 and len(daemon._arrival_phases) < 1000
    assert len(daemon.session._pending) == 0
    assert daemon.stats.summary()["round_trip_us"]["n"] == STATS_WINDOW
    await daemon.stop()


# -------------------------------------------------------------------------------- liveness


async def test_a_board_gone_past_the_timeout_fails_the_daemon(log: Any) -> None:
    board = FakeBoard()
    with board:
        daemon = await started(board, log, board_lost_timeout_s=0.3)
    try:  # the board's side of the pty is closed: the port is gone
        exc = await asyncio.wait_for(daemon.wait_failed(), 5)
        assert isinstance(exc, BoardLostError) and "0.3 s" in str(exc)
    finally:
        await daemon.stop()


def _run_cli(*args: str, timeout: float = 30) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "host_daemon.cli", *args],
                          capture_output=True, text=True, timeout=timeout)


def test_cli_exits_3_when_the_board_stays_gone(tmp_path: Path) -> None:
    from tests.host_daemon.conftest import start_board

    board = start_board(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "host_daemon.cli", "--port", board.url,
                             "--board-lost-timeout-s", "0.5", "--duration", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # stopped once the session is up: a fixed sleep raced the start on a loaded host (a
        # board gone before the handshake is a port that does not answer: exit 2)
        assert proc.stderr is not None
        head = ""
        while "session_ready" not in head:
            line = proc.stderr.readline()
            assert line, f"the daemon ended before its session was up:\n{head}"
            head += line
        time.sleep(0.5)
        board.stop()
        _, err = proc.communicate(timeout=30)
        err = head + err
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == cli.EXIT_BOARD_LOST, err
    lines = [x for x in err.splitlines() if x.startswith("aecom-daemon:")]
    assert lines == [lines[0]] and "gone for more than 0.5 s" in lines[0]
    assert "Traceback" not in err


def test_cli_exits_2_on_a_mid_session_foreign_board_info() -> None:
    with FakeBoard() as board:
        proc = subprocess.Popen([sys.executable, "-m", "host_daemon.cli", "--port", board.path,
                                 "--duration", "60"], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 20
            while not any(isinstance(x, m.Hello) for x in board.received):
                assert time.monotonic() < deadline
                time.sleep(0.05)
            time.sleep(0.5)
            board.write(board_info(schema_hash=0xDEADBEEF))
            _, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 2, err
    line = [x for x in err.splitlines() if x.startswith("aecom-daemon:")]
    assert len(line) == 1 and "0xDEADBEEF" in line[0] and f"0x{m.SCHEMA_HASH:08X}" in line[0]
    assert "Traceback" not in err


# ----------------------------------------------------------------------------- credentials


def test_mqtt_password_from_a_file_or_the_environment(tmp_path: Path, log: Any,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    ap = cli.build_parser()
    pw = tmp_path / "pw"
    pw.write_text("from-file\n")
    args = ap.parse_args(["--port", "x", "--mqtt", "mqtt://daemon@h", "--mqtt-password-file",
                          str(pw)])
    assert cli.mqtt_settings(args, log).password == "from-file"
    monkeypatch.setenv(cli.PASSWORD_ENV, "from-env")
    args = ap.parse_args(["--port", "x", "--mqtt", "mqtts://daemon@h"])
    s = cli.mqtt_settings(args, log)
    assert s.password == "from-env" and s.tls
    ca = tmp_path / "ca.pem"
    ca.write_text("x")
    args = ap.parse_args(["--port", "x", "--mqtt", "mqtt://h", "--mqtt-ca", str(ca)])
    from host_daemon.mqtt import MqttConfigError
    with pytest.raises(MqttConfigError, match="need TLS"):
        cli.mqtt_settings(args, log)


def test_cli_bad_mqtt_settings_fail_before_the_port_is_opened() -> None:
    proc = _run_cli("--port", "/dev/nope", "--mqtt", "mqtt://h", "--mqtt-ca", "/nonexistent")
    assert proc.returncode == 2 and "--mqtt-ca" in proc.stderr and "no such file" in proc.stderr
    assert "no such port" not in proc.stderr
