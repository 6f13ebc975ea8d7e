"""The mode state machine: which SET_MODE requests are allowed from which mode.

Transitions happen only by command (this table), by a detected fault (any mode but ESTOP ->
FAULT), by the watchdog (INIT, TORQUE, VELOCITY -> HOLD) and at boot (BOOT -> IDLE). The table
is written out in the firmware doc (docs, firmware.md) and tested row by row.
"""

from __future__ import annotations

from protocol.messages import Mode

BOOT, IDLE, INIT, TORQUE, VELOCITY, HOLD, FAULT, ESTOP = (
    int(Mode.BOOT), int(Mode.IDLE), int(Mode.INIT), int(Mode.TORQUE), int(Mode.VELOCITY),
    int(Mode.HOLD), int(Mode.FAULT), int(Mode.ESTOP))

#: current mode -> modes a SET_MODE may request. Requesting the current mode is a no-op ACK
#: where listed. ESTOP is allowed from everywhere; FAULT and BOOT are never requested.
ALLOWED_TRANSITIONS: dict[int, frozenset[int]] = {
    BOOT: frozenset({ESTOP}),
    IDLE: frozenset({IDLE, INIT, TORQUE, VELOCITY, HOLD, ESTOP}),
    INIT: frozenset({IDLE, INIT, TORQUE, VELOCITY, HOLD, ESTOP}),
    TORQUE: frozenset({IDLE, INIT, TORQUE, VELOCITY, HOLD, ESTOP}),
    VELOCITY: frozenset({IDLE, INIT, TORQUE, VELOCITY, HOLD, ESTOP}),
    HOLD: frozenset({IDLE, INIT, TORQUE, VELOCITY, HOLD, ESTOP}),
    FAULT: frozenset({IDLE, ESTOP}),
    ESTOP: frozenset({IDLE, ESTOP}),
}

#: modes in which the host watchdog acts (the board is moving on the host's behalf)
WATCHDOG_MODES = frozenset({INIT, TORQUE, VELOCITY})
#: modes in which SET_PARAMETERS is accepted
PARAMETER_MODES = frozenset({IDLE, HOLD})
#: the setpoint message each mode takes
TORQUE_SETPOINT_MODES = frozenset({TORQUE})
VELOCITY_COMMAND_MODES = frozenset({VELOCITY})


def transition_allowed(current: int, requested: int) -> bool:
    """Whether SET_MODE `requested` is accepted in mode `current`."""
    allowed = ALLOWED_TRANSITIONS.get(current)
    return allowed is not None and requested in allowed
