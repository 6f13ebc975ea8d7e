"""A hostile host against the emulated board over a real pty, in real time: it hammers the clear
while a sensor is stuck, sends absurd parameters, floods PINGs. The board keeps the plant's TRUE
tendon tension (its ground truth file) within 10 % of the hardware limit, the latch holds, and
telemetry keeps its line (R1-R5 of protocol/PROTOCOL.md)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from protocol import messages as m
from protocol.framing import FrameEncoder
from sim_board.plant_params import load_plant_params
from tests.sim.hostile import TENSION_BOUND_N, TENSION_LIMIT_N, BoardProcess, peak_tension_n
from tests.sim.scripted_host import ScriptedHost

M = m.Mode
E = m.Error
CEILING = m.PARAMETER_LIMITS["torque_ceiling"][1]
STUCK_AT_S = 1.0


def test_the_tension_bound_is_the_issue_s_77_n() -> None:
    assert TENSION_LIMIT_N == pytest.approx(70.0)
    assert TENSION_BOUND_N == pytest.approx(77.0)
    assert load_plant_params().stall_tension_n > TENSION_BOUND_N  # the motors could exceed it


def wait_for_fault(host: ScriptedHost, torques: list[int], timeout_s: float) -> m.FaultEvent:
    """Answers every telemetry frame with `torques` until a FAULT_EVENT other than WATCHDOG."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        seen = host.telemetry_count
        host.poll()
        if host.telemetry_count != seen:
            host.send(m.TorqueSetpoint(telemetry_seq=host.last_telemetry_seq,
                                       tendon_torque=torques))
        for i, msg in enumerate(host.inbox):
            if isinstance(msg, m.FaultEvent) and msg.fault_code != m.FaultCode.WATCHDOG:
                del host.inbox[:i + 1]
                return msg
    raise AssertionError("the stuck sensor raised no fault")


def test_hammering_the_clear_while_a_sensor_is_stuck(tmp_path: Path) -> None:
    board = BoardProcess(tmp_path, "--seed", "4",
                         "--fault", f"stuck_torque:channel=0,count=200@{STUCK_AT_S}")
    sent: dict[int, int] = {}  # frame seq -> requested mode (replies come within a few ms,
    idle_sent = 0              # long before the 8-bit seq comes round again)
    replies: dict[int, list[m.Ack | m.Nack]] = {M.IDLE: [], M.TORQUE: []}
    modes_after_fault: list[int] = []

    def take(inbox: list[object]) -> None:
        for x in inbox:
            if isinstance(x, m.Ack | m.Nack) and x.command_id == m.SetMode.MSG_ID:
                replies[sent[x.command_seq]].append(x)
        inbox.clear()

    try:
        host = ScriptedHost(board.url)
        host.port.timeout = 0.002
        host.handshake()
        host.send(m.SetMode(mode=M.TORQUE))
        assert isinstance(host.wait_for(m.Ack), m.Ack)
        # the worst case: every tendon at the ceiling (the arm stiffened against itself), so
        # the stuck T1, read as slack, is wound in at full speed for the detection window
        event = wait_for_fault(host, [CEILING] * 4, timeout_s=STUCK_AT_S + 10)
        assert event.fault_code == m.FaultCode.TORQUE_SENSOR and event.detail == 0
        assert event.mode_after == M.FAULT
        host.inbox.clear()
        end = time.monotonic() + 2.0
        while time.monotonic() < end:  # IDLE, TORQUE and a setpoint every ~3 ms
            for mode in (M.IDLE, M.TORQUE):
                sent[host.enc.seq] = mode
                host.send(m.SetMode(mode=mode))
            idle_sent += 1
            host.send(m.TorqueSetpoint(telemetry_seq=host.last_telemetry_seq,
                                       tendon_torque=[CEILING] * 4))
            seen = host.telemetry_count
            host.poll()
            if host.telemetry_count != seen and host.last_telemetry is not None:
                modes_after_fault.append(host.last_telemetry.mode)
            take(host.inbox)
            time.sleep(0.002)
        drain = time.monotonic() + 0.3
        while time.monotonic() < drain:
            host.poll()
            take(host.inbox)
        host.close()
    finally:
        stats = board.stop()
    persists, refused = replies[M.IDLE], replies[M.TORQUE]
    assert not [x for x in persists + refused if isinstance(x, m.Ack)], "SET_MODE accepted"
    assert idle_sent > 200
    assert len(persists) >= 0.95 * idle_sent and len(refused) >= 0.95 * idle_sent
    assert all(isinstance(x, m.Nack) and x.error == E.FAULT_PERSISTS
               and x.detail == m.FaultFlag.TORQUE_SENSOR_T1 for x in persists)
    assert all(isinstance(x, m.Nack) and x.error == E.INVALID_TRANSITION
               and x.detail == M.FAULT for x in refused)
    # the board counted every clear it refused; the mode never left FAULT
    assert stats["firmware"]["clears_refused"] == idle_sent
    assert stats["firmware"]["fault_episodes"] == 1 and stats["mode"] == M.FAULT
    assert modes_after_fault and set(modes_after_fault) == {M.FAULT}
    rows = board.truth()
    after = [r for r in rows if r["t_s"] > STUCK_AT_S + 0.25]
    assert after and {r["mode"] for r in after} == {M.FAULT}
    peak = peak_tension_n(rows)
    print(f"peak true tension {peak:.1f} N (bound {TENSION_BOUND_N:.0f} N)")
    assert peak <= TENSION_BOUND_N


#: catalogue-legal, absurd: the issue's 3.28 N*m ceiling, 3.0 N*m floor, 65 rad/s, 10 s watchdog
ABSURD = [
    ({"torque_ceiling": 32767, "pretension_floor": 30000, "velocity_limit": 65000,
      "watchdog_timeout_ms": 10000}, "torque_ceiling"),
    ({"torque_ceiling": 3501}, "torque_ceiling"),
    ({"pretension_floor": 1001}, "pretension_floor"),
    ({"velocity_limit": 65000}, "velocity_limit"),
    ({"slew_limit": 65535}, "slew_limit"),
    ({"watchdog_timeout_ms": 10000}, "watchdog_timeout_ms"),
    ({"watchdog_timeout_ms": 5}, "watchdog_timeout_ms"),
]


def test_absurd_parameters_are_refused_and_the_tension_stays_bounded(tmp_path: Path) -> None:
    board = BoardProcess(tmp_path, "--seed", "5")
    try:
        host = ScriptedHost(board.url)
        host.handshake()
        for fields, bad in ABSURD:
            values = dict(m.PARAMETER_DEFAULTS)
            values.update(fields)
            host.send(m.SetParameters(**values).validate())  # wire-legal
            nack = host.wait_for(m.Nack)
            assert isinstance(nack, m.Nack) and nack.error == E.OUT_OF_RANGE, (fields, nack)
            assert nack.detail == m.SetParameters.FIELD_NAMES.index(bad), fields
        host.inbox.clear()
        host.send(m.Hello(protocol_major=m.PROTOCOL_VERSION_MAJOR,
                          protocol_minor=m.PROTOCOL_VERSION_MINOR, schema_hash=m.SCHEMA_HASH))
        params = host.wait_for(m.Parameters)
        assert isinstance(params, m.Parameters)
        assert params.to_dict() == m.PARAMETER_DEFAULTS  # nothing was applied
        host.wait_for(m.Ack)
        # then it asks for the most it can: every tendon to 3.28 N*m, then every motor in at
        # 32 rad/s; the ceiling and the velocity limit hold
        host.send(m.SetMode(mode=M.TORQUE))
        host.wait_for(m.Ack)
        host.hold_torques([32767] * 4, 1.5)
        host.send(m.SetMode(mode=M.VELOCITY))
        host.wait_for(m.Ack)
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            seen = host.telemetry_count
            host.poll()
            if host.telemetry_count != seen:
                host.send(m.VelocityCommand(telemetry_seq=host.last_telemetry_seq,
                                            motor_velocity=[32767] * 4))
        tele = host.last_telemetry
        assert tele is not None and tele.mode == M.VELOCITY
        host.close()
    finally:
        board.stop()
    peak = peak_tension_n(board.truth())
    print(f"peak true tension {peak:.1f} N (bound {TENSION_BOUND_N:.0f} N)")
    assert peak <= TENSION_BOUND_N


def test_a_ping_flood_at_line_rate_leaves_the_telemetry_its_line(tmp_path: Path) -> None:
    board = BoardProcess(tmp_path, "--seed", "6")
    baud = 921600
    try:
        host = ScriptedHost(board.url, baud=baud)
        host.port.timeout = 0
        host.handshake()
        host.inbox.clear()
        enc = FrameEncoder()
        ping = len(enc.encode(m.Ping(token=0)))
        per_s = baud / 10 / ping  # PINGs a second at line rate (8N1)
        times: list[int] = []
        missed: list[int] = []
        flags = 0
        pongs = 0
        start = time.monotonic()
        written = 0
        while time.monotonic() - start < 3.0:
            due = int((time.monotonic() - start) * per_s) - written
            if due > 0:
                host.port.write(b"".join(enc.encode(m.Ping(token=written + k))
                                         for k in range(due)))
                written += due
            seen = host.telemetry_count
            for msg in host.poll():
                if isinstance(msg, m.Telemetry):
                    times.append(msg.board_time_us)
                    missed.append(msg.missed_ticks)
                    flags |= msg.status_flags
            pongs += sum(isinstance(x, m.Pong) for x in host.inbox)
            host.inbox.clear()
            if host.telemetry_count == seen:
                time.sleep(0.001)
        host.close()
    finally:
        stats = board.stop()
    assert written >= 0.9 * 3.0 * per_s  # it was a flood at line rate
    # the telemetry frames the board's clock says were due between the first and the last
    # received, against those received (a count, not a time)
    period_us = 1_000_000 // m.PARAMETER_DEFAULTS["telemetry_rate_hz"]
    expected = (times[-1] - times[0]) // period_us + 1
    # frames the board itself never made because its own ticks ran late (a loaded host: its
    # missed_ticks went up across the gap) are not the PING flood's doing: not expected
    overloaded = sum((b - a) // period_us - 1
                     for a, b, ma, mb in zip(times, times[1:], missed, missed[1:], strict=False)
                     if (b - a) // period_us > 1 and mb != ma)
    delivered = len(times) / (expected - overloaded)
    print(f"telemetry delivered under a PING flood of {written / 3.0:.0f}/s: "
          f"{delivered:.1%} ({len(times)} of {expected - overloaded}; {overloaded} periods "
          f"the board's own missed ticks skipped); {pongs} PONGs")
    assert delivered >= 0.95
    assert flags & m.StatusFlag.PONG_DROPPED
    assert stats["firmware"]["pongs_dropped"] > 0.9 * written - stats["firmware"]["pongs_sent"]
    assert stats["firmware"]["pongs_sent"] <= 3.5 * 1e6 / m.PONG_MIN_INTERVAL_US + 10
