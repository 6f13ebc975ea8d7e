"""The motion checks' board-time arithmetic (aecom/conformance/checks_motion.py), on synthetic
telemetry: a frame sent before the command arrived is before t0 (signed, modulo 2^32), and the
ticks a board ran are bounded below by its telemetry grid and its missed ticks. Both were
wrong or missing when qemu's slow receive path and missed ticks made velocity-limit and
slew-limit fail (docs/firmware.md, "The qemu board")."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

from aecom.conformance.checks_motion import _rel_s, _ticks_run
from aecom.conformance.checks_stream import check_telemetry_rate
from aecom.conformance.context import expected_period_us
from aecom.conformance.link import Rx
from aecom.conformance.spec import DOCUMENTED_DEFAULTS
from protocol import messages as m


def tel(board_time_us: int, missed_ticks: int = 0) -> m.Telemetry:
    return m.Telemetry(board_time_us=board_time_us & 0xFFFF_FFFF, tendon_torque=[0] * 4,
                       motor_position=[0] * 4, motor_velocity=[0] * 4, ee_accel=[0] * 3,
                       ee_gyro=[0] * 3, base_accel=[0] * 3, base_gyro=[0] * 3, mode=4,
                       status_flags=0, fault_flags=0, last_command_seq=0,
                       last_command_age_us=0, round_trip_us=0, tick_duration_us=0,
                       missed_ticks=missed_ticks & 0xFFFF)


def test_a_frame_before_t0_is_before_it_across_the_wrap() -> None:
    t0 = 3_130_503
    assert _rel_s(tel(t0 - 1_200), t0) == -0.0012  # it was 4294.9661 s
    assert _rel_s(tel(t0 + 80_000), t0) == 0.08
    # board time wraps at 2^32 (HST-TIME-1): differences only
    t0 = 0xFFFF_FF00
    assert _rel_s(tel(t0 + 0x200), t0) == 0x200 * 1e-6
    assert _rel_s(tel(t0 - 0x100), t0) == -0x100 * 1e-6


def test_ticks_run_is_a_lower_bound_from_the_telemetry_grid() -> None:
    """divider ticks between two frames with missed_ticks unchanged, at least one otherwise
    (a skip, or a tick that overran), counted from the last frame at or before t0, less the
    grid's alignment (divider - 1)."""
    t0 = 1_000_000
    frames = [tel(t0 - 3_000, 65_535), tel(t0 + 1_000, 65_535), tel(t0 + 5_000, 65_535),
              tel(t0 + 30_000, 0), tel(t0 + 34_000, 0), tel(t0 + 38_000, 2)]
    assert _ticks_run(frames, t0, 4) == [0, 1, 5, 6, 10, 11]  # missed_ticks wraps at 2^16
    # without a frame before t0 the first frame is the reference
    assert _ticks_run(frames[1:], t0, 4) == [0, 1, 2, 6, 7]
    assert _ticks_run([], t0, 4) == []


class _SlowLink:
    """Telemetry at the requested rate by the board's stamps, arriving `slowdown` slower on
    the host; every `skip_every`-th frame says the board missed a tick (0: never)."""

    baud = 921_600

    def __init__(self, slowdown: float, skip_every: int) -> None:
        self.slowdown, self.skip_every = slowdown, skip_every
        self.frames: list[Rx] = []
        self.period_us = 4000
        self._board_us, self._host_s, self._missed, self._seq = 0, 0.0, 0, 0

    def run_for(self, seconds: float) -> None:
        for _ in range(int(seconds * 1e6 / self.period_us)):
            self._seq += 1
            if self.skip_every and self._seq % self.skip_every == 0:
                self._missed += 1
            self._board_us += self.period_us
            self._host_s += self.period_us * 1e-6 * (1 + self.slowdown)
            msg = tel(self._board_us, self._missed)
            self.frames.append(Rx(t=self._host_s, seq=self._seq & 0xFF, msg=msg,
                                  rej_before=0, rej_after=0, index=len(self.frames)))

    def since(self, mark: int) -> list[Rx]:
        return self.frames[mark:]


class _RateContext:
    tick_rate_hz = 1000
    parameters = DOCUMENTED_DEFAULTS

    def __init__(self, link: _SlowLink) -> None:
        self.link = link

    def baseline(self) -> None:
        return None

    def telemetry_capacity_hz(self) -> float:
        return 5000.0

    def set_parameters(self, params: m.Parameters) -> SimpleNamespace:
        self.link.period_us = int(expected_period_us(1000, params.telemetry_rate_hz))
        return SimpleNamespace(ack=True)


def _arrival_items(slowdown: float, skip_every: int) -> list[tuple[str, str, str]]:
    ctx: Any = _RateContext(_SlowLink(slowdown, skip_every))
    result = check_telemetry_rate(ctx)
    return [(i.what, i.status, i.measured) for i in result.items if "host arrival" in i.what]


def test_host_arrival_not_judged_only_when_the_board_says_it_missed_ticks() -> None:
    """A host arrival 3 % slow is a FAIL from a board that reports no missed ticks, and a
    SKIP saying "board overloaded" from one whose missed_ticks account for it (the verdict
    tests/firmware_c/test_board_c.py accepts from the ELF under unicorn on a loaded host)."""
    honest = _arrival_items(0.03, 0)
    assert honest and all(status == "FAIL" for _, status, _ in honest), honest
    busy = _arrival_items(0.03, 50)
    assert busy and all(status == "SKIP" and "board overloaded" in text
                        for _, status, text in busy), busy
    on_time = _arrival_items(0.0, 50)
    assert on_time and all(status == "PASS" for _, status, _ in on_time), on_time
