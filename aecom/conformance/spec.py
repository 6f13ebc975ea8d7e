"""What the checker expects of a board: the documented defaults, the mode table, its timing and
tolerances (host side: scaled by --timeout-scale; board side: not)."""

from __future__ import annotations

from protocol import messages as m
from protocol.names import enum_name

U32 = 0xFFFF_FFFF
RESET_MAGIC = 0x52535421
TELEMETRY_FRAME_BYTES = m.Telemetry.PAYLOAD_SIZE + m.FRAME_OVERHEAD

#: the defaults after boot: PROTOCOL.md section 8, "Hardware limits and defaults" (generated
#: from the catalogue into protocol.messages.PARAMETER_DEFAULTS; raw catalogue units)
DOCUMENTED_DEFAULTS = m.Parameters(**m.PARAMETER_DEFAULTS)



def defaults_with(**changes: int) -> m.SetParameters:
    """SET_PARAMETERS with the documented defaults but for `changes` (no range check)."""
    values = DOCUMENTED_DEFAULTS.to_dict()
    values.update(changes)
    return m.SetParameters(**values)


Mode = m.Mode
ALL_MODES = tuple(int(x) for x in Mode)
FREE_MODES = frozenset(int(x) for x in (Mode.IDLE, Mode.INIT, Mode.TORQUE, Mode.VELOCITY, Mode.HOLD,
                                   Mode.ESTOP))
#: the SET_MODE table of PROTOCOL.md section 5: current mode -> modes a SET_MODE may request
TRANSITIONS: dict[int, frozenset[int]] = {
    int(Mode.BOOT): frozenset({int(Mode.ESTOP)}),
    int(Mode.IDLE): FREE_MODES,
    int(Mode.INIT): FREE_MODES,
    int(Mode.TORQUE): FREE_MODES,
    int(Mode.VELOCITY): FREE_MODES,
    int(Mode.HOLD): FREE_MODES,
    int(Mode.FAULT): frozenset({int(Mode.IDLE), int(Mode.ESTOP)}),
    int(Mode.ESTOP): frozenset({int(Mode.IDLE), int(Mode.ESTOP)}),
    int(Mode.LOCKOUT): frozenset({int(Mode.ESTOP)}),  # ACKed; the board stays in LOCKOUT
}
#: the modes a host can put the board in by SET_MODE alone (FAULT and BOOT are not requestable)
REACHABLE_MODES = (int(Mode.IDLE), int(Mode.INIT), int(Mode.TORQUE), int(Mode.VELOCITY),
                   int(Mode.HOLD), int(Mode.ESTOP))
WATCHDOG_MODES = frozenset({int(Mode.INIT), int(Mode.TORQUE), int(Mode.VELOCITY)})
PARAMETER_MODES = frozenset({int(Mode.IDLE), int(Mode.HOLD)})

# host-side timing (seconds of host wall time; all multiplied by --timeout-scale)
REPLY_TIMEOUT_S = 0.3
QUIET_WINDOW_S = 0.06
KEEPALIVE_PERIOD_S = 0.02
FIRST_FRAME_TIMEOUT_S = 1.5
REOPEN_TIMEOUT_S = 5.0
#: BRD-TEL-3: a tendon below this torque (raw, 0.005 N*m) is reported slack
SLACK_THRESHOLD = 50
#: the longest boot the spec allows (BRD-BOOT-1, PROTOCOL.md 5.5 BOOT_MAX_MS)
BOOT_MAX_S = 0.5
READ_SLICE_S = 0.002               # the port's read timeout: the longest a read blocks
# measurement windows (not scaled: they set the statistics, not a deadline)
RATE_WINDOW_S = 1.2
SEQUENCE_WINDOW_S = 1.0
# tolerances
RATE_TOLERANCE = 0.02              # relative: mean telemetry period, board stamps and host
MEDIAN_TOLERANCE = 0.01            # relative: the median board-time interval
BOARD_PERIOD_TOLERANCE_US = 1      # "exact" interval, reported: the 1 us timer quantum
WATCHDOG_TICKS_TOLERANCE = 2       # board time: fires within timeout + 2 tick periods
WATCHDOG_EARLY_TICKS = 1           # ... and not before timeout - 1 tick period
WATCHDOG_WALL_TOLERANCE_S = 0.15   # host wall time (times --timeout-scale): scheduler stalls


def mode_name(value: int) -> str:
    """The mode's name, an unknown one as "mode N"."""
    return enum_name(Mode, value, "mode {value}")


def error_name(value: int) -> str:
    """The NACK error's name, an unknown one as "error N"."""
    return enum_name(m.Error, value, "error {value}")

