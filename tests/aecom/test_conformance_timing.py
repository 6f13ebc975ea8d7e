"""The motion checks' board-time arithmetic (aecom/conformance/checks_motion.py), on synthetic
telemetry: a frame sent before the command arrived is before t0 (signed, modulo 2^32), and the
ticks a board ran are bounded below by its telemetry grid and its missed ticks. Both were
wrong or missing when qemu's slow receive path and missed ticks made velocity-limit and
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
