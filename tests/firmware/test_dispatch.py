"""The firmware's dispatch table: one handler per host command of the catalogue."""

from __future__ import annotations

from firmware_py import firmware as fw_module
from firmware_py.firmware import RESET_MAGIC, Firmware
from protocol import messages as m
from protocol.catalogue import Direction, load_catalogue
from tests.firmware.fakehal import FakeHal


def test_every_host_command_of_the_catalogue_has_a_handler_and_no_board_message_has() -> None:
    fw = Firmware(FakeHal())
    specs = load_catalogue().messages
    h2b = {s.id for s in specs if s.direction is Direction.HOST_TO_BOARD}
    b2h = {s.id for s in specs if s.direction is Direction.BOARD_TO_HOST}
    wrong_direction = {mid for mid, (h, _) in fw._handlers.items() if h == fw._on_board_to_host}
    assert wrong_direction == b2h
    assert set(fw._handlers) - wrong_direction == h2b
    gates = {mid: gate for mid, (_, gate) in fw._handlers.items() if mid in h2b}
    # PING before the range check and without a session, HELLO without a session, the rest
    # inside a session
    assert gates[m.Ping.MSG_ID] == fw_module._ANYTIME
    assert gates[m.Hello.MSG_ID] == fw_module._NO_SESSION
    assert {g for mid, g in gates.items() if mid not in (m.Ping.MSG_ID, m.Hello.MSG_ID)} == {
        fw_module._IN_SESSION}


def test_a_subclass_override_of_a_handler_is_the_one_dispatched() -> None:
    seen: list[int] = []

    class Spy(Firmware):
        def _handle_set_mode(self, seq: int, requested: int, now: int) -> None:
            seen.append(requested)
            super()._handle_set_mode(seq, requested, now)

    hal = FakeHal()
    fw = Spy(hal)
    fw.session_open = True
    fw._dispatch(1, m.SetMode(mode=m.Mode.ESTOP), 0)
    assert seen == [m.Mode.ESTOP] and fw.mode == m.Mode.ESTOP


def test_a_host_command_without_a_handler_is_checked_then_ignored() -> None:
    hal = FakeHal()
    fw = Firmware(hal)
    del fw._handlers[m.Heartbeat.MSG_ID]
    fw._dispatch(4, m.Heartbeat(telemetry_seq=0), 0)
    (nack,) = hal.received()
    assert isinstance(nack, m.Nack) and nack.error == m.Error.NO_SESSION
    fw.session_open = True
    fw._dispatch(5, m.Heartbeat(telemetry_seq=0), 0)
    assert hal.received() == [] and fw.last_command_seq == 0
    del fw._handlers[m.Ack.MSG_ID]
    fw._dispatch(6, m.Ack(command_id=1, command_seq=2), 0)
    (nack,) = hal.received()
    assert isinstance(nack, m.Nack) and nack.error == m.Error.WRONG_DIRECTION


def test_reset_magic_is_the_catalogue_constant() -> None:
    assert RESET_MAGIC == m.RESET_MAGIC == load_catalogue().constant("RESET_MAGIC").value
    assert RESET_MAGIC.to_bytes(4, "big") == b"RST!"
