"""Fault injection and the CLI's handling of bad input."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import pytest

from aecom.boardproc import launch_board
from protocol import messages as m
from protocol.framing import FrameEncoder, StreamDecoder
from protocol.handshake import own_hello
from sim_board.board import EmulatedBoard
from sim_board.cli import parse_fault
from tests.sim.scripted_host import ScriptedHost


def hello(enc: FrameEncoder) -> bytes:
    return enc.encode(own_hello())


def torque_session(board: EmulatedBoard, ticks: int, torques: list[int],
                   dec: StreamDecoder | None = None) -> tuple[StreamDecoder, list[m.Telemetry]]:
    enc = FrameEncoder()
    dec = dec or StreamDecoder()
    board.feed_rx(hello(enc))
    board.step(3)
    board.feed_rx(enc.encode(m.SetMode(mode=m.Mode.TORQUE)))
    tele: list[m.Telemetry] = []
    for _ in range(ticks):
        board.step()
        for seq, msg in dec.feed(board.take_tx()):
            if isinstance(msg, m.Telemetry):
                tele.append(msg)
                board.feed_rx(enc.encode(m.TorqueSetpoint(telemetry_seq=seq,
                                                          tendon_torque=torques)))
    return dec, tele


def test_parse_fault_specs() -> None:
    assert parse_fault("snap:channel=1@20") == (20.0, "snap", {"channel": 1.0})
    assert parse_fault("corrupt:p=0.01") == (0.0, "corrupt", {"p": 0.01})
    for bad in ("explode@3", "snap:channel@2", "snap:channel=x", "drop@soon"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_fault(bad)


@pytest.mark.parametrize(("args", "message"), [
    (["--payload-kg", "2"], "--payload-kg: 2 is out of range: must be 0..0.5 kg"),
    (["--tcp", "127.0.0.1:notaport"], "--tcp: '127.0.0.1:notaport'"),
    (["--fault", "explode"], "unknown fault 'explode'"),
    (["--tick-rate", "7"], "tick_rate_hz must divide"),
    (["--baud", "0"], "--baud: 0 is out of range"),
])
def test_cli_refuses_bad_input_clearly(args: list[str], message: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "sim_board.cli", *args], capture_output=True,
                          text=True, timeout=30)
    assert proc.returncode == 2
    assert message in proc.stderr


def test_link_corruption_is_counted_and_survived() -> None:
    board = EmulatedBoard(seed=3)
    board.inject("corrupt", p=0.002)
    dec, tele = torque_session(board, 4000, [800, 300, 300, 300])
    assert dec.stats.bad_crc > 0 and dec.stats.frames_ok > 500
    assert board.link_stats["tx_corrupted"] > 0 and board.link_stats["rx_corrupted"] > 0
    assert board.firmware.decoder.stats.rejected > 0
    assert tele[-1].mode == m.Mode.TORQUE


def test_link_delay_shows_in_the_measured_round_trip() -> None:
    board = EmulatedBoard(seed=3)
    board.inject("delay", s=0.01)
    _, tele = torque_session(board, 1500, [600, 300, 300, 300])
    rtts = [t.round_trip_us for t in tele[-50:]]
    assert min(rtts) >= 20_000  # 10 ms each way


def test_tendon_snap_goes_slack() -> None:
    board = EmulatedBoard(seed=3)
    torque_session(board, 500, [600, 600, 600, 600])
    board.inject("snap", channel=1)
    _, tele = torque_session(board, 300, [600, 600, 600, 600])
    truth = board.truth()
    assert truth.tension_n[1] == 0.0 and truth.snapped[1]
    assert tele[-1].status_flags & m.StatusFlag.SLACK_T2


def test_board_reset_fault_restarts_the_session() -> None:
    board = EmulatedBoard(seed=3)
    torque_session(board, 200, [600, 300, 300, 300])
    board.inject("reset", cause=m.ResetCause.BROWNOUT)
    board.step(5)
    infos = [x for _, x in StreamDecoder().feed(board.take_tx()) if isinstance(x, m.BoardInfo)]
    assert infos and infos[-1].reset_cause == m.ResetCause.BROWNOUT
    assert board.firmware.mode == m.Mode.IDLE and not board.firmware.session_open


def test_a_line_too_slow_for_the_telemetry_overflows_the_tx_queue() -> None:
    with launch_board("--baud", "115200") as board:
        host = ScriptedHost(board.url, baud=115200)
        host.handshake()
        host.send(m.SetParameters(inner_gain=24576, torque_ceiling=3500, pretension_floor=200,
                                  velocity_limit=8000, slew_limit=2000, telemetry_rate_hz=1000,
                                  watchdog_timeout_ms=100))
        host.wait_for(m.Ack)
        flags = 0
        end = time.monotonic() + 2.0
        count0 = host.telemetry_count
        while time.monotonic() < end:
            host.poll()
            if host.last_telemetry is not None:
                flags |= host.last_telemetry.status_flags
        rate = (host.telemetry_count - count0) / 2.0
        host.close()
    assert flags & m.StatusFlag.TX_OVERFLOW
    assert rate < 200  # 115200 baud carries at most 160 telemetry frames a second
