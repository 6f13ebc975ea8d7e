"""The emulated board stepped in-process: lockstep determinism, watchdog timing, reset."""

from __future__ import annotations

from protocol import messages as m
from protocol.framing import FrameEncoder, StreamDecoder
from protocol.handshake import own_hello
from sim_board.board import EmulatedBoard


def scripted_run(seed: int, ticks: int = 1500) -> tuple[bytes, list[float]]:
    """A host answering every telemetry at once, as lockstep guarantees; returns the bytes."""
    board = EmulatedBoard(seed=seed, lockstep=True)
    enc, dec = FrameEncoder(), StreamDecoder()
    wire = bytearray()
    board.feed_rx(enc.encode(own_hello()))
    board.feed_rx(enc.encode(m.SetMode(mode=m.Mode.TORQUE)))
    for _ in range(ticks):
        board.step()
        out = board.take_tx()
        wire += out
        for seq, msg in dec.feed(out):
            if isinstance(msg, m.Telemetry):
                board.feed_rx(enc.encode(m.TorqueSetpoint(
                    telemetry_seq=seq, tendon_torque=[1200, 300, 300, 300])))
    return bytes(wire), board.truth().joint_angles_rad.tolist()


def test_lockstep_runs_are_bit_for_bit_repeatable() -> None:
    a = scripted_run(seed=5)
    b = scripted_run(seed=5)
    c = scripted_run(seed=6)
    assert a == b
    assert a[0] != c[0]  # other noise, other bytes


def test_watchdog_fires_after_its_timeout_in_board_time() -> None:
    board = EmulatedBoard(seed=1)
    enc, dec = FrameEncoder(), StreamDecoder()
    board.feed_rx(enc.encode(own_hello()))
    board.step(3)
    board.feed_rx(enc.encode(m.SetMode(mode=m.Mode.TORQUE)))
    board.step(1)
    t_last_command = board.time_us
    fired_at = None
    for _ in range(300):
        board.step()
        for _, msg in dec.feed(board.take_tx()):
            if isinstance(msg, m.FaultEvent) and msg.fault_code == m.FaultCode.WATCHDOG:
                fired_at = msg.board_time_us
        if fired_at is not None:
            break
    assert fired_at is not None
    waited_ms = (fired_at - t_last_command) / 1000 + 1  # the command was handled a tick earlier
    assert 100 <= waited_ms <= 102
    assert board.firmware.mode == m.Mode.HOLD


def test_reset_command_reboots_with_its_cause() -> None:
    board = EmulatedBoard(seed=1)
    enc, dec = FrameEncoder(), StreamDecoder()
    board.feed_rx(enc.encode(own_hello()))
    board.step(3)
    board.feed_rx(enc.encode(m.Reset(magic=0x52535421)))
    board.step(5)
    msgs = [msg for _, msg in StreamDecoder().feed(board.take_tx())]
    infos = [x for x in msgs if isinstance(x, m.BoardInfo)]
    assert infos[-1].reset_cause == m.ResetCause.COMMAND
    assert board.resets == 1 and not board.firmware.session_open
    _ = dec


def test_stuck_torque_sensor_sends_the_arm_to_fault() -> None:
    board = EmulatedBoard(seed=1)
    enc = FrameEncoder()
    board.feed_rx(enc.encode(own_hello()))
    board.step(3)
    board.feed_rx(enc.encode(m.SetMode(mode=m.Mode.VELOCITY)))
    board.step(1)
    board.inject("stuck_torque", channel=2)
    for _ in range(260):
        board.feed_rx(enc.encode(m.VelocityCommand(telemetry_seq=0, motor_velocity=[0] * 4)))
        board.step()
    assert board.firmware.mode == m.Mode.FAULT
    assert board.firmware.fault_flags & m.FaultFlag.TORQUE_SENSOR_T3
