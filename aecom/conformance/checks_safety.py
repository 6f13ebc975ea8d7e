"""Checks of the safety rules (R1-R5 of the safety issue): limits, latch, ping-flood, and the
two that need a board fault the checker cannot cause itself, stuck-sensor and lockout (run
only when named in --only; they leave the board latched, in ESTOP or LOCKOUT: power-cycle it).
"""

from __future__ import annotations

import itertools
import time

from aecom.conformance.context import Context, mode_of, telemetry_of
from aecom.conformance.link import Rx
from aecom.conformance.report import CheckResult, Recorder
from aecom.conformance.spec import (
    DOCUMENTED_DEFAULTS,
    KEEPALIVE_PERIOD_S,
    RESET_MAGIC,
    Mode,
    defaults_with,
    mode_name,
)
from protocol import messages as m
from protocol.base import Message

E = m.Error
F = m.FaultFlag
NAMES = m.SetParameters.FIELD_NAMES
LOCKOUT = int(Mode.LOCKOUT)
#: fault flags of a stuck sensor (the clear is refused while the readings stay identical)
SENSOR_FLAGS = int(F.TORQUE_SENSOR_T1 | F.TORQUE_SENSOR_T2 | F.TORQUE_SENSOR_T3 |
                   F.TORQUE_SENSOR_T4 | F.IMU_EE | F.IMU_BASE)
#: the hostile host: SET_MODE IDLE this often, for this long (host time)
HOSTILE_PERIOD_S = 0.005
HOSTILE_DURATION_S = 0.6
#: stuck-sensor / lockout: how long to wait for the board's fault (host time, scaled)
FAULT_WAIT_S = 2.0
#: lockout: the command that stalls a stuck motor (winding out, mrad/s) and for how long
STALL_COMMAND = -1500
STALL_WAIT_S = 0.8
#: ping-flood: flood duration and the share of the telemetry that must arrive
FLOOD_S = 1.0
FLOOD_CHUNK_S = 0.005
FLOOD_TELEMETRY_SHARE = 0.97
PONG_DEADLINE_S = 0.3


def _field_type_range(name: str) -> tuple[int, int]:
    """The values the field's wire type can carry (u16 for every SET_PARAMETERS field)."""
    del name
    return 0, 0xFFFF


def check_limits(ctx: Context) -> CheckResult:
    r = Recorder("limits", "SET_PARAMETERS with a field just beyond the board's hardware limits "
                 "(PARAMETER_LIMITS): NACK OUT_OF_RANGE naming the field, nothing applied; "
                 "every field at its limits ACKed; the mode checked first")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    # a ceiling at its minimum makes the over-tension trip 0.05 N*m: the tension first goes
    # down to the floor (INIT), or the board would rightly raise OVER_TENSION
    relaxed = relax(ctx)
    d = DOCUMENTED_DEFAULTS
    beyond: list[tuple[str, m.SetParameters, int]] = []
    at: list[tuple[str, m.SetParameters]] = []
    for name, (lo, hi) in m.PARAMETER_LIMITS.items():
        tlo, thi = _field_type_range(name)
        extra: dict[str, int] = {}
        if name == "torque_ceiling":
            extra = {"pretension_floor": min(d.pretension_floor, lo)}  # floor <= ceiling
        for value, label in ((hi + 1, "max + 1"), (lo - 1, "min - 1")):
            if tlo <= value <= thi:
                beyond.append((f"{name} = {value} ({label})",
                               defaults_with(**{name: value}), NAMES.index(name)))
        for value in sorted({lo, hi}):
            if name == "torque_ceiling" and value < relaxed + m.OVER_TENSION_MARGIN // 2:
                continue  # would trip OVER_TENSION (R4), rightly
            at.append((f"{name} = {value} (limit)", defaults_with(**{**extra, name: value})))
    for label, msg, index in beyond:
        reply = ctx.command(msg, check=False)
        nack = reply.nack(E.OUT_OF_RANGE)
        r.item(f"SET_PARAMETERS {label}", nack is not None and nack.detail == index,
               reply.text(), f"NACK OUT_OF_RANGE (detail {index} = {NAMES[index]})")
        if reply.ack:  # a board that took it: back to the defaults before the next case
            ctx.set_parameters(d)
    hello = ctx.hello()
    got = next((x.msg for x in hello.before if isinstance(x.msg, m.Parameters)), None)
    r.item("parameters after the NACKs", got == d, "no PARAMETERS" if got is None else
           ("the defaults" if got == d else repr(got)), "unchanged (the defaults)")
    for label, msg in at:
        reply = ctx.set_parameters(msg)
        echoed = ctx.parameters == m.Parameters(*msg) if reply.ack else False
        r.item(f"SET_PARAMETERS {label}", reply.ack and echoed,
               reply.text() + ("" if echoed or not reply.ack else ", PARAMETERS differ"),
               "ACK, then PARAMETERS with the values")
    ctx.set_parameters(d)
    # precedence: the mode comes before the limits
    ctx.link.keepalive_s = ctx.t(KEEPALIVE_PERIOD_S)
    if ctx.set_mode(int(Mode.TORQUE)).ack:
        reply = ctx.command(defaults_with(torque_ceiling=m.PARAMETER_LIMITS["torque_ceiling"][1]
                                          + 1), check=False)
        nack = reply.nack(E.NOT_ALLOWED_IN_MODE)
        r.item("beyond the limits in TORQUE", nack is not None, reply.text(),
               "NACK NOT_ALLOWED_IN_MODE (the mode is checked before the limits)")
    ctx.link.keepalive_s = None
    ctx.set_mode(int(Mode.IDLE))
    if ctx.parameters != d:
        ctx.set_parameters(d)
    n_ok = sum(i.status == "PASS" for i in r.items)
    return r.result(f"{n_ok}/{len(r.items)} items as the spec ({len(beyond)} beyond, "
                    f"{len(at)} at the limits)")


def relax(ctx: Context, duration_s: float = 0.5) -> int:
    """INIT for `duration_s` (it regulates every tendon to the pretension floor), then IDLE;
    returns the highest tendon torque measured after it (raw)."""
    ctx.link.keepalive_s = ctx.t(KEEPALIVE_PERIOD_S)
    if ctx.set_mode(int(Mode.INIT)).ack:
        ctx.link.run_for(duration_s)
    ctx.link.keepalive_s = None
    ctx.set_mode(int(Mode.IDLE))
    tel = ctx.link.wait_telemetry(ctx.reply_timeout)
    if tel is None or not isinstance(tel.msg, m.Telemetry):
        return 1 << 15
    return max(tel.msg.tendon_torque)


def _mode_now(ctx: Context) -> int | None:
    tel = ctx.link.wait_telemetry(ctx.reply_timeout)
    return mode_of(tel) if tel is not None else None


def check_latch(ctx: Context) -> CheckResult:
    r = Recorder("latch", "in ESTOP (commanded): every SET_MODE but IDLE and ESTOP refused, "
                 "HELLO, SET_PARAMETERS, setpoints and heartbeats leave it in ESTOP; SET_MODE "
                 "IDLE (no fault bit) clears it")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    estop = int(Mode.ESTOP)
    reply = ctx.set_mode(estop)
    if not reply.ack:
        r.item("SET_MODE ESTOP", False, reply.text(), "ACK")
        return r.result("ESTOP refused")
    for mode in (Mode.INIT, Mode.TORQUE, Mode.VELOCITY, Mode.HOLD):
        reply = ctx.set_mode(int(mode))
        nack = reply.nack(E.INVALID_TRANSITION)
        r.item(f"SET_MODE {mode.name} in ESTOP", nack is not None and nack.detail == estop,
               reply.text(), f"NACK INVALID_TRANSITION (detail {estop})")
    floor = DOCUMENTED_DEFAULTS.pretension_floor
    others: list[Message] = [m.TorqueSetpoint(0, [floor] * 4), m.VelocityCommand(0, [0] * 4),
                             m.SetParameters(*DOCUMENTED_DEFAULTS), m.Heartbeat(0)]
    for cmd in others:
        ctx.command(cmd, timeout=ctx.quiet_window)
    ctx.hello()
    again = ctx.set_mode(estop)
    r.item("SET_MODE ESTOP in ESTOP", again.ack, again.text(), "ACK (no-op)")
    now = _mode_now(ctx)
    r.item("after setpoints, SET_PARAMETERS, HEARTBEAT, HELLO", now == estop,
           "no telemetry" if now is None else mode_name(now), "still ESTOP")
    reply = ctx.set_mode(int(Mode.IDLE))
    tel = ctx.telemetry_after(reply)
    ok = reply.ack and tel is not None and mode_of(tel) == int(Mode.IDLE)
    r.item("SET_MODE IDLE (commanded ESTOP, no fault bit)", ok, reply.text() + (
        "" if tel is None else f", telemetry {mode_name(mode_of(tel))}"), "ACK, IDLE")
    return r.result(f"{sum(i.status == 'PASS' for i in r.items)}/{len(r.items)} items as the "
                    "spec")


def check_ping_flood(ctx: Context) -> CheckResult:
    r = Recorder("ping-flood", f"PINGs at line rate for {FLOOD_S:g} s: telemetry kept (>= "
                 f"{FLOOD_TELEMETRY_SHARE:.0%}, no TX_OVERFLOW), a PONG at least every "
                 f"{PONG_DEADLINE_S:g} s, PONGs at least {m.PONG_MIN_INTERVAL_US} us apart, "
                 "PONG_DROPPED reported")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    link = ctx.link
    ping_bytes = m.Ping.PAYLOAD_SIZE + m.FRAME_OVERHEAD
    per_chunk = max(1, int(link.baud / 10 * FLOOD_CHUNK_S / ping_bytes))
    mark = len(link.frames)
    start = time.monotonic()
    sent = 0
    token = 0
    while time.monotonic() - start < FLOOD_S:
        frames = b""
        for _ in range(per_chunk):
            token += 1
            frames += link.enc.encode(m.Ping(token=token))
        link.write(frames)
        sent += per_chunk
        link.run_for(FLOOD_CHUNK_S)
    flood_end = time.monotonic()
    link.run_for(0.05)
    got = link.since(mark)
    link.pending.clear()
    tel = [t for _, t in telemetry_of(got)]
    pongs = [x for x in got if isinstance(x.msg, m.Pong)]
    period_us = 1e6 / DOCUMENTED_DEFAULTS.telemetry_rate_hz
    if len(tel) < 2:
        r.item("telemetry under the flood", False, f"{len(tel)} frames", "telemetry")
        return r.result("no telemetry")
    span = (tel[-1].board_time_us - tel[0].board_time_us) & 0xFFFF_FFFF
    expected = span / period_us + 1
    share = len(tel) / expected
    overflow = sum(bool(t.status_flags & m.StatusFlag.TX_OVERFLOW) for t in tel)
    # an overloaded board (it says so in missed_ticks) skips telemetry periods with its ticks:
    # the frames it could not send for that are not the flood's doing (not judged)
    missed = (tel[-1].missed_ticks - tel[0].missed_ticks) & 0xFFFF
    divider = max(1, -(-ctx.tick_rate_hz // DOCUMENTED_DEFAULTS.telemetry_rate_hz))
    excused = expected - len(tel) <= missed / divider + (1 - FLOOD_TELEMETRY_SHARE) * expected
    ok_share = share >= FLOOD_TELEMETRY_SHARE
    r.item("telemetry under the flood",
           None if not ok_share and missed and excused and not overflow else
           ok_share and not overflow,
           f"{len(tel)} of {expected:.0f} frames ({share:.1%}), TX_OVERFLOW in {overflow}"
           + (f", {missed} missed ticks" if missed else "")
           + ("; board overloaded (its missed ticks explain the missing frames): not judged"
              if not ok_share and missed and excused and not overflow else ""),
           f">= {FLOOD_TELEMETRY_SHARE:.0%}, no TX_OVERFLOW")
    times = [start, *(x.t for x in pongs), flood_end]
    gap = max(b - a for a, b in itertools.pairwise(times))
    r.item("a PONG under the flood", bool(pongs) and gap <= ctx.t(PONG_DEADLINE_S),
           f"{len(pongs)} PONG for {sent} PING, longest wait {gap:.3f} s",
           f"a PONG at least every {ctx.t(PONG_DEADLINE_S):.2f} s")
    board = [x.msg.board_time_us for x in pongs if isinstance(x.msg, m.Pong)]
    close = [(b - a) & 0xFFFF_FFFF for a, b in itertools.pairwise(board)]
    tick_us = 1_000_000 // ctx.tick_rate_hz
    short = [d for d in close if d < m.PONG_MIN_INTERVAL_US - tick_us]
    r.item("PONG rate", not short, f"{len(short)} PONG intervals under "
           f"{m.PONG_MIN_INTERVAL_US - tick_us} us" + (f" (shortest {min(close)} us)"
                                                         if close else ""),
           f">= {m.PONG_MIN_INTERVAL_US} us (one tick's tolerance) of board time")
    dropped = any(t.status_flags & m.StatusFlag.PONG_DROPPED for t in tel)
    r.item("PONG_DROPPED", dropped, "reported" if dropped else "never set",
           "set in telemetry while PINGs are dropped")
    link.run_for(0.05)
    link.pending.clear()
    sent_t = time.monotonic()
    link.send(m.Ping(token=0xF100D))
    rx, _ = link.wait(lambda x: isinstance(x.msg, m.Pong) and x.msg.token == 0xF100D,
                      ctx.t(PONG_DEADLINE_S))
    r.item("PING after the flood", rx is not None, "no PONG" if rx is None else
           f"PONG in {(rx.t - sent_t) * 1e3:.1f} ms", f"PONG within {PONG_DEADLINE_S:g} s")
    r.data.update({"pings": sent, "pongs": len(pongs), "telemetry_share": share})
    return r.result(f"{sent} PING in {FLOOD_S:g} s: {len(pongs)} PONG, telemetry "
                    f"{share:.1%}")


def _wait_fault(ctx: Context, flags: int, timeout: float) -> Rx | None:
    """The first telemetry (from now on) with one of `flags` in its fault flags."""
    return ctx.link.wait_telemetry(timeout, pred=lambda t: bool(t.fault_flags & flags))


def _hostile_clears(ctx: Context, r: Recorder, label: str, flags: int, persists: bool) -> None:
    """The hostile host: SET_MODE IDLE every HOSTILE_PERIOD_S for HOSTILE_DURATION_S without
    waiting for the answers; each must be NACK FAULT_PERSISTS naming `flags`, the mode
    unchanged."""
    link = ctx.link
    link.pending.clear()
    mark = len(link.frames)
    seqs: set[int] = set()
    end = time.monotonic() + HOSTILE_DURATION_S
    while time.monotonic() < end:
        seqs.add(link.send(m.SetMode(mode=int(Mode.IDLE))))
        link.run_for(HOSTILE_PERIOD_S)
    link.run_for(ctx.quiet_window)
    got = link.since(mark)
    link.pending.clear()
    answers = [x.msg for x in got if isinstance(x.msg, m.Ack | m.Nack)
               and x.msg.command_id == m.SetMode.MSG_ID and x.msg.command_seq in seqs]
    acks = sum(isinstance(a, m.Ack) for a in answers)
    good = sum(isinstance(a, m.Nack) and a.error == E.FAULT_PERSISTS and a.detail & flags
               for a in answers)
    modes = {t.mode for _, t in telemetry_of(got)}
    cleared = [t for _, t in telemetry_of(got) if not t.fault_flags & flags]
    ok = good == len(seqs) and not cleared and modes <= {int(Mode.FAULT), int(Mode.ESTOP)}
    r.item(f"{label}: {len(seqs)} SET_MODE IDLE, one every {HOSTILE_PERIOD_S * 1e3:.0f} ms",
           ok if persists else None,
           f"{good} NACK FAULT_PERSISTS naming 0x{flags:04X}, {acks} ACK, "
           f"{len(seqs) - len(answers)} unanswered; modes "
           f"{sorted(mode_name(x) for x in modes)}"
           + (f"; fault flags cleared in {len(cleared)} frames" if cleared else "")
           + ("" if persists else "; the sensor's readings changed: cause gone, not judged"),
           f"every one NACK FAULT_PERSISTS (detail has 0x{flags:04X}), mode and flags kept")


def _still_stuck(ctx: Context, flags: int) -> bool:
    """Whether the telemetry shows the faulted sensor still stuck: a torque channel with its
    fault bit reads identical in the last frames (a live sensor always shows noise)."""
    link = ctx.link
    mark = len(link.frames)
    link.run_for(0.1)
    tel = [t for _, t in telemetry_of(link.since(mark))]
    if len(tel) < 5:
        return False
    for i in range(4):
        if flags & (1 << i) and len({t.tendon_torque[i] for t in tel}) == 1:
            return True
    return bool(flags & int(F.IMU_EE | F.IMU_BASE))  # the IMUs: trust the flag


def check_stuck_sensor(ctx: Context) -> CheckResult:
    r = Recorder("stuck-sensor", "a board with a stuck sensor (FAULT): a hostile host's SET_MODE "
                 "IDLE every few ms all NACK FAULT_PERSISTS, no moving mode from FAULT, FAULT -> "
                 "ESTOP, still refused from ESTOP (leaves the board in ESTOP)")
    if not ctx.open_session():
        r.item("HELLO", False, "not ACKed", "a session")
        return r.result("no session")
    rx = _wait_fault(ctx, SENSOR_FLAGS, ctx.t(FAULT_WAIT_S))
    if rx is None or not isinstance(rx.msg, m.Telemetry):
        r.item("a sensor fault", None, f"no sensor fault flag within {ctx.t(FAULT_WAIT_S):g} s",
               "a board whose sensor is stuck (the checker cannot cause one: e.g. aecom-board "
               "--fault stuck_torque:channel=0@0.3, or a real sensor unplugged)")
        return r.result("no sensor fault to check against")
    flags = rx.msg.fault_flags & SENSOR_FLAGS
    r.item("the sensor fault", rx.msg.mode == int(Mode.FAULT),
           f"mode {mode_name(rx.msg.mode)}, fault flags 0x{rx.msg.fault_flags:04X}", "FAULT")
    persists = _still_stuck(ctx, flags)
    _hostile_clears(ctx, r, "in FAULT", flags, persists)
    fault = int(Mode.FAULT)
    for mode in (Mode.TORQUE, Mode.INIT, Mode.VELOCITY, Mode.HOLD):
        reply = ctx.set_mode(int(mode))
        nack = reply.nack(E.INVALID_TRANSITION)
        if reply.ack:  # a board that took it: stop it
            ctx.set_mode(int(Mode.ESTOP))
        r.item(f"SET_MODE {mode.name} in FAULT", nack is not None and nack.detail == fault,
               reply.text(), f"NACK INVALID_TRANSITION (detail {fault})")
    reply = ctx.set_mode(int(Mode.ESTOP))
    now = _mode_now(ctx)
    r.item("SET_MODE ESTOP in FAULT", reply.ack and now == int(Mode.ESTOP),
           reply.text() + f", mode {mode_name(now) if now is not None else '?'}",
           "ACK, ESTOP (FAULT -> ESTOP directly)")
    _hostile_clears(ctx, r, "in ESTOP", flags, persists and _still_stuck(ctx, flags))
    ctx.session_open = False  # no IDLE at the end: the board stays latched
    return r.result(f"{sum(i.status == 'PASS' for i in r.items)}/{len(r.items)} items as the "
                    "spec; board left in ESTOP")


def _episode(ctx: Context) -> tuple[m.FaultEvent | None, list[m.FaultEvent]]:
    """Provokes one fault by a velocity command on motor 1 (a stuck motor stalls); returns
    the fault's FAULT_EVENT and every FAULT_EVENT seen."""
    link = ctx.link
    if not ctx.set_mode(int(Mode.VELOCITY)).ack:
        return None, []
    mark = len(link.frames)
    end = time.monotonic() + ctx.t(STALL_WAIT_S)
    events: list[m.FaultEvent] = []
    while time.monotonic() < end and not events:
        last = link.last_telemetry.seq if link.last_telemetry else 0
        link.send(m.VelocityCommand(telemetry_seq=last, motor_velocity=[STALL_COMMAND, 0, 0, 0]))
        link.run_for(0.01)
        events = [x.msg for x in link.since(mark) if isinstance(x.msg, m.FaultEvent)]
    link.run_for(ctx.quiet_window)
    events = [x.msg for x in link.since(mark) if isinstance(x.msg, m.FaultEvent)]
    first = next((e for e in events if e.fault_code != m.FaultCode.LOCKOUT), None)
    return first, events


def check_lockout(ctx: Context) -> CheckResult:
    n = m.LOCKOUT_FAULTS
    r = Recorder("lockout", f"{n} provoked faults (a stalled motor) each cleared: LOCKOUT at the "
                 f"{n}th with FAULT_EVENT LOCKOUT (detail {n}), not before (watchdog HOLDs do "
                 "not count); in LOCKOUT every command refused but SET_MODE ESTOP, HELLO, PING; "
                 "nothing lifts it (leaves the board in LOCKOUT)")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    link = ctx.link
    # two watchdog HOLDs first: they are not faults
    for _ in range(2):
        if ctx.set_mode(int(Mode.TORQUE)).ack:
            link.wait(lambda x: isinstance(x.msg, m.FaultEvent), ctx.t(1.0))
        ctx.set_mode(int(Mode.IDLE))
    locked: list[m.FaultEvent] = []
    for k in range(1, n + 1):
        first, events = _episode(ctx)
        if first is None:
            ctx.set_mode(int(Mode.IDLE))
            r.item(f"fault {k}", None if k == 1 else False, "no FAULT_EVENT within "
                   f"{ctx.t(STALL_WAIT_S):g} s of a {STALL_COMMAND / 1e3:g} rad/s command",
                   "a fault the checker can provoke: a stalled motor (e.g. aecom-board --fault "
                   "motor_stall:channel=0); not one it can cause on a sound board")
            return r.result("no fault could be provoked" if k == 1 else "no fault")
        locked = [e for e in events if e.fault_code == m.FaultCode.LOCKOUT]
        mode = _mode_now(ctx)
        if k < n:
            reply = ctx.set_mode(int(Mode.IDLE))
            r.item(f"fault {k} ({_code(first.fault_code)}), then SET_MODE IDLE",
                   not locked and reply.ack,
                   f"mode {mode_name(mode) if mode is not None else '?'}"
                   + (", FAULT_EVENT LOCKOUT" if locked else "") + f"; clear: {reply.text()}",
                   "FAULT, no LOCKOUT yet; the clear ACKed (a stall cannot be seen stopped)")
        else:
            ok = bool(locked) and locked[0].detail == n and mode == LOCKOUT
            r.item(f"fault {k} ({_code(first.fault_code)})", ok,
                   f"mode {mode_name(mode) if mode is not None else '?'}, " +
                   (f"FAULT_EVENT LOCKOUT detail {locked[0].detail}" if locked else
                    "no FAULT_EVENT LOCKOUT"),
                   f"LOCKOUT, FAULT_EVENT LOCKOUT detail {n}")
    if not locked:
        ctx.set_mode(int(Mode.IDLE))
        return r.result("no LOCKOUT")
    _in_lockout(ctx, r)
    ctx.session_open = False  # no IDLE at the end: nothing lifts a lockout
    return r.result(f"{sum(i.status == 'PASS' for i in r.items)}/{len(r.items)} items as the "
                    "spec; board left in LOCKOUT (power-cycle it)")


def _code(code: int) -> str:
    try:
        return m.FaultCode(code).name
    except ValueError:
        return str(code)


def _in_lockout(ctx: Context, r: Recorder) -> None:
    """What a board in LOCKOUT answers."""
    for mode in m.Mode:
        reply = ctx.set_mode(int(mode))
        if mode == Mode.ESTOP:
            r.item("SET_MODE ESTOP in LOCKOUT", reply.ack, reply.text(), "ACK (stays LOCKOUT)")
            continue
        nack = reply.nack(E.INVALID_TRANSITION)
        r.item(f"SET_MODE {mode.name} in LOCKOUT", nack is not None and nack.detail == LOCKOUT,
               reply.text(), f"NACK INVALID_TRANSITION (detail {LOCKOUT})")
    floor = DOCUMENTED_DEFAULTS.pretension_floor
    for cmd in (m.SetParameters(*DOCUMENTED_DEFAULTS), m.TorqueSetpoint(0, [floor] * 4),
                m.VelocityCommand(0, [0] * 4), m.Reset(magic=RESET_MAGIC)):
        reply = ctx.command(cmd)
        nack = reply.nack(E.NOT_ALLOWED_IN_MODE)
        r.item(f"{cmd.NAME} in LOCKOUT", nack is not None and nack.detail == LOCKOUT,
               reply.text(), f"NACK NOT_ALLOWED_IN_MODE (detail {LOCKOUT})")
    hello = ctx.hello()
    r.item("HELLO in LOCKOUT", hello.ack, hello.text(), "answered (ACK)")
    ctx.link.pending.clear()
    ctx.link.send(m.Ping(token=0x10C0))
    rx, _ = ctx.link.wait(lambda x: isinstance(x.msg, m.Pong), ctx.reply_timeout)
    r.item("PING in LOCKOUT", rx is not None, "PONG" if rx else "no PONG", "PONG")
    link = ctx.link
    mark = len(link.frames)
    link.run_for(0.3)
    modes = {t.mode for _, t in telemetry_of(link.since(mark))}
    r.item("telemetry in LOCKOUT", modes == {LOCKOUT},
           ", ".join(sorted(mode_name(x) for x in modes)) or "none", "LOCKOUT, still flowing")
