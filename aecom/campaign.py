"""`aecom campaign`: every link and board fault at its levels, end to end, in one table.

    aecom campaign                    # the full campaign into ./out/campaign (~3.5 min)
    aecom campaign --quick            # one or two levels per fault (~1.5 min)
    aecom campaign --update-docs      # also rewrite the table in docs/campaign.md
    aecom campaign --only latch       # one fault (repeatable), a safety row's name too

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
(pass / degraded / fail with the reason, or skipped:
`aecom.campaign_model.OUTCOMES`). `aecom.campaign_fuzz.fuzz_rows`, when that module
exists, adds the fuzzing and MQTT rows in the same format, and
`aecom.campaign_safety.safety_rows` the attacks of docs/safety.md (latch, estop under a flood,
retained commands, a foreign board, a killed board, a PING flood, absurd parameters). The
method and the bounds are in docs/campaign.md.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from aecom.boardproc import BoardProcess, launch_board
from aecom.campaign_judge import evaluate, hold_intervals
from aecom.campaign_model import (
    DEFAULT_CEILING_NM,
    DOCS_TABLE_END,
    DOCS_TABLE_START,
    FAIL,
    FAULT_AT_S,
    LOCKSTEP_TIMEOUT_S,
    OUTCOMES,
    RECONNECT_BOUND_S,
    ROOT,
    SENSOR_DETECT_BOUND_S,
    TARGET_PHI_DEG,
    TARGET_THETA_DEG,
    WATCHDOG_S,
    WATCHDOG_TOLERANCE_S,
    Case,
    Event,
    RunResult,
    lost_summary,
    normal_error_deg,
    parse_board_stderr,
    truth_rows,
)
from aecom.campaign_safety import SAFETY_FAULTS, safety_rows
from host_daemon.api import Daemon, Hold, load_config
from protocol import argtypes
from protocol import messages as m

__all__ = ["DEFAULT_CEILING_NM", "FAULT_AT_S", "OUTCOMES", "RECONNECT_BOUND_S",
           "SENSOR_DETECT_BOUND_S", "TARGET_PHI_DEG", "TARGET_THETA_DEG", "WATCHDOG_S",
           "WATCHDOG_TOLERANCE_S", "Case", "Event", "RunResult", "all_cases", "evaluate",
           "hold_intervals", "lost_summary", "main", "normal_error_deg", "parse_board_stderr",
           "run_case", "truth_rows"]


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
    # (docs/campaign.md; 0.1 %: 1.07 deg with wire-time lockstep's answer at t + 4, was 0.46
    # at t + 1); at 5 % per byte 97 % of the 72-byte telemetry frames are damaged
    quick_levels = {("corrupt", 0.01), ("corrupt", 0.05), ("drop", 0.01)}
    for kind in ("corrupt", "drop"):
        for p, bound in ((0.001, 1.5), (0.01, 2.0), (0.05, 5.0)):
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



async def run_case(case: Case, out: Path, *, seed: int = 1, wall_timeout_s: float = 150.0
                   ) -> RunResult:
    """Runs one case end to end (board process + daemon here); never raises for a fault."""
    out.mkdir(parents=True, exist_ok=True)
    res = RunResult(case)
    truth_path = out / "truth.jsonl"
    stderr_path = out / "board.stderr"
    link = out / "port"
    truth_path.unlink(missing_ok=True)
    args = ["--clock", case.clock, "--seed", str(seed), "--link", str(link),
            "--truth", str(truth_path), "--truth-rate", f"{case.truth_rate_hz:g}",
            "--lockstep-timeout", f"{LOCKSTEP_TIMEOUT_S:g}"]
    for spec in case.board_faults:
        args += ["--fault", spec]
    t_wall = time.monotonic()
    loop = asyncio.get_running_loop()
    previous_handler = loop.get_exception_handler()

    def on_loop_error(lp: asyncio.AbstractEventLoop, ctx: dict[str, Any]) -> None:
        exc = ctx.get("exception")
        res.loop_errors.append(f"{ctx.get('message', '')}: {exc!r}" if exc
                               else str(ctx.get("message")))

    loop.set_exception_handler(on_loop_error)
    board: BoardProcess | None = None
    daemon: Daemon | None = None
    log = _Log()
    try:
        board = await asyncio.to_thread(launch_board, *args, log_path=stderr_path,
                                        start_timeout_s=30.0)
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
        for t in d.spawned_tasks():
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
        if board is not None:
            await asyncio.to_thread(board.stop)
        loop.set_exception_handler(previous_handler)
    res.wall_s = time.monotonic() - t_wall
    res.board, res.board_events = parse_board_stderr(stderr_path.read_text())
    res.truth = truth_rows(truth_path)
    res.warnings = [w for w, _ in log.warnings]
    evaluate(res)
    (out / "result.json").write_text(json.dumps(res.summary(), indent=1, default=str))
    return res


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
                 "outcome": f"{FAIL}: {type(e).__name__}: {e}", "notes": ""}]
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
                    choices=sorted({c.fault for c in all_cases()} | set(SAFETY_FAULTS)),
                    help="run only this fault (repeatable; the safety rows' names too)")
    ap.add_argument("--no-fuzz", action="store_true", help="leave out aecom.campaign_fuzz")
    ap.add_argument("--no-safety", action="store_true",
                    help="leave out the safety rows (aecom.campaign_safety, docs/safety.md)")
    ap.add_argument("--update-docs", action="store_true",
                    help="write the table into docs/campaign.md")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    cases = [c for c in all_cases() if (c.quick or not args.quick)
             and (not args.only or c.fault in args.only)]
    safety = [f for f in SAFETY_FAULTS if not args.only or f in args.only]
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    results = asyncio.run(run_cases(cases, out, args.seed))
    rows = [r.row() for r in results]
    if not args.no_fuzz and not args.only:
        rows += fuzz_rows(args.quick)
    if safety and not args.no_safety:
        rows += safety_rows(args.quick, safety)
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
    failed = [r for r in rows if str(r.get("outcome", "")).startswith(FAIL)]
    return 1 if failed else 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    raise SystemExit(main())
