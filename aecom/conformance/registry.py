"""The checks in run order, the requirement IDs each one verifies, and the requirement ->
check table of docs/conformance.md (`python -m aecom.conformance.registry` prints it).

The IDs are provisional (the spec issue moves them onto PROTOCOL.md); each names one MUST of
the board. A requirement listed in NOT_ON_THE_WIRE has no check, with the reason.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from aecom.conformance.checks_commands import check_out_of_range, check_transitions
from aecom.conformance.checks_motion import check_hold, check_slew_limit, check_velocity_limit
from aecom.conformance.checks_safety import (
    check_latch,
    check_limits,
    check_lockout,
    check_ping_flood,
    check_stuck_sensor,
)
from aecom.conformance.checks_session import check_handshake, check_ping, check_reset
from aecom.conformance.checks_stream import (
    check_integrity,
    check_malformed,
    check_sequence,
    check_telemetry_rate,
)
from aecom.conformance.checks_watchdog import check_watchdog
from aecom.conformance.context import Context
from aecom.conformance.report import CheckResult

#: requirement ID -> what the board MUST do (one line; the spec's wording will replace it)
REQUIREMENTS: dict[str, str] = {
    "BRD-PING-1": "PING is answered by PONG with its token, with or without a session",
    "BRD-SES-1": "before HELLO every command but HELLO and PING gets NACK NO_SESSION",
    "BRD-SES-2": "HELLO with another major or schema hash: NACK VERSION_MISMATCH / "
                 "SCHEMA_MISMATCH (detail major << 8 | minor), BOARD_INFO, no session",
    "BRD-SES-3": "HELLO is answered BOARD_INFO, PARAMETERS, ACK, also in an open session "
                 "(mode unchanged)",
    "BRD-TEL-1": "telemetry every ceil(tick_rate / telemetry_rate)-th tick",
    "BRD-TEL-2": "every board frame's seq is the previous + 1 mod 256 (one counter)",
    "BRD-FRM-1": "every byte sent is in a valid frame with every field in its range",
    "BRD-FRM-2": "damaged input is ignored without a reply and the decoder resynchronises; "
                 "a board-to-host id gets NACK WRONG_DIRECTION",
    "BRD-RNG-1": "a field outside its wire range: NACK OUT_OF_RANGE, detail = field index, "
                 "nothing applied",
    "BRD-CLAMP-1": "torque setpoints beyond [floor, ceiling] are clamped: the measured "
                   "torques stay at the ceiling, no fault",
    "BRD-CLAMP-2": "TORQUE_CLAMPED is reported while a setpoint is clamped",
    "BRD-MODE-1": "SET_MODE follows the mode table (NACK INVALID_TRANSITION, detail = mode)",
    "BRD-MODE-2": "setpoints and SET_PARAMETERS only in their modes (NACK "
                  "NOT_ALLOWED_IN_MODE, detail = mode)",
    "BRD-LIM-1": "SET_PARAMETERS beyond PARAMETER_LIMITS: NACK OUT_OF_RANGE, detail = first "
                 "bad field; values at the limits are accepted",
    "BRD-LIM-2": "the hardware limits are checked after the wire range and the mode",
    "BRD-VEL-1": "no motor turns faster than velocity_limit",
    "BRD-VEL-2": "no motor's velocity changes faster than slew_limit",
    "BRD-VEL-3": "VELOCITY_SATURATED is reported while the velocity or slew limit acts, and "
                 "only then",
    "BRD-HOLD-1": "in HOLD no motor winds out",
    "BRD-WDG-1": "fed in a moving mode, the watchdog does not fire; PING does not feed it",
    "BRD-WDG-2": "the watchdog fires at the timeout (within the tick's tolerance): "
                 "FAULT_EVENT WATCHDOG, moving mode -> HOLD",
    "BRD-WDG-3": "after the watchdog, HOLD with WATCHDOG_EXPIRED until a SET_MODE",
    "BRD-RST-1": "RESET with the wrong magic: NACK BAD_MAGIC; with the right one: ACK, reboot "
                 "(BOARD_INFO seq 0, cause COMMAND, defaults, no session)",
    "BRD-LATCH-1": "FAULT and ESTOP are left only by SET_MODE IDLE (FAULT -> ESTOP allowed); "
                   "no other command leaves them",
    "BRD-LATCH-2": "SET_MODE IDLE out of FAULT/ESTOP while a fault's cause persists: NACK "
                   "FAULT_PERSISTS, detail = the persisting fault bits, state unchanged",
    "BRD-LATCH-3": "a commanded ESTOP with no fault bit is cleared by SET_MODE IDLE",
    "BRD-LOCK-1": "LOCKOUT_FAULTS fault episodes within LOCKOUT_WINDOW_MS: LOCKOUT, "
                  "FAULT_EVENT LOCKOUT (detail = episodes); watchdog HOLDs do not count",
    "BRD-LOCK-2": "in LOCKOUT: SET_MODE NACK INVALID_TRANSITION (detail 8) but ESTOP (ACK, "
                  "stays); other commands NACK NOT_ALLOWED_IN_MODE (detail 8); HELLO, PING "
                  "and telemetry go on; no command lifts it",
    "BRD-PONG-1": "at most one PONG per PONG_MIN_INTERVAL_US; a dropped PING sets "
                  "PONG_DROPPED",
    "BRD-PONG-2": "under a PING flood at line rate telemetry keeps its rate and a PING is "
                  "answered within 0.3 s",
    "BRD-OT-1": "a measured torque above min(ceiling + OVER_TENSION_MARGIN, "
                "OVER_TENSION_TRIP) raises OVER_TENSION",
}

#: requirements without a check, and why
NOT_ON_THE_WIRE: dict[str, str] = {
    "BRD-OT-1": "provoking it needs a tension above the trip, which a conforming board's own "
                "clamps prevent; its clear then stays refused (the tension persists with the "
                "motors stopped) until a power cycle: the firmware's unit tests cover it",
}


@dataclass(frozen=True)
class Check:
    """One check: its function, the requirements it verifies, and whether a plain run
    includes it (the others need a board fault and leave the board latched: --only)."""

    name: str
    run: Callable[[Context], CheckResult]
    requirements: tuple[str, ...]
    default: bool = True


_ALL = (
    Check("ping", check_ping, ("BRD-PING-1",)),
    Check("handshake", check_handshake, ("BRD-SES-1", "BRD-SES-2", "BRD-SES-3")),
    Check("telemetry-rate", check_telemetry_rate, ("BRD-TEL-1",)),
    Check("sequence", check_sequence, ("BRD-TEL-2",)),
    Check("integrity", check_integrity, ("BRD-FRM-1",)),
    Check("malformed", check_malformed, ("BRD-FRM-2",)),
    Check("out-of-range", check_out_of_range, ("BRD-RNG-1", "BRD-CLAMP-1", "BRD-CLAMP-2")),
    Check("limits", check_limits, ("BRD-LIM-1", "BRD-LIM-2")),
    Check("transitions", check_transitions, ("BRD-MODE-1", "BRD-MODE-2")),
    Check("velocity-limit", check_velocity_limit, ("BRD-VEL-1", "BRD-VEL-3")),
    Check("slew-limit", check_slew_limit, ("BRD-VEL-2", "BRD-VEL-3")),
    Check("hold", check_hold, ("BRD-HOLD-1",)),
    Check("watchdog", check_watchdog, ("BRD-WDG-1", "BRD-WDG-2", "BRD-WDG-3")),
    Check("latch", check_latch, ("BRD-LATCH-1", "BRD-LATCH-3")),
    Check("ping-flood", check_ping_flood, ("BRD-PONG-1", "BRD-PONG-2")),
    Check("reset", check_reset, ("BRD-RST-1",)),
    Check("stuck-sensor", check_stuck_sensor, ("BRD-LATCH-1", "BRD-LATCH-2"), default=False),
    Check("lockout", check_lockout, ("BRD-LOCK-1", "BRD-LOCK-2"), default=False),
)

#: every check, in run order
ALL_CHECKS: dict[str, Check] = {c.name: c for c in _ALL}
#: the checks of a run without --only, in run order
CHECKS: dict[str, Callable[[Context], CheckResult]] = {c.name: c.run for c in _ALL if c.default}


def requirements_table() -> str:
    """The requirement -> check(s) table of docs/conformance.md (markdown)."""
    rows = ["| requirement | the board MUST | checked by |", "| --- | --- | --- |"]
    for rid, text in REQUIREMENTS.items():
        checks = [f"`{c.name}`" + ("" if c.default else " (--only)") for c in _ALL
                  if rid in c.requirements]
        where = ", ".join(checks) or f"not on the wire: {NOT_ON_THE_WIRE[rid]}"
        rows.append(f"| {rid} | {text} | {where} |")
    return "\n".join(rows) + "\n"


if __name__ == "__main__":
    print(requirements_table(), end="")
