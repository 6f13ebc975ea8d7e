"""The tendon board's firmware: protocol dispatch, mode machine, watchdog, the inner torque loop.

Integer-only, as it would be flashed: every quantity is a raw catalogue unit (torque in
a tenth of a mN*m, motor angle in mrad, velocity in mrad per s, time in us). `tick()` runs
once per control period (1 kHz by default) from the board's timer interrupt, in this order:

1. read the host's bytes and dispatch complete frames;
2. read the sensors; calibrate the torques (offset and Q16 gain per channel);
3. detect faults (stuck or railed sensors, stalled motors, over-tension, the fault line); a
   fault episode counts toward the lockout (three within 60 s: LOCKOUT, motors off for good);
4. the host watchdog;
5. the mode's control law: the inner torque P loop of eq. 25 on the host's T_d, the INIT
   regulation to the pretension floor, the HOLD floor keeping, or the host's direct motor
   velocities (baselines, eq. 20 and 21);
6. the limits: tension floor and ceiling on setpoints, velocity limit, slew limit, and no
   winding in above the ceiling;
7. motor commands; telemetry every ceil(tick_rate over telemetry_rate)-th tick;
8. the tick's own duration and the missed-tick flag.

The safety rules R1-R5 (protocol/PROTOCOL.md, sections 4 and 5): FAULT and ESTOP are latched
until an explicit SET_MODE IDLE (R1), which is refused with NACK FAULT_PERSISTS while a latched
fault's cause persists (R2); LOCKOUT after LOCKOUT_FAULTS fault episodes within
LOCKOUT_WINDOW_MS, left only by a power cycle (R3); SET_PARAMETERS within the hardware limits
and a fixed over-tension trip (R4); at most one PONG per PONG_MIN_INTERVAL_US (R5).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from firmware_py import config as c
from firmware_py.config import FirmwareConfig
from firmware_py.core import _TORQUE_SENSOR_FLAGS, U32, E, F, FirmwareCore, S
from firmware_py.fixedpoint import div_trunc, mul_shift_round_sat16, sat_q15, wrap_i32
from firmware_py.hal import Hal
from firmware_py.modes import (
    BOOT,
    ESTOP,
    FAULT,
    HOLD,
    IDLE,
    INIT,
    LATCHED_MODES,
    LOCKOUT,
    PARAMETER_MODES,
    TORQUE,
    TORQUE_SETPOINT_MODES,
    VELOCITY,
    VELOCITY_COMMAND_MODES,
    WATCHDOG_MODES,
    mode_after,
    transition_allowed,
)
from protocol import messages as m
from protocol.base import Message
from protocol.catalogue import Direction
from protocol.handshake import version_error

__all__ = ["RESET_MAGIC", "Firmware", "FirmwareCore"]

RESET_MAGIC = m.RESET_MAGIC

_SLACK_FLAGS = (int(S.SLACK_T1), int(S.SLACK_T2), int(S.SLACK_T3), int(S.SLACK_T4))
_TORQUE_CLAMPED = int(S.TORQUE_CLAMPED)
_VELOCITY_SATURATED = int(S.VELOCITY_SATURATED)
_ZERO4: list[int] = [0, 0, 0, 0]
#: (min, max) hardware limits of the SET_PARAMETERS fields, in field order (R4)
_PARAMETER_LIMITS: tuple[tuple[int, int], ...] = tuple(
    m.PARAMETER_LIMITS[name] for name in m.SetParameters.FIELD_NAMES)

# When a host command is handled (the gate of its dispatch-table entry): before the range check
# and without a session (PING), after the range check without a session (HELLO), or after the
# range check within a session (every other command)
_ANYTIME, _NO_SESSION, _IN_SESSION = 0, 1, 2

#: one host command's handler: (frame seq, the message, board time in us)
Handler = Callable[[int, Any, int], None]


def _sat_u16(x: int) -> int:
    return 0xFFFF if x > 0xFFFF else (0 if x < 0 else x)


class Firmware(FirmwareCore):
    """One boot of the board's firmware. A reset makes a new instance (as a reboot would)."""

    def __init__(self, hal: Hal, config: FirmwareConfig | None = None) -> None:
        super().__init__(hal, config)
        #: message id -> (handler, gate): the host commands this firmware takes, and every
        #: board-to-host id (NACK WRONG_DIRECTION). Adding a host command is its catalogue
        #: entry and one handler here (a test checks that every host-to-board message of the
        #: catalogue has one). Bound at boot, so a subclass's override of a handler is the one
        #: dispatched.
        handlers: dict[int, tuple[Handler, int]] = {
            cls.MSG_ID: (self._on_board_to_host, _ANYTIME) for cls in m.MESSAGES_BY_ID.values()
            if cls.DIRECTION is Direction.BOARD_TO_HOST}
        handlers.update({
            m.Ping.MSG_ID: (self._on_ping, _ANYTIME),
            m.Hello.MSG_ID: (self._handle_hello, _NO_SESSION),
            m.TorqueSetpoint.MSG_ID: (self._on_torque_setpoint, _IN_SESSION),
            m.VelocityCommand.MSG_ID: (self._on_velocity_command, _IN_SESSION),
            m.Heartbeat.MSG_ID: (self._on_heartbeat, _IN_SESSION),
            m.SetMode.MSG_ID: (self._on_set_mode, _IN_SESSION),
            m.SetParameters.MSG_ID: (self._handle_set_parameters, _IN_SESSION),
            m.Reset.MSG_ID: (self._on_reset, _IN_SESSION),
        })
        self._handlers = handlers
        #: a message class outside the table (not of the catalogue): as if it were in it
        self._unlisted: tuple[Handler, int] = (self._on_unlisted, _ANYTIME)

    # ------------------------------------------------------------------------------------------
    # host commands
    # ------------------------------------------------------------------------------------------

    def _dispatch(self, seq: int, msg: Message, now: int) -> None:
        handler, gate = self._handlers.get(msg.MSG_ID, self._unlisted)
        if gate:
            err = msg.out_of_range()
            if err is not None:
                self._nack(msg.MSG_ID, seq, E.OUT_OF_RANGE, err.field_index)
                return
            if gate == _IN_SESSION and not self.session_open:
                self._nack(msg.MSG_ID, seq, E.NO_SESSION)
                return
        handler(seq, msg, now)

    def _on_board_to_host(self, seq: int, msg: Message, now: int) -> None:
        self._nack(msg.MSG_ID, seq, E.WRONG_DIRECTION)

    def _on_unlisted(self, seq: int, msg: Message, now: int) -> None:
        """A message class without a table entry: by its direction, then checked and ignored."""
        if msg.DIRECTION is Direction.BOARD_TO_HOST:
            self._on_board_to_host(seq, msg, now)
            return
        err = msg.out_of_range()
        if err is not None:
            self._nack(msg.MSG_ID, seq, E.OUT_OF_RANGE, err.field_index)
        elif not self.session_open:
            self._nack(msg.MSG_ID, seq, E.NO_SESSION)

    def _on_ping(self, seq: int, msg: m.Ping, now: int) -> None:
        # R5: telemetry has priority; at most one PONG per PONG_MIN_INTERVAL_US
        if (now - self._last_pong_us) & U32 >= m.PONG_MIN_INTERVAL_US:
            self._last_pong_us = now
            self.pongs_sent += 1
            self._send(m.Pong(token=msg.token, board_time_us=now))
        else:
            self.pongs_dropped += 1
            self._events |= S.PONG_DROPPED

    def _on_torque_setpoint(self, seq: int, msg: m.TorqueSetpoint, now: int) -> None:
        if self.mode not in TORQUE_SETPOINT_MODES:
            self._nack(msg.MSG_ID, seq, E.NOT_ALLOWED_IN_MODE, self.mode)
            return
        self.torque_setpoint = list(msg.tendon_torque)
        self._feed_watchdog(seq, now)
        self._note_reply(msg.telemetry_seq, now)

    def _on_velocity_command(self, seq: int, msg: m.VelocityCommand, now: int) -> None:
        if self.mode not in VELOCITY_COMMAND_MODES:
            self._nack(msg.MSG_ID, seq, E.NOT_ALLOWED_IN_MODE, self.mode)
            return
        self.velocity_command = list(msg.motor_velocity)
        self._feed_watchdog(seq, now)
        self._note_reply(msg.telemetry_seq, now)

    def _on_heartbeat(self, seq: int, msg: m.Heartbeat, now: int) -> None:
        self._feed_watchdog(seq, now)
        self._note_reply(msg.telemetry_seq, now)

    def _on_set_mode(self, seq: int, msg: m.SetMode, now: int) -> None:
        self._handle_set_mode(seq, msg.mode, now)

    def _on_reset(self, seq: int, msg: m.Reset, now: int) -> None:
        mid = msg.MSG_ID
        if self.mode == LOCKOUT:  # R3: only a power cycle leaves LOCKOUT
            self._nack(mid, seq, E.NOT_ALLOWED_IN_MODE, self.mode)
            return
        if msg.magic != RESET_MAGIC:
            self._nack(mid, seq, E.BAD_MAGIC)
            return
        self._send(m.Ack(command_id=mid, command_seq=seq))
        self.resetting = True  # BRD-RST-2: nothing more is handled or sent before the boot
        self.hal.request_reset()


    def _handle_hello(self, seq: int, msg: m.Hello, now: int) -> None:
        mine = (m.PROTOCOL_VERSION_MAJOR << 8) | m.PROTOCOL_VERSION_MINOR
        # section 6: another major is refused; the schema hash is compared only within one
        # major.minor (another minor of the same major is compatible by the versioning rule)
        error = version_error(msg.protocol_major, msg.protocol_minor, msg.schema_hash)
        if error:
            self._nack(msg.MSG_ID, seq, error, mine)
            self._send(self.board_info_message())
            return
        self.session_open = True
        if self.mode == BOOT:
            self.mode = IDLE  # the self test is done; a host is waiting, so finish booting now
        self._feed_watchdog(seq, now)
        self._send(self.board_info_message())
        self._send(self.parameters_message())
        self._send(m.Ack(command_id=msg.MSG_ID, command_seq=seq))

    def _handle_set_mode(self, seq: int, requested: int, now: int) -> None:
        mid = m.SetMode.MSG_ID
        current = self.mode
        if not transition_allowed(current, requested):
            self._nack(mid, seq, E.INVALID_TRANSITION, current)
            return
        clear = current in LATCHED_MODES and requested == IDLE
        if clear:
            # R2: the operator's clear, refused while a fault's cause persists; the fault
            # detection counters run on (a cause that comes back is a new fault episode)
            persists = self.persisting_causes()
            if persists:
                self.clears_refused += 1
                self._nack(mid, seq, E.FAULT_PERSISTS, persists)
                return
        self._feed_watchdog(seq, now)
        if requested == ESTOP:
            self.hal.set_motors_enabled(False)
        after = mode_after(current, requested)
        if after != current:
            if clear:
                self.fault_flags = 0
                self.hal.set_motors_enabled(True)
            if requested == TORQUE:
                # bumpless: hold the tensions there are until the host's first setpoint
                lo, hi = self.pretension_floor, self.torque_ceiling
                self.torque_setpoint = [lo if t < lo else (hi if t > hi else t)
                                        for t in self.torque]
            elif requested == VELOCITY:
                self.velocity_command = [0] * 4
            self.mode = after
        if requested != HOLD:
            self.watchdog_expired = False
        self._send(m.Ack(command_id=mid, command_seq=seq))

    def _handle_set_parameters(self, seq: int, msg: m.SetParameters, now: int) -> None:
        mid = msg.MSG_ID
        if self.mode not in PARAMETER_MODES:
            self._nack(mid, seq, E.NOT_ALLOWED_IN_MODE, self.mode)
            return
        # R4: the hardware limits of this board design, first bad field in field order
        for i, (lo, hi) in enumerate(_PARAMETER_LIMITS):
            v = msg[i]
            if v < lo or v > hi:
                self._nack(mid, seq, E.OUT_OF_RANGE, i)
                return
        if msg.pretension_floor > msg.torque_ceiling:
            self._nack(mid, seq, E.OUT_OF_RANGE, m.SetParameters.FIELD_NAMES.index(
                "pretension_floor"))
            return
        if msg.telemetry_rate_hz > self.config.tick_rate_hz:
            self._nack(mid, seq, E.OUT_OF_RANGE, m.SetParameters.FIELD_NAMES.index(
                "telemetry_rate_hz"))
            return
        self.inner_gain = msg.inner_gain
        self.torque_ceiling = msg.torque_ceiling
        self.pretension_floor = msg.pretension_floor
        self.velocity_limit = msg.velocity_limit
        self.slew_limit = msg.slew_limit
        self.telemetry_rate_hz = msg.telemetry_rate_hz
        self.watchdog_timeout_ms = msg.watchdog_timeout_ms
        self._derive_parameters()
        self._feed_watchdog(seq, now)
        self._send(m.Ack(command_id=mid, command_seq=seq))
        self._send(self.parameters_message())

    # ------------------------------------------------------------------------------------------
    # the tick
    # ------------------------------------------------------------------------------------------

    def service_uart(self, now: int | None = None) -> None:
        """Dispatches the complete frames received so far (also callable between ticks, as
        the UART's idle-line interrupt would)."""
        data = self.hal.uart_read()
        if data:
            t = self.hal.now_us() if now is None else now
            for seq, msg in self.decoder.feed(data):
                if self.resetting:  # BRD-RST-2: the bytes behind an accepted RESET are lost
                    break
                self._dispatch(seq, msg, t)

    def tick(self) -> None:
        """One control period (see the module docstring for the order)."""
        hal = self.hal
        t0 = hal.tick_timer_us()
        now = hal.now_us()
        period = self.period_us
        elapsed_ticks = 1
        slot = self._slot_us
        if slot is None:  # the first tick starts the grid
            self._slot_us = now
        else:
            # late by the time past this tick's slot on the grid (signed: one started before
            # its slot is not late); a period or more late: the ticks in between never ran
            slot = (slot + period) & U32
            late = (now - slot) & U32
            if late < 0x8000_0000 and late >= period:
                skipped = div_trunc(late, period)
                self.missed_ticks += skipped
                # the tick count follows the board clock, so telemetry stays on its time grid
                self.tick_count += skipped
                elapsed_ticks += skipped
                self._events |= S.MISSED_TICK
                slot = (slot + skipped * period) & U32
            self._slot_us = slot
        self.tick_count += 1

        # 1. host input
        self.service_uart(now)

        # 2. sensors and calibration: torque = (adc - offset) * gain_q16, rounded, saturated
        adc = hal.read_torque_adc()
        enc = hal.read_encoders()
        # one frame per telemetry period of the board clock, also when the tick of that
        # period was skipped (then the first tick after it sends)
        telemetry_index = div_trunc(self.tick_count, self.telemetry_divider)
        telemetry_tick = telemetry_index != self._telemetry_index
        if telemetry_tick:
            self._telemetry_index = telemetry_index
        if telemetry_tick:
            # the IMUs are read over I2C for telemetry only (the host runs the filters)
            self.imu_ee = hal.read_imu_ee()
            self.imu_base = hal.read_imu_base()
            self._check_imus(now)
        cfg = self.config
        off = cfg.torque_offset_counts
        gain = cfg.torque_gain_q16
        torque = self.torque = [
            sat_q15(((adc[0] - off[0]) * gain[0] + 0x8000) >> 16),
            sat_q15(((adc[1] - off[1]) * gain[1] + 0x8000) >> 16),
            sat_q15(((adc[2] - off[2]) * gain[2] + 0x8000) >> 16),
            sat_q15(((adc[3] - off[3]) * gain[3] + 0x8000) >> 16)]
        zero = self._encoder_zero
        mrad_q16 = cfg.encoder_mrad_per_count_q16
        self.position_mrad = [
            (wrap_i32(enc[0] - zero[0]) * mrad_q16 + 0x8000) >> 16,
            (wrap_i32(enc[1] - zero[1]) * mrad_q16 + 0x8000) >> 16,
            (wrap_i32(enc[2] - zero[2]) * mrad_q16 + 0x8000) >> 16,
            (wrap_i32(enc[3] - zero[3]) * mrad_q16 + 0x8000) >> 16]

        # 3. faults; 4. boot and watchdog
        self._detect_faults(adc, enc, now, elapsed_ticks)
        mode = self.mode
        if mode == BOOT and self.tick_count >= c.BOOT_TICKS:
            self.mode = mode = IDLE
            if not self.session_open:  # a HELLO during boot was answered with BOARD_INFO
                self._send(self.board_info_message())
        # BRD-WDG-2: fires at the first tick whose start is >= timeout after the feed's stamp
        if mode in WATCHDOG_MODES and (now - self._last_feed_us) & U32 >= \
                self.watchdog_timeout_ms * 1000:
            self.watchdog_expired = True
            self.mode = HOLD
            self._send(m.FaultEvent(board_time_us=now, fault_code=m.FaultCode.WATCHDOG,
                                    mode_before=mode, mode_after=HOLD,
                                    detail=(now - self._last_feed_us) & 0x7FFF_FFFF))
            mode = HOLD

        # 5. the mode's control law -> desired motor velocities (mrad/s)
        floor = self.pretension_floor
        ceiling = self.torque_ceiling
        k = self.inner_gain
        events = 0
        if mode == TORQUE:
            desired = []
            setpoint = self.torque_setpoint
            for i in range(4):
                target = setpoint[i]
                if target < floor:
                    target = floor
                    events |= _TORQUE_CLAMPED
                elif target > ceiling:
                    target = ceiling
                    events |= _TORQUE_CLAMPED
                # eq. 24-25: v = k_t,p * (T_d - T), Q4.12 gain on raw counts
                desired.append(mul_shift_round_sat16(k, sat_q15(target - torque[i]), 12))
        elif mode == INIT:
            desired = [mul_shift_round_sat16(k, sat_q15(floor - t), 12) for t in torque]
        elif mode == HOLD:
            # keep the floor; never wind out
            desired = [max(0, mul_shift_round_sat16(k, sat_q15(floor - t), 12)) for t in torque]
        elif mode == VELOCITY:
            desired = self.velocity_command
        elif mode == FAULT and self.fault_flags & F.OVER_TENSION:
            # over-tension relief: a tendon above the ceiling is paid out by the P law toward
            # the ceiling (never wound in; a channel whose sensor is itself faulty is left
            # still), so the cause goes away and the operator's clear can be accepted
            flags = self.fault_flags
            desired = [0 if flags & _TORQUE_SENSOR_FLAGS[i] else
                       min(0, mul_shift_round_sat16(k, sat_q15(ceiling - torque[i]), 12))
                       for i in range(4)]
        else:  # BOOT, IDLE, FAULT, ESTOP, LOCKOUT: stopped
            desired = _ZERO4

        # 6. limits
        out = self.motor_command
        if desired is not _ZERO4:
            vlim = self.velocity_limit
            slew = self.slew_per_tick
            for i in range(4):
                v = desired[i]
                if v > vlim:
                    v = vlim
                    events |= _VELOCITY_SATURATED
                elif v < -vlim:
                    v = -vlim
                    events |= _VELOCITY_SATURATED
                if v > 0 and torque[i] >= ceiling:
                    v = 0  # never wind in above the tension ceiling
                    events |= _TORQUE_CLAMPED
                prev = out[i]
                if v > prev + slew:
                    v = prev + slew
                    events |= _VELOCITY_SATURATED
                elif v < prev - slew:
                    v = prev - slew
                    events |= _VELOCITY_SATURATED
                # the hard bounds win over the slew ramp: a velocity limit just lowered by
                # SET_PARAMETERS, the ceiling, and HOLD's never-wind-out apply at once
                if v > vlim:
                    v = vlim
                elif v < -vlim:
                    v = -vlim
                if v > 0:
                    if torque[i] >= ceiling:
                        v = 0
                    elif mode == VELOCITY:
                        # the host's velocities are torque-blind: wind in no faster than a P law
                        # to the ceiling, so the servo's lag cannot carry a tendon past it
                        cap = mul_shift_round_sat16(c.CEILING_APPROACH_GAIN_Q12,
                                                    ceiling - torque[i], 12)
                        if v > cap:
                            v = cap
                            events |= _TORQUE_CLAMPED
                    elif mode == FAULT:
                        v = 0  # relief only pays out (the slew ramp may not wind in)
                elif v < 0 and mode == HOLD:
                    v = 0
                out[i] = v
        else:
            out[0] = out[1] = out[2] = out[3] = 0
        if events:
            self._events |= events

        # 7. motor commands and telemetry
        hal.set_motor_velocity(out)
        if telemetry_tick and mode != BOOT:
            self._send_telemetry(now)

        # 8. the tick's own duration
        duration = (hal.tick_timer_us() - t0) & U32
        self.last_tick_duration_us = duration
        if duration > self._max_tick_us:
            self._max_tick_us = duration
        if duration > period:
            self.missed_ticks += 1
            self._events |= S.MISSED_TICK

    def _send_telemetry(self, now: int) -> None:
        pos = self.position_mrad
        prev = self._position_at_telemetry
        scale = self.config.tick_rate_hz
        div = self.telemetry_divider
        self.velocity_mrad_s = [sat_q15(div_trunc((pos[i] - prev[i]) * scale, div))
                                for i in range(4)]
        self._position_at_telemetry = pos
        torque = self.torque
        status = self._events
        for i in range(4):
            if torque[i] < c.SLACK_THRESHOLD:
                status |= _SLACK_FLAGS[i]
        if self.watchdog_expired:
            status |= S.WATCHDOG_EXPIRED
        if self.session_open:
            status |= S.SESSION_OPEN
        if self.config.extra_capabilities & m.CapabilitiesFlag.LOCKSTEP:
            status |= S.LOCKSTEP
        self._events = 0
        ee = self.imu_ee
        base = self.imu_base
        msg = m.Telemetry.from_values((
            now & U32, *torque, *[sat_q15(p) for p in pos], *self.velocity_mrad_s,
            *ee, *base, self.mode, status & 0xFFFF, self.fault_flags & 0xFFFF,
            self.last_command_seq, _sat_u16((now - self._last_command_us) & U32),
            _sat_u16(self.round_trip_us), _sat_u16(self._max_tick_us),
            self.missed_ticks & 0xFFFF))
        self._max_tick_us = 0
        seq = self._send(msg)
        # the round trip starts when the frame goes to the UART (its board_time_us is the
        # sample's time, the tick's start)
        self._telemetry_sent_us[seq] = self.hal.now_us()
        self._telemetry_pending[seq] = True
        self.last_telemetry_seq = seq
        self.reply_pending = True
