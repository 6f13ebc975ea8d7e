"""`aecom-conformance`: checks an AeCoM tendon board against the protocol spec over a serial port.

    aecom-conformance --port /dev/ttyACM0                 # a real board
    aecom-conformance --port /dev/pts/3 --json report.json
    aecom-conformance --port socket://127.0.0.1:5760 --only watchdog,reset --timeout-scale 3

It speaks `protocol/PROTOCOL.md` through `protocol.framing` and `protocol.messages` only, over
any port `serial.serial_for_url` opens, so a real STM32 board and the emulated one are checked
the same way (this package never imports the firmware or the simulator). Every check is a
function taking the run's `Context` and returning a `CheckResult`; each one brings the board
to a known state itself (session open, IDLE, documented default parameters) and leaves it
there, so any subset runs alone (`--only`). What each check measures, its tolerance, why, and
the requirement IDs it verifies: `docs/conformance.md`.

Modules: `link` (the serial link), `context` (session helpers), `report` (PASS/FAIL/SKIP),
`spec` (what is expected), `checks_*` (one per group), `registry` (order and requirement
IDs), `cli`.

Exit status: 0 when every check passed, 1 when one failed (or the link was lost), 2 on a
usage or port error (including a port on which no valid frame arrives), 3 when none failed
but one was skipped (0 with --allow-skip).
"""

from __future__ import annotations

from aecom.conformance.cli import build_parser, main, preflight, run_check
from aecom.conformance.context import Context, Reply
from aecom.conformance.link import Link, LinkError, PortError, Rx
from aecom.conformance.registry import ALL_CHECKS, CHECKS, REQUIREMENTS, requirements_table
from aecom.conformance.report import CheckResult, Item, Recorder
from aecom.conformance.spec import DOCUMENTED_DEFAULTS, TRANSITIONS

__all__ = [
    "ALL_CHECKS",
    "CHECKS",
    "DOCUMENTED_DEFAULTS",
    "REQUIREMENTS",
    "TRANSITIONS",
    "CheckResult",
    "Context",
    "Item",
    "Link",
    "LinkError",
    "PortError",
    "Recorder",
    "Reply",
    "Rx",
    "build_parser",
    "main",
    "preflight",
    "requirements_table",
    "run_check",
]
