"""The firmware against a fake HAL: session, modes, inner loop, limits, watchdog, faults."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from firmware_py import config as c
from firmware_py.firmware import RESET_MAGIC, Firmware
from firmware_py.fixedpoint import mul_shift_round_sat16
from firmware_py.modes import ALLOWED_TRANSITIONS, mode_after
from protocol import messages as m
from protocol.base import Message
from protocol.handshake import own_hello
from tests.firmware.fakehal import FakeHal

M = m.Mode
S = m.StatusFlag


def run(fw: Firmware, hal: FakeHal, ticks: int) -> list[Message]:
    out: list[Message] = []
    for _ in range(ticks):
        fw.tick()
        hal.advance()
        out += hal.received()
    return out


def booted() -> tuple[Firmware, FakeHal]:
    hal = FakeHal()
    fw = Firmware(hal)
    run(fw, hal, c.BOOT_TICKS + 1)
    return fw, hal


def session() -> tuple[Firmware, FakeHal]:
    fw, hal = booted()
    hal.send(own_hello())
    run(fw, hal, 1)
    return fw, hal


def set_mode(fw: Firmware, hal: FakeHal, mode: int) -> list[Message]:
    hal.send(m.SetMode(mode=mode))
    return [x for x in run(fw, hal, 1) if not isinstance(x, m.Telemetry)]


def of(kind: type[Message], msgs: list[Message]) -> list[Message]:
    return [x for x in msgs if isinstance(x, kind)]


def test_boot_goes_idle_and_announces_itself() -> None:
    hal = FakeHal()
    hal.cause = m.ResetCause.BROWNOUT
    fw = Firmware(hal)
    assert fw.mode == M.BOOT
    msgs = run(fw, hal, c.BOOT_TICKS)
    assert fw.mode == M.IDLE
    (info,) = of(m.BoardInfo, msgs)
    assert info.reset_cause == m.ResetCause.BROWNOUT and info.schema_hash == m.SCHEMA_HASH
    assert info.tick_rate_hz == 1000 and info.board_id == 0xAEC00001


def test_handshake_answers_info_parameters_ack() -> None:
    fw, hal = booted()
    seq = hal.send(m.Hello(protocol_major=m.PROTOCOL_VERSION_MAJOR, protocol_minor=0,
                           schema_hash=m.SCHEMA_HASH))
    msgs = [x for x in run(fw, hal, 1) if not isinstance(x, m.Telemetry)]
    assert [type(x) for x in msgs] == [m.BoardInfo, m.Parameters, m.Ack]
    assert msgs[2] == m.Ack(command_id=m.Hello.MSG_ID, command_seq=seq)
    assert fw.session_open


@pytest.mark.parametrize(("major", "schema", "error"), [
    (m.PROTOCOL_VERSION_MAJOR + 1, m.SCHEMA_HASH, m.Error.VERSION_MISMATCH),
    (m.PROTOCOL_VERSION_MAJOR, m.SCHEMA_HASH ^ 1, m.Error.SCHEMA_MISMATCH),
])
def test_handshake_mismatch_is_refused_with_versions(major: int, schema: int,
                                                     error: int) -> None:
    fw, hal = booted()
    hal.send(m.Hello(protocol_major=major, protocol_minor=m.PROTOCOL_VERSION_MINOR,
                     schema_hash=schema))
    msgs = [x for x in run(fw, hal, 1) if not isinstance(x, m.Telemetry)]
    assert [type(x) for x in msgs] == [m.Nack, m.BoardInfo]
    nack = msgs[0]
    assert isinstance(nack, m.Nack) and nack.error == error
    assert nack.detail == (m.PROTOCOL_VERSION_MAJOR << 8) | m.PROTOCOL_VERSION_MINOR
    assert not fw.session_open


def test_commands_before_hello_are_refused_but_ping_works() -> None:
    fw, hal = booted()
    hal.send(m.SetMode(mode=M.TORQUE))
    hal.send(m.Ping(token=77))
    msgs = [x for x in run(fw, hal, 1) if not isinstance(x, m.Telemetry)]
    assert msgs[0] == m.Nack(command_id=m.SetMode.MSG_ID, command_seq=0,
                             error=m.Error.NO_SESSION, detail=0)
    assert isinstance(msgs[1], m.Pong) and msgs[1].token == 77
    assert fw.mode == M.IDLE


def test_wrong_direction_and_out_of_range_are_nacked_with_detail() -> None:
    fw, hal = session()
    hal.send(m.Ack(command_id=1, command_seq=2))
    hal.send(m.SetParameters.from_values([100, 3000, 100, 100, 10, 0, 100]), check=False)
    msgs = [x for x in run(fw, hal, 1) if not isinstance(x, m.Telemetry)]
    assert isinstance(msgs[0], m.Nack) and msgs[0].error == m.Error.WRONG_DIRECTION
    assert isinstance(msgs[1], m.Nack) and msgs[1].error == m.Error.OUT_OF_RANGE
    assert msgs[1].detail == m.SetParameters.FIELD_NAMES.index("telemetry_rate_hz")


ALL_MODES = [int(x) for x in M]
ROOT = Path(__file__).resolve().parents[2]


def parse_mode_table(text: str) -> dict[int, frozenset[int]]:
    """The `| from \\ to |` table of a markdown page: mode -> the modes whose cell is "yes"."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| from \\ to |"))
    cols = [x.strip(" `") for x in lines[start].strip().strip("|").split("|")][1:]
    assert cols == [M(x).name for x in ALL_MODES], cols
    table: dict[int, frozenset[int]] = {}
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [x.strip(" `") for x in line.strip().strip("|").split("|")]
        assert len(cells) == len(cols) + 1, line
        assert all(x in ("yes", "no") for x in cells[1:]), line
        table[int(M[cells[0]])] = frozenset(
            int(M[col]) for col, cell in zip(cols, cells[1:], strict=True) if cell == "yes")
    return table


@pytest.mark.parametrize("current", ALL_MODES, ids=lambda x: M(x).name)
@pytest.mark.parametrize("requested", ALL_MODES, ids=lambda x: M(x).name)
def test_mode_transition_table_row_by_row(current: int, requested: int) -> None:
    fw, hal = session()
    fw.mode = current
    msgs = set_mode(fw, hal, requested)
    allowed = requested in ALLOWED_TRANSITIONS[current]
    if allowed:
        assert of(m.Ack, msgs), msgs
        # LOCKOUT ACKs ESTOP and stays LOCKOUT; every other accepted request is carried out
        assert fw.mode == (M.LOCKOUT if current == M.LOCKOUT else requested)
        assert fw.mode == mode_after(current, requested)
    else:
        (nack,) = of(m.Nack, msgs)
        assert nack.error == m.Error.INVALID_TRANSITION and nack.detail == current
        # BOOT leaves by itself for IDLE once its ticks are done; every other mode stays
        assert fw.mode == (M.IDLE if current == M.BOOT else current)


def test_transition_table_covers_every_mode() -> None:
    assert sorted(ALLOWED_TRANSITIONS) == ALL_MODES
    # R1: FAULT leaves by IDLE (the clear) or ESTOP; ESTOP by IDLE; LOCKOUT by nothing
    assert ALLOWED_TRANSITIONS[M.FAULT] == {M.IDLE, M.ESTOP}
    assert ALLOWED_TRANSITIONS[M.ESTOP] == {M.IDLE, M.ESTOP}
    assert ALLOWED_TRANSITIONS[M.LOCKOUT] == {M.ESTOP}
    assert all(M.ESTOP in allowed for allowed in ALLOWED_TRANSITIONS.values())
    assert not any(M.LOCKOUT in allowed or M.FAULT in allowed or M.BOOT in allowed
                   for allowed in ALLOWED_TRANSITIONS.values())


@pytest.mark.parametrize("page", ["docs/firmware.md", "protocol/PROTOCOL.md"])
def test_transition_table_matches_the_docs(page: str) -> None:
    table = parse_mode_table((ROOT / page).read_text())
    assert table == {k: frozenset(v) for k, v in ALLOWED_TRANSITIONS.items()}


def test_inner_torque_loop_is_eq_25_in_q12() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.TORQUE)
    hal.adc = [205 + 1000, 205 + 500, 205 + 100, 205 + 2000]
    hal.adc_noise = False
    hal.send(m.TorqueSetpoint(telemetry_seq=0, tendon_torque=[1500, 1500, 1500, 1500]))
    run(fw, hal, 60)  # the slew limit lets the command reach the P law
    torque = fw.torque
    expect = [mul_shift_round_sat16(fw.inner_gain, 1500 - t, 12) for t in torque]
    expect = [max(-fw.velocity_limit, min(fw.velocity_limit, v)) for v in expect]
    assert hal.motor_velocity == expect
    assert expect[0] > 0 and expect[3] < 0  # below setpoint winds in, above pays out


def test_setpoints_are_clamped_to_floor_and_ceiling() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.TORQUE)
    hal.send(m.TorqueSetpoint(telemetry_seq=0, tendon_torque=[-32768, 32767, 0, 100]))
    msgs = run(fw, hal, 5)
    tele = of(m.Telemetry, msgs)[-1]
    assert tele.status_flags & S.TORQUE_CLAMPED
    # T2 asks far above the ceiling: the effective target is the ceiling, so the error is
    # ceiling - torque, and the command is bounded by the velocity limit and the slew
    assert all(abs(v) <= fw.velocity_limit for v in hal.motor_velocity)
    assert all(v >= 0 for v in hal.motor_velocity)  # every target >= floor > torque ~ 0


def test_velocity_and_slew_limits() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.VELOCITY)
    hal.send(m.VelocityCommand(telemetry_seq=0, motor_velocity=[30000, -30000, 100, 0]))
    run(fw, hal, 1)
    slew = fw.slew_per_tick
    assert hal.motor_velocity == [slew, -slew, 100, 0]
    for _ in range(200):
        hal.send(m.VelocityCommand(telemetry_seq=0, motor_velocity=[30000, -30000, 100, 0]))
        run(fw, hal, 1)
    assert hal.motor_velocity == [fw.velocity_limit, -fw.velocity_limit, 100, 0]


def test_never_winds_in_above_the_ceiling() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.VELOCITY)
    hal.adc = [205 + 2800, 205, 205, 205]  # T1 at 0.36 N*m: above the 0.35 N*m ceiling
    hal.send(m.VelocityCommand(telemetry_seq=0, motor_velocity=[2000, 2000, 0, 0]))
    run(fw, hal, 1)
    assert hal.motor_velocity[0] == 0 and hal.motor_velocity[1] > 0


def test_watchdog_puts_the_board_in_hold_within_its_timeout() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.TORQUE)
    timeout_ticks = c.DEFAULT_WATCHDOG_TIMEOUT_MS  # 1 ms ticks
    msgs = run(fw, hal, timeout_ticks - 2)
    assert fw.mode == M.TORQUE and not of(m.FaultEvent, msgs)
    msgs = run(fw, hal, 4)
    assert fw.mode == M.HOLD
    (event,) = of(m.FaultEvent, msgs)
    assert event.fault_code == m.FaultCode.WATCHDOG and event.mode_before == M.TORQUE
    tele = of(m.Telemetry, run(fw, hal, 10))[-1]
    assert tele.mode == M.HOLD and tele.status_flags & S.WATCHDOG_EXPIRED
    # in HOLD: every tendon above the floor is held (never wound out), below it wound in
    hal.adc = [205 + 1000, 205, 205 + 1000, 205]
    run(fw, hal, 50)
    assert hal.motor_velocity[0] == 0 and hal.motor_velocity[1] > 0
    assert all(v >= 0 for v in hal.motor_velocity)
    # the host resumes by command; the flag clears
    assert of(m.Ack, set_mode(fw, hal, M.TORQUE))
    tele = of(m.Telemetry, run(fw, hal, 10))[-1]
    assert tele.mode == M.TORQUE and not tele.status_flags & S.WATCHDOG_EXPIRED


def test_heartbeat_keeps_the_watchdog_fed() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.TORQUE)
    for _ in range(10):
        hal.send(m.Heartbeat(telemetry_seq=0))
        run(fw, hal, 40)
    assert fw.mode == M.TORQUE


def test_setpoint_outside_its_mode_is_nacked() -> None:
    fw, hal = session()
    hal.send(m.TorqueSetpoint(telemetry_seq=0, tendon_torque=[200] * 4))
    (nack,) = of(m.Nack, run(fw, hal, 1))
    assert nack.error == m.Error.NOT_ALLOWED_IN_MODE and nack.detail == M.IDLE


def test_parameters_only_in_idle_or_hold_and_consistent() -> None:
    fw, hal = session()
    good = m.SetParameters(inner_gain=4096, torque_ceiling=3000, pretension_floor=300,
                           velocity_limit=5000, slew_limit=500, telemetry_rate_hz=500,
                           watchdog_timeout_ms=50)
    hal.send(good)
    msgs = run(fw, hal, 1)
    assert of(m.Ack, msgs) and of(m.Parameters, msgs)[0].to_dict() == good.to_dict()
    assert fw.telemetry_divider == 2 and fw.slew_per_tick == 50
    hal.send(m.SetParameters(inner_gain=4096, torque_ceiling=100, pretension_floor=300,
                             velocity_limit=5000, slew_limit=500, telemetry_rate_hz=500,
                             watchdog_timeout_ms=50))
    (nack,) = of(m.Nack, run(fw, hal, 1))
    assert nack.error == m.Error.OUT_OF_RANGE and nack.detail == 2
    set_mode(fw, hal, M.TORQUE)
    hal.send(good)
    (nack,) = of(m.Nack, run(fw, hal, 1))
    assert nack.error == m.Error.NOT_ALLOWED_IN_MODE


def test_telemetry_rate_follows_the_parameter() -> None:
    fw, hal = session()
    msgs = run(fw, hal, 1000)
    assert len(of(m.Telemetry, msgs)) == 250
    times = [t.board_time_us for t in of(m.Telemetry, msgs)]
    assert {b - a for a, b in itertools.pairwise(times)} == {4000}


def test_round_trip_and_lockstep_reply_tracking() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.TORQUE)
    while fw.tick_count % fw.telemetry_divider:  # stop right after a telemetry tick
        run(fw, hal, 1)
    assert fw.reply_pending
    seq = fw.last_telemetry_seq
    assert seq is not None
    run(fw, hal, 2)
    hal.send(m.TorqueSetpoint(telemetry_seq=seq, tendon_torque=[300] * 4))
    run(fw, hal, 1)  # handled 3 ticks after the telemetry left
    assert not fw.reply_pending and fw.round_trip_us == 3000
    tele = of(m.Telemetry, run(fw, hal, 4))[-1]
    assert tele.round_trip_us == 3000


def test_stuck_torque_sensor_faults_and_stops_the_motors() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.TORQUE)
    hal.adc_noise = False
    msgs = []
    for _ in range(c.SENSOR_STUCK_TICKS + 5):
        hal.send(m.TorqueSetpoint(telemetry_seq=0, tendon_torque=[2000] * 4))
        msgs += run(fw, hal, 1)
    assert fw.mode == M.FAULT
    events = of(m.FaultEvent, msgs)
    assert events and events[0].fault_code == m.FaultCode.TORQUE_SENSOR
    assert hal.motor_velocity == [0, 0, 0, 0]
    assert of(m.Telemetry, run(fw, hal, 4))[-1].fault_flags & m.FaultFlag.TORQUE_SENSOR_T1
    # the clear is judged on the readings up to now: refused while stuck (R2), accepted once
    # the sensors have moved again
    (nack,) = of(m.Nack, set_mode(fw, hal, M.IDLE))
    assert nack.error == m.Error.FAULT_PERSISTS and nack.detail == 0b1111
    hal.adc_noise = True
    run(fw, hal, 1)
    assert of(m.Ack, set_mode(fw, hal, M.IDLE)) and fw.fault_flags == 0


def test_stuck_imu_faults() -> None:
    fw, hal = session()
    hal.imu_noise = False
    run(fw, hal, (c.IMU_STUCK_SAMPLES + 2) * fw.telemetry_divider)
    assert fw.mode == M.FAULT and fw.fault_flags & m.FaultFlag.IMU_EE


def test_stalled_motor_faults() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.VELOCITY)
    hal.motor_moves = False
    for _ in range(c.STALL_TICKS + 30):
        hal.send(m.VelocityCommand(telemetry_seq=0, motor_velocity=[3000, 0, 0, 0]))
        run(fw, hal, 1)
    assert fw.mode == M.FAULT and fw.fault_flags & m.FaultFlag.MOTOR_STALL


def test_moving_motor_is_not_a_stall() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.VELOCITY)
    for _ in range(c.STALL_TICKS + 30):
        hal.send(m.VelocityCommand(telemetry_seq=0, motor_velocity=[1000, -1000, 0, 0]))
        run(fw, hal, 1)
    assert fw.mode == M.VELOCITY


def test_fault_line_is_an_estop() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.TORQUE)
    hal.fault = True
    run(fw, hal, 1)
    assert fw.mode == M.ESTOP and not hal.motors_enabled and hal.motor_velocity == [0] * 4


def test_missed_tick_flag_and_count() -> None:
    fw, hal = session()
    hal.tick_cost_us = 1500
    tele = of(m.Telemetry, run(fw, hal, 4))[-1]
    assert tele.status_flags & S.MISSED_TICK and tele.tick_duration_us == 1500
    assert fw.missed_ticks >= 4
    hal.tick_cost_us = 30
    before = fw.missed_ticks
    hal.t_us += 5000  # the scheduler ran us 5 ms late
    run(fw, hal, 1)
    assert fw.missed_ticks == before + 5


def test_reset_needs_the_magic() -> None:
    fw, hal = session()
    hal.send(m.Reset(magic=1))
    (nack,) = of(m.Nack, run(fw, hal, 1))
    assert nack.error == m.Error.BAD_MAGIC and not hal.reset_requested
    hal.send(m.Reset(magic=RESET_MAGIC))
    assert of(m.Ack, run(fw, hal, 1)) and hal.reset_requested


def test_tx_overflow_is_reported() -> None:
    fw, hal = session()
    hal.tx_room = False
    run(fw, hal, 8)
    hal.tx_room = True
    tele = of(m.Telemetry, run(fw, hal, 4))[-1]
    assert tele.status_flags & S.TX_OVERFLOW


def test_a_hello_during_boot_is_not_followed_by_a_second_board_info() -> None:
    hal = FakeHal()
    fw = Firmware(hal)
    hal.send(own_hello())
    msgs = run(fw, hal, c.BOOT_TICKS + 3)
    assert len(of(m.BoardInfo, msgs)) == 1 and fw.mode == M.IDLE and fw.session_open


def test_telemetry_stays_on_the_board_clock_grid_across_skipped_ticks() -> None:
    fw, hal = session()
    while fw.tick_count % fw.telemetry_divider:
        run(fw, hal, 1)
    run(fw, hal, 1)
    hal.t_us += 3000  # three ticks never ran, the next telemetry tick among them
    msgs = run(fw, hal, 8)
    times = [t.board_time_us for t in of(m.Telemetry, msgs)]
    # the frame due in the skipped ticks goes out on the first tick after them (1 ms late),
    # and the next ones are back on the 4 ms grid of the board clock (not shifted by the gap)
    assert [b - a for a, b in itertools.pairwise(times)] == [3000, 4000]
