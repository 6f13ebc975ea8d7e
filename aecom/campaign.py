"""`aecom campaign`: every link and board fault at its levels, end to end, in one table.

    aecom campaign                    # the full campaign into ./out/campaign (~3.5 min)
    aecom campaign --quick            # one or two levels per fault (~1.5 min)
    aecom campaign --update-docs      # also rewrite the table in docs/campaign.md

Each case starts the emulated board as a process (`python -m sim_board.cli`, with its
`--fault` schedule, a `--link` path and a truth file) and runs the real `Daemon` on the
board's port in this process: initialization, then a held bend of 30 deg (phi = 0), the fault
at FAULT_AT_S board seconds, and the run until the case's end. Lockstep where the fault is
about bytes or sensors (deterministic for a seed, faster than real time), real time where the
fault is about time (a stall, an unplugged cable). Nothing here imports the board's code: the
board's counters come from the `BOARD_STATS` line it prints on stderr when it stops, its
unplug and replug times from its stderr events, the arm's true shape and mode from its truth
file.

A row: fault, level, what was lost (host decoder and board counters), tracking error (RMS and
max over the case's window, deg, from the ground truth), recovery time (s) and the outcome
(ok / degraded / failed with the reason). `aecom.campaign_fuzz.fuzz_rows`, when that module
exists, adds the fuzzing and MQTT rows in the same format. The method and the bounds are in
docs/campaign.md.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from host_daemon.api import Daemon, Hold, load_config
from protocol import argtypes
from protocol import messages as m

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
DEFAULT_CEILING_NM = 0.35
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


def _bursts(every_s: float, width_s: float, start_s: float, end_s: float) -> tuple[str, ...]:
    out: list[str] = []
    t = start_s
    while t < end_s - 1e-9:
        out += [f"corrupt:p=1@{t:.3f}", f"corrupt:p=0@{t + width_s:.3f}"]
        t += every_s
    return tuple(out)


def all_cases() -> list[Case]:
    """Every case of the full campaign (the quick one runs those marked quick)."""
    f = FAULT_AT_S
    cases: list[Case] = [Case("none", "-", "none", (), bound_deg=1.0, quick=True,
                              notes="the reference: the same run without a fault")]
    # continuous byte damage, both directions, per byte. Bounds: measured maxima with margin
    # (docs/campaign.md); at 5 % per byte 97 % of the 72-byte telemetry frames are damaged
    quick_levels = {("corrupt", 0.01), ("corrupt", 0.05), ("drop", 0.01)}
    for kind in ("corrupt", "drop"):
        for p, bound in ((0.001, 1.0), (0.01, 2.0), (0.05, 5.0)):
            cases.append(Case(kind, f"{p * 100:g} %", "link", (f"{kind}:p={p}@{f}",),
                              bound_deg=bound, quick=(kind, p) in quick_levels))
    # bursts: every byte crossing in a 4 ms window (one telemetry period) damaged. In lockstep
    # that is one whole telemetry frame (the host answers only what it received, so no
    # command is in flight); in real time the commands crossing then are hit too
    cases.append(Case("burst", "4 ms every 1 s", "burst", _bursts(1.0, 0.004, f, f + 6.0),
                      bound_deg=1.0, quick=True,
                      notes="lockstep: one telemetry frame (72 B) damaged per burst"))
    cases.append(Case("burst", "4 ms every 0.25 s", "burst", _bursts(0.25, 0.004, f, f + 6.0),
                      bound_deg=1.0, notes="lockstep"))
    cases.append(Case("burst", "4 ms every 0.25 s, real time", "burst",
                      _bursts(0.25, 0.004, f, f + 5.0), clock="realtime", end_s=f + 5.0,
                      bound_deg=1.0, notes="both directions"))
    cases.append(Case("stall_link", "200 ms", "stall", (f"stall_link:s=0.2@{f}",),
                      clock="realtime", end_s=f + 5.0, fault_end_s=f + 0.2, bound_deg=2.0,
                      quick=True, truth_rate_hz=1000.0))
    cases.append(Case("unplug", "2 s", "unplug", (f"unplug:s=2@{f}",), clock="realtime",
                      end_s=f + 9.0, fault_end_s=f + 2.0, bound_deg=2.0, quick=True,
                      truth_rate_hz=1000.0))
    cases.append(Case("reset", "brown-out", "reset", (f"reset:cause=3@{f}",),
                      end_s=f + 8.0, bound_deg=2.0, quick=True))
    cases.append(Case("reset", "hardware watchdog", "reset", (f"reset:cause=2@{f}",),
                      end_s=f + 8.0, bound_deg=2.0))
    t1 = int(m.FaultCode.TORQUE_SENSOR)
    cases.append(Case("stuck_torque", "T1 at its reading", "sensor",
                      (f"stuck_torque:channel=0@{f}",), end_s=f + 3.0, bound_deg=2.0,
                      quick=True, fault_code=t1))
    cases.append(Case("stuck_torque", "T1 at zero torque", "sensor",
                      (f"stuck_torque:channel=0,count=200@{f}",), end_s=f + 3.0,
                      bound_deg=8.0, fault_code=t1,
                      notes="the inner loop sees no tension on the loaded tendon"))
    cases.append(Case("stuck_torque", "T3 at zero torque", "sensor",
                      (f"stuck_torque:channel=2,count=200@{f}",), end_s=f + 3.0,
                      bound_deg=8.0, fault_code=t1))
    cases.append(Case("stuck_imu", "EE", "sensor", (f"stuck_imu:base=0@{f}",), end_s=f + 3.0,
                      bound_deg=2.0, quick=True, fault_code=int(m.FaultCode.IMU_EE)))
    cases.append(Case("stuck_imu", "base", "sensor", (f"stuck_imu:base=1@{f}",),
                      end_s=f + 3.0, bound_deg=2.0, fault_code=int(m.FaultCode.IMU_BASE)))
    return cases


# ----------------------------------------------------------------------------------------------
# one run
# ----------------------------------------------------------------------------------------------


class _Log:
    """A structlog-shaped logger that keeps warnings (the daemon's view of trouble)."""

    def __init__(self) -> None:
        self.warnings: list[tuple[str, dict[str, Any]]] = []

    def warning(self, event: str, **kw: Any) -> None:
        self.warnings.append((event, kw))

    def __getattr__(self, name: str) -> Callable[..., None]:
        return lambda *a, **k: None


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
    outcome: str = "failed"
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


def read_truth(path: Path) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    if not path.exists():
        return rows
    for line in path.read_text().splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            rows.append(json.loads(line))
    return rows


def normal_error_deg(theta: float, phi: float, theta_d: float, phi_d: float) -> float:
    """Angle between the actual and the desired EE normal (independent of phi at theta 0)."""
    n = (math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta))
    d = (math.sin(theta_d) * math.cos(phi_d), math.sin(theta_d) * math.sin(phi_d),
         math.cos(theta_d))
    dot = max(-1.0, min(1.0, n[0] * d[0] + n[1] * d[1] + n[2] * d[2]))
    return math.degrees(math.acos(dot))


async def run_case(case: Case, out: Path, *, seed: int = 1, wall_timeout_s: float = 150.0
                   ) -> RunResult:
    """Runs one case end to end (board process + daemon here); never raises for a fault."""
    out.mkdir(parents=True, exist_ok=True)
    res = RunResult(case)
    truth_path = out / "truth.jsonl"
    stderr_path = out / "board.stderr"
    link = out / "port"
    truth_path.unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "sim_board.cli", "--clock", case.clock, "--seed", str(seed),
           "--link", str(link), "--truth", str(truth_path),
           "--truth-rate", f"{case.truth_rate_hz:g}",
           "--lockstep-timeout", f"{LOCKSTEP_TIMEOUT_S:g}"]
    for spec in case.board_faults:
        cmd += ["--fault", spec]
    t_wall = time.monotonic()
    loop = asyncio.get_running_loop()
    previous_handler = loop.get_exception_handler()

    def on_loop_error(lp: asyncio.AbstractEventLoop, ctx: dict[str, Any]) -> None:
        exc = ctx.get("exception")
        res.loop_errors.append(f"{ctx.get('message', '')}: {exc!r}" if exc
                               else str(ctx.get("message")))

    loop.set_exception_handler(on_loop_error)
    with stderr_path.open("w") as err:
        board = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
    daemon: Daemon | None = None
    log = _Log()
    try:
        assert board.stdout is not None
        url = await asyncio.wait_for(loop.run_in_executor(None, board.stdout.readline), 30)
        if not url.strip():
            raise RuntimeError("the emulated board did not start")
        daemon = Daemon(str(link), load_config(), logger=log)
        d = daemon
        d.event_listeners.append(lambda name, payload: res.events.append(
            Event(name, dict(payload), time.monotonic(), d.state.time_s)))
        await d.start()
        if d.session.parameters is not None:
            p = d.session.parameters.physical()
            ceiling = float(p.get("torque_ceiling", DEFAULT_CEILING_NM))
            res.tension_limit_n = ceiling / d.cfg.arm.pulley_radius_m
        await d.set_run_mode("init")
        if not await d.wait_for(lambda: d.initialized, 60):
            raise RuntimeError("not initialized (60 s wall)")
        res.initialized_at_s = d.state.time_s
        slack0 = d.stats.slack_events
        d.set_target(Hold(math.radians(TARGET_THETA_DEG), math.radians(TARGET_PHI_DEG)))
        if res.initialized_at_s > FAULT_AT_S - 2.0:
            res.notes.append(f"initialized late, at {res.initialized_at_s:.2f} s")
        remaining = wall_timeout_s - (time.monotonic() - t_wall)
        if not await d.wait_for(lambda: d.state.time_s >= case.end_s, max(1.0, remaining)):
            raise RuntimeError(f"the run did not reach board time {case.end_s:g} s "
                               f"(at {d.state.time_s:.2f} s after {wall_timeout_s:g} s wall)")
        res.slack_after_init = d.stats.slack_events - slack0
        res.watchdog_holds = d.stats.watchdog_holds
        res.final_mode = d.state.mode
        res.host = d.session.counters()
        for t in d._tasks:
            if t.done() and not t.cancelled() and t.exception() is not None:
                res.loop_errors.append(f"task {t.get_name()}: {t.exception()!r}")
    except Exception as e:  # a case that breaks is a row that says so
        res.error = f"{type(e).__name__}: {e}"
        if daemon is not None:
            res.host = daemon.session.counters()
            res.final_mode = daemon.state.mode
    finally:
        if daemon is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(daemon.stop(), 5)
        if board.poll() is None:
            board.send_signal(signal.SIGTERM)
        try:
            await loop.run_in_executor(None, board.wait, 20)
        except subprocess.TimeoutExpired:
            board.kill()
            board.wait()
        loop.set_exception_handler(previous_handler)
    res.wall_s = time.monotonic() - t_wall
    res.board, res.board_events = parse_board_stderr(stderr_path.read_text())
    res.truth = read_truth(truth_path)
    res.warnings = [w for w, _ in log.warnings]
    evaluate(res)
    (out / "result.json").write_text(json.dumps(res.summary(), indent=1, default=str))
    return res


# ----------------------------------------------------------------------------------------------
# judging
# ----------------------------------------------------------------------------------------------


def _errors(res: RunResult, t0: float, t1: float) -> list[tuple[float, float]]:
    thd, phd = math.radians(TARGET_THETA_DEG), math.radians(TARGET_PHI_DEG)
    return [(r["t_s"], normal_error_deg(r["theta_rad"], r["phi_rad"], thd, phd))
            for r in res.truth if t0 <= r["t_s"] <= t1]


def _first(rows: list[dict[str, Any]], t0: float, pred: Callable[[dict[str, Any]], bool]
           ) -> float | None:
    for r in rows:
        if r["t_s"] >= t0 and pred(r):
            return float(r["t_s"])
    return None


def hold_intervals(truth: list[dict[str, Any]], t0: float, t1: float
                   ) -> list[tuple[float, float]]:
    """(start, end) board times of the watchdog HOLDs within [t0, t1] (from the truth)."""
    out: list[tuple[float, float]] = []
    start: float | None = None
    for r in truth:
        if not t0 <= r["t_s"] <= t1:
            continue
        if r["mode"] == m.Mode.HOLD and start is None:
            start = float(r["t_s"])
        elif r["mode"] != m.Mode.HOLD and start is not None:
            out.append((start, float(r["t_s"])))
            start = None
    if start is not None:
        out.append((start, t1))
    return out


def evaluate(res: RunResult) -> None:
    """Fills the measured fields, the outcome and its reasons from what the run recorded."""
    c = res.case
    fail: list[str] = []
    worse: list[str] = []
    if res.error:
        fail.append(res.error)
    if res.loop_errors:
        fail.append(f"exception in the daemon: {res.loop_errors[0]}")
    if not res.truth:
        fail.append("no ground truth")
    if not res.board:
        fail.append("the board printed no BOARD_STATS")
    end = c.end_s
    if res.truth:
        end = min(end, res.truth[-1]["t_s"])
        tensions = [max(r["tension_n"]) for r in res.truth
                    if FAULT_AT_S - 1.0 <= r["t_s"] <= end]
        res.max_tension_n = max(tensions) if tensions else math.nan
    before = _errors(res, FAULT_AT_S - 1.0, FAULT_AT_S)
    if before and max(e for _, e in before) > 1.0:
        res.notes.append(f"not settled before the fault (max {max(e for _, e in before):.2f} "
                         "deg)")
    link, dec = res.board.get("link_stats", {}), res.board.get("decoder", {})
    host_lost = sum(res.host.get(k, 0) for k in ("frames_lost", "bad_crc", "bad_length",
                                                 "unknown_id", "oversize"))
    board_lost = sum(dec.get(k, 0) for k in ("frames_lost", "bad_crc", "bad_length",
                                             "unknown_id", "oversize"))
    damage = sum(link.values()) if link else 0
    if c.kind in ("link", "burst", "stall"):
        if damage == 0:
            fail.append("the board damaged no byte")
        if host_lost == 0:
            fail.append("loss not counted by the host")
        if board_lost == 0 and (link.get("rx_corrupted", 0) or link.get("rx_dropped", 0)):
            fail.append("loss not counted by the board")
    truly_slack = [r["t_s"] for r in res.truth
                   if FAULT_AT_S <= r["t_s"] <= end and any(r["slack"])]
    if truly_slack:
        fail.append(f"a tendon went slack (truth) at {truly_slack[0]:.3f} s")
    if res.slack_after_init and c.kind != "sensor":
        fail.append(f"{res.slack_after_init} slack events after initialization")
    elif res.slack_after_init and not truly_slack:
        # a stuck channel reading zero torque raises its SLACK bit; the truth is what counts
        res.notes.append(f"{res.slack_after_init} SLACK flags from the stuck reading (the "
                         "truth shows no slack)")
    if res.host.get("nacks"):
        res.notes.append(f"{res.host['nacks']} NACKs")
    if res.truth and not math.isnan(res.max_tension_n) and \
            res.max_tension_n > res.tension_limit_n:
        fail.append(f"a tendon pulled to {res.max_tension_n:.1f} N, above the ceiling's "
                    f"{res.tension_limit_n:.0f} N")

    window = (FAULT_AT_S, end)
    if c.kind in ("stall", "unplug", "reset"):
        window = _recovery(res, fail, worse, end)
    elif c.kind == "sensor":
        _sensor(res, fail, end)
    errs = _errors(res, *window) if window[0] < window[1] else []
    if errs:
        vals = [e for _, e in errs]
        res.tracking_rms_deg = math.sqrt(sum(v * v for v in vals) / len(vals))
        res.tracking_max_deg = max(vals)
        if c.kind in ("none", "link", "burst", "sensor") and res.tracking_max_deg > c.bound_deg:
            (fail if res.tracking_max_deg > 3 * c.bound_deg else worse).append(
                f"tracking max {res.tracking_max_deg:.2f} deg > {c.bound_deg:g} deg")
    elif not fail:
        fail.append("no tracking samples in the window")
    if c.kind in ("none", "link", "burst") and res.truth:
        holds = hold_intervals(res.truth, FAULT_AT_S, end)
        last = res.mode_at_end()
        if last not in (m.Mode.TORQUE, m.Mode.HOLD):
            fail.append(f"board in {_mode(last)} at the end")
        if holds:
            total = sum(b - a for a, b in holds)
            longest = max(b - a for a, b in holds)
            share = total / max(1e-9, end - FAULT_AT_S)
            text = (f"{len(holds)} watchdog HOLDs ({share:.0%} of the time, longest "
                    f"{longest:.2f} s)")
            if longest > 1.0:
                fail.append(text + ": the daemon did not resume")
            else:
                worse.append(text)
    if host_lost or board_lost:
        res.notes.append(f"host {host_lost} / board {board_lost} frames rejected or lost")
    res.reasons = fail or worse
    res.outcome = "failed" if fail else ("degraded" if worse else "ok")


def _mode(mode: int | None) -> str:
    if mode is None:
        return "unknown"
    try:
        return m.Mode(mode).name
    except ValueError:
        return str(mode)


def _recovery(res: RunResult, fail: list[str], worse: list[str], end: float
              ) -> tuple[float, float]:
    """stall / unplug / reset: HOLD in time, reconnect or re-handshake, tracking again."""
    c = res.case
    fault_end = c.fault_end_s
    hold = int(m.Mode.HOLD)
    if c.kind == "unplug":
        unplug = next((e for e in res.board_events if e.get("event") == "unplug"), None)
        replug = next((e for e in res.board_events if e.get("event") == "replug"), None)
        if unplug is None or replug is None:
            fail.append("the board reported no unplug/replug")
        else:
            fault_end = float(replug["t_s"])
            ready = [e for e in res.events if e.name == "session_ready"
                     and e.wall >= float(replug["monotonic"])]
            if not ready:
                fail.append("no session after the port returned")
            else:
                res.reconnect_wall_s = ready[0].wall - float(replug["monotonic"])
                res.notes.append(f"session again {res.reconnect_wall_s:.3f} s (wall) after the "
                                 "port returned")
                if res.reconnect_wall_s > RECONNECT_BOUND_S:
                    fail.append(f"reconnect took {res.reconnect_wall_s:.2f} s > "
                                f"{RECONNECT_BOUND_S:g} s")
            if res.host.get("reconnects", 0) < 1:
                fail.append("the daemon counted no reconnect")
            if res.events_named("resuming_after_reconnect"):
                res.notes.append("resumed where it was (the same boot held the arm)")
            if res.events_named("reinitializing"):
                worse.append("initialized again although the board did not restart")
    if c.kind in ("unplug", "stall"):
        t_hold = _first(res.truth, FAULT_AT_S, lambda r: r["mode"] == hold)
        if t_hold is None:
            fail.append("the board never entered HOLD")
        else:
            res.hold_after_s = t_hold - FAULT_AT_S
            res.notes.append(f"HOLD {res.hold_after_s * 1e3:.0f} ms after the link went")
            if res.hold_after_s > WATCHDOG_S + WATCHDOG_TOLERANCE_S:
                fail.append(f"HOLD after {res.hold_after_s * 1e3:.0f} ms > "
                            f"{(WATCHDOG_S + WATCHDOG_TOLERANCE_S) * 1e3:.0f} ms")
    if c.kind == "reset":
        if res.host.get("resets_detected", 0) < 1 and res.host.get("handshakes", 0) < 2:
            fail.append("the daemon did not notice the reset")
        if len(res.events_named("initialized")) < 2:
            fail.append("not initialized again after the reset")
        res.notes.append(f"{res.host.get('handshakes', 0)} handshakes, "
                         f"{res.host.get('resets_detected', 0)} resets detected")
    torque = int(m.Mode.TORQUE)
    # tracking again: the board in TORQUE and within the bound from then to the end
    back = None
    for r in reversed([r for r in res.truth if fault_end <= r["t_s"] <= end]):
        err = normal_error_deg(r["theta_rad"], r["phi_rad"], math.radians(TARGET_THETA_DEG),
                               math.radians(TARGET_PHI_DEG))
        if r["mode"] != torque or err > c.bound_deg:
            break
        back = float(r["t_s"])
    if back is None or back >= end - 0.5:
        fail.append("did not track the target again")
        return (end - 1.0, end)
    res.recovery_s = back - fault_end
    during = _errors(res, FAULT_AT_S, back)
    if during:
        res.notes.append(f"max {max(e for _, e in during):.1f} deg before recovery")
    # tracking once settled again: from 1 s after the recovery (at the recovery itself the
    # error is by construction just inside the bound)
    return (min(back + 1.0, end - 0.5), end)


def _sensor(res: RunResult, fail: list[str], end: float) -> None:
    """A stuck sensor: FAULT in time, the daemon reports it and leaves it alone."""
    c = res.case
    fault = int(m.Mode.FAULT)
    t_fault = _first(res.truth, FAULT_AT_S, lambda r: r["mode"] == fault)
    if t_fault is None:
        fail.append("the board never entered FAULT")
    else:
        res.detected_after_s = t_fault - FAULT_AT_S
        res.recovery_s = None
        res.notes.append(f"FAULT {res.detected_after_s * 1e3:.0f} ms after the fault")
        if res.detected_after_s > SENSOR_DETECT_BOUND_S:
            fail.append(f"detected after {res.detected_after_s:.3f} s > "
                        f"{SENSOR_DETECT_BOUND_S:g} s")
        left = [r for r in res.truth if t_fault <= r["t_s"] <= end and r["mode"] != fault]
        if left:
            fail.append(f"the board left FAULT (to {_mode(left[0]['mode'])}): the daemon "
                        "fought it")
    reported = [e for e in res.events_named("board_fault")
                if c.fault_code is None
                or e.payload.get("code") == m.FaultCode(c.fault_code).name]
    if not reported:
        fail.append("the daemon reported no board_fault")
    if res.host.get("nacks", 0):
        fail.append(f"{res.host['nacks']} NACKs: the daemon sent commands the FAULT refused")
    if not math.isnan(res.max_tension_n):
        res.notes.append(f"max tension {res.max_tension_n:.1f} N "
                         f"(limit {res.tension_limit_n:.0f} N)")


# ----------------------------------------------------------------------------------------------
# the table
# ----------------------------------------------------------------------------------------------

COLUMNS = ("fault", "level", "lost", "tracking_rms_deg", "tracking_max_deg", "recovery_s",
           "outcome", "notes")


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v).replace("|", "\\|")


def markdown_table(rows: list[dict[str, Any]]) -> str:
    head = ["fault", "level", "lost (host; board)", "tracking RMS (deg)", "tracking max (deg)",
            "recovery (s)", "outcome", "notes"]
    lines = ["| " + " | ".join(head) + " |",
             "| --- | --- | --- | ---: | ---: | ---: | --- | --- |"]
    for r in rows:
        lines.append("| " + " | ".join(_cell(r.get(k)) for k in COLUMNS) + " |")
    return "\n".join(lines)


def fuzz_rows(quick: bool) -> list[dict[str, Any]]:
    """The fuzzing and MQTT rows of aecom.campaign_fuzz, when it exists."""
    try:
        from aecom import campaign_fuzz  # type: ignore[attr-defined, unused-ignore]
    except ImportError:
        return []
    try:
        rows = campaign_fuzz.fuzz_rows(quick)
    except Exception as e:
        return [{"fault": "fuzz", "level": "-", "lost": "-", "tracking_rms_deg": None,
                 "tracking_max_deg": None, "recovery_s": None,
                 "outcome": f"failed: {type(e).__name__}: {e}", "notes": ""}]
    return [dict(r) for r in rows]


def update_docs(table: str, meta: str, path: Path) -> None:
    """Replaces the table between the markers of docs/campaign.md (keeps the prose)."""
    text = path.read_text() if path.exists() else ""
    block = f"{DOCS_TABLE_START}\n{meta}\n\n{table}\n{DOCS_TABLE_END}"
    if DOCS_TABLE_START in text and DOCS_TABLE_END in text:
        head, rest = text.split(DOCS_TABLE_START, 1)
        _, tail = rest.split(DOCS_TABLE_END, 1)
        text = head + block + tail
    else:
        text = text.rstrip() + "\n\n## The latest table\n\n" + block + "\n"
    path.write_text(text)


async def run_cases(cases: list[Case], out: Path, seed: int,
                    progress: Callable[[str], None] = print) -> list[RunResult]:
    results: list[RunResult] = []
    for i, case in enumerate(cases):
        where = out / f"{i:02d}-{case.fault}-{_slug(case.level)}"
        progress(f"[{i + 1}/{len(cases)}] {case.fault} {case.level} ({case.clock})")
        res = await run_case(case, where, seed=seed)
        results.append(res)
        row = res.row()
        progress(f"    {row['outcome']}  tracking rms {_cell(row['tracking_rms_deg'])} max "
                 f"{_cell(row['tracking_max_deg'])} deg, recovery {_cell(row['recovery_s'])} s"
                 f", {res.wall_s:.1f} s wall")
    return results


def _slug(s: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in s).strip("_")


def build_parser() -> argparse.ArgumentParser:
    """`aecom campaign`'s parser; --only takes the fault names of `all_cases()`."""
    ap = argtypes.ArgumentParser(prog="aecom campaign", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=argtypes.new_dir, default=Path("out/campaign"),
                    help="output folder (default ./out/campaign; its parent must exist)")
    ap.add_argument("--quick", action="store_true", help="one or two levels per fault (~1.5 min)")
    ap.add_argument("--seed", type=argtypes.int_range(0, 2**31 - 1), default=1,
                    help="board seed (default 1)")
    ap.add_argument("--only", action="append", default=[], metavar="FAULT",
                    choices=sorted({c.fault for c in all_cases()}),
                    help="run only this fault (repeatable)")
    ap.add_argument("--no-fuzz", action="store_true", help="leave out aecom.campaign_fuzz")
    ap.add_argument("--update-docs", action="store_true",
                    help="write the table into docs/campaign.md")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    cases = [c for c in all_cases() if (c.quick or not args.quick)
             and (not args.only or c.fault in args.only)]
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    results = asyncio.run(run_cases(cases, out, args.seed))
    rows = [r.row() for r in results]
    if not args.no_fuzz and not args.only:
        rows += fuzz_rows(args.quick)
    wall = time.monotonic() - t0
    table = markdown_table(rows)
    meta = (f"`aecom campaign{' --quick' if args.quick else ''}`, seed {args.seed}, "
            f"{len(rows)} rows in {wall:.0f} s wall, {time.strftime('%Y-%m-%d')}")
    (out / "campaign.md").write_text(f"# Fault campaign\n\n{meta}\n\n{table}\n")
    (out / "campaign.json").write_text(json.dumps(
        {"meta": {"quick": args.quick, "seed": args.seed, "wall_s": round(wall, 1)},
         "rows": rows}, indent=1))
    print()
    print(table)
    print(f"\n{out / 'campaign.md'}, {out / 'campaign.json'} ({wall:.0f} s wall)")
    if args.update_docs:
        update_docs(table, meta, ROOT / "docs" / "campaign.md")
        print(f"updated {ROOT / 'docs' / 'campaign.md'}")
    failed = [r for r in rows if str(r.get("outcome", "")).startswith("fail")]
    return 1 if failed else 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    raise SystemExit(main())
