"""The emulated board's identity (--board-id, a default derived from the seed), its TCP port
taking one host at a time, its safety counters, and the over-tension bound of the plant in-process
(deterministic: no real time)."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest

from protocol import messages as m
from protocol.framing import FrameEncoder, StreamDecoder
from protocol.handshake import own_hello
from sim_board.board import EmulatedBoard, board_uid_for_seed, parse_board_id
from tests.sim.hostile import TENSION_BOUND_N, BoardProcess
from tests.sim.scripted_host import ScriptedHost

M = m.Mode
CEILING = m.PARAMETER_LIMITS["torque_ceiling"][1]


def boot_info(board: EmulatedBoard) -> m.BoardInfo:
    board.step(3)
    (info,) = [x for _, x in StreamDecoder().feed(board.take_tx()) if isinstance(x, m.BoardInfo)]
    assert isinstance(info, m.BoardInfo)
    return info


def test_the_default_board_id_follows_the_seed() -> None:
    ids = [board_uid_for_seed(s) for s in range(2000)]
    assert len(set(ids)) == len(ids)  # two seeds, two ids
    assert boot_info(EmulatedBoard(seed=7)).board_id == boot_info(EmulatedBoard(seed=7)).board_id
    assert boot_info(EmulatedBoard(seed=7)).board_id == board_uid_for_seed(7)
    assert boot_info(EmulatedBoard(seed=8)).board_id != board_uid_for_seed(7)
    # a reset keeps the id (it is the board's, not the boot's)
    board = EmulatedBoard(seed=7)
    board.inject("reset")
    assert boot_info(board).board_id == board_uid_for_seed(7)
    assert boot_info(EmulatedBoard(seed=7, board_uid=0xDEAD_0001)).board_id == 0xDEAD_0001


@pytest.mark.parametrize(("text", "value"), [("DEAD0001", 0xDEAD0001), ("0x1f", 0x1F),
                                             ("ffffffff", 0xFFFFFFFF), ("0", 0)])
def test_parse_board_id(text: str, value: int) -> None:
    assert parse_board_id(text) == value


@pytest.mark.parametrize("text", ["", "zz", "1_0000_0000", "-1", "1.5"])
def test_parse_board_id_refuses(text: str) -> None:
    with pytest.raises(ValueError):
        parse_board_id(text)


def test_the_tcp_port_refuses_a_second_client(tmp_path: Path) -> None:
    board = BoardProcess(tmp_path, "--tcp", "127.0.0.1:0", "--board-id", "C0FFEE01",
                         "--seed", "9")
    try:
        first = ScriptedHost(board.url)
        info = first.handshake()
        assert info.board_id == 0xC0FFEE01
        host, port = board.url.removeprefix("socket://").rsplit(":", 1)
        with socket.create_connection((host, int(port)), timeout=5) as intruder:
            intruder.sendall(FrameEncoder().encode(m.SetMode(mode=M.ESTOP)))
            intruder.settimeout(5)
            got = b""
            end = time.monotonic() + 5
            while time.monotonic() < end:  # closed at once: EOF (or a reset), no telemetry
                try:
                    chunk = intruder.recv(4096)
                except ConnectionResetError:
                    break
                if not chunk:
                    break
                got += chunk
            assert got == b""
        # the first host still has the board, in its mode, with its telemetry
        count = first.telemetry_count
        first.wait_for(m.Telemetry)
        first.wait_for(m.Telemetry)
        assert first.telemetry_count > count and first.last_telemetry is not None
        assert first.last_telemetry.mode == M.IDLE
        first.close()
        # once it has gone, the next host is taken
        time.sleep(0.2)
        second = ScriptedHost(board.url)
        assert second.handshake().board_id == 0xC0FFEE01
        second.close()
    finally:
        stats = board.stop()
    assert stats["tcp_refused_clients"] == 1 and stats["board_id"] == "0xC0FFEE01"
    refused = [line for line in board.stderr_lines() if "tcp_client_refused" in line]
    assert len(refused) == 1


def test_the_pty_link_still_works_with_a_board_id(tmp_path: Path) -> None:
    link = tmp_path / "ttyAECOM"
    board = BoardProcess(tmp_path, "--link", str(link), "--seed", "3")
    try:
        assert board.url == str(link) and link.is_symlink()
        host = ScriptedHost(board.url)
        assert host.handshake().board_id == board_uid_for_seed(3)
        host.close()
    finally:
        board.stop()


def torque_run(board: EmulatedBoard, seconds: float, torques: list[int],
               mode: int = M.TORQUE, stuck_at_s: float | None = None) -> float:
    """Answers every telemetry in `mode`; the peak true tension (every tick)."""
    enc, dec = FrameEncoder(), StreamDecoder()
    board.feed_rx(enc.encode(own_hello()))
    board.step(3)
    board.feed_rx(enc.encode(m.SetMode(mode=mode)))
    cls = m.TorqueSetpoint if mode == M.TORQUE else m.VelocityCommand
    peak = 0.0
    for _ in range(round(seconds * board.tick_rate_hz)):
        if stuck_at_s is not None and board.time_s >= stuck_at_s:
            board.inject("stuck_torque", channel=0, count=200)
            stuck_at_s = None
        board.step()
        for seq, msg in dec.feed(board.take_tx()):
            if isinstance(msg, m.Telemetry):
                board.feed_rx(enc.encode(cls.from_values((seq, *torques))))
        peak = max(peak, float(max(board.truth().tension_n)))
    return peak


def test_a_stuck_sensor_at_the_ceiling_cannot_overwind_in_its_detection_window() -> None:
    board = EmulatedBoard(seed=3)
    peak = torque_run(board, 2.5, [CEILING] * 4, stuck_at_s=1.5)
    assert board.firmware.mode == M.FAULT
    print(f"stuck T1 with every tendon at the ceiling: peak true tension {peak:.1f} N")
    assert peak <= TENSION_BOUND_N


def test_torque_blind_velocities_cannot_carry_a_tendon_past_the_bound() -> None:
    board = EmulatedBoard(seed=3)
    peak = torque_run(board, 3.0, [32767] * 4, mode=M.VELOCITY)
    assert board.firmware.mode == M.VELOCITY
    print(f"every motor in at the velocity limit: peak true tension {peak:.1f} N")
    assert peak <= TENSION_BOUND_N


def test_the_board_reports_its_safety_counters() -> None:
    board = EmulatedBoard(seed=3)
    enc = FrameEncoder()
    board.feed_rx(enc.encode(own_hello()))
    for k in range(20):
        board.feed_rx(enc.encode(m.Ping(token=k)))
    board.step(3)
    counters = board.firmware_counters()
    assert counters == {"pongs_sent": 1, "pongs_dropped": 19, "fault_episodes": 0,
                        "clears_refused": 0, "lockout": 0}
