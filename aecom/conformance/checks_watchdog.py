"""The host watchdog check."""

from __future__ import annotations

import math
import time

from aecom.conformance.context import (
    Context,
    mode_of,
    ms,
    status_of,
    telemetry_of,
)
from aecom.conformance.link import Rx, describe
from aecom.conformance.report import CheckResult, Recorder
from aecom.conformance.spec import (
    DOCUMENTED_DEFAULTS,
    U32,
    WATCHDOG_EARLY_TICKS,
    WATCHDOG_TICKS_TOLERANCE,
    WATCHDOG_WALL_TOLERANCE_S,
    Mode,
    defaults_with,
    mode_name,
)
from protocol import messages as m


def check_watchdog(ctx: Context) -> CheckResult:
    tol_ticks = WATCHDOG_TICKS_TOLERANCE
    early_ticks = WATCHDOG_EARLY_TICKS
    r = Recorder("watchdog", f"fed: no HOLD; quiet in TORQUE: FAULT_EVENT WATCHDOG and HOLD "
                 f"after timeout - {early_ticks} .. timeout + {tol_ticks} ticks of board time, in "
                 "integer us (host wall "
                 f"time within +{WATCHDOG_WALL_TOLERANCE_S * 1e3:.0f} ms x scale); stays "
                 "in HOLD; SET_MODE resumes")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    link = ctx.link
    tick_us = 1_000_000 // ctx.tick_rate_hz
    summary: list[str] = []
    # BRD-WDG-5: in IDLE nothing is fed and nothing fires
    mark = len(link.frames)
    link.run_for(2.5 * DOCUMENTED_DEFAULTS.watchdog_timeout_ms / 1000)
    fired = [x for x in link.since(mark) if isinstance(x.msg, m.FaultEvent)]
    r.item("IDLE, nothing sent for 2.5 timeouts", not fired,
           ", ".join(describe(x) for x in fired) or "no FAULT_EVENT", "no FAULT_EVENT, IDLE")
    for timeout_ms, pings in ((DOCUMENTED_DEFAULTS.watchdog_timeout_ms, False), (50, True)):
        label = f"{timeout_ms} ms"
        if timeout_ms != DOCUMENTED_DEFAULTS.watchdog_timeout_ms:
            reply = ctx.set_parameters(defaults_with(watchdog_timeout_ms=timeout_ms))
            if not reply.ack:
                r.item(f"{label}: SET_PARAMETERS", False, reply.text(), "ACK")
                continue
        timeout_s = timeout_ms / 1000
        reply = ctx.set_mode(int(Mode.TORQUE))
        if not reply.ack:
            r.item(f"{label}: SET_MODE TORQUE", False, reply.text(), "ACK")
            continue
        # fed at timeout / 3 for three timeouts: no HOLD
        mark = len(link.frames)
        end = time.monotonic() + 3 * timeout_s
        while time.monotonic() < end:
            last = link.last_telemetry.seq if link.last_telemetry else 0
            link.send(m.Heartbeat(telemetry_seq=last))
            link.run_for(timeout_s / 3)
        last = link.last_telemetry.seq if link.last_telemetry else 0
        fed_seq = link.send(m.Heartbeat(telemetry_seq=last))
        fed_t = time.monotonic()
        fed = link.since(mark)
        early = [x for x in fed if isinstance(x.msg, m.FaultEvent)]
        modes = {t.mode for _, t in telemetry_of(fed)}
        r.item(f"{label}: fed by HEARTBEAT every timeout / 3", not early and
               modes == {int(Mode.TORQUE)},
               f"{len(early)} FAULT_EVENT, modes {sorted(mode_name(x) for x in modes)}",
               "no FAULT_EVENT, TORQUE throughout")
        if early:
            ctx.set_mode(int(Mode.IDLE))
            continue
        # quiet (or only PINGs, which do not feed the watchdog)
        mark = len(link.frames)
        deadline = fed_t + ctx.t(5 * timeout_s + 0.5)
        event: Rx | None = None
        next_ping = time.monotonic()
        pongs = 0
        while event is None and time.monotonic() < deadline:
            if pings and time.monotonic() >= next_ping:
                link.send(m.Ping(token=timeout_ms))
                next_ping += 0.01
            link.poll(0.005 if pings else deadline - time.monotonic())
            for x in link.since(mark):
                if isinstance(x.msg, m.FaultEvent) and x.msg.fault_code == m.FaultCode.WATCHDOG:
                    event = x
                    break
        quiet = "only PINGs every 10 ms" if pings else "nothing sent"
        if event is None:
            r.item(f"{label}: {quiet}", False,
                   f"no FAULT_EVENT WATCHDOG within {ms(deadline - fed_t)}",
                   f"FAULT_EVENT WATCHDOG after {timeout_ms} ms")
            ctx.set_mode(int(Mode.IDLE))
            continue
        assert isinstance(event.msg, m.FaultEvent)
        pongs = sum(isinstance(x.msg, m.Pong) for x in link.since(mark))
        # the board time of the last feed: a telemetry naming the heartbeat, minus its age
        feed = next((t for _, t in telemetry_of(link.since(mark))
                     if t.last_command_seq == fed_seq and t.last_command_age_us < 65535), None)
        wall = event.t - fed_t
        ev = event.msg
        ok_event = ev.mode_before == int(Mode.TORQUE) and ev.mode_after == int(Mode.HOLD)
        # HOLD with WATCHDOG_EXPIRED, kept for two timeouts (observed first: its telemetry
        # also tells whether the board missed ticks meanwhile)
        link.run_for(2 * timeout_s)
        after = [t for _, t in telemetry_of(link.since(event.index + 1))]
        missed = (after[0].missed_ticks - feed.missed_ticks) & 0xFFFF \
            if after and feed is not None else 0
        # integer microseconds of board time, the tick's tolerance on both sides: the board
        # checks once a tick (it may fire up to a tick after the deadline, and the feed may
        # land just after a tick: 2 ticks late) and may stamp the feed at the tick that
        # handled it (1 tick early); a board firing exactly at the timeout passes
        timeout_us = timeout_ms * 1000
        lo_us = timeout_us - early_ticks * tick_us
        hi_us = timeout_us + (tol_ticks + missed) * tick_us
        if feed is not None:
            fed_board = (feed.board_time_us - feed.last_command_age_us) & U32
            board_us = (ev.board_time_us - fed_board) & U32
            board = board_us / 1e6
            ok_board = lo_us <= board_us <= hi_us
            board_text = f"board {board_us} us"
        else:
            board, ok_board, board_text = math.nan, False, "board time unknown (no telemetry " \
                "named the last HEARTBEAT)"
        ok_wall = lo_us / 1e6 - 0.002 <= wall <= timeout_s + ctx.t(WATCHDOG_WALL_TOLERANCE_S)
        if feed is not None:  # BRD-WDG-4 / BRD-FLT-3: detail = the elapsed microseconds
            r.item(f"{label}: FAULT_EVENT detail", abs(ev.detail - board_us) <= tick_us,
                   f"detail {ev.detail}", f"the elapsed board time, {board_us} us (+-1 tick)")
        # within the window only because the board says it missed ticks: overloaded, not
        # judged (a late watchdog would hide in the widening)
        widened = ok_board and feed is not None and board_us > timeout_us + tol_ticks * tick_us
        verdict: bool | None = None if widened and ok_event and ok_wall else (
            ok_event and ok_board and ok_wall)
        r.item(f"{label}: {quiet}", verdict,
               f"FAULT_EVENT WATCHDOG {mode_name(ev.mode_before)} -> {mode_name(ev.mode_after)}"
               f" after {board_text}, host {ms(wall)}" + (f", {pongs} PONG" if pings else "")
               + (f", {missed} missed ticks" if missed else "")
               + ("; board overloaded (in the window only by its missed ticks): not judged"
                  if widened else ""),
               f"TORQUE -> HOLD after {lo_us} .. {hi_us} us of board time (-{early_ticks} tick, "
               + (f"+{tol_ticks} ticks + {missed} missed)" if missed else
                  f"+{tol_ticks} ticks)")
               + f", {lo_us / 1e3 - 2:g} .. "
               f"{timeout_ms + ctx.t(WATCHDOG_WALL_TOLERANCE_S) * 1e3:.0f} ms host")
        if pings:
            r.item(f"{label}: PONG while the watchdog ran", pongs > 0, f"{pongs} PONG",
                   "PINGs answered (and not feeding)")
        modes = {t.mode for t in after}
        expired = all(t.status_flags & m.StatusFlag.WATCHDOG_EXPIRED for t in after)
        r.item(f"{label}: after the event", bool(after) and modes == {int(Mode.HOLD)} and
               expired, f"modes {sorted(mode_name(x) for x in modes)}, WATCHDOG_EXPIRED "
               + ("set" if expired else "not always set") + f" over {len(after)} frames",
               "HOLD with WATCHDOG_EXPIRED in every frame (never leaves by itself)")
        # resume
        reply = ctx.set_mode(int(Mode.TORQUE))
        tel = ctx.telemetry_after(reply)
        ok = reply.ack and tel is not None and mode_of(tel) == int(Mode.TORQUE) and not (
            status_of(tel) & m.StatusFlag.WATCHDOG_EXPIRED)
        r.item(f"{label}: resume by SET_MODE TORQUE", ok, reply.text() + (
            "" if tel is None else f", telemetry {mode_name(mode_of(tel))}, WATCHDOG_EXPIRED "
            + ("set" if status_of(tel) & m.StatusFlag.WATCHDOG_EXPIRED else "clear")),
            "ACK, TORQUE, WATCHDOG_EXPIRED clear")
        if ok and pings:
            # BRD-NACK-3: refused commands do not feed it (VELOCITY_COMMAND in TORQUE)
            mark = len(link.frames)
            end = time.monotonic() + 3 * timeout_s
            nacked = 0
            while time.monotonic() < end and not any(
                    isinstance(x.msg, m.FaultEvent) for x in link.since(mark)):
                last = link.last_telemetry.seq if link.last_telemetry else 0
                link.send(m.VelocityCommand(telemetry_seq=last, motor_velocity=[0] * 4))
                link.run_for(timeout_s / 5)
            link.run_for(0.01)
            nacked = sum(isinstance(x.msg, m.Nack) for x in link.since(mark))
            fired = [x for x in link.since(mark) if isinstance(x.msg, m.FaultEvent)
                     and x.msg.fault_code == m.FaultCode.WATCHDOG]
            r.item(f"{label}: only refused commands (VELOCITY_COMMAND in TORQUE)",
                   bool(fired) and nacked > 0,
                   f"{nacked} NACK, " + ("FAULT_EVENT WATCHDOG" if fired else
                                         f"no FAULT_EVENT in {3 * timeout_ms} ms"),
                   "NACKed, and the watchdog fires all the same (BRD-NACK-3)")
        ctx.set_mode(int(Mode.IDLE))
        r.data[f"{timeout_ms}_ms"] = {"board_s": board, "wall_s": wall, "pongs": pongs}
        summary.append(f"{timeout_ms} ms: board {ms(board)}, host {ms(wall)}")
    ctx.set_mode(int(Mode.IDLE))
    if ctx.parameters != DOCUMENTED_DEFAULTS:
        ctx.set_parameters(DOCUMENTED_DEFAULTS)
    return r.result("; ".join(summary) or "no measurement")

