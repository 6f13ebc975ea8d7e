"""firmware_py against the requirements of protocol/PROTOCOL.md that the checker cannot see on
the wire (BRD-BOOT-2, BRD-TEL-6, BRD-TICK-1 ...) and against the page's tables (the defaults,
the board-design constants of section 5.5), plus the spec decisions that changed it
(BRD-WDG-2's >=, BRD-RST-2)."""

from __future__ import annotations

import re
from pathlib import Path

from firmware_py import config as c
from firmware_py.firmware import RESET_MAGIC, Firmware
from firmware_py.modes import IDLE, TORQUE
from protocol import messages as m
from protocol.handshake import own_hello
from tests.firmware.fakehal import FakeHal
from tests.firmware.test_firmware import booted, of, run, session, set_mode

ROOT = Path(__file__).resolve().parents[2]
SPEC = (ROOT / "protocol" / "PROTOCOL.md").read_text()
E = m.Error


def _table_rows(heading: str) -> list[list[str]]:
    part = SPEC.split(heading, 1)[1]
    rows = []
    for line in part.splitlines()[1:]:
        if line.startswith("#"):
            break
        if line.startswith("| `"):
            rows.append([cell.strip(" `") for cell in line.strip("|").split("|")])
    return rows


def test_the_defaults_are_the_pages() -> None:
    rows = _table_rows("### Hardware limits and defaults")
    page = {r[0]: int(r[1]) for r in rows}
    assert page == c.FirmwareConfig().defaults == m.PARAMETER_DEFAULTS


def test_the_board_design_constants_are_the_firmwares() -> None:
    page = {r[0]: int(r[1]) for r in _table_rows("### 5.5 Board-design constants")}
    fw = {"SLACK_THRESHOLD": c.SLACK_THRESHOLD, "SENSOR_STUCK_TICKS": c.SENSOR_STUCK_TICKS,
          "SENSOR_RAIL_TICKS": c.SENSOR_RAIL_TICKS, "IMU_STUCK_SAMPLES": c.IMU_STUCK_SAMPLES,
          "STALL_TICKS": c.STALL_TICKS, "STALL_MIN_COMMAND": c.STALL_MIN_COMMAND,
          "CEILING_APPROACH_GAIN": c.CEILING_APPROACH_GAIN_Q12,
          "TICK_RATE_HZ": c.FirmwareConfig().tick_rate_hz}
    assert {k: page[k] for k in fw} == fw
    assert c.BOOT_TICKS * 1000 // c.FirmwareConfig().tick_rate_hz <= page["BOOT_MAX_MS"]


def test_an_accepted_hello_during_boot_ends_it() -> None:
    """BRD-BOOT-2: BOARD_INFO, PARAMETERS, ACK (the first numbered 0), no second BOARD_INFO."""
    hal = FakeHal()
    fw = Firmware(hal)
    hal.send(own_hello())
    fw.tick()
    hal.advance()
    frames = hal.host_decoder.feed(bytes(hal.tx))
    hal.tx.clear()
    assert [type(x) for _, x in frames][:3] == [m.BoardInfo, m.Parameters, m.Ack]
    assert frames[0][0] == 0 and fw.mode == IDLE and fw.session_open
    later = run(fw, hal, c.BOOT_TICKS + 5)
    assert not of(m.BoardInfo, later)


def test_a_refused_hello_during_boot_does_not_end_it() -> None:
    """BRD-BOOT-2: NACK, BOARD_INFO, and the boot's own BOARD_INFO still follows."""
    hal = FakeHal()
    fw = Firmware(hal)
    hal.send(m.Hello(protocol_major=m.PROTOCOL_VERSION_MAJOR + 1, protocol_minor=0,
                     schema_hash=0))
    hal.send(m.SetMode(mode=IDLE))
    msgs = run(fw, hal, c.BOOT_TICKS + 2)
    kinds = [type(x) for x in msgs if not isinstance(x, m.Telemetry)]
    assert kinds == [m.Nack, m.BoardInfo, m.Nack, m.BoardInfo]
    assert msgs[2].error == E.NO_SESSION  # type: ignore[attr-defined]
    assert not fw.session_open and fw.mode == IDLE


def test_no_telemetry_in_boot() -> None:
    """BRD-BOOT-1: the first frame is BOARD_INFO numbered 0; nothing before it."""
    hal = FakeHal()
    fw = Firmware(hal)
    seen = []
    for _ in range(c.BOOT_TICKS + 6):
        fw.tick()
        hal.advance()
        seen += hal.host_decoder.feed(bytes(hal.tx))
        hal.tx.clear()
    assert seen[0][0] == 0 and isinstance(seen[0][1], m.BoardInfo)


def test_reset_takes_effect_after_its_ack() -> None:
    """BRD-RST-2: the PING behind an accepted RESET is not answered, nothing follows the ACK."""
    fw, hal = session()
    hal.send(m.Reset(magic=RESET_MAGIC))
    hal.send(m.Ping(token=5))
    msgs = run(fw, hal, 1)
    assert [type(x) for x in msgs] == [m.Ack] and hal.reset_requested


def test_the_watchdog_fires_exactly_at_the_timeout() -> None:
    """BRD-WDG-2 (>=) and BRD-WDG-4's detail, with an exact timer."""
    fw, hal = session()
    set_mode(fw, hal, TORQUE)
    hal.send(m.Heartbeat(telemetry_seq=0))
    fed_at = hal.t_us
    msgs = run(fw, hal, 150)
    (event,) = of(m.FaultEvent, msgs)
    assert isinstance(event, m.FaultEvent)
    assert (event.board_time_us - fed_at) == fw.watchdog_timeout_ms * 1000 == event.detail


def test_a_dropped_frame_keeps_its_number() -> None:
    """BRD-SEQ-2: the two telemetry frames dropped on a full queue leave a gap of two, and the
    next frame says TX_OVERFLOW."""
    fw, hal = session()
    run(fw, hal, 4)
    before = fw.encoder.seq
    hal.tx_room = False
    for _ in range(8):  # two telemetry periods at 250 Hz
        fw.tick()
        hal.advance()
    hal.tx.clear()
    hal.tx_room = True
    assert (fw.encoder.seq - before) % 256 == 2
    for _ in range(4):
        fw.tick()
        hal.advance()
    ((seq, tel),) = hal.host_decoder.feed(bytes(hal.tx))
    assert seq == (before + 2) % 256
    assert isinstance(tel, m.Telemetry) and tel.status_flags & m.StatusFlag.TX_OVERFLOW


def test_the_telemetry_divider_rounds_up() -> None:
    """BRD-TEL-1: 300 Hz at a 1 kHz tick is every 4th tick."""
    fw, hal = session()
    values = m.PARAMETER_DEFAULTS | {"telemetry_rate_hz": 300}
    hal.send(m.SetParameters(**values))
    run(fw, hal, 1)
    assert fw.telemetry_divider == 4


def test_skipped_ticks_are_counted_not_run() -> None:
    """BRD-TICK-1: a tick 4 periods past its slot counts 4 missed ticks and advances the tick
    count by 5."""
    fw, hal = session()
    before, count = fw.missed_ticks, fw.tick_count
    hal.t_us += 4 * hal.period_us
    fw.tick()
    assert fw.missed_ticks - before == 4 and fw.tick_count - count == 5


def _ticks_at(fw: Firmware, hal: FakeHal, starts_us: list[int]) -> tuple[int, int]:
    """Runs one tick at each board time; the missed ticks and the tick count they added."""
    before, count = fw.missed_ticks, fw.tick_count
    for t in starts_us:
        hal.t_us = t
        fw.tick()
    return fw.missed_ticks - before, fw.tick_count - count


def test_ticks_late_by_less_than_two_periods_each_count_on_the_grid() -> None:
    """BRD-TICK-1: ticks at 0, 1.5 and 3.0 periods: the one due at 2 never ran (the previous
    start's rule saw two gaps of 1.5 periods and counted nothing)."""
    fw, hal = session()
    t = hal.t_us  # the next slot
    assert _ticks_at(fw, hal, [t, t + 1500, t + 3000]) == (1, 4)
    assert fw.tick_count == hal.t_us // hal.period_us + 1  # the clock's (from its 0)


def test_a_tick_started_before_its_slot_is_not_late() -> None:
    """BRD-TICK-1: jitter: a tick 100 us before its slot, the next 950 us after its own:
    none missed (the previous start's rule saw a gap of 2.05 periods and counted one)."""
    fw, hal = session()
    t = hal.t_us
    assert _ticks_at(fw, hal, [t - 100, t + 1950, t + 2050]) == (0, 3)


def test_sustained_overrun_keeps_the_tick_count_on_the_clock() -> None:
    """BRD-TICK-1: ticks every 1.5 periods for 3 s: one in three never runs, and the tick
    count (the telemetry grid) follows the board clock, not the ticks run."""
    fw, hal = session()
    t, count = hal.t_us, fw.tick_count
    missed, advanced = _ticks_at(fw, hal, [t + 1500 * k for k in range(2001)])
    assert (missed, advanced) == (1000, 3001)
    assert fw.tick_count - count == (hal.t_us - t) // hal.period_us + 1


def test_the_grid_crosses_the_timer_wrap() -> None:
    """BRD-TICK-1 across 2^32 us: slots and lateness modulo 2^32; the first tick of a new
    firmware (a reset) starts its grid wherever it runs and counts nothing."""
    hal = FakeHal()
    fw = Firmware(hal)
    t = 2**32 - 2_500
    assert _ticks_at(fw, hal, [t + 1500 * k for k in range(10)]) == (4, 14)
    assert _ticks_at(fw, hal, [t + 14_000 - 40, t + 16_990]) == (1, 3)
    fw = Firmware(hal)  # a power cycle: a new grid
    assert _ticks_at(fw, hal, [t + 17_500, t + 19_000]) == (0, 2)


def test_the_first_reply_measures_the_round_trip() -> None:
    """BRD-TEL-6: a second command naming the same telemetry frame changes nothing."""
    fw, hal = session()
    while fw.last_telemetry_seq is None:
        run(fw, hal, 1)
    k = fw.last_telemetry_seq
    hal.t_us += 300
    hal.send(m.Heartbeat(telemetry_seq=k))
    fw.service_uart()
    first = fw.round_trip_us
    hal.t_us += 500
    hal.send(m.Heartbeat(telemetry_seq=k))
    fw.service_uart()
    assert first > 0 and fw.round_trip_us == first


def test_the_nack_precedence_examples_of_the_page() -> None:
    """BRD-NACK-1's two examples on firmware_py."""
    fw, hal = booted()
    hal.send(m.SetMode(mode=9), check=False)
    (nack,) = of(m.Nack, run(fw, hal, 1))
    assert isinstance(nack, m.Nack) and (nack.error, nack.detail) == (E.OUT_OF_RANGE, 0)
    fw, hal = session()
    set_mode(fw, hal, TORQUE)
    hal.send(m.SetParameters(**(m.PARAMETER_DEFAULTS | {"pretension_floor": 900,
                                                        "torque_ceiling": 500})))
    (nack,) = of(m.Nack, run(fw, hal, 1))
    assert isinstance(nack, m.Nack) and (nack.error, nack.detail) == (E.NOT_ALLOWED_IN_MODE,
                                                                       TORQUE)
    assert re.search(r"`SET_MODE 9` without a session is `NACK OUT_OF_RANGE`", SPEC)
