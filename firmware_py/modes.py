"""The mode state machine: which SET_MODE requests are allowed from which mode.

Transitions happen only by command (this table), by a detected fault (any mode but ESTOP and
LOCKOUT -> FAULT; the fault line: any mode but LOCKOUT -> ESTOP), by the lockout (the third
fault episode within the window: -> LOCKOUT), by the watchdog (INIT, TORQUE, VELOCITY -> HOLD)
and at boot (BOOT -> IDLE). The table is written out in the spec (protocol/PROTOCOL.md,
section 5, generated with it from the catalogue) and in the firmware doc (docs/firmware.md),
and tested row by row against both.
"""

from __future__ import annotations

from protocol.messages import MODE_TRANSITIONS, Mode
from protocol.messages import STICKY_MODES as _STICKY_MODES

BOOT, IDLE, INIT, TORQUE, VELOCITY, HOLD, FAULT, ESTOP, LOCKOUT = (
    int(Mode.BOOT), int(Mode.IDLE), int(Mode.INIT), int(Mode.TORQUE), int(Mode.VELOCITY),
    int(Mode.HOLD), int(Mode.FAULT), int(Mode.ESTOP), int(Mode.LOCKOUT))

#: current mode -> modes a SET_MODE may request (ACK). Requesting the current mode is a no-op
#: ACK where listed. ESTOP is accepted everywhere; FAULT, BOOT and LOCKOUT are never
#: requested. FAULT and ESTOP are latched (R1): they leave only by SET_MODE IDLE (the clear,
#: which the firmware also refuses while a fault's cause persists: NACK FAULT_PERSISTS), or
#: FAULT -> ESTOP. LOCKOUT ACKs ESTOP and stays LOCKOUT (STICKY_MODES). The table is the
#: catalogue's `[modes]` (protocol/catalogue.toml), generated into protocol.messages; a C
#: build would keep it as a const bitmask per mode.
ALLOWED_TRANSITIONS: dict[int, frozenset[int]] = {
    int(current): frozenset(int(x) for x in allowed)
    for current, allowed in MODE_TRANSITIONS.items()}

#: modes an accepted SET_MODE never leaves (the request is ACKed, the mode stays): only a power
#: cycle (a new firmware instance) leaves LOCKOUT
STICKY_MODES: frozenset[int] = frozenset(int(x) for x in _STICKY_MODES)
#: latched modes: SET_MODE IDLE out of them is the operator's clear (R2)
LATCHED_MODES = frozenset({FAULT, ESTOP})
#: modes in which the host watchdog acts (the board is moving on the host's behalf)
WATCHDOG_MODES = frozenset({INIT, TORQUE, VELOCITY})
#: modes in which SET_PARAMETERS is accepted
PARAMETER_MODES = frozenset({IDLE, HOLD})
#: the setpoint message each mode takes
TORQUE_SETPOINT_MODES = frozenset({TORQUE})
VELOCITY_COMMAND_MODES = frozenset({VELOCITY})


def transition_allowed(current: int, requested: int) -> bool:
    """Whether SET_MODE `requested` is accepted (ACK) in mode `current`."""
    allowed = ALLOWED_TRANSITIONS.get(current)
    return allowed is not None and requested in allowed


def mode_after(current: int, requested: int) -> int:
    """The mode after an accepted SET_MODE `requested` in mode `current`."""
    return current if current in STICKY_MODES else requested
