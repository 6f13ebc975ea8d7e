"""Checks of what the board sends by itself: telemetry-rate, sequence, integrity; and of its
decoder: malformed."""

from __future__ import annotations

import itertools
import math
import random
import statistics

from aecom.conformance.context import (
    Context,
    expected_period_us,
    lsq_slope,
    mode_of,
    ms,
    telemetry_of,
    unwrap_seq,
)
from aecom.conformance.link import Rx, describe
from aecom.conformance.report import CheckResult, Recorder
from aecom.conformance.spec import (
    BOARD_PERIOD_TOLERANCE_US,
    DOCUMENTED_DEFAULTS,
    MEDIAN_TOLERANCE,
    RATE_TOLERANCE,
    RATE_WINDOW_S,
    SEQUENCE_WINDOW_S,
    SLACK_THRESHOLD,
    U32,
    Mode,
    defaults_with,
    mode_name,
)
from protocol import messages as m
from protocol.framing import crc16, encode_frame


def check_telemetry_rate(ctx: Context) -> CheckResult:
    r = Recorder("telemetry-rate", f"mean period within {RATE_TOLERANCE:.0%} by the board's "
                 f"stamps (median within {MEDIAN_TOLERANCE:.0%}) and by host arrival, at 250 "
                 "(default), 100 and 500 Hz")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    tick = ctx.tick_rate_hz
    link = ctx.link
    summary: list[str] = []
    # 300 Hz: not a divisor of a 1 kHz tick, so the rounding of BRD-TEL-1 shows (every
    # ceil(1000 / 300) = 4th tick: 250 Hz)
    for rate in (DOCUMENTED_DEFAULTS.telemetry_rate_hz, 100, 300, 500):
        label = f"{rate} Hz" + (" (default)" if rate == DOCUMENTED_DEFAULTS.telemetry_rate_hz
                                else "")
        if rate > 0.8 * ctx.telemetry_capacity_hz():
            r.item(label, None, f"the line carries {ctx.telemetry_capacity_hz():.0f} frames/s "
                   f"at {link.baud} baud", "a line with 25 % headroom")
            continue
        if rate != (ctx.parameters.telemetry_rate_hz if ctx.parameters else -1):
            reply = ctx.set_parameters(defaults_with(telemetry_rate_hz=rate))
            if not reply.ack:
                r.item(label, False, f"SET_PARAMETERS: {reply.text()}", "ACK")
                continue
        link.run_for(0.1)  # the new divider takes effect
        mark = len(link.frames)
        link.run_for(RATE_WINDOW_S)
        tel = telemetry_of(link.since(mark))
        if len(tel) < 10:
            r.item(label, False, f"{len(tel)} telemetry frames in {RATE_WINDOW_S} s",
                   f"about {rate * RATE_WINDOW_S:.0f}")
            continue
        period = expected_period_us(tick, rate)
        ks = unwrap_seq([rx.seq for rx, _ in tel])
        # the board's stamps: every telemetry interval (other frame types share the counter,
        # so only consecutive numbers make an interval)
        intervals: list[float] = []
        clean: list[float] = []
        flagged = 0
        for (_a, ta), (_b, tb), ka, kb in zip(tel, tel[1:], ks, ks[1:], strict=False):
            if kb - ka != 1:
                continue
            interval = float((tb.board_time_us - ta.board_time_us) & U32)
            intervals.append(interval)
            if tb.missed_ticks != ta.missed_ticks or tb.status_flags & m.StatusFlag.MISSED_TICK:
                flagged += 1
            else:
                clean.append(interval)
        missed = (tel[-1][1].missed_ticks - tel[0][1].missed_ticks) & 0xFFFF
        if not intervals:
            r.item(label, False, "no two consecutive telemetry frames", "a telemetry stream")
            continue
        span_us = (tel[-1][1].board_time_us - tel[0][1].board_time_us) & U32
        mean_board = span_us / (ks[-1] - ks[0])
        median = statistics.median(intervals)
        devs = sorted(abs(d - period) for d in intervals)
        p95 = devs[min(len(devs) - 1, int(0.95 * len(devs)))]
        exact = sum(d <= BOARD_PERIOD_TOLERANCE_US for d in devs)
        mean_err = mean_board / period - 1.0
        ok_board = abs(median - period) <= MEDIAN_TOLERANCE * period and \
            abs(mean_err) <= RATE_TOLERANCE
        # a board that says it missed ticks (missed_ticks, MISSED_TICK) is overloaded, not
        # wrong, when its other intervals are right: not judged (SKIP), and said so
        overloaded = not ok_board and flagged > 0 and bool(clean) and abs(
            statistics.median(clean) - period) <= MEDIAN_TOLERANCE * period
        verdict: bool | None = None if overloaded else ok_board
        r.item(f"{label}: board time", verdict,
               ("board overloaded (missed_ticks +" + f"{missed}, {flagged} intervals flagged; "
                f"the others' median {statistics.median(clean):.0f} us): not judged; "
                if overloaded else "") +
               f"mean {mean_board:.1f} us ({mean_err:+.2%}), median {median:.0f} us, "
               f"{exact}/{len(intervals)} exact to {BOARD_PERIOD_TOLERANCE_US} us, p95 "
               f"deviation {p95:.0f} us" + (f", {flagged} intervals with MISSED_TICK"
                                             if flagged else ""),
               f"{period:.0f} us: mean within {RATE_TOLERANCE:.0%}, median within "
               f"{MEDIAN_TOLERANCE:.0%}")
        # host arrival: least-squares period over the frame counter (robust to chunking and
        # to the jitter of single frames; the tails of a non-real-time host are not judged)
        times = [rx.t for rx, _ in tel]
        slope = lsq_slope([float(k) for k in ks], times)
        host_rate = 1.0 / slope if slope > 0 else math.nan
        nominal = 1e6 / period
        rel = host_rate / nominal - 1.0
        resid = [t - (times[0] + slope * (k - ks[0])) for t, k in zip(times, ks, strict=True)]
        mean_r = sum(resid) / len(resid)
        jitter = math.sqrt(sum((x - mean_r) ** 2 for x in resid) / len(resid))
        ok_host = abs(rel) <= RATE_TOLERANCE
        # the board's own missed ticks slow its frames in real time too: an overloaded board
        # (it says so in missed_ticks) is not judged on arrival either
        busy = overloaded or (ok_board and missed > 0)
        not_judged = busy and not ok_host
        r.item(f"{label}: host arrival", None if not_judged else ok_host,
               (f"board overloaded (missed_ticks +{missed} in the window): not judged; "
                if not_judged else "") +
               f"{host_rate:.2f} Hz ({rel:+.2%}) from {len(tel)} frames, jitter rms "
               f"{ms(jitter)}", f"{nominal:.1f} Hz +-{RATE_TOLERANCE:.0%}")
        r.data[f"{rate}_hz"] = {"frames": len(tel), "expected_period_us": period,
                                "board_mean_period_us": mean_board,
                                "board_median_period_us": median,
                                "board_exact_intervals": exact,
                                "board_p95_deviation_us": p95, "intervals": len(intervals),
                                "missed_tick_intervals": flagged, "missed_ticks": missed,
                                "board_overloaded": overloaded,
                                "host_rate_hz": host_rate, "host_rate_error": rel,
                                "host_jitter_rms_ms": jitter * 1e3}
        summary.append(f"{rate} Hz: board {mean_board:.0f} us, host {host_rate:.1f} Hz")
    ctx.set_parameters(DOCUMENTED_DEFAULTS)
    return r.result("; ".join(summary))


def _fast_rate(ctx: Context) -> int:
    """The telemetry rate for the sequence checks: 500 Hz, or what the line carries."""
    return max(1, min(500, int(0.6 * ctx.telemetry_capacity_hz())))


def _observe_fast(ctx: Context, r: Recorder) -> tuple[list[Rx], int, int] | None:
    """Telemetry at the fast rate for long enough to wrap the counter; returns the frames,
    the decoder's stats at the start and the rate; restores the defaults."""
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return None
    rate = _fast_rate(ctx)
    reply = ctx.set_parameters(defaults_with(telemetry_rate_hz=rate))
    if not reply.ack:
        r.item(f"SET_PARAMETERS {rate} Hz", False, reply.text(), "ACK")
        return None
    link = ctx.link
    link.run_for(0.05)
    mark = len(link.frames)
    rejected0 = link.dec.stats.rejected
    # 300 frames at the rate the board really sends (BRD-TEL-1 rounds the divider up: 192 Hz
    # asked is 167 Hz sent), enough for a wrap with margin for a few missed ticks
    sent_hz = 1e6 / expected_period_us(ctx.tick_rate_hz, rate)
    window = min(3.0, max(SEQUENCE_WINDOW_S, 300.0 / sent_hz))
    link.run_for(window)
    frames = link.since(mark)
    ctx.set_parameters(DOCUMENTED_DEFAULTS)
    return frames, rejected0, rate


def check_sequence(ctx: Context) -> CheckResult:
    r = Recorder("sequence", "every board frame seq = previous + 1 mod 256 at rest on a clean "
                 "link (gaps only where the decoder rejected a frame or the board reports "
                 "TX_OVERFLOW); 255 -> 0")
    got = _observe_fast(ctx, r)
    if got is None:
        return r.result("no observation")
    frames, _, rate = got
    gaps: list[str] = []
    explained = 0
    wraps = 0
    for a, b in itertools.pairwise(frames):
        d = (b.seq - a.seq) & 0xFF
        if a.seq == 255 and b.seq == 0:
            wraps += 1
        if d == 1:
            continue
        overflow = isinstance(b.msg, m.Telemetry) and bool(
            b.msg.status_flags & m.StatusFlag.TX_OVERFLOW)
        if b.rej_after > a.rej_before or overflow:
            explained += 1
        else:
            gaps.append(f"{a.seq}->{b.seq}")
    r.item("consecutive", len(frames) > 10 and not gaps,
           f"{len(frames)} frames at {rate} Hz, {len(gaps)} unexplained gaps"
           + (f" ({', '.join(gaps[:6])}{', ...' if len(gaps) > 6 else ''})" if gaps else "")
           + (f", {explained} explained by rejected frames or TX_OVERFLOW" if explained else ""),
           "no gap, no repeat")
    r.item("wrap 255 -> 0", (wraps > 0) if len(frames) > 260 else None,
           f"{wraps} wraps seen", ">= 1 wrap from 255 to 0")
    r.data.update({"frames": len(frames), "rate_hz": rate, "unexplained_gaps": len(gaps),
                   "explained_gaps": explained, "wraps": wraps})
    return r.result(f"{len(frames)} frames, {len(gaps)} gaps, {wraps} wraps")


def check_integrity(ctx: Context) -> CheckResult:
    r = Recorder("integrity", "every byte from the board in valid frames (0 rejected frames, "
                 "0 stray bytes) with fields in their catalogue ranges, on a clean link")
    stats0 = dict(ctx.link.dec.stats.as_dict())
    got = _observe_fast(ctx, r)
    if got is None:
        return r.result("no observation")
    frames, _, rate = got
    # the decoder stats over the observation (bytes of the parameter changes included)
    stats1 = ctx.link.dec.stats.as_dict()
    delta = {k: stats1[k] - stats0[k] for k in ("bad_crc", "bad_length", "unknown_id",
                                                "oversize", "garbage_bytes")}
    bad = {k: v for k, v in delta.items() if v}
    r.item("frames valid", not bad,
           ", ".join(f"{k} {v}" for k, v in bad.items()) or
           f"{len(frames)} frames at {rate} Hz, none rejected",
           "no bad CRC, bad length, unknown id, oversize or stray byte")
    out_of_range = [f"{rx.msg.NAME}: {e}" for rx in frames
                    if (e := rx.msg.out_of_range()) is not None]
    r.item("fields in range", not out_of_range,
           f"{len(out_of_range)} out of range" + (f" ({out_of_range[0]})" if out_of_range
                                                   else ""), "every field in its range")
    # BRD-TEL-3: SLACK_Tn exactly when the frame's tendon_torque[n] < SLACK_THRESHOLD
    wrong_slack = 0
    example = ""
    for _, t in telemetry_of(frames):
        for i in range(4):
            slack = bool(t.status_flags & (1 << i))
            if slack != (t.tendon_torque[i] < SLACK_THRESHOLD):
                wrong_slack += 1
                example = example or f"T{i + 1} = {t.tendon_torque[i] * 1e-4:.4f} N*m with " \
                    f"SLACK_T{i + 1} {'set' if slack else 'clear'}"
    r.item("SLACK_Tn flags", not wrong_slack, f"{wrong_slack} wrong" + (
        f" (first: {example})" if example else ""),
        f"SLACK_Tn set exactly when T_n < {SLACK_THRESHOLD * 1e-4:.4f} N*m")
    r.data.update({"frames": len(frames), "rate_hz": rate, "decoder": delta})
    return r.result(f"{len(frames)} frames, " + (", ".join(f"{k} {v}" for k, v in bad.items())
                                                 or "0 rejected"))


def _malformed_cases() -> list[tuple[str, bytes, bool]]:
    """(name, bytes, whether the bytes hide a PING that must be answered with token 0xC0DE)."""
    rng = random.Random(0xA5A5)
    garbage = bytes(rng.choice((0xA5, rng.randrange(256))) for _ in range(96))
    hold = encode_frame(m.SetMode(mode=int(Mode.HOLD)), 200)
    params = encode_frame(m.SetParameters(*DOCUMENTED_DEFAULTS), 201)
    body = bytes((m.MAGIC, 4, 202, 0x30)) + b"\x00\x01\x02\x03"
    unknown = body + crc16(body).to_bytes(2, "little")
    body = bytes((m.MAGIC, 2, 203, m.SetMode.MSG_ID)) + bytes((int(Mode.HOLD), 0))
    bad_length = body + crc16(body).to_bytes(2, "little")
    body = bytes((m.MAGIC, 200, 204, m.SetMode.MSG_ID)) + bytes(200)
    oversize = body + crc16(body).to_bytes(2, "little")
    bad_crc = hold[:-2] + bytes((hold[-2] ^ 0x01, hold[-1]))
    ping = encode_frame(m.Ping(token=0xC0DE), 205)
    hidden = bytes((m.MAGIC, m.SetParameters.PAYLOAD_SIZE, 206, m.SetParameters.MSG_ID)) \
        + ping + bytes(6)
    return [
        ("random garbage", garbage, False),
        ("truncated SET_MODE", hold[:4], False),
        ("truncated SET_PARAMETERS", params[:11], False),
        ("unknown id 0x30", unknown, False),
        ("bad CRC (SET_MODE HOLD)", bad_crc, False),
        ("bad length (SET_MODE, 2 bytes)", bad_length, False),
        ("oversize length 200", oversize, False),
        ("stray magic before a PING", bytes((m.MAGIC,)) + ping, True),
        ("PING hidden in a false frame", hidden, True),
    ]


def check_malformed(ctx: Context) -> CheckResult:
    r = Recorder("malformed", "garbage, truncated, unknown-id, bad-CRC, bad-length and oversize "
                 "frames ignored (no reply, no mode change, telemetry goes on); a valid command "
                 "right after answered; a frame after a false start decoded")
    err = ctx.baseline(params=False)
    if err:
        r.item("baseline", False, err, "session, IDLE")
        return r.result(err)
    link = ctx.link
    latencies: list[float] = []
    idle = int(Mode.IDLE)
    for name, data, hides_ping in _malformed_cases():
        mark = len(link.frames)
        link.write(data)
        link.run_for(ctx.quiet_window)
        # the command right after; a truncated frame may hold it until the frame's claimed
        # length has arrived (spec, section 2), so a second one follows if the first waits
        first = ctx.set_mode(idle)
        second = ctx.set_mode(idle) if not first.ack else None
        if first.ack:
            latencies.append(first.latency_ms)
        else:
            link.run_for(ctx.quiet_window)
        probes = {first.seq} | ({second.seq} if second is not None else set())
        got = [x for x in link.since(mark) if not isinstance(x.msg, m.Telemetry)]
        acked = {x.msg.command_seq for x in got
                 if isinstance(x.msg, m.Ack) and x.msg.command_id == m.SetMode.MSG_ID}
        pong = any(isinstance(x.msg, m.Pong) and x.msg.token == 0xC0DE for x in got)
        replies = [x for x in got
                   if not (isinstance(x.msg, m.Ack) and x.msg.command_seq in probes)
                   and not (hides_ping and isinstance(x.msg, m.Pong))]
        answered = probes <= acked
        tel = link.wait_telemetry(ctx.reply_timeout, after=len(link.frames))
        mode_ok = tel is not None and mode_of(tel) == idle
        ok = not replies and answered and mode_ok and (pong or not hides_ping)
        measured = ("no reply" if not replies else
                    "reply: " + ", ".join(describe(x) for x in replies))
        if hides_ping:
            measured += "; PING answered" if pong else "; PING not answered"
        measured += "; next SET_MODE " + ("ACKed" if first.seq in acked else "not ACKed")
        if second is not None:
            measured += ", a second one " + ("ACKed" if second.seq in acked else "not ACKed")
        if not mode_ok:
            measured += "; telemetry " + ("stopped" if tel is None else
                                          f"mode {mode_name(mode_of(tel))}")
        r.item(name, ok, measured,
               ("PING inside answered; " if hides_ping else "no reply; ") +
               "next command ACKed; IDLE, telemetry on")
    # a board-to-host id is refused, not ignored
    reply = ctx.command(m.Pong(token=1, board_time_us=0))
    r.item("board-to-host id (PONG) sent to the board",
           reply.nack(m.Error.WRONG_DIRECTION) is not None, reply.text(),
           "NACK WRONG_DIRECTION")
    lat = f", next-command latency mean {sum(latencies) / len(latencies):.1f} ms" \
        if latencies else ""
    return r.result(f"{sum(i.status == 'PASS' for i in r.items)}/{len(r.items)} cases as the "
                    f"spec{lat}")

