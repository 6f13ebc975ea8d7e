"""BRD-TICK-1 on the tick timer's grid through the C firmware (the host build and the ELF under
unicorn), tick for tick against firmware_py: ticks late by less than two periods each still
count the slots that never ran, a tick started before its slot (jitter) is not late, and the
grid crosses the timer's 2^32 us wrap. The counts are read from the boards' own telemetry."""

from __future__ import annotations

import itertools
import random
from dataclasses import replace

import pytest

from protocol import messages as m
from protocol.framing import StreamDecoder
from tests.firmware_c.harness import CBoard, Pair, need
from tests.firmware_c.sessions import PERIOD_US, Session
from tests.firmware_c.test_differential import _describe, last_velocity

MISSED = int(m.StatusFlag.MISSED_TICK)


def _run(cboard: CBoard, starts_us: list[int]) -> tuple[list[m.Telemetry], int]:
    """One tick at each board time (the first boots the board) on both firmwares, then ten on
    the grid; the telemetry frames and firmware_py's missed-tick count."""
    session = Session(seed=7, ticks=0)
    pair = Pair(cboard)
    dec = StreamDecoder()
    tel: list[m.Telemetry] = []
    motor = [0, 0, 0, 0]
    last = starts_us[-1]
    tail = [last + PERIOD_US * k for k in range(1, 11)]
    for t, now in enumerate([*starts_us, *tail]):
        now &= 0xFFFF_FFFF
        inp = replace(session.inputs(motor), now_us=now, timer_us=(now, (now + 40) & 0xFFFF_FFFF),
                      rx=b"", rx_early=b"")
        py, c = pair.step(inp)
        if py != c:
            raise AssertionError(_describe(t, py, c))
        motor = last_velocity(py.motors, motor)
        tel += [x for _, x in dec.feed(c.tx) if isinstance(x, m.Telemetry)]
    assert pair.py is not None
    return tel, pair.py.missed_ticks


@pytest.fixture(scope="module", params=["host", "unicorn"])
def cboard(request: pytest.FixtureRequest) -> CBoard:
    return CBoard(need(request.param), board_uid=0)


@pytest.mark.parametrize("t0", [5_000, 2**32 - 100_000], ids=["plain", "wrap"])
def test_ticks_every_one_and_a_half_periods_keep_the_telemetry_on_the_clock(
        cboard: CBoard, t0: int) -> None:
    """Starts at 0, 1.5, 3.0 ... ms: the slot at 2 ms (and every third) never ran; the previous
    start's rule counted none of them and its telemetry ran 1.5 times slow."""
    starts = [t0 + 1500 * k for k in range(301)]  # 450 ms: 451 slots, 301 ticks run
    tel, missed = _run(cboard, starts)
    assert missed == 150 and tel[-1].missed_ticks == 150
    during = [x for x in tel if (x.board_time_us - t0) & 0xFFFF_FFFF <= 450_000]
    assert all(x.status_flags & MISSED for x in during[1:])
    # one frame per 4 ms of board clock (250 Hz), each up to a tick (1.5 ms) late
    span = (during[-1].board_time_us - during[0].board_time_us) & 0xFFFF_FFFF
    assert abs(span - 4_000 * (len(during) - 1)) <= 1_500, (span, len(during))


def test_jitter_before_and_after_the_slot_counts_nothing(cboard: CBoard) -> None:
    """Every tick within (-100, +950) us of its slot: no slot without a tick, none missed (the
    previous start's rule counted one per gap of 2 periods or more: a late tick after an early
    one)."""
    r = random.Random(3)
    starts = [5_000]
    for k in range(1, 400):  # a tick starts after the previous one ended (40 us)
        slot = 5_000 + PERIOD_US * k
        starts.append(r.choice([slot + j for j in (-100, -60, 0, 30, 900, 950)
                                if slot + j >= starts[-1] + 50]))
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert sum(g >= 2 * PERIOD_US for g in gaps) > 10  # what the old rule counted
    tel, missed = _run(cboard, starts)
    assert missed == 0 and tel[-1].missed_ticks == 0
    assert not any(x.status_flags & MISSED for x in tel)
