"""The checks in run order and the requirement IDs of protocol/PROTOCOL.md each one verifies;
the requirement -> check table of docs/conformance.md (`python -m aecom.conformance.registry`
prints it). The requirements themselves are read from the page (aecom.conformance.requirements);
a board requirement with a MUST and no check carries the page's "not observable" mark.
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
from aecom.conformance.checks_spec import (
    check_boot,
    check_bumpless,
    check_nacks,
    check_tx_overflow,
)
from aecom.conformance.checks_stream import (
    check_integrity,
    check_malformed,
    check_sequence,
    check_telemetry_rate,
)
from aecom.conformance.checks_watchdog import check_watchdog
from aecom.conformance.context import Context
from aecom.conformance.report import CheckResult
from aecom.conformance.requirements import Requirement, load_requirements
from aecom.conformance.requirements import requirements_table as _table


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
    Check("handshake", check_handshake, ("BRD-SES-1", "BRD-SES-2", "BRD-VER-1", "BRD-VER-2")),
    Check("telemetry-rate", check_telemetry_rate, ("BRD-TEL-1", "BRD-TEL-2")),
    Check("sequence", check_sequence, ("BRD-SEQ-1",)),
    Check("tx-overflow", check_tx_overflow, ("BRD-SEQ-2",)),
    Check("integrity", check_integrity, ("BRD-FRM-1", "BRD-TEL-3")),
    Check("malformed", check_malformed, ("BRD-FRM-2",)),
    Check("nacks", check_nacks, ("BRD-NACK-1", "BRD-NACK-2")),
    Check("out-of-range", check_out_of_range, ("BRD-RNG-1", "BRD-LIM-2", "BRD-CLAMP-1",
                                               "BRD-CLAMP-2")),
    Check("limits", check_limits, ("BRD-LIM-1",)),
    Check("transitions", check_transitions, ("BRD-MODE-1", "BRD-MODE-2", "BRD-CMD-1")),
    Check("bumpless", check_bumpless, ("BRD-MODE-3", "BRD-MODE-4", "BRD-MODE-5")),
    Check("velocity-limit", check_velocity_limit, ("BRD-VEL-1", "BRD-VEL-3")),
    Check("slew-limit", check_slew_limit, ("BRD-VEL-2", "BRD-VEL-3")),
    Check("hold", check_hold, ("BRD-WDG-3",)),
    Check("watchdog", check_watchdog, ("BRD-WDG-1", "BRD-WDG-2", "BRD-WDG-4", "BRD-WDG-5",
                                       "BRD-NACK-3", "BRD-TEL-5", "BRD-FLT-3")),
    Check("latch", check_latch, ("BRD-LATCH-1", "BRD-LATCH-3")),
    Check("ping-flood", check_ping_flood, ("BRD-PONG-1", "BRD-PONG-2")),
    Check("reset", check_reset, ("BRD-RST-1", "BRD-RST-2", "BRD-SEQ-1")),
    Check("boot", check_boot, ("BRD-BOOT-1", "BRD-RST-2")),
    Check("stuck-sensor", check_stuck_sensor, ("BRD-LATCH-1", "BRD-LATCH-2"), default=False),
    Check("lockout", check_lockout, ("BRD-LOCK-1", "BRD-LOCK-2", "BRD-FLT-3"), default=False),
)

#: every check, in run order
ALL_CHECKS: dict[str, Check] = {c.name: c for c in _ALL}
#: the checks of a run without --only, in run order
CHECKS: dict[str, Callable[[Context], CheckResult]] = {c.name: c.run for c in _ALL if c.default}


#: the requirements of protocol/PROTOCOL.md (ID -> requirement), read from the page
REQUIREMENTS: dict[str, Requirement] = load_requirements()


def requirements_table() -> str:
    """The requirement -> check(s) / daemon test(s) table of docs/conformance.md (markdown)."""
    return _table({c.name: (c.requirements, c.default) for c in _ALL}, REQUIREMENTS)


if __name__ == "__main__":
    print(requirements_table(), end="")
