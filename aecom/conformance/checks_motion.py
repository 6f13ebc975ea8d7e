"""Checks of the motion limits, judged on the motors' measured positions (not only the flags):
velocity-limit, slew-limit, hold.

The moves wind the tendons out (negative velocity: slack, harmless) and then back in by as
much as they went out; winding in is bounded by the board's own ceiling guard.
"""

from __future__ import annotations

import time

from aecom.conformance.checks_commands import frames_without
from aecom.conformance.context import Context, telemetry_of
from aecom.conformance.report import CheckResult, Recorder
from aecom.conformance.spec import DOCUMENTED_DEFAULTS, Mode, defaults_with, mode_name
from protocol import messages as m

_SAT = int(m.StatusFlag.VELOCITY_SATURATED)
#: velocity-limit: the limit set for the check (2 rad/s) and the command beyond it (5 rad/s)
VLIM_MRAD_S = 2000
VLIM_COMMAND = 5000
#: measured speed tolerance: 5 % plus 20 mrad/s (encoder quantum over the window)
SPEED_TOLERANCE = 0.05
SPEED_QUANTUM_MRAD_S = 20.0
#: slew-limit: the slew set for the check, 0.1 rad/s^2 units (10 rad/s^2), and the step (2 rad/s)
SLEW_LIMIT = 100
SLEW_STEP_MRAD_S = 2000
#: the ramp may lag (motor response) but never lead: allowed speed a * (t + 20 ms) + 150 mrad/s
SLEW_LEAD_S = 0.02
SLEW_SLACK_MRAD_S = 150.0
#: hold: the tension raised before HOLD (0.2 N*m) and what counts as winding out
HOLD_TORQUE = 2000
HOLD_WINDOUT_TOLERANCE_MRAD = 10
HOLD_VELOCITY_TOLERANCE_FRAMES = 2   # mrad per telemetry period (encoder quantum, twice)
COMMAND_PERIOD_S = 0.01
#: velocity-limit: from this long after the command inside the limit, its speed and the flag
SETTLE_S = 0.08
#: slew-limit: the speed and the flag judged from this long after the ramp's last tick on (by
#: the board's ticks run), for at least SETTLED_MIN_S of board time
SETTLED_AFTER_S = 0.1
SETTLED_MIN_S = 0.15
#: how much longer a command is driven, at most, when the board's missed ticks push the end
#: of its ramp toward the end of the drive (then the rest is "board overloaded")
EXTEND_MAX_S = 0.5
EXTEND_STEP_S = 0.05


def _drive(ctx: Context, cmd: list[int], duration_s: float) -> tuple[int, list[m.Telemetry]]:
    """VELOCITY_COMMAND `cmd` every 10 ms for `duration_s`; returns the frame number of the
    first command and the telemetry received meanwhile."""
    link = ctx.link
    mark = len(link.frames)
    first: int | None = None
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        last = link.last_telemetry.seq if link.last_telemetry else 0
        seq = link.send(m.VelocityCommand(telemetry_seq=last, motor_velocity=cmd))
        first = seq if first is None else first
        link.run_for(COMMAND_PERIOD_S)
    link.run_for(0.01)
    assert first is not None
    return first, [t for _, t in telemetry_of(link.since(mark))]


def _command_time_us(tel: list[m.Telemetry], seq: int) -> int | None:
    """The board time at which command `seq` was received (a telemetry naming it, minus its
    age), or None."""
    for t in tel:
        if t.last_command_seq == seq and t.last_command_age_us < 65535:
            return t.board_time_us - t.last_command_age_us
    return None


def _rel_s(t: m.Telemetry, t0_us: int) -> float:
    """Board seconds from `t0_us` to the frame, signed (differences modulo 2^32, HST-TIME-1): a
    frame sent before the command arrived, but read after it was sent (a slow receive path:
    qemu's USART takes a byte per main-loop round trip), is before t0, not 4295 s after it."""
    d = (t.board_time_us - t0_us) & 0xFFFF_FFFF
    return (d - (1 << 32) if d >= 1 << 31 else d) * 1e-6


def _ticks_run(tel: list[m.Telemetry], t0_us: int, divider: int) -> list[int]:
    """Per frame, at least how many ticks the board ran since `t0_us`, by its own report: a
    board ramps per tick run (BRD-VEL-2 per tick; BRD-TICK-1 skips without catching up), so a
    board that skips ticks, or starts them 1-2 periods apart (not a skip), ramps later in
    board time. Its telemetry goes out once per `divider` ticks of its tick count, so two
    consecutive frames with `missed_ticks` unchanged (BRD-TEL-7) are `divider` ticks run
    apart, and any two at least one; counted from the last frame at or before t0 (the first
    frame if none), less the grid's alignment. A lower bound: it never takes a frame as
    after a ramp the board may still be running."""
    if not tel:
        return []
    ref = max((k for k, t in enumerate(tel) if _rel_s(t, t0_us) <= 0), default=0)
    out = [0] * len(tel)
    ran = 1 - divider
    for k in range(ref + 1, len(tel)):
        ran += divider if tel[k].missed_ticks == tel[k - 1].missed_ticks else 1
        out[k] = ran
    return out


def _speeds(tel: list[m.Telemetry], t0_us: int, a_s: float, b_s: float) -> list[float] | None:
    """Each motor's mean velocity, mrad/s, between `a_s` and `b_s` after t0 (by positions)."""
    win = [t for t in tel if a_s <= _rel_s(t, t0_us) <= b_s]
    if len(win) < 2:
        return None
    dt = _rel_s(win[-1], t0_us) - _rel_s(win[0], t0_us)
    if dt <= 0:
        return None
    return [(win[-1].motor_position[i] - win[0].motor_position[i]) / dt for i in range(4)]


def _divider(ctx: Context) -> int:
    """Ticks per telemetry frame at the documented default rate (the motion checks' rate)."""
    return -(-ctx.tick_rate_hz // DOCUMENTED_DEFAULTS.telemetry_rate_hz)


def _settled(ctx: Context, cmd: list[int], tel: list[m.Telemetry], t0_us: int, ticks: int,
             min_span_s: float) -> tuple[list[m.Telemetry], list[m.Telemetry]]:
    """The frames from `ticks` ticks run after t0 on (by the board's own count, _ticks_run),
    driving `cmd` on, up to EXTEND_MAX_S, while they span less than `min_span_s` of board
    time; returns all the telemetry and those frames."""
    extra = 0.0
    while True:
        ran = _ticks_run(tel, t0_us, _divider(ctx))
        out = [t for t, n in zip(tel, ran, strict=True) if n >= ticks and _rel_s(t, t0_us) > 0]
        span = _rel_s(out[-1], t0_us) - _rel_s(out[0], t0_us) if len(out) > 1 else 0.0
        if span >= min_span_s or extra >= EXTEND_MAX_S:
            return tel, out
        _, more = _drive(ctx, cmd, EXTEND_STEP_S)
        tel = tel + more
        extra += EXTEND_STEP_S


def _overloaded(tel: list[m.Telemetry], t0_us: int, settled: list[m.Telemetry]) -> str:
    """The words of an item not judged: the board's missed ticks left too little after a ramp."""
    missed = (tel[-1].missed_ticks - tel[0].missed_ticks) & 0xFFFF if tel else 0
    after = _rel_s(settled[-1], t0_us) - _rel_s(settled[0], t0_us) if len(settled) > 1 else 0
    return (f"board overloaded (missed_ticks +{missed}: {after * 1e3:.0f} ms of board time "
            "after the ramp's last tick): not judged")


def _rewind(ctx: Context, start: tuple[int, ...] | None) -> None:
    """Winds the motors back in by what they went out since `start` (positions, mrad), at
    2 rad/s, then IDLE and the documented defaults."""
    ctx.set_mode(int(Mode.IDLE))
    if ctx.parameters != DOCUMENTED_DEFAULTS:
        ctx.set_parameters(DOCUMENTED_DEFAULTS)
    now = ctx.link.wait_telemetry(ctx.reply_timeout)
    if start is not None and now is not None and isinstance(now.msg, m.Telemetry):
        out = max(s - p for s, p in zip(start, now.msg.motor_position, strict=True))
        if out > 20 and ctx.set_mode(int(Mode.VELOCITY)).ack:
            _drive(ctx, [2000] * 4, out / 2000 + 0.05)
    ctx.set_mode(int(Mode.IDLE))


def _start(ctx: Context, r: Recorder, params: m.SetParameters | None
           ) -> tuple[int, ...] | None:
    """Baseline, the check's parameters, VELOCITY; returns the motor positions at the start."""
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return None
    if params is not None:
        reply = ctx.set_parameters(params)
        if not reply.ack:
            r.item(f"SET_PARAMETERS {params}", False, reply.text(), "ACK")
            return None
    tel = ctx.link.wait_telemetry(ctx.reply_timeout)
    if tel is None or not isinstance(tel.msg, m.Telemetry):
        r.item("telemetry", False, "none", "telemetry")
        return None
    reply = ctx.set_mode(int(Mode.VELOCITY))
    if not reply.ack:
        r.item("SET_MODE VELOCITY", False, reply.text(), "ACK")
        return None
    return tuple(tel.msg.motor_position)


def check_velocity_limit(ctx: Context) -> CheckResult:
    lim = VLIM_MRAD_S
    r = Recorder("velocity-limit", f"VELOCITY_COMMAND {VLIM_COMMAND / 1e3:g} rad/s against a "
                 f"{lim / 1e3:g} rad/s limit: measured motor speeds at the limit (+"
                 f"{SPEED_TOLERANCE:.0%}), VELOCITY_SATURATED; a command inside the limit "
                 "followed, flag clear")
    start = _start(ctx, r, defaults_with(velocity_limit=lim))
    if start is None:
        return r.result("no measurement")
    summary = ""
    try:
        seq, tel = _drive(ctx, [-VLIM_COMMAND] * 4, 0.3)
        t0 = _command_time_us(tel, seq)
        sp = _speeds(tel, t0, 0.12, 0.3) if t0 is not None else None
        if t0 is None or sp is None:
            r.item("beyond the limit", False, "no telemetry naming the command", "telemetry")
            return r.result("no measurement")
        top = max(abs(v) for v in sp)
        bound = lim * (1 + SPEED_TOLERANCE) + SPEED_QUANTUM_MRAD_S
        r.item(f"speed at {-VLIM_COMMAND / 1e3:g} rad/s commanded", top <= bound,
               "measured " + ", ".join(f"{v / 1e3:+.2f}" for v in sp) + " rad/s",
               f"|v| <= {bound / 1e3:.2f} rad/s (limit {lim / 1e3:g})")
        win = [t for t in tel if 0.02 <= _rel_s(t, t0) <= 0.3]
        gap = frames_without(win, _SAT)
        r.item("VELOCITY_SATURATED while limited", bool(win) and gap == 0,
               f"missing in {gap} of {len(win)} frames",
               "set in every frame (per tick, BRD-TEL-4)")
        cmd = [-lim // 2] * 4
        seq, tel = _drive(ctx, cmd, 0.25)
        t0 = _command_time_us(tel, seq)
        if t0 is None:
            r.item("inside the limit", False, "no telemetry naming the command", "telemetry")
            return r.result("no measurement")
        # the ramp from the limit down to the command takes a few ticks (the default slew):
        # judged from SETTLE_S of ticks the board ran after the command on (not by board time:
        # a board that missed ticks ramps later, BRD-TICK-1; not before the command arrived)
        tel, after = _settled(ctx, cmd, tel, t0, round(SETTLE_S * ctx.tick_rate_hz),
                              0.25 - SETTLE_S)
        want = lim / 2
        sp = _speeds(after, t0, _rel_s(after[0], t0), _rel_s(after[0], t0) + 0.25 - SETTLE_S) \
            if after else None
        flagged = sum(bool(t.status_flags & _SAT) for t in after)
        if sp is None:
            r.item(f"speed at {-want / 1e3:g} rad/s commanded", None,
                   _overloaded(tel, t0, after), f"{-want / 1e3:g} rad/s +-15 %")
        else:
            ok = all(abs(abs(v) - want) <= 0.15 * want + SPEED_QUANTUM_MRAD_S for v in sp)
            r.item(f"speed at {-want / 1e3:g} rad/s commanded", ok,
                   "measured " + ", ".join(f"{v / 1e3:+.2f}" for v in sp) + " rad/s",
                   f"{-want / 1e3:g} rad/s +-15 %")
        if not after:
            r.item("VELOCITY_SATURATED inside the limit", None, _overloaded(tel, t0, after),
                   "clear once the ramp is done")
        else:
            r.item("VELOCITY_SATURATED inside the limit", flagged == 0,
                   f"set in {flagged} of {len(after)} frames", "clear once the ramp is done")
        r.data["speeds_mrad_s"] = sp
        summary = f"limited to {top / 1e3:.2f} rad/s against {lim / 1e3:g}"
    finally:
        _rewind(ctx, start)
    return r.result(summary)


def check_slew_limit(ctx: Context) -> CheckResult:
    a = SLEW_LIMIT * 100.0  # mrad/s^2
    r = Recorder("slew-limit", f"a {SLEW_STEP_MRAD_S / 1e3:g} rad/s step with slew_limit "
                 f"{a / 1e3:g} rad/s^2: measured speeds never ahead of the ramp, the command "
                 "reached, VELOCITY_SATURATED during the ramp only")
    start = _start(ctx, r, defaults_with(slew_limit=SLEW_LIMIT))
    if start is None:
        return r.result("no measurement")
    summary = ""
    try:
        ramp_s = SLEW_STEP_MRAD_S / a
        seq, tel = _drive(ctx, [-SLEW_STEP_MRAD_S] * 4, ramp_s + 0.25)
        t0 = _command_time_us(tel, seq)
        if t0 is None:
            r.item("step", False, "no telemetry naming the command", "telemetry")
            return r.result("no measurement")
        worst = 0.0
        worst_at = ""
        k = 0.0
        while k + 0.04 <= ramp_s:
            sp = _speeds(tel, t0, k, k + 0.04)
            if sp is not None:
                allowed = a * (k + 0.04 + SLEW_LEAD_S) + SLEW_SLACK_MRAD_S
                excess = max(abs(v) for v in sp) - allowed
                if excess > worst or not worst_at:
                    worst, worst_at = excess, f"{max(abs(v) for v in sp) / 1e3:.2f} rad/s " \
                        f"at {k * 1e3:.0f}-{(k + 0.04) * 1e3:.0f} ms (allowed " \
                        f"{allowed / 1e3:.2f})"
            k += 0.04
        r.item("speed during the ramp", bool(worst_at) and worst <= 0, worst_at or "no frames",
               f"|v| <= a * (t + {SLEW_LEAD_S * 1e3:.0f} ms) + {SLEW_SLACK_MRAD_S:.0f} mrad/s")
        # the ramp ends after ramp_ticks ticks run (BRD-VEL-2 per tick): in board time that is
        # later by the ticks the board says it missed (BRD-TICK-1, BRD-TEL-7)
        rate = ctx.tick_rate_hz
        per_tick = max(1, SLEW_LIMIT * 100 // rate)
        ramp_ticks = -(-SLEW_STEP_MRAD_S // per_tick)
        tel, settled = _settled(ctx, [-SLEW_STEP_MRAD_S] * 4, tel, t0,
                                ramp_ticks + round(SETTLED_AFTER_S * rate), SETTLED_MIN_S)
        span = _rel_s(settled[-1], t0) - _rel_s(settled[0], t0) if len(settled) > 1 else 0.0
        overloaded = _overloaded(tel, t0, settled)
        if span < SETTLED_MIN_S / 2:
            r.item("speed after the ramp", None, overloaded, f"{-SLEW_STEP_MRAD_S / 1e3:g} "
                   "rad/s +-15 %")
        else:
            a_s = _rel_s(settled[0], t0)
            sp = _speeds(settled, t0, a_s, a_s + SETTLED_MIN_S)
            ok = sp is not None and all(
                abs(abs(v) - SLEW_STEP_MRAD_S) <= 0.15 * SLEW_STEP_MRAD_S for v in sp)
            r.item("speed after the ramp", ok, "no frames" if sp is None else
                   ", ".join(f"{v / 1e3:+.2f}" for v in sp) + " rad/s",
                   f"{-SLEW_STEP_MRAD_S / 1e3:g} rad/s +-15 %")
        win = [t for t in tel if 0.02 <= _rel_s(t, t0) <= ramp_s - 0.02]
        gap = frames_without(win, _SAT)
        r.item("VELOCITY_SATURATED during the ramp", bool(win) and gap == 0,
               f"missing in {gap} of {len(win)} frames",
               "set in every frame (per tick, BRD-TEL-4)")
        flagged = sum(bool(t.status_flags & _SAT) for t in settled)
        if flagged:  # for the report: when, by which count, in which mode, naming what
            ran = dict(zip(map(id, tel), _ticks_run(tel, t0, _divider(ctx)), strict=True))
            r.data["flagged_after_ramp"] = [
                {"t_ms": round(_rel_s(t, t0) * 1e3, 1), "ticks_run": ran[id(t)],
                 "mode": t.mode, "last_command_seq": t.last_command_seq,
                 "missed_ticks": t.missed_ticks} for t in settled if t.status_flags & _SAT]
        if span < SETTLED_MIN_S / 2 and not flagged:
            r.item("VELOCITY_SATURATED after the ramp", None, overloaded, "clear")
        else:
            r.item("VELOCITY_SATURATED after the ramp", flagged == 0,
                   f"set in {flagged} of {len(settled)} frames",
                   f"clear from {SETTLED_AFTER_S * 1e3:.0f} ms after the ramp's last tick")
        summary = "ramp " + (worst_at or "not measured")
    finally:
        _rewind(ctx, start)
    return r.result(summary)


def check_hold(ctx: Context) -> CheckResult:
    r = Recorder("hold", f"tension raised to {HOLD_TORQUE * 1e-4:.2f} N*m in TORQUE, then HOLD "
                 f"for 0.4 s: no motor winds out (position within {HOLD_WINDOUT_TOLERANCE_MRAD}"
                 " mrad, no frame's velocity below -"
                 f"{HOLD_VELOCITY_TOLERANCE_FRAMES} mrad per telemetry period)")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    link = ctx.link
    reply = ctx.set_mode(int(Mode.TORQUE))
    if not reply.ack:
        r.item("SET_MODE TORQUE", False, reply.text(), "ACK")
        return r.result("no measurement")
    end = time.monotonic() + 0.4
    while time.monotonic() < end:
        last = link.last_telemetry.seq if link.last_telemetry else 0
        link.send(m.TorqueSetpoint(telemetry_seq=last, tendon_torque=[HOLD_TORQUE] * 4))
        link.run_for(COMMAND_PERIOD_S)
    reply = ctx.set_mode(int(Mode.HOLD))
    if not reply.ack or reply.rx is None:
        r.item("SET_MODE HOLD", False, reply.text(), "ACK")
        ctx.set_mode(int(Mode.IDLE))
        return r.result("no measurement")
    link.run_for(0.4)
    tel = [t for _, t in telemetry_of(link.frames[reply.rx.index + 1:])]
    ctx.set_mode(int(Mode.IDLE))
    if len(tel) < 5:
        r.item("HOLD telemetry", False, f"{len(tel)} frames", "0.4 s of telemetry")
        return r.result("no measurement")
    floor = DOCUMENTED_DEFAULTS.pretension_floor
    loaded = min(tel[0].tendon_torque)
    if loaded < floor + 500:
        r.item("tension above the floor", None, f"{loaded * 1e-4:.3f} N*m at HOLD entry",
               f">= {(floor + 500) * 1e-4:.2f} N*m (a loaded arm: without tendons there is "
               "nothing HOLD could wind out)")
        return r.result("no load to hold")
    modes = {t.mode for t in tel}
    r.item("mode", modes == {int(Mode.HOLD)}, ", ".join(sorted(mode_name(x) for x in modes)),
           "HOLD throughout")
    out = [tel[0].motor_position[i] - min(t.motor_position[i] for t in tel) for i in range(4)]
    r.item("motor positions in HOLD", max(out) <= HOLD_WINDOUT_TOLERANCE_MRAD,
           "wound out " + ", ".join(f"{x} mrad" for x in out),
           f"<= {HOLD_WINDOUT_TOLERANCE_MRAD} mrad each")
    rate = ctx.parameters.telemetry_rate_hz if ctx.parameters else \
        DOCUMENTED_DEFAULTS.telemetry_rate_hz
    vtol = HOLD_VELOCITY_TOLERANCE_FRAMES * rate
    low = min(min(t.motor_velocity) for t in tel)
    r.item("motor velocity in HOLD", low >= -vtol, f"lowest {low} mrad/s",
           f">= -{vtol} mrad/s")
    torque = [sum(t.tendon_torque) / 4 * 1e-4 for t in (tel[0], tel[-1])]
    r.data.update({"wound_out_mrad": out, "lowest_velocity_mrad_s": low,
                   "mean_torque_nm": torque})
    return r.result(f"wound out at most {max(out)} mrad, tension {torque[0]:.3f} -> "
                    f"{torque[1]:.3f} N*m")
