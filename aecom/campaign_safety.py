"""Campaign rows for the attacks of issue 10 (docs/safety.md), each end to end against the
emulated board (a process, `python -m sim_board.cli`, real time, with a truth file) and the
real daemon (in this process, or `aecom-daemon` / `aecom run` as a process), each with its
bound:

- `latch`: `{"mode":"run"}` every 150 ms against a stuck torque sensor, then an estop and a
  run: the board never leaves FAULT/ESTOP, one fault episode, true tension <= 77 N;
- `estop flood`: an estop under 1000 commands/s (valid and invalid) from one MQTT client: it
  lands (board ESTOP within 1 s, and stays), latency from the publish to the daemon's first
  telemetry with mode ESTOP reported against one loop period + 20 ms (else degraded);
- `retained live`: retained commands published while the daemon is connected: not executed;
- `foreign board`: another schema hash or protocol major at the handshake, or an unsolicited
  foreign BOARD_INFO mid-session (a relay rewrites the board's frames): `aecom-daemon` exits 2
  with one line naming both hashes, no setpoint sent;
- `board killed`: the board SIGKILLed during `aecom run` (the run fails with the reason) and
  under `aecom-daemon --board-lost-timeout-s 1` (exit 3);
- `ping flood`: PINGs at line rate injected on the line beside a running daemon: telemetry
  delivered >= 95 %, no watchdog HOLD;
- `absurd parameters`: a decimal slip in the config (`torque_ceiling_nm = 3.0`: exit 2
  before the port is opened) and the issue's absurd SET_PARAMETERS put on the line in place
  of the daemon's (NACK OUT_OF_RANGE naming the field, the defaults kept).

Outcomes: `aecom.campaign_model.OUTCOMES`; the MQTT rows are `skipped` without mosquitto.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Coroutine
from pathlib import Path
from typing import Any

from aecom.campaign_board import (
    ABSURD,
    BAUD,
    MQTT_FAULTS,
    SAFETY_FAULTS,
    TELEMETRY_DELIVERED_MIN,
    TENSION_BOUND_N,
    Board,
    Row,
    init_and_hold,
    peak_n,
    safety_row,
    started,
)
from aecom.campaign_model import FAIL, SKIPPED, NullLog
from aecom.campaign_mqtt import Mosquitto, find_mosquitto
from aecom.campaign_relay import Relay
from aecom.campaign_safety_mqtt import estop_flood_row, latch_row, retained_row
from protocol import messages as m
from protocol.base import Message
from protocol.framing import encode_frame

__all__ = ["SAFETY_FAULTS", "safety_rows"]


# ------------------------------------------------------------------------------ foreign board


def _daemon_cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "host_daemon.cli", *args]


def foreign_row(tmp: Path, level: str) -> Row:
    """`aecom-daemon` behind a relay that makes the board foreign (schema, major, or a foreign
    BOARD_INFO 1 s into the session): exit 2, one line naming both hashes, no setpoint."""
    board = Board(tmp, "--seed", "10")
    schema = 0xDEADBEEF if level != "major 7" else m.SCHEMA_HASH

    seen: list[m.BoardInfo] = []

    def up(seq: int, msg: Message) -> Message | None:
        if isinstance(msg, m.BoardInfo):
            seen.append(msg)
        if isinstance(msg, m.BoardInfo) and level != "mid-session BOARD_INFO":
            values = msg.to_dict()
            values.update(schema_hash=schema,
                          protocol_major=7 if level == "major 7" else msg.protocol_major)
            return m.BoardInfo(**values)
        return msg

    relay = Relay(board.link, rewrite_up=up).start()
    fail: list[str] = []
    setpoints_before = 0
    try:
        proc = subprocess.Popen(_daemon_cli("--port", relay.path, "--duration", "30",
                                            "--init"),
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if level == "mid-session BOARD_INFO":
            time.sleep(2.0)
            setpoints_before = relay.stats.down["TorqueSetpoint"]
            if seen:
                relay.inject_up(m.BoardInfo(**{**seen[-1].to_dict(), "schema_hash": 0xDEADBEEF}))
            else:
                fail.append("no BOARD_INFO crossed the relay")
        try:
            _, err = proc.communicate(timeout=40)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
            fail.append("aecom-daemon did not exit")
    finally:
        relay.stop()
        board.stop()
    lines = [x for x in err.splitlines() if x.startswith("aecom-daemon:")]
    if proc.returncode != 2:
        fail.append(f"exit {proc.returncode} (2 expected)")
    named = bool(lines) and ("0xDEADBEEF" in lines[0] or "protocol 7" in lines[0]) \
        and f"0x{m.SCHEMA_HASH:08X}" in lines[0]
    if len(lines) != 1 or not named:
        fail.append(f"the message does not name both versions: {lines}")
    if "Traceback" in err:
        fail.append("a traceback")
    setpoints = relay.stats.down["TorqueSetpoint"]
    if level != "mid-session BOARD_INFO" and setpoints:
        fail.append(f"{setpoints} setpoints sent to a foreign board")
    notes = [f"exit {proc.returncode}: {lines[0][:150] if lines else '-'}"]
    if level == "mid-session BOARD_INFO":
        notes.append(f"setpoints {setpoints_before} before the foreign BOARD_INFO, "
                     f"{setpoints - setpoints_before} after")
    return safety_row("foreign-board", level, lost="-", fail=fail, worse=[], notes=notes)


# ------------------------------------------------------------------------------- board killed


def _children(pid: int) -> list[int]:
    out: list[int] = []
    with contextlib.suppress(OSError):
        for task in Path(f"/proc/{pid}/task").iterdir():
            out += [int(x) for x in (task / "children").read_text().split()]
    return out


def _child_running(pid: int, module: str) -> int | None:
    for c in _children(pid):
        with contextlib.suppress(OSError):
            if module in Path(f"/proc/{c}/cmdline").read_bytes().decode().split("\0"):
                return c
    return None


def killed_in_run_row(tmp: Path) -> Row:
    """`aecom run demo`; the board SIGKILLed once the scenario runs."""
    fail: list[str] = []
    proc = subprocess.Popen([sys.executable, "-m", "aecom.cli", "run", "demo", "--out",
                             str(tmp)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    t_kill = None
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if "] start " in line:
                break
        pid = _child_running(proc.pid, "sim_board.cli")
        if pid is None:
            fail.append("no board process found")
        else:
            os.kill(pid, signal.SIGKILL)
            t_kill = time.monotonic()
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    took = time.monotonic() - t_kill if t_kill is not None else math.nan
    result: dict[str, Any] = {}
    with contextlib.suppress(OSError, ValueError):
        result = json.loads((tmp / "demo" / "result.json").read_text())
    if proc.returncode == 0:
        fail.append("exit 0")
    if "died during the run" not in err:
        fail.append("the reason is not given")
    if result.get("status") != "failed":
        fail.append(f"result status {result.get('status')}")
    return safety_row("board-killed", "during aecom run", lost="-", fail=fail, worse=[],
                notes=[f"exit {proc.returncode} {took:.1f} s after the kill; reason: "
                       f"{str(result.get('reason'))[:120]}"])


def killed_under_daemon_row(tmp: Path) -> Row:
    """`aecom-daemon --board-lost-timeout-s 1`; the board SIGKILLed 2 s in: exit 3."""
    board = Board(tmp, "--seed", "11")
    proc = subprocess.Popen(_daemon_cli("--port", str(board.link), "--board-lost-timeout-s",
                                        "1", "--duration", "60"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    # killed once the daemon's session is up (a fixed 2 s raced the start on a loaded host,
    # and a board gone before the handshake is exit 2, not a lost board)
    head = _lines_until(proc, "session_ready", 30.0)
    time.sleep(1.0)
    board.proc.kill()
    t_kill = time.monotonic()
    try:
        _, err = proc.communicate(timeout=30)
        err = head + err
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    took = time.monotonic() - t_kill
    board.stop()
    fail = [] if proc.returncode == 3 else [f"exit {proc.returncode} (3 expected)"]
    lines = [x for x in err.splitlines() if x.startswith("aecom-daemon:")]
    return safety_row("board-killed", "under aecom-daemon, --board-lost-timeout-s 1", lost="-",
                fail=fail, worse=[], notes=[f"exit {proc.returncode} {took:.1f} s after the "
                                            f"kill: {lines[0][:120] if lines else '-'}"])


def _lines_until(proc: subprocess.Popen[str], marker: str, timeout_s: float) -> str:
    """`proc`'s stderr up to the first line holding `marker` (or its end, or `timeout_s`)."""
    assert proc.stderr is not None
    seen: list[str] = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        line = proc.stderr.readline()
        seen.append(line)
        if not line or marker in line:
            break
    return "".join(seen)


# --------------------------------------------------------------------------------- ping flood


async def ping_flood_run(tmp: Path, span_s: float) -> dict[str, Any]:
    """PINGs at line rate injected toward the board for `span_s` beside a running daemon
    holding 30 deg: telemetry delivered (frames forwarded to the daemon against those the
    board's clock says were due), watchdog HOLDs, the board's PONG counters."""
    board = Board(tmp, "--seed", "12")
    relay = Relay(board.link).start()
    per_s = BAUD / 10 / len(encode_frame(m.Ping(token=0), 0))  # 8N1: 10 bits a byte
    d = await started(relay.path)
    try:
        initialized = await init_and_hold(d)
        holds0 = d.stats.watchdog_holds
        n0 = len(relay.stats.telemetry)
        relay.start_flood(per_s, lambda k: m.Ping(token=k & 0xFFFF_FFFF))
        await asyncio.sleep(span_s)
        relay.stop_flood()
        tele = relay.stats.telemetry[n0:]
        holds = d.stats.watchdog_holds - holds0
        ready = d.session.ready
    finally:
        await d.stop()
        relay.stop()
        stats = board.stop()
    period_us = 1_000_000 // m.PARAMETER_DEFAULTS["telemetry_rate_hz"]
    expected = (tele[-1][1] - tele[0][1]) // period_us + 1 if len(tele) > 1 else 1
    fw = stats.get("firmware", {})
    return {"per_s": per_s, "span_s": span_s, "injected": relay.stats.injected,
            "telemetry": len(tele), "expected": expected, "delivered": len(tele) / expected,
            "holds": holds, "ready": ready, "initialized": initialized,
            "pongs_sent": fw.get("pongs_sent"), "pongs_dropped": fw.get("pongs_dropped")}


async def ping_flood_row(tmp: Path, quick: bool) -> Row:
    r = await ping_flood_run(tmp, 2.0 if quick else 5.0)
    fail: list[str] = []
    if not r["initialized"]:
        fail.append("not initialized")
    if r["delivered"] < TELEMETRY_DELIVERED_MIN:
        fail.append(f"telemetry delivered {r['delivered']:.1%} < 95 %")
    if r["holds"] or not r["ready"]:
        fail.append(f"{r['holds']} watchdog HOLDs, session ready {r['ready']}")
    return safety_row("ping-flood", f"line rate ({r['per_s']:.0f} PINGs/s at {BAUD} baud)",
                      lost=f"telemetry {r['telemetry']}/{r['expected']} delivered "
                      f"({r['delivered']:.1%})", fail=fail, worse=[],
                      notes=[f"{r['injected']} PINGs over {r['span_s']:g} s beside the running "
                             f"daemon; board PONGs sent {r['pongs_sent']}, dropped "
                             f"{r['pongs_dropped']}; watchdog HOLDs {r['holds']}"])


# -------------------------------------------------------------------------- absurd parameters


def config_slip_row(tmp: Path) -> Row:
    """`torque_ceiling_nm = 3.0` in the daemon's config: exit 2 before the port is opened."""
    board = Board(tmp, "--seed", "13")
    relay = Relay(board.link).start()
    cfg = tmp / "slip.toml"
    cfg.write_text("[board]\ntorque_ceiling_nm = 3.0\n")
    try:
        proc = subprocess.run(_daemon_cli("--port", relay.path, "--config", str(cfg),
                                          "--duration", "5"),
                              capture_output=True, text=True, timeout=60)
        time.sleep(0.2)
    finally:
        relay.stop()
        board.stop()
    lines = [x for x in proc.stderr.splitlines() if x.startswith("aecom-daemon:")]
    fail = [] if proc.returncode == 2 else [f"exit {proc.returncode} (2 expected)"]
    if len(lines) != 1 or "torque_ceiling_nm" not in lines[0] or "Traceback" in proc.stderr:
        fail.append(f"not one line naming the key: {proc.stderr[-200:]}")
    frames = sum(relay.stats.down.values())
    if frames:
        fail.append(f"{frames} frames sent to the board")
    return safety_row("absurd-parameters", "config torque_ceiling_nm = 3.0", lost="-", fail=fail,
                worse=[], notes=[f"exit {proc.returncode}, {frames} frames to the board: "
                                 f"{lines[0][:140] if lines else '-'}"])


async def absurd_on_the_line_row(tmp: Path) -> Row:
    """The daemon's SET_PARAMETERS replaced on the line by the issue's absurd values."""
    board = Board(tmp, "--seed", "14")

    def down(seq: int, msg: Message) -> Message | None:
        if isinstance(msg, m.SetParameters):
            values = msg.to_dict()
            values.update(ABSURD)
            return m.SetParameters(**values)
        return msg

    relay = Relay(board.link, rewrite_down=down).start()
    fail: list[str] = []
    log = _Warnings()
    d = await started(relay.path, log)
    try:
        ok = await init_and_hold(d)
        await asyncio.sleep(1.0)
        params = d.session.parameters
    finally:
        await d.stop()
        relay.stop()
        board.stop()
    nacks = [n for n in relay.stats.nacks if n.command_id == m.SetParameters.MSG_ID]
    field = m.SetParameters.FIELD_NAMES.index("torque_ceiling")
    if not nacks or nacks[0].error != m.Error.OUT_OF_RANGE or nacks[0].detail != field:
        fail.append(f"not NACKed OUT_OF_RANGE naming torque_ceiling: {nacks}")
    if params is not None and params.torque_ceiling > m.PARAMETER_LIMITS["torque_ceiling"][1]:
        fail.append(f"the board reports a ceiling of {params.torque_ceiling}")
    peak = peak_n(board.truth())
    if not peak <= TENSION_BOUND_N:
        fail.append(f"true tension {peak:.1f} N > {TENSION_BOUND_N:.0f} N")
    return safety_row("absurd-parameters", "3.28 N*m ceiling, 3.0 N*m floor, 65 rad/s, 10 s "
                "watchdog on the line", lost="-", fail=fail, worse=[],
                notes=[f"NACK {m.Error(nacks[0].error).name if nacks else '-'} detail "
                       f"{nacks[0].detail if nacks else '-'} (field torque_ceiling); daemon "
                       f"warned {'parameters_refused' in log.names}; initialized {ok}; peak "
                       f"true tension {peak:.1f} N (bound {TENSION_BOUND_N:.0f} N)"])


class _Warnings(NullLog):
    def __init__(self) -> None:
        self.names: list[str] = []

    def warning(self, event: str, **kw: Any) -> None:
        self.names.append(event)


# ---------------------------------------------------------------------------------------- all


def _run_async(fn: Callable[..., Coroutine[Any, Any, Row]], tmp: Path, **kw: Any) -> Row:
    return asyncio.run(fn(tmp, **kw))


def safety_rows(quick: bool, only: list[str] | None = None,
                progress: Callable[[str], None] = print) -> list[Row]:
    """Every safety row (fewer trials and levels if `quick`; `only`: these faults)."""
    want = [f for f in SAFETY_FAULTS if not only or f in only]
    mosq = find_mosquitto()
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="aecom-safety-") as d:
        tmp = Path(d)
        broker: Mosquitto | None = None
        if mosq is not None and any(f in MQTT_FAULTS for f in want):
            (tmp / "mqtt").mkdir()
            broker = Mosquitto(tmp / "mqtt")
            broker.start()
        jobs: list[tuple[str, Callable[[Path], Row]]] = []
        for f in want:
            if f in MQTT_FAULTS and broker is None:
                rows.append({"fault": f, "level": "-", "lost": "-", "tracking_rms_deg": None,
                             "tracking_max_deg": None, "recovery_s": None,
                             "outcome": SKIPPED, "notes": "mosquitto not available"})
                continue
            if f in MQTT_FAULTS:
                assert broker is not None
                fn = {"latch": latch_row, "estop-flood": estop_flood_row,
                      "retained-live": retained_row}[f]
                jobs.append((f, functools.partial(_run_async, fn, broker=broker,
                                                  quick=quick)))
            elif f == "foreign-board":
                levels = ["schema 0xDEADBEEF"] if quick else [
                    "schema 0xDEADBEEF", "major 7", "mid-session BOARD_INFO"]
                jobs += [(f"{f} {lv}", functools.partial(foreign_row, level=lv))
                         for lv in levels]
            elif f == "board-killed":
                jobs.append((f"{f} (aecom run)", killed_in_run_row))
                if not quick:
                    jobs.append((f"{f} (aecom-daemon)", killed_under_daemon_row))
            elif f == "ping-flood":
                jobs.append((f, functools.partial(_run_async, ping_flood_row, quick=quick)))
            elif f == "absurd-parameters":
                jobs.append((f"{f} (config)", config_slip_row))
                jobs.append((f"{f} (line)", functools.partial(_run_async,
                                                              absurd_on_the_line_row)))
        try:
            for i, (name, job) in enumerate(jobs):
                progress(f"[safety {i + 1}/{len(jobs)}] {name}")
                t0 = time.monotonic()
                try:
                    row = job(tmp / f"{i:02d}")
                except Exception as e:  # a row that breaks says so
                    row = {"fault": name, "level": "-", "lost": "-", "tracking_rms_deg": None,
                           "tracking_max_deg": None, "recovery_s": None,
                           "outcome": f"{FAIL}: {type(e).__name__}: {e}", "notes": ""}
                progress(f"    {row['outcome']}  ({time.monotonic() - t0:.1f} s wall)")
                rows.append(row)
        finally:
            if broker is not None:
                broker.stop()
    return rows
