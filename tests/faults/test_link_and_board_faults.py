"""Link and board faults end to end: the emulated board in its own process (with --fault), the
real daemon on its port, a held bend of 30 deg; each test states its bound.

The runs are `aecom.campaign.run_case` (the same machinery as `aecom campaign`): lockstep where
the fault is about bytes or sensors (deterministic, faster than real time), real time where
it is about time (a stall, an unplugged cable). Tracking errors are from the board's ground
truth (the angle between the true and the desired EE normal). The reference run without a
fault tracks within ~0.58 deg (the host's estimate against the truth), so the bounds below
are that plus what the fault may cost, with margin over what was measured (docs/campaign.md).
"""

from __future__ import annotations

import asyncio
import dataclasses
import errno
import math
import os
import select
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
import serial

from aecom.campaign import (
    FAULT_AT_S,
    RECONNECT_BOUND_S,
    WATCHDOG_S,
    WATCHDOG_TOLERANCE_S,
    Case,
    RunResult,
    all_cases,
    hold_intervals,
    parse_board_stderr,
    run_case,
)
from protocol import messages as m
from sim_board.plant_params import load_plant_params
from sim_board.uart import PtyUart

pytestmark = pytest.mark.timeout(120)

CASES = {(c.fault, c.level): c for c in all_cases()}
PARAMS = load_plant_params()
#: the board's torque ceiling over the true pulley radius: a tendon above it was wound
#: toward its limit
TENSION_LIMIT_N = 0.35 / PARAMS.pulley_radius_m


def case(fault: str, level: str, **changes: object) -> Case:
    return dataclasses.replace(CASES[(fault, level)], **changes)  # type: ignore[arg-type]


def assert_clean(res: RunResult) -> None:
    """No exception anywhere, a complete run, the board's counters reported."""
    assert res.error is None, res.error
    assert not res.loop_errors, res.loop_errors
    assert res.initialized_at_s is not None and res.initialized_at_s < FAULT_AT_S - 2
    assert res.board, "the board printed no BOARD_STATS"
    assert res.truth


def rows_from(res: RunResult, t0: float) -> list[dict[str, Any]]:
    """Truth lines from board time t0 to the case's end (the truth goes on while the daemon
    stops and sets the board IDLE)."""
    return [r for r in res.truth if t0 <= r["t_s"] <= res.case.end_s]


def host_lost(res: RunResult) -> int:
    return sum(res.host.get(k, 0) for k in ("frames_lost", "bad_crc", "bad_length",
                                            "unknown_id", "oversize"))


def board_lost(res: RunResult) -> int:
    dec = res.board["decoder"]
    return sum(dec.get(k, 0) for k in ("frames_lost", "bad_crc", "bad_length", "unknown_id",
                                       "oversize"))


# (fault, level, tracking bound in deg): measured maxima with the lockstep answer at tick t + 4
# (the default, docs/results.md "Wire-time lockstep"; the reference without a fault 0.58):
# 0.69 / 0.58 / 2.62 (corrupt) and 1.07 / 0.57 / 3.64 (drop), against 0.47 / 0.49 / 0.86 and
# 0.46 / 0.47 / 0.45 with the answer at t + 1: the 3 ms later answer costs a lost frame more
# (the bounds were 1.0 / 1.0 / 3.0 then). At 5 % per byte 97 % of the telemetry frames are
# damaged, the watchdog drops the board to HOLD again and again (which holds the shape) and the
# daemon resumes it each time, so the bound is looser
LINK_LEVELS = [("corrupt", "0.1 %", 1.5), ("corrupt", "1 %", 1.5), ("corrupt", "5 %", 4.5),
               ("drop", "0.1 %", 1.5), ("drop", "1 %", 1.5), ("drop", "5 %", 4.5)]


#: lockstep runs at once (each is a board process and a daemon in a thread of its own): a
#: lockstep run's result does not depend on the machine's load, and a board and its daemon
#: take turns, so two runs keep the 2 cores busy where one leaves one idle
LINK_JOBS = 2


@pytest.fixture(scope="module")
def link_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], RunResult]:
    """The LINK_LEVELS runs (lockstep), LINK_JOBS at a time, each in its own event loop."""
    root = tmp_path_factory.mktemp("link")

    def one(fault: str, level: str) -> RunResult:
        out = root / f"{fault}-{level.replace(' ', '').replace('%', 'pc')}"
        return asyncio.run(run_case(case(fault, level, end_s=FAULT_AT_S + 4.0), out))

    with ThreadPoolExecutor(max_workers=LINK_JOBS) as ex:
        futures = {(f, lv): ex.submit(one, f, lv) for f, lv, _ in LINK_LEVELS}
        return {key: fut.result() for key, fut in futures.items()}


@pytest.mark.parametrize(("fault", "level", "bound_deg"), LINK_LEVELS,
                         ids=[f"{f}-{lv}" for f, lv, _ in LINK_LEVELS])
def test_byte_damage_keeps_tracking_and_every_loss_is_counted(
        link_runs: dict[tuple[str, str], RunResult], fault: str, level: str,
        bound_deg: float) -> None:
    res = link_runs[(fault, level)]
    assert_clean(res)
    assert res.tracking_max_deg <= bound_deg, res.row()
    assert res.slack_after_init == 0
    assert not any(any(r["slack"]) for r in rows_from(res, FAULT_AT_S))
    link = res.board["link_stats"]
    assert link[f"tx_{'corrupted' if fault == 'corrupt' else 'dropped'}"] > 0
    assert link[f"rx_{'corrupted' if fault == 'corrupt' else 'dropped'}"] > 0
    assert host_lost(res) > 0 and board_lost(res) > 0, (res.host, res.board)
    # the host hears every damaged telemetry frame as lost, within resync slack
    assert res.host["frames_lost"] > 0 and res.host["sequence_gaps"] > 0
    # HOLDs (at 5 %) are resumed within 1 s of board time: never stuck in HOLD. (The lockstep
    # daemon's resume no longer waits out a wall-clock ACK timeout, which had made a HOLD's
    # board-time length depend on the host's load: host_daemon/policy.py _resume_if_held;
    # longest measured 0.45-0.5 s, before 0.6-0.74 s.)
    holds = hold_intervals(res.truth, FAULT_AT_S, res.case.end_s)
    assert all(b - a < 1.0 for a, b in holds), holds
    assert res.mode_at_end() in (m.Mode.TORQUE, m.Mode.HOLD)
    if level != "5 %":
        assert not holds and res.watchdog_holds == 0


async def test_bursts_of_damaged_bytes_cost_one_frame_each(tmp_path: Path) -> None:
    """Every second a 4 ms window of damage (one whole telemetry frame in lockstep): each
    burst is one sequence gap on the host, tracking within 1 deg, no HOLD."""
    res = await run_case(case("burst", "4 ms every 1 s", end_s=FAULT_AT_S + 4.0), tmp_path)
    assert_clean(res)
    bursts = 4
    assert res.board["link_stats"]["tx_corrupted"] >= bursts * 72
    assert res.host["sequence_gaps"] >= bursts and res.host["frames_lost"] >= bursts
    assert res.tracking_max_deg <= 1.0
    assert res.slack_after_init == 0 and res.watchdog_holds == 0
    assert not hold_intervals(res.truth, FAULT_AT_S, res.case.end_s)


async def test_a_200_ms_stall_holds_then_resumes_without_slack(tmp_path: Path) -> None:
    """Real time: the board enters HOLD within its 100 ms watchdog (+10 ms), the daemon
    resumes it (even though the FAULT_EVENT was lost in the stall) within 0.5 s of the link
    returning, tracking stays within 2 deg."""
    res = await run_case(case("stall_link", "200 ms", end_s=FAULT_AT_S + 3.0), tmp_path)
    assert_clean(res)
    assert res.hold_after_s is not None
    assert WATCHDOG_S - 0.010 <= res.hold_after_s <= WATCHDOG_S + WATCHDOG_TOLERANCE_S
    assert res.recovery_s is not None and res.recovery_s <= 0.5, res.row()
    assert res.tracking_max_deg <= 2.0
    assert _max_error_after(res, FAULT_AT_S) <= 2.0
    assert res.slack_after_init == 0
    # both sides counted the stall: telemetry lost on the host, commands lost on the board
    assert res.host["frames_lost"] > 0 and res.board["decoder"]["frames_lost"] > 0
    assert res.board["link_stats"]["tx_dropped"] > 0 and res.board["link_stats"]["rx_dropped"] > 0
    assert res.mode_at_end() == m.Mode.TORQUE


def _max_error_after(res: RunResult, t0: float) -> float:
    from aecom.campaign import normal_error_deg

    return max(normal_error_deg(r["theta_rad"], r["phi_rad"], math.radians(30), 0.0)
               for r in rows_from(res, t0))


async def test_unplugged_cable_holds_reconnects_and_resumes(tmp_path: Path) -> None:
    """Real time, unplug 2 s: HOLD within 100 ms + 10 ms of board time, the host's reads fail
    (port lost), the daemon has a session again within 1 s (wall) of the port returning,
    sees the same boot holding the arm and resumes it where it was (no new initialization),
    and the board is back in TORQUE tracking within 2 deg within 1.5 s."""
    res = await run_case(case("unplug", "2 s", end_s=FAULT_AT_S + 8.0), tmp_path)
    assert_clean(res)
    assert "port_lost" in res.warnings
    assert res.hold_after_s is not None
    assert WATCHDOG_S - 0.010 <= res.hold_after_s <= WATCHDOG_S + WATCHDOG_TOLERANCE_S
    # HOLD for the whole unplug: the board never leaves it by itself
    replug = next(e for e in res.board_events if e["event"] == "replug")
    during = [r["mode"] for r in res.truth
              if FAULT_AT_S + res.hold_after_s <= r["t_s"] < replug["t_s"]]
    assert during and all(mode == m.Mode.HOLD for mode in during)
    assert res.reconnect_wall_s is not None and res.reconnect_wall_s <= RECONNECT_BOUND_S
    assert res.host["reconnects"] == 1 and res.host["port_losses"] >= 1
    assert res.recovery_s is not None and res.recovery_s <= 1.5, res.row()
    assert len(res.events_named("resuming_after_reconnect")) == 1
    assert len(res.events_named("initialized")) == 1  # resumed, not initialized again
    assert not res.events_named("reinitializing")
    assert res.mode_at_end() == m.Mode.TORQUE
    assert res.slack_after_init == 0
    assert res.board["unplugs"] == 1 and res.board["link_stats"]["tx_dropped"] > 0


async def test_a_board_reset_is_noticed_and_the_arm_reinitialized(tmp_path: Path) -> None:
    """Lockstep, brown-out at 5 s: the daemon notices (unsolicited BOARD_INFO), re-handshakes,
    initializes again and tracks within 2 deg again within 6 s of board time."""
    res = await run_case(case("reset", "brown-out", end_s=FAULT_AT_S + 7.0), tmp_path)
    assert_clean(res)
    assert res.host["resets_detected"] == 1 and res.host["handshakes"] == 2
    assert len(res.events_named("initialized")) == 2
    assert res.board["resets"] == 1
    assert res.recovery_s is not None and res.recovery_s <= 6.0, res.row()
    assert res.mode_at_end() == m.Mode.TORQUE
    assert res.slack_after_init == 0


SENSOR_CASES = [("stuck_torque", "T1 at its reading", m.FaultCode.TORQUE_SENSOR),
                ("stuck_torque", "T1 at zero torque", m.FaultCode.TORQUE_SENSOR),
                ("stuck_imu", "EE", m.FaultCode.IMU_EE)]


@pytest.mark.parametrize(("fault", "level", "code"), SENSOR_CASES,
                         ids=[f"{f}-{lv}" for f, lv, _ in SENSOR_CASES])
async def test_a_stuck_sensor_stops_the_motors_instead_of_winding_a_tendon(
        tmp_path: Path, fault: str, level: str, code: m.FaultCode) -> None:
    """Lockstep: the board detects it (FAULT within 0.25 s: 200 identical ADC ticks or 50
    identical IMU samples, and a FAULT_EVENT), stops the motors (no tendon above the ceiling
    over the pulley radius, none slack), the daemon reports it and leaves FAULT alone."""
    res = await run_case(case(fault, level, end_s=FAULT_AT_S + 2.0), tmp_path)
    assert_clean(res)
    assert res.detected_after_s is not None and res.detected_after_s <= 0.25
    t_fault = FAULT_AT_S + res.detected_after_s
    after = rows_from(res, t_fault)
    assert all(r["mode"] == m.Mode.FAULT for r in after)  # the daemon does not fight it
    reported = [e.payload for e in res.events_named("board_fault")]
    assert any(p["code"] == code.name and p["mode_after"] == "FAULT" for p in reported)
    # at most the setpoint in flight when the fault latched (wire-time lockstep: the answer
    # to the telemetry of tick t lands at t + 4, after a fault raised at t + 1..t + 3) is
    # refused
    assert res.host["nacks"] <= 1
    # motors stopped: the true tensions stop changing, stay below the ceiling, none slack
    tensions = [r["tension_n"] for r in rows_from(res, FAULT_AT_S - 1.0)]
    assert max(max(t) for t in tensions) < TENSION_LIMIT_N
    settled = [r["tension_n"] for r in after if r["t_s"] >= t_fault + 0.1]
    for i in range(4):
        assert max(t[i] for t in settled) - min(t[i] for t in settled) < 1.0
    assert not any(any(r["slack"]) for r in after)
    assert res.tracking_max_deg <= CASES[(fault, level)].bound_deg


def test_unplug_hangs_up_the_pty_and_a_new_one_appears_at_the_link(tmp_path: Path) -> None:
    """The host's end hangs up (readable, then EOF or EIO: pyserial raises, as when a USB
    CDC-ACM device disappears); the link goes, then points at a new pty."""
    link = str(tmp_path / "port")
    port = PtyUart(link)
    first = os.path.realpath(link)
    host = os.open(link, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    ser = serial.Serial(link, timeout=0)
    try:
        port.write(b"x")
        assert os.read(host, 10) == b"x"
        port.unplug()
        assert not os.path.lexists(link)
        assert select.select([host], [], [], 1.0)[0] == [host]
        try:
            assert os.read(host, 10) == b""
        except OSError as e:
            assert e.errno == errno.EIO
        with pytest.raises(serial.SerialException):
            ser.read(10)
        port.replug()
        assert os.path.realpath(link) != first
        again = os.open(link, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        port.write(b"y")
        assert os.read(again, 10) == b"y"
        os.close(again)
    finally:
        ser.close()
        os.close(host)
        port.close()


def test_the_board_prints_its_counters_when_it_stops(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "sim_board.cli", "--clock", "fast", "--duration", "0.3",
         "--fault", "unplug:s=0.1@0.1", "--link", str(tmp_path / "port")],
        capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    stats, events = parse_board_stderr(proc.stderr)
    assert [e["event"] for e in events] == ["unplug", "replug"]
    assert events[1]["t_s"] == pytest.approx(0.2, abs=0.003)
    assert stats["unplugs"] == 1 and stats["t_s"] >= 0.3
    assert set(stats["link_stats"]) == {"rx_dropped", "rx_corrupted", "tx_dropped",
                                        "tx_corrupted"}
    assert "bad_crc" in stats["decoder"]
