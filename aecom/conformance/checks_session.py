"""Checks of the session: ping, handshake, reset."""

from __future__ import annotations

import itertools
import random
import time

from aecom.conformance.context import (
    Context,
    mode_of,
    ms,
    status_of,
)
from aecom.conformance.report import CheckResult, Recorder
from aecom.conformance.spec import (
    DOCUMENTED_DEFAULTS,
    RESET_MAGIC,
    U32,
    Mode,
    defaults_with,
    mode_name,
)
from protocol import messages as m
from protocol.base import Message
from protocol.names import enum_name


def check_ping(ctx: Context) -> CheckResult:
    r = Recorder("ping", "PONG with the PING's token, before and after a session")
    rng = random.Random(0x9146)
    closed, how = ctx.close_session()
    rtts: list[float] = []

    def pings(phase: str, n: int = 5) -> None:
        ok = 0
        times: list[int] = []
        wrong: list[str] = []
        for k in range(n):
            if k:  # R5: one PONG per PONG_MIN_INTERVAL_US; a faster PING may go unanswered
                time.sleep(1.5 * m.PONG_MIN_INTERVAL_US * 1e-6)
            token = rng.getrandbits(32)
            rx = None
            for _attempt in range(2):  # R5: a PING inside another's interval may go unanswered
                sent = time.monotonic()
                ctx.link.pending.clear()
                ctx.link.send(m.Ping(token=token))
                rx, _ = ctx.link.wait(lambda r: isinstance(r.msg, m.Pong), ctx.reply_timeout)
                if rx is not None:
                    break
                time.sleep(2 * m.PONG_MIN_INTERVAL_US * 1e-6)
            if rx is None:
                wrong.append("no PONG")
                continue
            assert isinstance(rx.msg, m.Pong)
            if rx.msg.token != token:
                wrong.append(f"token 0x{rx.msg.token:08X} for 0x{token:08X}")
                continue
            ok += 1
            times.append(rx.msg.board_time_us)
            rtts.append(rx.t - sent)
        forward = all(0 < (b - a) & U32 < 0x8000_0000 for a, b in itertools.pairwise(times))
        r.item(f"PING {phase}", ok == n and forward,
               f"{ok}/{n} PONG with the token" + (f" ({'; '.join(wrong)})" if wrong else "")
               + ("" if forward else ", board_time_us not increasing"),
               f"{n}/{n} PONG with the token, board_time_us increasing")

    if closed:
        pings("without a session")
    else:
        r.item("PING without a session", None, f"could not close the session: {how}",
               "a board without a session")
    if ctx.open_session():
        pings("in a session")
    else:
        r.item("PING in a session", False, "HELLO not ACKed", "a session")
    ctx.set_mode(int(Mode.IDLE))
    if rtts:
        r.data["rtt_ms"] = {"mean": 1e3 * sum(rtts) / len(rtts), "max": 1e3 * max(rtts)}
        return r.result(f"{len(rtts)} PONG, round trip mean {ms(sum(rtts) / len(rtts))}, "
                        f"max {ms(max(rtts))}")
    return r.result("no PONG")


def check_handshake(ctx: Context) -> CheckResult:
    r = Recorder("handshake", "HELLO -> BOARD_INFO, PARAMETERS, ACK with our versions and "
                 "schema; mismatches NACKed, commands before HELLO NACK NO_SESSION")
    mine = (m.PROTOCOL_VERSION_MAJOR << 8) | m.PROTOCOL_VERSION_MINOR
    link = ctx.link

    # 1. a closed session refuses every command but HELLO and PING
    closed, how = ctx.close_session()
    if not closed:
        r.item("close the session", False, how, "SET_MODE NACK NO_SESSION, or RESET ACKed")
    else:
        floor = DOCUMENTED_DEFAULTS.pretension_floor
        commands: list[Message] = [
            m.SetMode(mode=int(Mode.IDLE)), m.SetParameters(*DOCUMENTED_DEFAULTS),
            m.Heartbeat(telemetry_seq=0), m.TorqueSetpoint(0, [floor] * 4),
            m.VelocityCommand(0, [0] * 4), m.Reset(magic=RESET_MAGIC)]
        for cmd in commands:
            reply = ctx.command(cmd)
            r.item(f"{cmd.NAME} before HELLO", reply.nack(m.Error.NO_SESSION) is not None,
                   reply.text(), "NACK NO_SESSION")
        tel = link.wait_telemetry(ctx.reply_timeout)
        r.item("SESSION_OPEN before HELLO",
               tel is not None and not status_of(tel) & m.StatusFlag.SESSION_OPEN,
               "no telemetry" if tel is None else f"status 0x{status_of(tel):04X}",
               "SESSION_OPEN clear")

    # 2. another major, 3. another schema hash: NACK then BOARD_INFO, session stays closed
    for label, major, schema, error in (
            ("HELLO with major + 1", m.PROTOCOL_VERSION_MAJOR + 1, m.SCHEMA_HASH,
             m.Error.VERSION_MISMATCH),
            ("HELLO with another schema hash", m.PROTOCOL_VERSION_MAJOR, m.SCHEMA_HASH ^ U32,
             m.Error.SCHEMA_MISMATCH)):
        link.pending.clear()
        reply = ctx.command(m.Hello(protocol_major=major & 0xFF,
                                    protocol_minor=m.PROTOCOL_VERSION_MINOR, schema_hash=schema))
        nack = reply.nack(error)
        info_rx, _ = link.wait(lambda x: isinstance(x.msg, m.BoardInfo), ctx.reply_timeout)
        detail_ok = nack is not None and info_rx is not None and \
            isinstance(info_rx.msg, m.BoardInfo) and \
            nack.detail == (info_rx.msg.protocol_major << 8 | info_rx.msg.protocol_minor)
        r.item(label, nack is not None and info_rx is not None and detail_ok,
               f"{reply.text()}, then " + ("BOARD_INFO" if info_rx else "no BOARD_INFO"),
               f"NACK {error.name} (detail = board major << 8 | minor = 0x{mine:04X}), "
               "then BOARD_INFO")
        if closed:
            probe = ctx.set_mode(int(Mode.IDLE))
            r.item(f"session after {label}", probe.nack(m.Error.NO_SESSION) is not None,
                   f"SET_MODE IDLE: {probe.text()}", "still closed: NACK NO_SESSION")

    # 3b. section 6: another minor of the same major is accepted whatever its hash
    other = ctx.hello(minor=(m.PROTOCOL_VERSION_MINOR + 1) & 0xFF, schema=m.SCHEMA_HASH ^ 0x5A5A)
    r.item("HELLO with minor + 1 and another schema hash", other.ack, other.text(),
           "ACK (the hash is compared only within one major.minor)")

    # 4. the right HELLO
    reply = ctx.hello()
    kinds = [x.msg.NAME for x in reply.before] + ([reply.rx.msg.NAME] if reply.rx else [])
    r.item("HELLO answers", kinds == ["BOARD_INFO", "PARAMETERS", "ACK"], ", ".join(kinds) or
           reply.text(), "BOARD_INFO, PARAMETERS, ACK in that order")
    info = next((x.msg for x in reply.before if isinstance(x.msg, m.BoardInfo)), None)
    params = next((x.msg for x in reply.before if isinstance(x.msg, m.Parameters)), None)
    if info is not None:
        ours = (m.PROTOCOL_VERSION_MAJOR, m.PROTOCOL_VERSION_MINOR, m.SCHEMA_HASH)
        theirs = (info.protocol_major, info.protocol_minor, info.schema_hash)
        r.item("versions and schema hash", theirs == ours,
               f"{theirs[0]}.{theirs[1]} schema 0x{theirs[2]:08X}",
               f"{ours[0]}.{ours[1]} schema 0x{ours[2]:08X}")
        r.data["board_info"] = info.to_dict()
        if params is not None:
            same = (info.telemetry_rate_hz, info.watchdog_timeout_ms) == (
                params.telemetry_rate_hz, params.watchdog_timeout_ms)
            r.item("BOARD_INFO agrees with PARAMETERS", same,
                   f"{info.telemetry_rate_hz} Hz / {info.watchdog_timeout_ms} ms vs "
                   f"{params.telemetry_rate_hz} Hz / {params.watchdog_timeout_ms} ms",
                   "same telemetry rate and watchdog timeout")
    if reply.rx is not None and isinstance(reply.rx.msg, m.Ack):
        tel = link.wait_telemetry(ctx.reply_timeout)
        r.item("SESSION_OPEN after HELLO",
               tel is not None and bool(status_of(tel) & m.StatusFlag.SESSION_OPEN),
               "no telemetry" if tel is None else f"status 0x{status_of(tel):04X}",
               "SESSION_OPEN set")
        probe = ctx.set_mode(int(Mode.IDLE))
        r.item("command in the session", probe.ack, f"SET_MODE IDLE: {probe.text()}", "ACK")

        # 5. HELLO again in a session: same answers, mode unchanged
        if ctx.set_mode(int(Mode.HOLD)).ack:
            again = ctx.hello()
            kinds = [x.msg.NAME for x in again.before] + ([again.rx.msg.NAME]
                                                           if again.rx else [])
            tel = link.wait_telemetry(ctx.reply_timeout)
            mode = mode_of(tel) if tel else None
            r.item("HELLO in an open session",
                   kinds == ["BOARD_INFO", "PARAMETERS", "ACK"] and mode == int(Mode.HOLD),
                   f"{', '.join(kinds) or again.text()}; mode then "
                   f"{mode_name(mode) if mode is not None else '?'}",
                   "BOARD_INFO, PARAMETERS, ACK; mode unchanged (HOLD)")
        ctx.set_mode(int(Mode.IDLE))
    ctx.open_session()
    return r.result(f"{sum(i.status == 'PASS' for i in r.items)}/{len(r.items)} items as the spec")



def check_reset(ctx: Context) -> CheckResult:
    r = Recorder("reset", "wrong magic NACK BAD_MAGIC; right magic ACK then BOARD_INFO "
                 "(reset_cause COMMAND, seq 0, counter going on from 0), documented default "
                 "parameters, session closed")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    link = ctx.link
    changed = defaults_with(telemetry_rate_hz=100, watchdog_timeout_ms=200)
    reply = ctx.set_parameters(changed)
    r.item("SET_PARAMETERS 100 Hz / 200 ms (to see them revert)", reply.ack, reply.text(), "ACK")

    mark = len(link.frames)
    reply = ctx.command(m.Reset(magic=0xDEADBEEF))
    nack = reply.nack(m.Error.BAD_MAGIC)
    link.run_for(ctx.quiet_window)
    rebooted = [x for x in link.since(mark) if isinstance(x.msg, m.BoardInfo)]
    r.item("RESET magic 0xDEADBEEF", nack is not None and not rebooted,
           reply.text() + (", then BOARD_INFO (it reset)" if rebooted else ""),
           "NACK BAD_MAGIC, no reset")

    mark = len(link.frames)
    reply = ctx.command(m.Reset(magic=RESET_MAGIC))
    ack_ok = reply.ack
    info_rx, _ = link.wait(lambda x: isinstance(x.msg, m.BoardInfo), ctx.t(2.0))
    ctx.session_open = False
    if not ack_ok or info_rx is None:
        r.item("RESET magic 0x52535421", False, reply.text() +
               (", no BOARD_INFO" if info_rx is None else ""), "ACK, then BOARD_INFO")
        ctx.open_session()
        return r.result("no reset")
    info = info_rx.msg
    assert isinstance(info, m.BoardInfo) and reply.rx is not None
    r.item("RESET magic 0x52535421", True,
           f"ACK, BOARD_INFO {ms(info_rx.t - reply.rx.t)} later", "ACK, then BOARD_INFO")
    r.item("reset_cause", info.reset_cause == m.ResetCause.COMMAND,
           enum_name(m.ResetCause, info.reset_cause, "{value}"), "COMMAND")
    r.item("sequence restarts", info_rx.seq == 0, f"BOARD_INFO seq {info_rx.seq}", "seq 0")
    link.run_for(0.05)
    i = info_rx.index
    after = link.frames[i:i + 6]
    seqs = [x.seq for x in after]
    r.item("counter after the reset", seqs == list(range(info_rx.seq, info_rx.seq + len(seqs)))
           and len(seqs) > 1, " ".join(map(str, seqs)), "0 1 2 ...")
    r.item("BOARD_INFO defaults", (info.telemetry_rate_hz, info.watchdog_timeout_ms) == (
        DOCUMENTED_DEFAULTS.telemetry_rate_hz, DOCUMENTED_DEFAULTS.watchdog_timeout_ms),
        f"{info.telemetry_rate_hz} Hz, {info.watchdog_timeout_ms} ms",
        f"{DOCUMENTED_DEFAULTS.telemetry_rate_hz} Hz, {DOCUMENTED_DEFAULTS.watchdog_timeout_ms}"
        " ms")
    tel = link.wait_telemetry(ctx.reply_timeout, after=i)
    r.item("telemetry after the reset", tel is not None and mode_of(tel) == int(Mode.IDLE)
           and not status_of(tel) & m.StatusFlag.SESSION_OPEN,
           "none" if tel is None else f"mode {mode_name(mode_of(tel))}, SESSION_OPEN "
           + ("set" if status_of(tel) & m.StatusFlag.SESSION_OPEN else "clear"),
           "IDLE, SESSION_OPEN clear")
    probe = ctx.set_mode(int(Mode.IDLE))
    r.item("session after the reset", probe.nack(m.Error.NO_SESSION) is not None,
           f"SET_MODE IDLE: {probe.text()}", "closed: NACK NO_SESSION")
    hello = ctx.hello()
    got = next((x.msg for x in hello.before if isinstance(x.msg, m.Parameters)), None)
    r.item("parameters after the reset", got == DOCUMENTED_DEFAULTS,
           "no PARAMETERS" if got is None else ("the documented defaults"
                                                 if got == DOCUMENTED_DEFAULTS else repr(got)),
           "the documented defaults (docs/firmware.md)")
    ctx.set_mode(int(Mode.IDLE))
    return r.result(f"reset in {ms(info_rx.t - reply.rx.t)}, "
                    f"{sum(i.status == 'PASS' for i in r.items)}/{len(r.items)} items as the spec")


