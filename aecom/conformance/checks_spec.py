"""Checks of the spec's finer rules: the NACK precedence and details (nacks), the boot after a
RESET (boot), the sequence number of a frame dropped on a full TX queue (tx-overflow), and the
setpoint on entering TORQUE and VELOCITY (bumpless)."""

from __future__ import annotations

import itertools
import time

from aecom.conformance.context import Context, mode_of, telemetry_of
from aecom.conformance.link import describe
from aecom.conformance.report import CheckResult, Recorder
from aecom.conformance.spec import (
    BOOT_MAX_S,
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
#: bumpless: how far the torques may move after entering TORQUE without a setpoint (0.03 N*m)
BUMPLESS_TOLERANCE = 300
#: bumpless: how far a motor may turn after entering VELOCITY without a command, mrad
STILL_TOLERANCE_MRAD = 15
#: bumpless: INIT must bring the tension to the floor within this (0.03 N*m)
INIT_TOLERANCE = 300
BUMPLESS_LOAD = 2000            # 0.2 N*m: the tension raised first, so the floor is a change
HELLO_BURST = 60                # HELLOs written at once to overflow the board's TX queue


def check_nacks(ctx: Context) -> CheckResult:
    r = Recorder("nacks", "each refusal by the first failing check of BRD-NACK-1 (direction, "
                 "wire range, session, mode, own checks) with the detail of BRD-NACK-2")
    names = m.SetParameters.FIELD_NAMES
    d = DOCUMENTED_DEFAULTS

    def expect(label: str, msg: Message, error: int, detail: int) -> None:
        reply = ctx.command(msg, check=False)
        nack = reply.nack()
        ok = nack is not None and nack.error == error and nack.detail == detail
        r.item(label, ok, reply.text(), f"NACK {E(error).name} (detail {detail})")

    closed, how = ctx.close_session()
    if not closed:
        r.item("close the session", None, how, "no session")
    else:
        expect("no session: PONG (board-to-host id)", m.Pong(token=1, board_time_us=0),
               E.WRONG_DIRECTION, 0)
        expect("no session: SET_MODE 9 (wire range before session)", m.SetMode(mode=9),
               E.OUT_OF_RANGE, 0)
        expect("no session: SET_PARAMETERS slew_limit = 0", defaults_with(slew_limit=0),
               E.OUT_OF_RANGE, names.index("slew_limit"))
        expect("no session: TORQUE_SETPOINT", m.TorqueSetpoint(0, [d.pretension_floor] * 4),
               E.NO_SESSION, 0)
        expect("no session: RESET with a bad magic (session before the magic)",
               m.Reset(magic=0xDEADBEEF), E.NO_SESSION, 0)
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    idle, torque = int(Mode.IDLE), int(Mode.TORQUE)
    expect("IDLE: SET_PARAMETERS telemetry_rate_hz = 0 and slew_limit = 0 (first bad field)",
           defaults_with(telemetry_rate_hz=0, slew_limit=0), E.OUT_OF_RANGE,
           names.index("slew_limit"))
    expect("IDLE: SET_PARAMETERS ceiling beyond its limit and floor above it (limits first)",
           defaults_with(torque_ceiling=m.PARAMETER_LIMITS["torque_ceiling"][1] + 500,
                         pretension_floor=m.PARAMETER_LIMITS["torque_ceiling"][1] + 1000),
           E.OUT_OF_RANGE, names.index("torque_ceiling"))
    expect("IDLE: SET_PARAMETERS pretension_floor 0.09 > torque_ceiling 0.05 N*m",
           defaults_with(pretension_floor=900, torque_ceiling=500), E.OUT_OF_RANGE,
           names.index("pretension_floor"))
    expect("IDLE: SET_MODE LOCKOUT", m.SetMode(mode=int(Mode.LOCKOUT)), E.INVALID_TRANSITION,
           idle)
    expect("IDLE: TORQUE_SETPOINT", m.TorqueSetpoint(0, [d.pretension_floor] * 4),
           E.NOT_ALLOWED_IN_MODE, idle)
    expect("IDLE: RESET with a bad magic", m.Reset(magic=0xDEADBEEF), E.BAD_MAGIC, 0)
    ctx.link.keepalive_s = ctx.t(KEEPALIVE_PERIOD_S)
    reply = ctx.set_mode(torque)
    if not reply.ack:
        r.item("SET_MODE TORQUE", False, reply.text(), "ACK")
    else:
        expect("TORQUE: SET_PARAMETERS floor > ceiling (mode before own checks)",
               defaults_with(pretension_floor=900, torque_ceiling=500), E.NOT_ALLOWED_IN_MODE,
               torque)
        expect("TORQUE: SET_PARAMETERS velocity_limit beyond its limit (mode before limits)",
               defaults_with(velocity_limit=m.PARAMETER_LIMITS["velocity_limit"][1] + 1),
               E.NOT_ALLOWED_IN_MODE, torque)
        expect("TORQUE: VELOCITY_COMMAND", m.VelocityCommand(0, [0] * 4),
               E.NOT_ALLOWED_IN_MODE, torque)
        expect("TORQUE: SET_MODE 200 (wire range before the table)", m.SetMode(mode=200),
               E.OUT_OF_RANGE, 0)
    ctx.link.keepalive_s = None
    ctx.set_mode(idle)
    return r.result(f"{sum(i.status == 'PASS' for i in r.items)}/{len(r.items)} refusals as "
                    "the spec")


def check_boot(ctx: Context) -> CheckResult:
    r = Recorder("boot", "RESET with a PING behind it in one write: ACK, then nothing (the "
                 f"PING lost) until BOARD_INFO with seq 0 within {BOOT_MAX_S * 1e3:.0f} ms, no "
                 "TELEMETRY before it, then IDLE")
    err = ctx.baseline(params=False)
    if err:
        r.item("baseline", False, err, "session, IDLE")
        return r.result(err)
    link = ctx.link
    link.pending.clear()
    mark = len(link.frames)
    reset_seq = link.next_seq()
    data = link.enc.encode(m.Reset(magic=RESET_MAGIC)) + link.enc.encode(m.Ping(token=0xB007))
    sent = time.monotonic()
    link.write(data)
    ctx.session_open = False

    def is_ack(x: object) -> bool:
        msg = getattr(x, "msg", None)
        return isinstance(msg, m.Ack) and msg.command_id == m.Reset.MSG_ID and \
            msg.command_seq == reset_seq

    ack, _ = link.wait(lambda x: is_ack(x), ctx.reply_timeout)
    if ack is None:
        r.item("RESET", False, "no ACK", "ACK")
        ctx.open_session()
        return r.result("no reset")
    info, _ = link.wait(lambda x: isinstance(x.msg, m.BoardInfo), ctx.t(2.0) + BOOT_MAX_S)
    link.run_for(ctx.quiet_window)
    if info is None:
        r.item("boot", False, "no BOARD_INFO within 2 s", "BOARD_INFO")
        ctx.open_session()
        return r.result("no boot")
    assert isinstance(info.msg, m.BoardInfo)
    between = link.frames[ack.index + 1:info.index]
    r.item("after the ACK, before BOARD_INFO", not between,
           ", ".join(f"{describe(x)} (seq {x.seq})" for x in between) or "nothing",
           "nothing (the board sends nothing after the ACK of RESET until its boot)")
    first = link.frames[ack.index + 1] if len(link.frames) > ack.index + 1 else None
    r.item("first frame of the boot", first is not None and first.seq == 0 and
           isinstance(first.msg, m.BoardInfo),
           "none" if first is None else f"{describe(first)} seq {first.seq}",
           "BOARD_INFO with seq 0")
    r.item("reset cause", info.msg.reset_cause == m.ResetCause.COMMAND,
           str(info.msg.reset_cause), "COMMAND (1)")
    took = info.t - sent
    r.item("boot time", took <= BOOT_MAX_S + ctx.reply_timeout,
           f"BOARD_INFO {took * 1e3:.0f} ms after the RESET was written",
           f"<= {BOOT_MAX_S * 1e3:.0f} ms (+ {ctx.reply_timeout * 1e3:.0f} ms host latency)")
    pong = [x for x in link.since(mark) if isinstance(x.msg, m.Pong) and x.msg.token == 0xB007]
    r.item("the PING behind the RESET", not pong, "answered" if pong else "not answered",
           "lost with the reboot (BRD-RST-2)")
    tel = link.wait_telemetry(ctx.reply_timeout, after=info.index + 1)
    r.item("after the boot", tel is not None and mode_of(tel) == int(Mode.IDLE),
           "no telemetry" if tel is None else mode_name(mode_of(tel)), "IDLE")
    ctx.parameters = None
    ctx.open_session()
    return r.result(f"boot in {took * 1e3:.0f} ms")


def check_tx_overflow(ctx: Context) -> CheckResult:
    r = Recorder("tx-overflow", f"{HELLO_BURST} HELLOs in one write (3 answers each): the frames "
                 "the board could not queue leave gaps in its sequence at least as many as the "
                 "answers missing, and TX_OVERFLOW is set")
    err = ctx.baseline(params=False)
    if err:
        r.item("baseline", False, err, "session, IDLE")
        return r.result(err)
    link = ctx.link
    link.pending.clear()
    mark = len(link.frames)
    rejected0 = link.dec.stats.rejected
    seqs = set()
    data = b""
    for _ in range(HELLO_BURST):
        seqs.add(link.next_seq())
        data += link.enc.encode(m.Hello(protocol_major=m.PROTOCOL_VERSION_MAJOR,
                                        protocol_minor=m.PROTOCOL_VERSION_MINOR,
                                        schema_hash=m.SCHEMA_HASH))
    link.write(data)
    link.run_for(max(0.3, ctx.t(0.3)))
    link.pending.clear()
    frames = link.since(mark)
    answers = sum(1 for x in frames if isinstance(x.msg, m.BoardInfo | m.Parameters) or (
        isinstance(x.msg, m.Ack | m.Nack) and x.msg.command_id == m.Hello.MSG_ID
        and x.msg.command_seq in seqs))
    missing = 3 * HELLO_BURST - answers
    gaps = sum(((b.seq - a.seq) & 0xFF) - 1 for a, b in itertools.pairwise(frames))
    overflow = any(t.status_flags & m.StatusFlag.TX_OVERFLOW for _, t in telemetry_of(frames))
    clean = link.dec.stats.rejected == rejected0
    r.data.update({"answers": answers, "missing": missing, "gaps": gaps, "tx_overflow": overflow})
    if missing <= 0:
        r.item("overflow provoked", None, f"all {answers} answers arrived",
               "a transmit queue smaller than the burst's answers (the reference board: 1 KiB)")
        return r.result("no overflow provoked")
    if not clean:
        r.item("clean link", None, "the decoder rejected bytes meanwhile", "a clean link")
        return r.result("link not clean")
    r.item("TX_OVERFLOW", overflow, "set" if overflow else "never set",
           "set in a telemetry frame after the drops")
    r.item("dropped frames consume sequence numbers", gaps >= missing,
           f"{missing} answers missing, {gaps} sequence numbers skipped",
           f">= {missing} skipped (BRD-SEQ-2)")
    tel = link.wait_telemetry(ctx.reply_timeout)
    r.item("after the burst", tel is not None and mode_of(tel) == int(Mode.IDLE) and bool(
        tel.msg.status_flags & m.StatusFlag.SESSION_OPEN) if tel is not None and isinstance(
            tel.msg, m.Telemetry) else False, "no telemetry" if tel is None else
        mode_name(mode_of(tel)), "IDLE, session open")
    ctx.open_session()
    return r.result(f"{missing} answers dropped, {gaps} numbers skipped")


def check_bumpless(ctx: Context) -> CheckResult:
    r = Recorder("bumpless", "INIT settles at the floor; entering TORQUE without a setpoint holds "
                 "the measured torques (not an earlier setpoint); entering VELOCITY without a "
                 "command keeps the motors still")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    link = ctx.link
    link.keepalive_s = ctx.t(KEEPALIVE_PERIOD_S)
    floor = DOCUMENTED_DEFAULTS.pretension_floor
    idle, torque = int(Mode.IDLE), int(Mode.TORQUE)
    summary = "no measurement"
    try:
        if not ctx.set_mode(torque).ack:
            r.item("SET_MODE TORQUE", False, "refused", "ACK")
            return r.result(summary)
        end = time.monotonic() + 0.4
        while time.monotonic() < end:
            last = link.last_telemetry.seq if link.last_telemetry else 0
            link.send(m.TorqueSetpoint(telemetry_seq=last, tendon_torque=[BUMPLESS_LOAD] * 4))
            link.run_for(0.01)
        ctx.set_mode(idle)
        reply = ctx.set_mode(int(Mode.INIT))
        if not reply.ack or reply.rx is None:
            r.item("SET_MODE INIT", False, reply.text(), "ACK")
            return r.result(summary)
        link.run_for(0.6)
        tel = [t for _, t in telemetry_of(link.frames[reply.rx.index + 1:])]
        late = tel[-25:]
        means = [sum(t.tendon_torque[i] for t in late) / max(1, len(late)) for i in range(4)]
        ok_init = bool(late) and all(abs(x - floor) <= INIT_TOLERANCE for x in means)
        r.item("INIT regulates to the floor", ok_init,
               "torques " + ", ".join(f"{x * 1e-4:.3f}" for x in means) + " N*m",
               f"{floor * 1e-4:.3f} +- {INIT_TOLERANCE * 1e-4:.2f} N*m")
        reply = ctx.set_mode(torque)
        if not reply.ack or reply.rx is None:
            r.item("SET_MODE TORQUE from INIT", False, reply.text(), "ACK")
            return r.result(summary)
        link.run_for(0.35)
        tel = [t for _, t in telemetry_of(link.frames[reply.rx.index + 1:])]
        if len(tel) < 5:
            r.item("TORQUE telemetry", False, f"{len(tel)} frames", "0.35 s of telemetry")
            return r.result(summary)
        entry = tel[0].tendon_torque
        drift = max(abs(t.tendon_torque[i] - entry[i]) for t in tel for i in range(4))
        r.item("entering TORQUE without a setpoint", drift <= BUMPLESS_TOLERANCE,
               f"torques moved by up to {drift * 1e-4:.3f} N*m from "
               + ", ".join(f"{x * 1e-4:.3f}" for x in entry) + " N*m",
               f"held within {BUMPLESS_TOLERANCE * 1e-4:.2f} N*m (the earlier setpoint was "
               f"{BUMPLESS_LOAD * 1e-4:.2f} N*m)")
        summary = f"TORQUE entry drift {drift * 1e-4:.3f} N*m"
        ctx.set_mode(idle)
        # VELOCITY: a command in one stint does not carry into the next
        start = link.wait_telemetry(ctx.reply_timeout)
        if ctx.set_mode(int(Mode.VELOCITY)).ack:
            end = time.monotonic() + 0.15
            while time.monotonic() < end:
                last = link.last_telemetry.seq if link.last_telemetry else 0
                link.send(m.VelocityCommand(telemetry_seq=last, motor_velocity=[-1000] * 4))
                link.run_for(0.01)
            ctx.set_mode(idle)
            link.run_for(0.05)
            reply = ctx.set_mode(int(Mode.VELOCITY))
            if reply.ack and reply.rx is not None:
                link.run_for(0.3)
                tel = [t for _, t in telemetry_of(link.frames[reply.rx.index + 1:])]
                moved = max((abs(t.motor_position[i] - tel[0].motor_position[i])
                             for t in tel for i in range(4)), default=1 << 16)
                r.item("entering VELOCITY without a command", bool(tel) and
                       moved <= STILL_TOLERANCE_MRAD, f"motors moved {moved} mrad in 0.3 s",
                       f"still (<= {STILL_TOLERANCE_MRAD} mrad)")
            else:
                r.item("SET_MODE VELOCITY again", False, reply.text(), "ACK")
            ctx.set_mode(idle)
            now = link.wait_telemetry(ctx.reply_timeout)
            if start is not None and now is not None and isinstance(start.msg, m.Telemetry) \
                    and isinstance(now.msg, m.Telemetry):
                out = max(s - p for s, p in zip(start.msg.motor_position,
                                                now.msg.motor_position, strict=True))
                if out > 20 and ctx.set_mode(int(Mode.VELOCITY)).ack:  # wind back in
                    end = time.monotonic() + out / 1000 + 0.05
                    while time.monotonic() < end:
                        last = link.last_telemetry.seq if link.last_telemetry else 0
                        link.send(m.VelocityCommand(telemetry_seq=last,
                                                    motor_velocity=[1000] * 4))
                        link.run_for(0.01)
        else:
            r.item("SET_MODE VELOCITY", False, "refused", "ACK")
    finally:
        link.keepalive_s = None
        ctx.set_mode(idle)
    return r.result(summary)
