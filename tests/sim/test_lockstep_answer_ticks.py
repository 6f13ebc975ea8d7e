"""Wire-time lockstep: the BoardRunner with a scripted host in-process. The setpoint answering
the telemetry of tick t takes effect at tick t + D (D = --lockstep-answer-ticks, by default
1 + ceil(wire time * tick rate), capped at the ticks per telemetry period), and runs repeat
bit for bit."""

from __future__ import annotations

import itertools
import os

import pytest

from protocol import messages as m
from protocol.framing import FrameEncoder, StreamDecoder
from protocol.handshake import own_hello
from sim_board.board import EmulatedBoard
from sim_board.runner import BoardRunner, telemetry_divider, wire_answer_ticks

#: the telemetry (counted from 0) whose answer carries the new setpoint
CHANGE_AT = 12
BASE = [300, 300, 300, 300]
NEW = [1500, 300, 300, 300]


class ScriptedHost:
    """A UartPort whose far end is a host answering every TELEMETRY at once (the answer is
    ready before the board next reads); telemetry number CHANGE_AT is answered with NEW."""

    url = "scripted"

    def __init__(self, board: EmulatedBoard, change: bool) -> None:
        self.board = board
        self.change = change
        self.enc, self.dec = FrameEncoder(), StreamDecoder()
        self.rx = bytearray(self.enc.encode(own_hello())
                            + self.enc.encode(m.SetMode(mode=m.Mode.TORQUE)))
        self.wire = bytearray()
        #: the board's tick count when each telemetry was written (its tick's index)
        self.telemetry_ticks: list[int] = []
        self._r, self._w = os.pipe()
        os.write(self._w, b"x")  # always readable: select never sleeps

    def fileno(self) -> int:
        return self._r

    def poll(self) -> None:
        pass

    def read(self) -> bytes:
        out, self.rx = bytes(self.rx), bytearray()
        return out

    def write(self, data: bytes) -> int:
        self.wire += data
        for seq, msg in self.dec.feed(data):
            if isinstance(msg, m.Telemetry):
                n = len(self.telemetry_ticks)
                self.telemetry_ticks.append(self.board.ticks)
                torque = NEW if self.change and n >= CHANGE_AT else BASE
                self.rx += self.enc.encode(m.TorqueSetpoint(telemetry_seq=seq,
                                                            tendon_torque=torque))
        return len(data)

    def close(self) -> None:
        os.close(self._r)
        os.close(self._w)

    def unplug(self) -> None:
        pass

    def replug(self) -> None:
        pass


def run(answer_ticks: int | None, change: bool, baud: int = 921600
        ) -> tuple[bytes, list[tuple[int, ...]], list[int], int]:
    """200 ms of lockstep; the wire, the motor command of every tick, the telemetry ticks, D."""
    board = EmulatedBoard(seed=4, lockstep=True)
    host = ScriptedHost(board, change)
    runner = BoardRunner(board, host, clock="lockstep", baud=baud,
                         lockstep_answer_ticks=answer_ticks)
    commands: list[tuple[int, ...]] = []
    advance = board.advance_plant

    def advance_and_log() -> None:
        commands.append(tuple(board.hal.motor_velocity_mrad_s))
        advance()

    board.advance_plant = advance_and_log  # type: ignore[method-assign]
    try:
        runner.run(0.2)
    finally:
        host.close()
    assert runner.final_stats()["lockstep_answer_ticks"] == runner.answer_ticks
    return bytes(host.wire), commands, host.telemetry_ticks, runner.answer_ticks


@pytest.mark.parametrize(("answer_ticks", "baud", "expected"), [
    (1, 921600, 1), (2, 921600, 2), (3, 921600, 3), (None, 921600, 4), (None, 115200, 4)])
def test_the_answer_takes_effect_at_tick_t_plus_d(answer_ticks: int | None, baud: int,
                                                   expected: int) -> None:
    wire, same, ticks, d = run(answer_ticks, change=False, baud=baud)
    _, changed, ticks2, _ = run(answer_ticks, change=True, baud=baud)
    assert d == expected
    assert ticks == ticks2 and len(ticks) > CHANGE_AT + 5
    assert [b - a for a, b in itertools.pairwise(ticks)] == [4] * (len(ticks) - 1)
    first = next(i for i, (a, b) in enumerate(zip(same, changed, strict=True)) if a != b)
    assert first == ticks[CHANGE_AT] + d
    # and the run repeats bit for bit
    assert run(answer_ticks, change=False, baud=baud)[:3] == (wire, same, ticks)


def test_wire_time_default() -> None:
    assert telemetry_divider(1000) == 4 and telemetry_divider(100) == 1
    # 87 bytes: 0.94 ms on the wire at 921 600 baud, + 2 ms of USB frames: 2.94 ms
    assert wire_answer_ticks(1000, 921600, 4) == 4
    assert wire_answer_ticks(1000, 921600, 8) == 4
    assert wire_answer_ticks(1000, 921600, 4, link_latency_us=0) == 2  # a bare UART
    assert wire_answer_ticks(1000, 9600, 4) == 4  # capped at the telemetry period
    assert wire_answer_ticks(1000, 9600, 100) == 94  # 90.6 ms + 2 ms: 93 ticks later
    assert wire_answer_ticks(2000, 921600, 8) == 7  # 5.9 ticks of 0.5 ms
    assert wire_answer_ticks(1000, 10_000_000, 8) == 4  # 0.09 ms + 2 ms
    assert wire_answer_ticks(1000, 10_000_000, 8, link_latency_us=0) == 2


def test_answer_ticks_beyond_the_telemetry_period_are_refused() -> None:
    board = EmulatedBoard(seed=1, lockstep=True)
    host = ScriptedHost(board, False)
    try:
        for bad in (0, 5):
            with pytest.raises(ValueError, match=r"1\.\.4"):
                BoardRunner(board, host, clock="lockstep", lockstep_answer_ticks=bad)
    finally:
        host.close()
