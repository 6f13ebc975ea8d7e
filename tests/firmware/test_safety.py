"""The safety rules R1-R5 of the spec (protocol/PROTOCOL.md, sections 4 and 5) against a fake HAL:
the latch, the clear refused while the cause persists, the lockout, the hardware limits and the
over-tension trip, the PONG rate limit."""

from __future__ import annotations

import itertools

import pytest

from firmware_py import config as c
from firmware_py.config import FirmwareConfig
from firmware_py.firmware import RESET_MAGIC, Firmware
from firmware_py.fixedpoint import mul_shift_round_sat16
from protocol import messages as m
from protocol.base import Message
from protocol.handshake import own_hello
from tests.firmware.fakehal import FakeHal
from tests.firmware.test_firmware import of, run, session, set_mode

M = m.Mode
F = m.FaultFlag
E = m.Error
S = m.StatusFlag
#: ADC counts at zero torque and 0.1 mN*m per count of the default calibration page
ZERO = 200
UNITS_PER_COUNT = 1.25


def counts_for(torque: int) -> int:
    """The ADC reading whose calibrated torque is `torque` (raw, a multiple of 5 units)."""
    assert torque % 5 == 0
    return ZERO + torque * 4 // 5


def nack(msgs: list[Message]) -> m.Nack:
    (n,) = of(m.Nack, msgs)
    assert isinstance(n, m.Nack)
    return n


def stuck_fault(fw: Firmware, hal: FakeHal, channel: int = 1) -> None:
    """TORQUE mode, then torque channel `channel` freezes until the board faults."""
    set_mode(fw, hal, M.TORQUE)
    hal.stuck[channel] = 300
    for _ in range(c.SENSOR_STUCK_TICKS + 2):
        hal.send(m.TorqueSetpoint(telemetry_seq=0, tendon_torque=[2000] * 4))
        run(fw, hal, 1)
    assert fw.mode == M.FAULT and fw.fault_flags == 1 << channel


def params(**fields: int) -> m.SetParameters:
    values = dict(m.PARAMETER_DEFAULTS)
    values.update(fields)
    return m.SetParameters(**values)


# ---------------------------------------------------------------------------------------------
# R1 latch
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("requested", [M.TORQUE, M.INIT, M.VELOCITY, M.HOLD],
                         ids=lambda x: M(x).name)
def test_fault_is_latched_against_every_mode_but_idle_and_estop(requested: int) -> None:
    fw, hal = session()
    stuck_fault(fw, hal)
    for _ in range(5):
        n = nack(set_mode(fw, hal, requested))
        assert n.error == E.INVALID_TRANSITION and n.detail == M.FAULT
    assert fw.mode == M.FAULT and fw.fault_flags == F.TORQUE_SENSOR_T2
    assert hal.motor_velocity == [0, 0, 0, 0]


def test_setpoints_hello_and_parameters_do_not_leave_fault() -> None:
    fw, hal = session()
    stuck_fault(fw, hal)
    hal.send(m.TorqueSetpoint(telemetry_seq=0, tendon_torque=[3000] * 4))
    hal.send(m.VelocityCommand(telemetry_seq=0, motor_velocity=[3000] * 4))
    hal.send(params())
    hal.send(m.Heartbeat(telemetry_seq=0))
    hal.send(own_hello())
    msgs = run(fw, hal, 3)
    assert [n.error for n in of(m.Nack, msgs)] == [E.NOT_ALLOWED_IN_MODE] * 3
    assert fw.mode == M.FAULT and fw.fault_flags == F.TORQUE_SENSOR_T2 and fw.session_open


def test_estop_from_fault_goes_straight_to_estop_and_keeps_the_fault_bits() -> None:
    fw, hal = session()
    stuck_fault(fw, hal)
    hal.stuck.clear()
    run(fw, hal, 2)  # the cause is gone, but nobody cleared
    hal.send(m.SetMode(mode=M.ESTOP))
    msgs = run(fw, hal, 5)
    assert of(m.Ack, msgs) and fw.mode == M.ESTOP
    assert [t.mode for t in of(m.Telemetry, msgs)] == [M.ESTOP] * len(of(m.Telemetry, msgs))
    assert not hal.motors_enabled and fw.fault_flags == F.TORQUE_SENSOR_T2
    # ESTOP again is a no-op ACK; only the clear leaves, and it clears the fault bits as well
    assert of(m.Ack, set_mode(fw, hal, M.ESTOP)) and fw.mode == M.ESTOP
    assert of(m.Ack, set_mode(fw, hal, M.IDLE)) and fw.mode == M.IDLE
    assert fw.fault_flags == 0 and hal.motors_enabled


def test_a_commanded_estop_without_fault_bits_clears() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.TORQUE)
    assert of(m.Ack, set_mode(fw, hal, M.ESTOP)) and not hal.motors_enabled
    n = nack(set_mode(fw, hal, M.TORQUE))
    assert n.error == E.INVALID_TRANSITION and n.detail == M.ESTOP
    assert of(m.Ack, set_mode(fw, hal, M.IDLE)) and hal.motors_enabled and fw.mode == M.IDLE
    assert fw.fault_episodes == 0


# ---------------------------------------------------------------------------------------------
# R2 the clear is refused while the cause persists
# ---------------------------------------------------------------------------------------------

def test_clear_is_refused_while_a_sensor_stays_stuck_and_accepted_once_it_moves() -> None:
    fw, hal = session()
    stuck_fault(fw, hal, channel=1)
    same_before = fw._adc_same[1]
    for _ in range(50):  # a host hammering the clear, every tick
        n = nack(set_mode(fw, hal, M.IDLE))
        assert n.error == E.FAULT_PERSISTS and n.detail == F.TORQUE_SENSOR_T2
        assert fw.mode == M.FAULT and fw.fault_flags == F.TORQUE_SENSOR_T2
    assert fw.clears_refused == 50
    # the detection counter was not reset by the refused clears: it kept counting
    assert fw._adc_same[1] == same_before + 50
    hal.stuck.clear()
    run(fw, hal, 1)  # one fresh reading
    msgs = set_mode(fw, hal, M.IDLE)
    assert of(m.Ack, msgs) and fw.mode == M.IDLE and fw.fault_flags == 0
    assert not of(m.FaultEvent, run(fw, hal, 50)) and fw.mode == M.IDLE


def test_a_sensor_that_sticks_again_after_a_clear_is_a_new_episode() -> None:
    fw, hal = session()
    stuck_fault(fw, hal)
    hal.stuck.clear()
    run(fw, hal, 1)
    assert of(m.Ack, set_mode(fw, hal, M.IDLE))
    stuck_fault(fw, hal)
    assert fw.fault_episodes == 2


def test_a_railed_sensor_persists() -> None:
    fw, hal = session()
    hal.stuck[3] = 0  # the bottom rail (4095 would also read as over-tension)
    msgs = run(fw, hal, 12)
    (event,) = of(m.FaultEvent, msgs)
    assert event.fault_code == m.FaultCode.TORQUE_SENSOR and event.detail == 3
    n = nack(set_mode(fw, hal, M.IDLE))
    assert n.error == E.FAULT_PERSISTS and n.detail == F.TORQUE_SENSOR_T4
    hal.stuck.clear()
    run(fw, hal, 1)
    assert of(m.Ack, set_mode(fw, hal, M.IDLE))


def test_a_stuck_imu_persists() -> None:
    fw, hal = session()
    hal.imu_noise = False
    run(fw, hal, (c.IMU_STUCK_SAMPLES + 2) * fw.telemetry_divider)
    assert fw.mode == M.FAULT
    n = nack(set_mode(fw, hal, M.IDLE))
    assert n.error == E.FAULT_PERSISTS and n.detail == F.IMU_EE | F.IMU_BASE
    hal.imu_noise = True
    run(fw, hal, 2 * fw.telemetry_divider)  # new samples (the IMUs are read for telemetry)
    assert of(m.Ack, set_mode(fw, hal, M.IDLE)) and fw.fault_flags == 0


def test_over_tension_clear_is_refused_while_the_tension_stays_high() -> None:
    fw, hal = session()
    hal.adc = [counts_for(4200), 245, 245, 245]  # 0.42 N*m: above the 0.40 N*m trip
    msgs = run(fw, hal, 2)
    (event,) = of(m.FaultEvent, msgs)
    assert event.fault_code == m.FaultCode.OVER_TENSION and event.detail == 0
    assert fw.mode == M.FAULT
    # the relief pays the over-tensioned tendon out; the others stay still
    assert hal.motor_velocity[0] < 0 and hal.motor_velocity[1:] == [0, 0, 0]
    for _ in range(10):
        n = nack(set_mode(fw, hal, M.IDLE))
        assert n.error == E.FAULT_PERSISTS and n.detail == F.OVER_TENSION
    hal.adc[0] = counts_for(3000)
    run(fw, hal, 1)
    assert of(m.Ack, set_mode(fw, hal, M.IDLE)) and fw.fault_flags == 0


def test_the_estop_line_persists_while_asserted() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.TORQUE)
    hal.fault = True
    run(fw, hal, 1)
    assert fw.mode == M.ESTOP and not hal.motors_enabled
    for _ in range(5):
        n = nack(set_mode(fw, hal, M.IDLE))
        assert n.error == E.FAULT_PERSISTS and n.detail == F.ESTOP_LINE
        assert not hal.motors_enabled
    hal.fault = False
    assert of(m.Ack, set_mode(fw, hal, M.IDLE)) and hal.motors_enabled and fw.fault_flags == 0


def test_the_detail_names_every_persisting_cause() -> None:
    fw, hal = session()
    stuck_fault(fw, hal, channel=0)
    hal.fault = True
    run(fw, hal, 1)
    assert fw.mode == M.ESTOP and fw.fault_flags == F.TORQUE_SENSOR_T1 | F.ESTOP_LINE
    n = nack(set_mode(fw, hal, M.IDLE))
    assert n.detail == F.TORQUE_SENSOR_T1 | F.ESTOP_LINE
    hal.fault = False
    assert nack(set_mode(fw, hal, M.IDLE)).detail == F.TORQUE_SENSOR_T1
    assert fw.fault_episodes == 1  # the second bit came while the first was latched


def test_a_motor_stall_clear_is_allowed_and_counts_toward_the_lockout() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.VELOCITY)
    hal.motor_moves = False
    for _ in range(c.STALL_TICKS + 30):
        hal.send(m.VelocityCommand(telemetry_seq=0, motor_velocity=[3000, 0, 0, 0]))
        run(fw, hal, 1)
    assert fw.mode == M.FAULT and fw.fault_flags == F.MOTOR_STALL
    assert of(m.Ack, set_mode(fw, hal, M.IDLE)) and fw.fault_flags == 0
    assert fw.fault_episodes == 1


# ---------------------------------------------------------------------------------------------
# R3 lockout
# ---------------------------------------------------------------------------------------------

def line_episode(fw: Firmware, hal: FakeHal) -> list[Message]:
    """One fault episode by the fault line, released and cleared unless it locked out."""
    hal.fault = True
    msgs = run(fw, hal, 2)
    hal.fault = False
    msgs += run(fw, hal, 1)
    if fw.mode != M.LOCKOUT:
        hal.send(m.SetMode(mode=M.IDLE))
        msgs += run(fw, hal, 1)
        assert fw.mode == M.IDLE
    return msgs


def later(hal: FakeHal, seconds: float) -> None:
    """Board time passes (the firmware sees the gap as skipped ticks)."""
    hal.t_us += round(seconds * 1e6)


def test_three_episodes_within_60_s_lock_the_board_out() -> None:
    fw, hal = session()
    line_episode(fw, hal)
    later(hal, 25)
    line_episode(fw, hal)
    later(hal, 34.9)  # the third at 59.9 s after the first
    set_mode(fw, hal, M.TORQUE)
    msgs = line_episode(fw, hal)
    assert fw.mode == M.LOCKOUT and fw.fault_episodes == 3
    events = of(m.FaultEvent, msgs)
    assert [e.fault_code for e in events] == [m.FaultCode.ESTOP_LINE, m.FaultCode.LOCKOUT]
    assert (events[0].mode_before, events[0].mode_after) == (M.TORQUE, M.ESTOP)
    assert (events[1].mode_before, events[1].mode_after) == (M.ESTOP, M.LOCKOUT)
    assert events[1].detail == m.LOCKOUT_FAULTS
    assert not hal.motors_enabled and hal.motor_velocity == [0, 0, 0, 0]
    assert of(m.Telemetry, run(fw, hal, 8))[-1].mode == M.LOCKOUT


def test_three_episodes_spread_over_more_than_60_s_do_not() -> None:
    fw, hal = session()
    line_episode(fw, hal)
    later(hal, 31)
    line_episode(fw, hal)
    later(hal, 31)  # 62 s after the first
    line_episode(fw, hal)
    assert fw.mode == M.IDLE and fw.fault_episodes == 3
    later(hal, 20)  # the second, third and fourth are within 60 s
    line_episode(fw, hal)
    assert fw.mode == M.LOCKOUT


def test_different_fault_kinds_count_together() -> None:
    fw, hal = session()
    stuck_fault(fw, hal)  # TORQUE_SENSOR
    hal.stuck.clear()
    run(fw, hal, 1)
    set_mode(fw, hal, M.IDLE)
    hal.adc[2] = counts_for(4200)  # OVER_TENSION
    run(fw, hal, 2)
    hal.adc[2] = 245
    run(fw, hal, 1)
    assert of(m.Ack, set_mode(fw, hal, M.IDLE))
    line_episode(fw, hal)  # ESTOP_LINE
    assert fw.mode == M.LOCKOUT


def test_watchdog_holds_are_not_faults() -> None:
    fw, hal = session()
    for _ in range(10):
        set_mode(fw, hal, M.TORQUE)
        msgs = run(fw, hal, c.DEFAULT_WATCHDOG_TIMEOUT_MS + 5)
        assert fw.mode == M.HOLD
        assert [e.fault_code for e in of(m.FaultEvent, msgs)] == [m.FaultCode.WATCHDOG]
    assert fw.fault_episodes == 0 and fw.fault_flags == 0


def lockout() -> tuple[Firmware, FakeHal]:
    fw, hal = session()
    for _ in range(m.LOCKOUT_FAULTS):
        line_episode(fw, hal)
    assert fw.mode == M.LOCKOUT
    return fw, hal


@pytest.mark.parametrize("requested", [int(x) for x in M], ids=lambda x: M(x).name)
def test_no_set_mode_leaves_lockout(requested: int) -> None:
    fw, hal = lockout()
    enables = len(hal.enable_log)
    msgs = set_mode(fw, hal, requested)
    if requested == M.ESTOP:
        assert of(m.Ack, msgs)
    else:
        n = nack(msgs)
        assert n.error == E.INVALID_TRANSITION and n.detail == M.LOCKOUT
    assert fw.mode == M.LOCKOUT and True not in hal.enable_log[enables:]


def test_nothing_leaves_lockout() -> None:
    fw, hal = lockout()
    enables = len(hal.enable_log)
    good_reset = hal.send(m.Reset(magic=RESET_MAGIC))
    hal.send(m.Reset(magic=1))
    hal.send(params())
    hal.send(m.TorqueSetpoint(telemetry_seq=0, tendon_torque=[3000] * 4))
    hal.send(m.VelocityCommand(telemetry_seq=0, motor_velocity=[3000] * 4))
    msgs = [x for x in run(fw, hal, 1) if not isinstance(x, m.Telemetry)]
    nacks = of(m.Nack, msgs)
    assert len(nacks) == 5 and not of(m.Ack, msgs)
    assert all(isinstance(n, m.Nack) and n.error == E.NOT_ALLOWED_IN_MODE
               and n.detail == M.LOCKOUT for n in nacks)
    assert isinstance(nacks[0], m.Nack) and nacks[0].command_seq == good_reset
    assert not hal.reset_requested
    # HELLO, PING and HEARTBEAT are still handled; a board-to-host id is still refused
    hal.send(own_hello())
    hal.send(m.Ping(token=5))
    hal.send(m.Heartbeat(telemetry_seq=0))
    hal.send(m.Ack(command_id=1, command_seq=1))
    msgs = [x for x in run(fw, hal, 1) if not isinstance(x, m.Telemetry)]
    assert [type(x) for x in msgs] == [m.BoardInfo, m.Parameters, m.Ack, m.Pong, m.Nack]
    # every SET_MODE, new faults, the fault line, a long time: still LOCKOUT, motors off
    for mode in M:
        hal.send(m.SetMode(mode=mode))
    hal.fault = True
    hal.stuck[0] = 300
    run(fw, hal, c.SENSOR_STUCK_TICKS + 5)
    hal.fault = False
    hal.stuck.clear()
    later(hal, 120)
    tele = of(m.Telemetry, run(fw, hal, 8))
    assert tele and all(t.mode == M.LOCKOUT for t in tele)
    assert fw.mode == M.LOCKOUT and True not in hal.enable_log[enables:]
    assert not hal.motors_enabled and hal.motor_velocity == [0, 0, 0, 0]
    assert fw.fault_flags & F.TORQUE_SENSOR_T1  # latched and reported, the mode stays


def test_a_power_cycle_leaves_lockout() -> None:
    fw, hal = lockout()
    fw = Firmware(hal)  # a new boot
    run(fw, hal, c.BOOT_TICKS + 1)
    assert fw.mode == M.IDLE and fw.fault_episodes == 0


# ---------------------------------------------------------------------------------------------
# R4 hardware limits and the over-tension trip
# ---------------------------------------------------------------------------------------------

def _beyond_limit_cases() -> list[tuple[str, int]]:
    cases = []
    for name, (lo, hi) in m.PARAMETER_LIMITS.items():
        i = m.SetParameters.FIELD_NAMES.index(name)
        wire_lo, wire_hi = m.SetParameters.VALUE_MIN[i], m.SetParameters.VALUE_MAX[i]
        if hi < wire_hi:
            cases += [(name, hi + 1), (name, wire_hi)]
        if lo > wire_lo:
            cases += [(name, lo - 1), (name, wire_lo)]
    return cases


BEYOND = _beyond_limit_cases()


def test_the_limit_cases_cover_the_narrowed_fields() -> None:
    assert {name for name, _ in BEYOND} == {"torque_ceiling", "pretension_floor",
                                            "velocity_limit", "slew_limit",
                                            "watchdog_timeout_ms"}
    assert set(m.PARAMETER_LIMITS) == set(m.SetParameters.FIELD_NAMES)


@pytest.mark.parametrize(("name", "value"), BEYOND, ids=[f"{n}={v}" for n, v in BEYOND])
def test_set_parameters_beyond_a_hardware_limit_is_nacked_with_its_field(name: str,
                                                                          value: int) -> None:
    fw, hal = session()
    before = fw.parameters_message()
    fields = {name: value}
    if name == "pretension_floor":
        fields["torque_ceiling"] = 3500  # the floor is not refused for being above the ceiling
    hal.send(params(**fields).validate())  # wire-legal
    n = nack(run(fw, hal, 1))
    assert n.error == E.OUT_OF_RANGE
    assert n.detail == m.SetParameters.FIELD_NAMES.index(name)
    assert fw.parameters_message() == before


@pytest.mark.parametrize("name", list(m.PARAMETER_LIMITS))
@pytest.mark.parametrize("side", [0, 1], ids=["min", "max"])
def test_set_parameters_at_each_hardware_limit_is_accepted(name: str, side: int) -> None:
    fw, hal = session()
    value = m.PARAMETER_LIMITS[name][side]
    fields = {name: value}
    if name == "torque_ceiling" and value < m.PARAMETER_DEFAULTS["pretension_floor"]:
        fields["pretension_floor"] = 0
    hal.send(params(**fields))
    msgs = run(fw, hal, 1)
    assert of(m.Ack, msgs), msgs
    assert getattr(fw.parameters_message(), name) == value


def test_the_first_bad_field_is_named_and_the_mode_comes_first() -> None:
    fw, hal = session()
    hal.send(params(velocity_limit=65000, torque_ceiling=32767, watchdog_timeout_ms=10000))
    n = nack(run(fw, hal, 1))
    assert n.error == E.OUT_OF_RANGE
    assert n.detail == m.SetParameters.FIELD_NAMES.index("torque_ceiling")
    set_mode(fw, hal, M.TORQUE)
    hal.send(params(torque_ceiling=32767))
    n = nack(run(fw, hal, 1))
    assert n.error == E.NOT_ALLOWED_IN_MODE and n.detail == M.TORQUE


@pytest.mark.parametrize(("ceiling", "trip"), [(2000, 2500), (3500, 4000), (100, 600)])
def test_the_over_tension_trip_follows_the_ceiling(ceiling: int, trip: int) -> None:
    fw, hal = session()
    hal.send(params(torque_ceiling=ceiling, pretension_floor=min(200, ceiling)))
    assert of(m.Ack, run(fw, hal, 1))
    assert fw.over_tension_trip == trip == min(ceiling + m.OVER_TENSION_MARGIN,
                                               m.OVER_TENSION_TRIP)
    hal.adc_noise = False
    hal.adc = [245, counts_for(trip), 245, 245]  # at the trip: no fault
    run(fw, hal, 5)
    assert fw.mode == M.IDLE and fw.fault_flags == 0
    hal.adc[1] += 1  # 1.25 units above it
    msgs = run(fw, hal, 1)
    (event,) = of(m.FaultEvent, msgs)
    assert event.fault_code == m.FaultCode.OVER_TENSION and event.detail == 1
    assert fw.mode == M.FAULT


def test_the_trip_holds_whatever_the_calibration_page_says() -> None:
    hal = FakeHal()
    cfg = FirmwareConfig()
    cfg.defaults["torque_ceiling"] = 32767  # a bad build: the absolute trip still holds
    fw = Firmware(hal, cfg)
    assert fw.over_tension_trip == m.OVER_TENSION_TRIP
    hal.adc = [245, 245, counts_for(4100), 245]
    run(fw, hal, c.BOOT_TICKS + 2)
    assert fw.fault_flags == F.OVER_TENSION and fw.mode == M.FAULT


# ---------------------------------------------------------------------------------------------
# R5 PONG priority
# ---------------------------------------------------------------------------------------------

def test_a_ping_burst_gets_one_pong_and_is_counted() -> None:
    fw, hal = session()
    while fw.tick_count % fw.telemetry_divider:  # right after a telemetry tick
        run(fw, hal, 1)
    for k in range(100):
        hal.send(m.Ping(token=k))
    msgs = run(fw, hal, 1)
    pongs = of(m.Pong, msgs)
    assert len(pongs) == 1 and isinstance(pongs[0], m.Pong) and pongs[0].token == 0
    assert fw.pongs_dropped == 99 and fw.pongs_sent == 1
    tele = of(m.Telemetry, run(fw, hal, fw.telemetry_divider))
    assert tele and tele[0].status_flags & S.PONG_DROPPED
    tele = of(m.Telemetry, run(fw, hal, fw.telemetry_divider))
    assert tele and not tele[0].status_flags & S.PONG_DROPPED  # an event: reported once


def test_pings_are_answered_once_per_interval() -> None:
    fw, hal = session()
    pongs = []
    for k in range(100):  # a PING every 1 ms for 100 ms
        hal.send(m.Ping(token=k))
        pongs += of(m.Pong, run(fw, hal, 1))
    interval_ticks = m.PONG_MIN_INTERVAL_US // hal.period_us
    assert [p.token for p in pongs if isinstance(p, m.Pong)] == list(
        range(0, 100, interval_ticks))
    assert fw.pongs_dropped == 100 - len(pongs)


def test_a_ping_flood_leaves_the_telemetry_whole() -> None:
    fw, hal = session()
    msgs: list[Message] = []
    for _ in range(1000):
        for k in range(10):
            hal.send(m.Ping(token=k))
        msgs += run(fw, hal, 1)
    assert len(of(m.Telemetry, msgs)) == 250
    assert len(of(m.Pong, msgs)) == 100 and fw.pongs_dropped == 9900


def test_velocity_mode_winds_in_no_faster_than_a_p_law_to_the_ceiling() -> None:
    fw, hal = session()
    set_mode(fw, hal, M.VELOCITY)
    hal.adc = [counts_for(3000), 245, 245, counts_for(3500)]
    for _ in range(100):
        hal.send(m.VelocityCommand(telemetry_seq=0, motor_velocity=[8000, 8000, -500, 8000]))
        run(fw, hal, 1)
    cap = mul_shift_round_sat16(c.CEILING_APPROACH_GAIN_Q12, 3500 - fw.torque[0], 12)
    assert 0 < hal.motor_velocity[0] == cap < fw.velocity_limit
    assert hal.motor_velocity[1] == fw.velocity_limit  # far below the ceiling: full speed
    assert hal.motor_velocity[2] == -500 and hal.motor_velocity[3] <= 0


def test_skipped_ticks_count_in_the_detection_windows() -> None:
    fw, hal = session()
    hal.stuck[0] = 300
    run(fw, hal, 100)
    assert fw.mode == M.IDLE
    later(hal, 0.15)  # 150 ticks never ran: the window is board time
    run(fw, hal, 1)
    assert fw.mode == M.FAULT and fw.fault_flags == F.TORQUE_SENSOR_T1


def test_over_tension_relief_pays_out_to_the_ceiling_and_never_winds_in() -> None:
    """In FAULT with OVER_TENSION latched, a tendon above the ceiling is paid out by the P
    law (slew and velocity limited), a tendon at or below it is left still; never wound in."""
    fw, hal = session()
    set_mode(fw, hal, M.TORQUE)
    hal.send(m.TorqueSetpoint(telemetry_seq=0, tendon_torque=[3000] * 4))
    hal.adc = [counts_for(4200), counts_for(2000), counts_for(100), counts_for(3400)]
    run(fw, hal, 1)
    assert fw.mode == M.FAULT and fw.fault_flags == F.OVER_TENSION
    seen: list[list[int]] = []
    for _ in range(c.SENSOR_STUCK_TICKS // 2):  # (constant readings: short of "stuck")
        run(fw, hal, 1)
        seen.append(list(hal.motor_velocity))
    assert all(v[0] <= 0 and v[1] == 0 and v[2] == 0 and v[3] == 0 for v in seen)
    law = mul_shift_round_sat16(fw.inner_gain, fw.torque_ceiling - fw.torque[0], 12)
    # the P law (the fake ADC jitters by a count or two), ramped by the slew limit
    assert abs(min(v[0] for v in seen) - max(law, -fw.velocity_limit)) <= 20 and law < 0
    steps = [b[0] - a[0] for a, b in itertools.pairwise(seen)]
    assert min(steps) >= -fw.slew_per_tick
    # at the ceiling the relief stops; the clear is accepted
    hal.adc = [counts_for(3490), counts_for(2005), counts_for(105), counts_for(3405)]
    run(fw, hal, 30)
    assert hal.motor_velocity == [0, 0, 0, 0]
    assert of(m.Ack, set_mode(fw, hal, M.IDLE)) and fw.mode == M.IDLE


def test_over_tension_relief_leaves_a_faulty_sensor_channel_still() -> None:
    """A railed sensor reads far above the trip; paying its tendon out would run the motor
    for ever on a reading that is not a tension: the channel stays still."""
    fw, hal = session()
    hal.adc = [245, 245, 245, 245]
    hal.stuck[0] = 4095  # railed high: over-tension at once and, after 10 ticks, a rail
    run(fw, hal, 20)
    assert fw.fault_flags & F.OVER_TENSION and fw.fault_flags & F.TORQUE_SENSOR_T1
    run(fw, hal, 5)
    assert hal.motor_velocity == [0, 0, 0, 0]
