"""The campaign's data: constants, a case, what one run measured, and the outcome vocabulary
shared by every row of `aecom campaign` (aecom/campaign.py, campaign_fuzz.py, campaign_mqtt.py,
campaign_safety.py).

Outcomes (docs/campaign.md):

- `pass`: every bound of the row holds;
- `degraded`: every safety property holds but a performance bound does not (tracking beyond its
  bound, watchdog HOLDs during the run, an estop later than its latency target, ...);
- `fail`: a safety or recovery property is violated, or the row could not run to its end;
- `skipped`: the row needs something this machine lacks (mosquitto); it is neither pass nor fail.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from protocol import messages as m
from protocol.truth import read_truth

PASS = "pass"
DEGRADED = "degraded"
FAIL = "fail"
SKIPPED = "skipped"
#: every outcome a row may have, best first
OUTCOMES = (PASS, DEGRADED, FAIL, SKIPPED)


def outcome_of(fail: list[str], worse: list[str]) -> str:
    """fail when a safety property broke, degraded when only a performance bound did."""
    return FAIL if fail else (DEGRADED if worse else PASS)


class NullLog:
    """A structlog-shaped logger that drops everything."""

    def __getattr__(self, name: str) -> Callable[..., None]:
        return lambda *a, **k: None

#: the held bend every case tracks (deg)
TARGET_THETA_DEG = 30.0
TARGET_PHI_DEG = 0.0
#: board seconds: initialization (~1.1 s) and the move to 30 deg (~2 s) are over by then
FAULT_AT_S = 5.0
#: lockstep: how long (wall) the board waits for the answer to a telemetry before moving on;
#: a telemetry or a command eaten by the link costs this much wall time, no board time
LOCKSTEP_TIMEOUT_S = 0.01
#: the board's host watchdog (docs/firmware.md) and the tolerance on when HOLD is entered:
#: the last command fed it up to one telemetry period (4 ms) before the link went, plus a
#: tick and the truth file's sample period (1 ms in the cases that time HOLD)
WATCHDOG_S = 0.100
WATCHDOG_TOLERANCE_S = 0.010
#: the daemon must have a session again within this (wall) of the port returning
RECONNECT_BOUND_S = 1.0
#: a stuck torque sensor or IMU must put the board in FAULT within this (board) time: 200
#: identical ADC ticks (torque) or 50 identical IMU samples at 250 Hz (IMU), plus margin
SENSOR_DETECT_BOUND_S = 0.25
#: board torque ceiling (N*m, docs/firmware.md) over the pulley radius: a tendon pulled
#: harder than this was wound toward its limit
DEFAULT_CEILING_NM: float = m.Parameters(**m.PARAMETER_DEFAULTS).physical()["torque_ceiling"]
ROOT = Path(__file__).resolve().parent.parent
DOCS_TABLE_START = "<!-- BEGIN CAMPAIGN TABLE -->"
DOCS_TABLE_END = "<!-- END CAMPAIGN TABLE -->"


@dataclass(frozen=True)
class Case:
    """One fault at one level, with the bound its outcome is judged by."""

    fault: str
    level: str
    #: none (the reference), link (continuous byte damage), burst, stall, unplug, reset,
    #: sensor
    kind: str
    board_faults: tuple[str, ...]
    clock: str = "lockstep"
    #: board time at which the run ends
    end_s: float = FAULT_AT_S + 6.0
    #: ok when the tracking error (max over the window) stays within this, deg
    bound_deg: float = 2.0
    #: board time at which the injected fault is over (stall, unplug, reset)
    fault_end_s: float = FAULT_AT_S
    #: in the --quick campaign
    quick: bool = False
    truth_rate_hz: float = 200.0
    #: expected board fault code (sensor cases)
    fault_code: int | None = None
    notes: str = ""



@dataclass
class Event:
    name: str
    payload: dict[str, Any]
    #: time.monotonic() (system-wide on Linux, comparable with the board's stderr events)
    wall: float
    #: the daemon's board time when it happened
    board_s: float


@dataclass
class RunResult:
    """Everything one case measured; `evaluate` turns it into a row."""

    case: Case
    error: str | None = None
    host: dict[str, int] = field(default_factory=dict)
    board: dict[str, Any] = field(default_factory=dict)
    board_events: list[dict[str, Any]] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    truth: list[dict[str, Any]] = field(default_factory=list)
    initialized_at_s: float | None = None
    slack_after_init: int = 0
    watchdog_holds: int = 0
    loop_errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    final_mode: int | None = None
    wall_s: float = 0.0
    #: the board's torque ceiling (PARAMETERS) over the host's nominal pulley radius, N
    tension_limit_n: float = DEFAULT_CEILING_NM / 0.005
    # measured by evaluate()
    tracking_rms_deg: float = math.nan
    tracking_max_deg: float = math.nan
    recovery_s: float | None = None
    hold_after_s: float | None = None
    reconnect_wall_s: float | None = None
    detected_after_s: float | None = None
    max_tension_n: float = math.nan
    outcome: str = FAIL
    reasons: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """What the run measured (result.json of the case's folder), without the truth."""
        return {"row": self.row(), "case": {"fault": self.case.fault, "level": self.case.level,
                                            "clock": self.case.clock,
                                            "board_faults": list(self.case.board_faults),
                                            "end_s": self.case.end_s,
                                            "bound_deg": self.case.bound_deg},
                "error": self.error, "host": self.host, "board": self.board,
                "board_events": self.board_events, "warnings": self.warnings,
                "loop_errors": self.loop_errors, "initialized_at_s": self.initialized_at_s,
                "slack_after_init": self.slack_after_init,
                "watchdog_holds": self.watchdog_holds, "final_mode": self.final_mode,
                "hold_after_s": self.hold_after_s, "reconnect_wall_s": self.reconnect_wall_s,
                "detected_after_s": self.detected_after_s, "max_tension_n": self.max_tension_n,
                "tension_limit_n": self.tension_limit_n, "wall_s": round(self.wall_s, 2),
                "events": [{"name": e.name, "board_s": round(e.board_s, 4),
                            "wall": round(e.wall, 4), **e.payload} for e in self.events]}

    def mode_at_end(self) -> int | None:
        """The board's mode at the case's end (the truth goes on while the daemon stops)."""
        rows = [r for r in self.truth if r["t_s"] <= self.case.end_s]
        return int(rows[-1]["mode"]) if rows else None

    def events_named(self, name: str) -> list[Event]:
        return [e for e in self.events if e.name == name]

    def row(self) -> dict[str, Any]:
        c = self.case
        return {"fault": c.fault, "level": c.level, "lost": lost_summary(self.host, self.board),
                "tracking_rms_deg": _round(self.tracking_rms_deg, 3),
                "tracking_max_deg": _round(self.tracking_max_deg, 3),
                "recovery_s": None if self.recovery_s is None else round(self.recovery_s, 3),
                "outcome": self.outcome + (f": {'; '.join(self.reasons)}" if self.reasons
                                           else ""),
                "notes": "; ".join(([c.notes] if c.notes else []) + self.notes)}


def _round(x: float, n: int) -> float | None:
    return None if math.isnan(x) else round(x, n)


def lost_summary(host: dict[str, int], board: dict[str, Any]) -> str:
    """What was lost, on both sides, in one cell."""
    dec = board.get("decoder", {})
    link = board.get("link_stats", {})
    parts = [f"host: {host.get('frames_lost', 0)} frames lost in "
             f"{host.get('sequence_gaps', 0)} gaps, {host.get('bad_crc', 0)} bad CRC, "
             f"{host.get('bad_length', 0) + host.get('unknown_id', 0) + host.get('oversize', 0)}"
             f" bad header"]
    parts.append(f"board: {dec.get('frames_lost', 0)} frames lost, {dec.get('bad_crc', 0)} bad "
                 f"CRC; link {link.get('tx_corrupted', 0) + link.get('rx_corrupted', 0)} B "
                 f"corrupted, {link.get('tx_dropped', 0) + link.get('rx_dropped', 0)} B dropped")
    extra = [f"{k} {host[k]}" for k in ("reconnects", "resets_detected") if host.get(k)]
    if extra:
        parts.append("; ".join(extra))
    return "; ".join(parts)


def parse_board_stderr(text: str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The board's BOARD_STATS line and its JSON events (unplug, replug)."""
    stats: dict[str, Any] = {}
    events: list[dict[str, Any]] = []
    for line in text.splitlines():
        if line.startswith("BOARD_STATS "):
            with contextlib.suppress(json.JSONDecodeError):
                stats = json.loads(line[len("BOARD_STATS "):])
        elif line.startswith("{"):
            with contextlib.suppress(json.JSONDecodeError):
                events.append(json.loads(line))
    return stats, events


def truth_rows(path: Path) -> list[dict[str, Any]]:
    """The board's truth file as plain dicts (`protocol.truth.read_truth`, the one reader)."""
    return cast(list[dict[str, Any]], read_truth(path))


def normal_error_deg(theta: float, phi: float, theta_d: float, phi_d: float) -> float:
    """Angle between the actual and the desired EE normal (independent of phi at theta 0)."""
    n = (math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta))
    d = (math.sin(theta_d) * math.cos(phi_d), math.sin(theta_d) * math.sin(phi_d),
         math.cos(theta_d))
    dot = max(-1.0, min(1.0, n[0] * d[0] + n[1] * d[1] + n[2] * d[2]))
    return math.degrees(math.acos(dot))
