"""The daemon's run modes (one vocabulary for the daemon, the CLI and the MQTT commands) and
the words it refuses a command with on a latched board."""

from __future__ import annotations

from enum import StrEnum

from host_daemon.util import enum_name, flag_names
from protocol import messages as m


class RunMode(StrEnum):
    """Operating modes the daemon can be asked to enter."""

    IDLE = "idle"
    INIT = "init"
    RUN = "run"
    HOLD = "hold"
    ESTOP = "estop"
    CLEAR_FAULT = "clear_fault"
    """The operator's explicit clear of a FAULT or ESTOP latch (SET_MODE IDLE on the wire);
    nothing else ever clears it."""


#: the run modes in which the daemon drives the board (the controller runs)
DRIVING = (RunMode.RUN, RunMode.INIT)
#: board modes that only an explicit clear (FAULT, ESTOP) or a power cycle (LOCKOUT) leave
LATCHED_MODES = (m.Mode.FAULT, m.Mode.ESTOP, m.Mode.LOCKOUT)


class BoardLatchedError(RuntimeError):
    """A command the board's latch forbids (FAULT, ESTOP or LOCKOUT); the message says what
    to do (clear_fault first, or power-cycle the board)."""


class FaultPersistsError(BoardLatchedError):
    """clear_fault refused by the board (NACK FAULT_PERSISTS): the flags' causes persist."""


def fault_names(flags: int) -> str:
    """The names of the fault flags set in `flags` (m.FaultFlag), or "none"."""
    return flag_names(m.FaultFlag, flags)


def latched_message(mode: int, fault_flags: int, what: str) -> str:
    """The one-line refusal of `what` on a board latched in `mode`."""
    name = enum_name(m.Mode, mode)
    if mode == m.Mode.LOCKOUT:
        return (f"{what} refused: the board is in LOCKOUT (latched faults: "
                f"{fault_names(fault_flags)}): no command leaves it, power-cycle the board")
    return (f"{what} refused: the board is in {name} (latched faults: "
            f"{fault_names(fault_flags)}): send clear_fault first")
