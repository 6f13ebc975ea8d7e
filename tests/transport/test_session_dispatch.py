"""`BoardSession._on_bytes` dispatches by message class (a table, not an isinstance chain):
what each board-to-host message does, and that a class without an entry still reaches
on_message."""

from __future__ import annotations

import asyncio

from host_daemon.session import BoardSession
from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder
from tests.host_daemon.fakeboard import board_info, telemetry
from tests.host_mqtt.helpers import RecordingLogger


def _session() -> tuple[BoardSession, list[Message], list[int], list[int]]:
    s = BoardSession("mem://never-opened", logger=RecordingLogger())
    messages: list[Message] = []
    samples: list[int] = []
    reads: list[int] = []
    s.on_message = messages.append
    s.on_telemetry = lambda seq, t, now: samples.append(seq)
    s.on_telemetry_read = lambda: reads.append(len(samples))
    return s, messages, samples, reads


def test_every_handled_class_is_a_board_to_host_message() -> None:
    s, *_ = _session()
    assert s._handlers and all(c.DIRECTION.name == "BOARD_TO_HOST" for c in s._handlers)


async def test_each_message_does_what_it_did() -> None:
    s, messages, samples, reads = _session()
    enc = FrameEncoder()
    loop = asyncio.get_running_loop()
    fut: asyncio.Future[Message] = loop.create_future()
    s._pending[(m.SetMode.MSG_ID, 7)] = fut
    burst = b"".join(enc.encode(x) for x in (
        telemetry(1000), telemetry(2000),
        m.Nack(command_id=m.SetMode.MSG_ID, command_seq=7, error=m.Error.NOT_ALLOWED_IN_MODE,
               detail=0),
        m.Parameters(**m.PARAMETER_DEFAULTS),
        m.FaultEvent(board_time_us=5, fault_code=m.FaultCode.WATCHDOG, mode_before=3,
                     mode_after=6, detail=0),
        board_info(board_id=9),
        m.Pong(token=1, board_time_us=5)))
    s._on_bytes(burst)
    assert samples == [0, 1] and s.last_telemetry_seq == 1
    assert reads == [2]  # once per read, after every frame of it
    assert [type(x) for x in messages] == [m.Nack, m.Parameters, m.FaultEvent, m.BoardInfo,
                                           m.Pong]  # telemetry does not go to on_message
    assert fut.done() and isinstance(fut.result(), m.Nack) and s.stats.nacks == 1
    assert s.parameters is not None and s.stats.fault_events == 1
    assert s.board_info is not None and s.board_info.board_id == 9  # unsolicited, kept


def test_no_telemetry_no_read_callback() -> None:
    s, messages, samples, reads = _session()
    s._on_bytes(FrameEncoder().encode(m.Pong(token=1, board_time_us=5)))
    assert reads == [] and samples == [] and len(messages) == 1
