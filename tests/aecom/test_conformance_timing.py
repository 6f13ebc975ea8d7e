"""The motion checks' board-time arithmetic (aecom/conformance/checks_motion.py), on synthetic
telemetry: a frame sent before the command arrived is before t0 (signed, modulo 2^32), and the
ticks a board ran are its board ticks less the ticks it says it missed (u16, wrapping). Both
were wrong or missing when qemu's slow receive path and missed ticks made velocity-limit and
slew-limit fail (docs/firmware.md, "The qemu board")."""

from __future__ import annotations

from aecom.conformance.checks_motion import _rel_s, _ticks_run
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


def test_ticks_run_subtract_the_missed_ticks_since_the_last_frame_before_t0() -> None:
    t0 = 1_000_000
    frames = [tel(t0 - 3_000, 65_530), tel(t0 + 100_000, 65_530),
              tel(t0 + 200_000, 65_530 + 40), tel(t0 + 300_000, 65_530 + 124)]
    # the reference is the frame before t0; missed_ticks wraps at 2^16
    assert _ticks_run(frames, t0, 1000) == [-3, 100, 160, 176]
    # without a frame before t0 the first frame is the reference
    assert _ticks_run(frames[1:], t0, 1000) == [100, 160, 176]
    assert _ticks_run([], t0, 1000) == []
