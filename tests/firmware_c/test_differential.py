"""firmware_c against firmware_py, tick for tick: the same per-tick input (received bytes, ADC,
encoders, IMUs, the fault line, the clock, the TX room) through the mailbox, identical TX bytes
and motor calls required (docs/firmware.md, "C port"). The C side runs as the host library
(every session) and as the Cortex-M4 ELF under unicorn (the scripted sessions and a few
hypothesis ones: the 10^5 ticks are the host's). Skipped with a one-line reason without gcc
(AECOM_REQUIRE_C=1 fails instead), or without arm-none-eabi-gcc or unicorn for the ELF
(AECOM_REQUIRE_FIRMWARE_C=1 fails instead)."""

from __future__ import annotations

import zlib
from collections import Counter

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.firmware_c.harness import MOTOR_VELOCITY, CBoard, Pair, TickOutput, need
from tests.firmware_c.sessions import Event, Session

#: ticks of the random sessions (with the scripted ones: above 10^5 in all)
RANDOM_SESSIONS = 20
RANDOM_TICKS = 5_000
#: each of these must occur at least this often over the whole run
COVERAGE_MIN = 20


@pytest.fixture(scope="module")
def cboard() -> CBoard:
    """The host build."""
    return CBoard(need("host"), board_uid=0)


@pytest.fixture(scope="module")
def elf_board() -> CBoard:
    """The Cortex-M4 ELF under unicorn (pre-warmed)."""
    return CBoard(need("unicorn"), board_uid=0)


def _describe(t: int, py: TickOutput, c: TickOutput) -> str:
    return (f"tick {t}: TX py={py.tx.hex()} c={c.tx.hex()} motors py={py.motors} c={c.motors} "
            f"reset py={py.reset_requested} c={c.reset_requested}")


def last_velocity(log: tuple[int, ...], motor: list[int]) -> list[int]:
    """The last set_motor_velocity of a tick's motor log (records: 1 v0..v3, or 2 enabled)."""
    k = 0
    while k < len(log):
        if log[k] == MOTOR_VELOCITY:
            motor = list(log[k + 1:k + 5])
            k += 5
        else:
            k += 2
    return motor


def run_session(cboard: CBoard, session: Session, total: Counter[str]) -> int:
    """Runs both firmwares on the session; asserts identity every tick. Returns the ticks."""
    pair = Pair(cboard, board_uid=session.rng.randrange(2**32))
    motor = [0, 0, 0, 0]
    lockout_ticks = 0
    for t in range(session.ticks):
        session.tick = t
        inp = session.inputs(motor)
        py, c = pair.step(inp)
        if py != c:
            raise AssertionError(_describe(t, py, c))
        session.observe(py.tx)
        motor = last_velocity(py.motors, motor)
        if py.reset_requested:
            session.mode = 0
            session.session_open = False
        if t % 97 == 0:
            assert pair.py_counters() == cboard.counters(), f"tick {t}: counters differ"
        if session.mode == 8:  # LOCKOUT: a power cycle after a while
            lockout_ticks += 1
            if lockout_ticks > 300:
                pair.pending_reboot = True
                pair.reset_cause = 0
                session.mode = 0
                session.session_open = False
                lockout_ticks = 0
                session.cov.add("power_cycle")
        if motor and min(motor) < 0 and session.mode == 6:
            session.cov.add("relief_tick")
    total.update(session.cov.counts)
    return session.ticks


def _handshake(t0: int = 3) -> list[Event]:
    return [(t0, "send", "hello"), (t0 + 5, "send", "params")]


SCRIPTS: dict[str, list[Event]] = {
    "torque_setpoints": [*_handshake(), (20, "send", "mode:TORQUE"), (21, "stream", True)],
    "watchdog_expiry": [*_handshake(), (20, "send", "mode:TORQUE"), (21, "stream", True),
                        (400, "stream", False), (900, "send", "mode:TORQUE"),
                        (901, "stream", True), (1300, "stream", False)],
    "stuck_sensor_refused_clears": [
        *_handshake(), (20, "send", "mode:TORQUE"), (21, "stream", True),
        (100, "adc", (1, "stuck")),
        *[(400 + 30 * i, "send", "mode:IDLE") for i in range(8)],
        (700, "adc", (1, "live")), (720, "send", "mode:IDLE"), (740, "send", "mode:TORQUE")],
    "over_tension_relief": [
        *_handshake(), (20, "send", "mode:TORQUE"), (21, "stream", True),
        (200, "tension", (2, 4500)),
        *[(210 + 40 * i, "send", "mode:IDLE") for i in range(12)]],
    "lockout": [
        *_handshake(), (20, "send", "mode:IDLE"),
        *[ev for k in range(4) for ev in (
            (100 + 300 * k, "fault_line", True), (150 + 300 * k, "fault_line", False),
            (160 + 300 * k, "send", "mode:IDLE"))],
        # in LOCKOUT (from the third episode, tick ~700, until the power cycle 300 ticks on)
        (760, "send", "mode:TORQUE"), (770, "send", "params"), (780, "send", "reset"),
        (790, "send", "mode:ESTOP"), (800, "send", "ping"), (810, "send", "mode:IDLE"),
        (1100, "send", "hello")],
    "malformed_input": [*_handshake(), *[(30 + 7 * i, "send", "malformed") for i in range(60)]],
    "reset": [*_handshake(), (50, "send", "bad_reset"), (60, "send", "reset"),
              (70, "send", "hello"), (90, "send", "mode:VELOCITY"), (91, "stream", True),
              (300, "send", "reset")],
    "imu_and_stall": [*_handshake(), (20, "send", "mode:VELOCITY"), (21, "heartbeat", True),
                      (25, "send", "vel_const"), (100, "enc_frozen", True),
                      (600, "enc_frozen", False), (601, "heartbeat", False),
                      (700, "send", "mode:IDLE"), (710, "imu_stuck", (0, True)),
                      *[(800 + 100 * i, "send", "mode:IDLE") for i in range(4)],
                      (1000, "imu_stuck", (0, False)), (1300, "send", "mode:IDLE")],
    "tx_overflow_and_pings": [*_handshake(), (20, "tx_room", 80),
                              *[(22 + 3 * i, "send", "ping") for i in range(40)],
                              (200, "tx_room", 8192)],
}


#: what each scripted session must show (at least once)
SCRIPT_SHOWS: dict[str, tuple[str, ...]] = {
    "torque_setpoints": ("clamp",),
    "watchdog_expiry": ("fault_event_WATCHDOG",),
    "stuck_sensor_refused_clears": ("fault_event_TORQUE_SENSOR", "nack_FAULT_PERSISTS"),
    "over_tension_relief": ("fault_event_OVER_TENSION", "relief_tick", "nack_FAULT_PERSISTS"),
    "lockout": ("fault_event_LOCKOUT", "nack_NOT_ALLOWED_IN_MODE", "nack_INVALID_TRANSITION",
                "power_cycle"),
    "malformed_input": ("malformed", "nack_WRONG_DIRECTION", "nack_OUT_OF_RANGE"),
    "reset": ("reset", "nack_BAD_MAGIC"),
    "imu_and_stall": ("fault_event_MOTOR_STALL", "fault_event_IMU_EE", "nack_FAULT_PERSISTS"),
    "tx_overflow_and_pings": ("tx_overflow", "pong_dropped", "pong"),
}


@pytest.mark.parametrize("target", ["host", "unicorn"])
@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_scripted_session_is_bit_identical(request: pytest.FixtureRequest, target: str,
                                           name: str) -> None:
    """Each scripted session, on the host build and on the ELF: identical TX and motor calls
    every tick, and its paths taken."""
    board: CBoard = request.getfixturevalue("cboard" if target == "host" else "elf_board")
    total: Counter[str] = Counter()
    run_session(board, Session(seed=zlib.crc32(name.encode()), ticks=2_000,
                               events=SCRIPTS[name]), total)
    assert [key for key in SCRIPT_SHOWS[name] if not total[key]] == []


def test_random_sessions_are_bit_identical_with_coverage(cboard: CBoard) -> None:
    """Random sessions (a chaotic host, failing sensors, a jittery clock) plus the scripted
    ones: above 10^5 ticks, identical, and every path of interest taken often enough."""
    total: Counter[str] = Counter()
    ticks = 0
    for name in sorted(SCRIPTS):
        ticks += run_session(cboard, Session(seed=len(name), ticks=2_000,
                                             events=SCRIPTS[name], chaos=0.3), total)
    for seed in range(RANDOM_SESSIONS):
        events: list[Event] = [*_handshake(), (20, "send", "mode:TORQUE"), (21, "stream", True)]
        for k in range(1, RANDOM_TICKS // 1000):  # clear, move, go quiet: a watchdog expiry
            events += [(1000 * k - 20, "repair", None), (1000 * k, "send", "mode:IDLE"),
                       (1000 * k + 10, "send", "mode:TORQUE"), (1000 * k + 11, "stream", True),
                       (1000 * k + 300, "pause", 250)]
        ticks += run_session(cboard, Session(seed=1000 + seed, ticks=RANDOM_TICKS,
                                             events=events, chaos=1.0), total)
    print(f"differential: {ticks} ticks; coverage {dict(sorted(total.items()))}")
    assert ticks >= 100_000
    needed = {"fault_event_WATCHDOG": "watchdog expiry", "nack_FAULT_PERSISTS": "refused clear",
              "clamp": "clamp", "reset": "reset", "malformed": "malformed input",
              "fault_event_LOCKOUT": "lockout", "relief_tick": "over-tension relief",
              "fault_event_ESTOP_LINE": "fault line", "fault_event_TORQUE_SENSOR": "torque sensor",
              "fault_event_IMU_EE": "EE IMU", "fault_event_IMU_BASE": "base IMU",
              "tx_overflow": "TX overflow", "pong_dropped": "PONG rate limit",
              "missed_tick": "missed tick", "nack_OUT_OF_RANGE": "out of range",
              "nack_NO_SESSION": "no session", "nack_WRONG_DIRECTION": "wrong direction",
              "power_cycle": "power cycle out of LOCKOUT"}
    for i, (key, what) in enumerate(needed.items()):
        least = COVERAGE_MIN if i < 5 else 1  # the brief's five, then every other path once
        assert total[key] >= least, f"{what}: {total[key]} < {least}"


#: the actions hypothesis schedules (any order, any tick)
ACTIONS: list[tuple[str, object]] = [
    ("send", name) for name in (
        "hello", "params", "ping", "reset", "bad_reset", "malformed", "heartbeat", "vel_const",
        "mode:IDLE", "mode:INIT", "mode:TORQUE", "mode:VELOCITY", "mode:HOLD", "mode:ESTOP",
        "mode:FAULT", "mode:BOOT", "mode:LOCKOUT")] + [
    ("stream", True), ("stream", False), ("heartbeat", True), ("pause", 150),
    ("adc", (0, "stuck")), ("adc", (1, "rail0")), ("adc", (2, "rail1")), ("adc", (3, "live")),
    ("tension", (1, 4500)), ("tension", (2, 100)), ("imu_stuck", (1, True)),
    ("enc_frozen", True), ("enc_frozen", False), ("fault_line", True), ("fault_line", False),
    ("tx_room", 0), ("tx_room", 90), ("tx_room", 8192), ("repair", None)]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1),
       schedule=st.lists(st.tuples(st.integers(0, 599), st.sampled_from(ACTIONS)),
                         max_size=40),
       chaos=st.sampled_from([0.0, 0.5, 2.0]))
def test_hypothesis_sessions_are_bit_identical(cboard: CBoard, seed: int,
                                               schedule: list[tuple[int, tuple[str, object]]],
                                               chaos: float) -> None:
    """Hypothesis-scheduled sessions of 600 ticks: identical TX and motor calls."""
    events: list[Event] = [*_handshake(), *((t, a, arg) for t, (a, arg) in schedule)]
    run_session(cboard, Session(seed=seed, ticks=600, events=events, chaos=chaos), Counter())


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**32 - 1),
       schedule=st.lists(st.tuples(st.integers(0, 599), st.sampled_from(ACTIONS)),
                         max_size=40),
       chaos=st.sampled_from([0.0, 0.5, 2.0]))
def test_hypothesis_sessions_are_bit_identical_on_the_elf(
        elf_board: CBoard, seed: int, schedule: list[tuple[int, tuple[str, object]]],
        chaos: float) -> None:
    """A few hypothesis-scheduled sessions on the ELF under unicorn."""
    events: list[Event] = [*_handshake(), *((t, a, arg) for t, (a, arg) in schedule)]
    run_session(elf_board, Session(seed=seed, ticks=600, events=events, chaos=chaos), Counter())


def test_differential_catches_a_difference(cboard: CBoard) -> None:
    """The test can fail: a C build that sets the LOCKSTEP capability (one bit of BOARD_INFO
    and of every telemetry's status) is caught at the first frame that carries it."""
    variant = CBoard(need("host", ("-DFW_EXTRA_CAPABILITIES=16u",)), board_uid=0)
    with pytest.raises(AssertionError, match="TX py="):
        run_session(variant, Session(seed=7, ticks=200, events=_handshake()), Counter())
