"""Checks of the commands: out-of-range and the mode table (transitions)."""

from __future__ import annotations

import math
import time

from aecom.conformance.context import (
    Context,
    mode_of,
    telemetry_of,
)
from aecom.conformance.link import Rx, describe
from aecom.conformance.report import CheckResult, Recorder
from aecom.conformance.spec import (
    ALL_MODES,
    DOCUMENTED_DEFAULTS,
    KEEPALIVE_PERIOD_S,
    PARAMETER_MODES,
    REACHABLE_MODES,
    TRANSITIONS,
    U32,
    Mode,
    mode_name,
)
from protocol import messages as m

#: out-of-range, the clamp: the loop's overshoot and the sensor noise allowed above the ceiling
CLAMP_PEAK_TOLERANCE = m.OVER_TENSION_MARGIN // 2   # 0.025 N*m, half way to the trip
CLAMP_MEAN_TOLERANCE = 100                           # 0.01 N*m, settled
CLAMP_HOLD_S = 0.5                   # the setpoint beyond the ceiling, held this long
CLAMP_SETTLED_US = 100_000           # the last 100 ms: settled


def frames_without(tel: list[m.Telemetry], flag: int) -> int:
    """How many of these frames lack `flag` (an event bit that acts every tick must be in
    every frame while its cause lasts, BRD-TEL-4)."""
    return sum(not t.status_flags & flag for t in tel)


def check_out_of_range(ctx: Context) -> CheckResult:
    r = Recorder("out-of-range", "NACK OUT_OF_RANGE naming the field (state unchanged); torque "
                 "setpoints beyond the ceiling clamped (TORQUE_CLAMPED, no fault)")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    d = DOCUMENTED_DEFAULTS
    names = m.SetParameters.FIELD_NAMES

    def params(**kw: int) -> m.SetParameters:
        values = d.to_dict()
        values["watchdog_timeout_ms"] = 200  # a visible change, were the board to apply it
        values.update(kw)
        return m.SetParameters(**values)

    cases: list[tuple[str, m.SetParameters, set[int]]] = [
        ("telemetry_rate_hz = 0", params(telemetry_rate_hz=0), {names.index("telemetry_rate_hz")}),
        ("telemetry_rate_hz = 1001", params(telemetry_rate_hz=1001),
         {names.index("telemetry_rate_hz")}),
        ("watchdog_timeout_ms = 1", params(watchdog_timeout_ms=1),
         {names.index("watchdog_timeout_ms")}),
        ("slew_limit = 0", params(slew_limit=0), {names.index("slew_limit")}),
        ("pretension_floor 0.09 > torque_ceiling 0.05 N*m (both within their limits)",
         params(pretension_floor=900, torque_ceiling=500),
         {names.index("pretension_floor")}),
    ]
    for label, msg, fields in cases:
        reply = ctx.command(msg, check=False)
        nack = reply.nack(m.Error.OUT_OF_RANGE)
        r.item(f"SET_PARAMETERS {label}", nack is not None and nack.detail in fields,
               reply.text(), "NACK OUT_OF_RANGE (detail " +
               " or ".join(f"{i} = {names[i]}" for i in sorted(fields)) + ")")
    for mode in (9, 255):  # 8 is LOCKOUT since catalogue 1.1: transitions refuses it
        reply = ctx.command(m.SetMode(mode=mode), check=False)
        nack = reply.nack(m.Error.OUT_OF_RANGE)
        r.item(f"SET_MODE {mode}", nack is not None and nack.detail == 0, reply.text(),
               "NACK OUT_OF_RANGE (detail 0 = mode)")
    # nothing of the refused commands was applied
    hello = ctx.hello()
    got = next((x.msg for x in hello.before if isinstance(x.msg, m.Parameters)), None)
    r.item("parameters after the NACKs", got == d, "none (no PARAMETERS)" if got is None else
           ("the defaults" if got == d else repr(got)), "unchanged (the defaults)")
    tel = ctx.link.wait_telemetry(ctx.reply_timeout)
    r.item("mode after the NACKs", tel is not None and mode_of(tel) == int(Mode.IDLE),
           "no telemetry" if tel is None else mode_name(mode_of(tel)), "IDLE")

    # torque beyond the ceiling: clamped, no fault
    link = ctx.link
    link.keepalive_s = None
    reply = ctx.set_mode(int(Mode.TORQUE))
    if not reply.ack:
        r.item("SET_MODE TORQUE", False, reply.text(), "ACK")
    else:
        fault_mark = len(link.frames)

        sent: set[int] = set()

        def hold(torques: list[int], duration: float) -> tuple[list[m.Telemetry], list[Rx]]:
            mark = len(link.frames)
            sent.clear()
            end = time.monotonic() + duration
            while time.monotonic() < end:
                last = link.last_telemetry.seq if link.last_telemetry else 0
                sent.add(link.send(m.TorqueSetpoint(telemetry_seq=last, tendon_torque=torques)))
                link.run_for(0.01)
            frames = link.since(mark)
            return [t for _, t in telemetry_of(frames)], [
                x for x in frames if isinstance(x.msg, m.Nack | m.FaultEvent)]

        inside = d.pretension_floor + 500
        tel_in, bad_in = hold([inside] * 4, 0.15)
        clamped_in = [bool(t.status_flags & m.StatusFlag.TORQUE_CLAMPED) for t in tel_in[-5:]]
        r.item("in-range setpoint", bool(tel_in) and not any(clamped_in) and not bad_in,
               f"TORQUE_CLAMPED in {sum(clamped_in)} of the last {len(clamped_in)} frames"
               + (f"; {', '.join(describe(x) for x in bad_in)}" if bad_in else ""),
               "TORQUE_CLAMPED clear, no NACK")
        tel_out, bad_out = hold([32767] * 4, CLAMP_HOLD_S)
        modes = {t.mode for t in tel_out}
        faults = [x for x in link.since(fault_mark) if isinstance(x.msg, m.FaultEvent)]
        fault_flags = max((t.fault_flags for t in tel_out), default=0)
        peak = max((max(t.tendon_torque) for t in tel_out), default=0)
        ok = bool(tel_out) and modes == {int(Mode.TORQUE)} and not faults and \
            not fault_flags and not bad_out
        r.item("setpoint 3.2767 N*m (beyond the ceiling)", ok,
               f"modes {sorted(mode_name(x) for x in modes)}, {len(faults)} FAULT_EVENT, fault "
               f"flags 0x{fault_flags:04X}"
               + (f"; {', '.join(describe(x) for x in bad_out)}" if bad_out else ""),
               "still TORQUE, no NACK, no fault")
        # the torques themselves, not only the flag: at most the ceiling (plus the loop's
        # overshoot and the sensor's noise)
        ceiling = d.torque_ceiling
        late = [t for t in tel_out if (tel_out[-1].board_time_us - t.board_time_us) & U32
                <= CLAMP_SETTLED_US] if tel_out else []
        settled = max((sum(t.tendon_torque[i] for t in late) / len(late) for i in range(4)),
                      default=0.0) if late else math.nan
        ok = bool(late) and peak <= ceiling + CLAMP_PEAK_TOLERANCE and \
            settled <= ceiling + CLAMP_MEAN_TOLERANCE
        r.item("measured torques beyond the ceiling", ok,
               f"peak {peak * 1e-4:.3f} N*m, settled {settled * 1e-4:.3f} N*m (highest "
               f"tendon's mean over the last {CLAMP_SETTLED_US // 1000} ms)",
               f"peak <= {(ceiling + CLAMP_PEAK_TOLERANCE) * 1e-4:.3f}, settled <= "
               f"{(ceiling + CLAMP_MEAN_TOLERANCE) * 1e-4:.3f} N*m (ceiling "
               f"{ceiling * 1e-4:.3f} N*m)")
        # BRD-TEL-4: per tick on the setpoint in force, so every frame shows it. The setpoint
        # in force is the board's own report: a frame whose last_command_seq (BRD-TEL-5: the
        # last frame that fed the watchdog, here only these setpoints) names one of the
        # setpoints beyond the ceiling; frames sent before the first of them arrived (a slow
        # receive path: qemu's USART takes a byte per main-loop round trip) are not judged
        judged = [t for t in tel_out if t.last_command_seq in sent]
        without = sum(not t.status_flags & m.StatusFlag.TORQUE_CLAMPED for t in judged)
        r.item("TORQUE_CLAMPED beyond the ceiling", bool(judged) and without == 0,
               f"missing in {without} of {len(judged)} frames" if judged else
               f"no frame names one of the setpoints beyond the ceiling (last_command_seq) in "
               f"{len(tel_out)} frames",
               "set in every frame (per tick on the setpoint in force, BRD-TEL-4)")
        r.data["clamp_peak_torque_nm"] = peak * 1e-4
    ctx.set_mode(int(Mode.IDLE))
    if ctx.parameters != DOCUMENTED_DEFAULTS:
        ctx.set_parameters(DOCUMENTED_DEFAULTS)
    return r.result(f"{sum(i.status == 'PASS' for i in r.items)}/{len(r.items)} items as the spec")


def check_transitions(ctx: Context) -> CheckResult:
    r = Recorder("transitions", "every SET_MODE cell of the docs/firmware.md table from the "
                 "reachable modes: ACK (and the mode in telemetry) or NACK INVALID_TRANSITION "
                 "(detail = current mode); setpoints outside their mode NACK "
                 "NOT_ALLOWED_IN_MODE")
    err = ctx.baseline()
    if err:
        r.item("baseline", False, err, "session, IDLE, default parameters")
        return r.result(err)
    link = ctx.link
    link.keepalive_s = ctx.t(KEEPALIVE_PERIOD_S)  # moving modes: keep the watchdog fed
    cells_ok = cells = 0
    idle = int(Mode.IDLE)

    def reach(mode: int) -> str | None:
        back = ctx.set_mode(idle)
        if not back.ack:
            return f"SET_MODE IDLE: {back.text()}"
        if mode != idle:
            there = ctx.set_mode(mode)
            if not there.ack:
                return f"SET_MODE {mode_name(mode)} from IDLE: {there.text()}"
        return None

    for src in REACHABLE_MODES:
        for dst in ALL_MODES:
            label = f"{mode_name(src)} -> {mode_name(dst)}"
            allowed = dst in TRANSITIONS[src]
            want = "ACK" if allowed else f"NACK INVALID_TRANSITION (detail {src})"
            problem = reach(src)
            cells += 1
            if problem:
                r.item(label, False, f"cannot reach {mode_name(src)}: {problem}", want)
                continue
            reply = ctx.set_mode(dst)
            if allowed:
                tel = ctx.telemetry_after(reply)
                ok = reply.ack and tel is not None and mode_of(tel) == dst
                measured = reply.text() + ("" if not reply.ack else
                                           (", no telemetry" if tel is None else
                                            f", telemetry mode {mode_name(mode_of(tel))}"))
                want += f", telemetry mode {mode_name(dst)}"
            else:
                nack = reply.nack(m.Error.INVALID_TRANSITION)
                ok = nack is not None and nack.detail == src
                measured = reply.text()
            cells_ok += ok
            r.item(label, ok, measured, want)

    # setpoints and parameters outside their modes
    floor = DOCUMENTED_DEFAULTS.pretension_floor
    for mode in REACHABLE_MODES:
        problem = reach(mode)
        if problem:
            r.item(f"commands in {mode_name(mode)}", False, problem, "reach the mode")
            continue
        for cmd, allowed_in in (
                (m.TorqueSetpoint(0, [floor] * 4), {int(Mode.TORQUE)}),
                (m.VelocityCommand(0, [0] * 4), {int(Mode.VELOCITY)}),
                (m.SetParameters(*DOCUMENTED_DEFAULTS), PARAMETER_MODES)):
            label = f"{cmd.NAME} in {mode_name(mode)}"
            if isinstance(cmd, m.SetParameters):
                reply = ctx.command(cmd)
                if mode in allowed_in:
                    r.item(label, reply.ack, reply.text(), "ACK")
                else:
                    nack = reply.nack(m.Error.NOT_ALLOWED_IN_MODE)
                    r.item(label, nack is not None and nack.detail == mode, reply.text(),
                           f"NACK NOT_ALLOWED_IN_MODE (detail {mode})")
                continue
            if mode in allowed_in:
                reply = ctx.command(cmd, timeout=ctx.quiet_window)
                r.item(label, reply.rx is None, "no reply" if reply.rx is None else
                       reply.text(), "accepted silently (setpoints are not ACKed)")
            else:
                reply = ctx.command(cmd)
                nack = reply.nack(m.Error.NOT_ALLOWED_IN_MODE)
                r.item(label, nack is not None and nack.detail == mode, reply.text(),
                       f"NACK NOT_ALLOWED_IN_MODE (detail {mode})")
    link.keepalive_s = None
    ctx.set_mode(idle)
    r.data["cells"] = cells
    r.data["cells_as_table"] = cells_ok
    others = [i for i in r.items if "->" not in i.what]
    return r.result(f"{cells_ok}/{cells} transition cells and "
                    f"{sum(i.status == 'PASS' for i in others)}/{len(others)} command/mode "
                    "cases as the table")

