"""Judging one campaign run (aecom/campaign.py): the measured fields, the outcome and its
reasons, from the ground truth, the board's counters and the daemon's events."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from aecom.campaign_model import (
    FAULT_AT_S,
    RECONNECT_BOUND_S,
    SENSOR_DETECT_BOUND_S,
    TARGET_PHI_DEG,
    TARGET_THETA_DEG,
    WATCHDOG_S,
    WATCHDOG_TOLERANCE_S,
    RunResult,
    normal_error_deg,
    outcome_of,
)
from protocol import messages as m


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
    res.outcome = outcome_of(fail, worse)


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
    # the setpoint in flight when the fault latched may be refused (in lockstep the answer to
    # the telemetry of tick t lands at t + 4, after a fault raised at t + 1..t + 3; on a cable
    # likewise): one NACK; more is the daemon driving a board it knows is in FAULT
    if res.host.get("nacks", 0) > 1:
        fail.append(f"{res.host['nacks']} NACKs: the daemon sent commands the FAULT refused")
    if not math.isnan(res.max_tension_n):
        res.notes.append(f"max tension {res.max_tension_n:.1f} N "
                         f"(limit {res.tension_limit_n:.0f} N)")
