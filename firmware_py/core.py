"""The firmware's state and what the tick and the host commands share: the parameters, the
output (frames, NACKs, faults, the lockout) and the fault detection (firmware_py.firmware runs
them: see its docstring for the tick's order and the safety rules R1-R5).

Integer-only, as it would be flashed: every quantity is a raw catalogue unit.
"""

from __future__ import annotations

from firmware_py import config as c
from firmware_py.config import FirmwareConfig
from firmware_py.fixedpoint import div_trunc
from firmware_py.hal import Hal
from firmware_py.modes import BOOT, ESTOP, FAULT, LOCKOUT
from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder, StreamDecoder

U32 = 0xFFFF_FFFF
S = m.StatusFlag
F = m.FaultFlag
E = m.Error

_TORQUE_SENSOR_FLAGS = (F.TORQUE_SENSOR_T1, F.TORQUE_SENSOR_T2, F.TORQUE_SENSOR_T3,
                        F.TORQUE_SENSOR_T4)
_IMU_FLAGS = (int(F.IMU_EE), int(F.IMU_BASE))
#: fault codes that are not fault episodes (they never count toward the lockout)
_NOT_EPISODES = (int(m.FaultCode.WATCHDOG), int(m.FaultCode.LOCKOUT))


class FirmwareCore:
    """One boot's state, parameters, output and fault detection (the base of `Firmware`)."""

    def __init__(self, hal: Hal, config: FirmwareConfig | None = None) -> None:

        self.hal = hal
        self.config = cfg = config or FirmwareConfig()
        self.period_us = div_trunc(1_000_000, cfg.tick_rate_hz)
        self.decoder = StreamDecoder()
        self.encoder = FrameEncoder()
        self.mode = BOOT
        self.reset_cause = hal.reset_cause()
        self.session_open = False
        #: an accepted RESET: the rest of this boot handles and sends nothing (BRD-RST-2)
        self.resetting = False
        # parameters in force (raw catalogue units)
        d = cfg.defaults
        self.inner_gain = d["inner_gain"]
        self.torque_ceiling = d["torque_ceiling"]
        self.pretension_floor = d["pretension_floor"]
        self.velocity_limit = d["velocity_limit"]
        self.slew_limit = d["slew_limit"]
        self.telemetry_rate_hz = d["telemetry_rate_hz"]
        self.watchdog_timeout_ms = d["watchdog_timeout_ms"]
        self.telemetry_divider = 1
        self.slew_per_tick = 1
        self.over_tension_trip = m.OVER_TENSION_TRIP
        self._derive_parameters()
        # setpoints and outputs
        self.torque_setpoint = [self.pretension_floor] * 4
        self.velocity_command = [0] * 4
        self.motor_command = [0] * 4
        # sensors (calibrated)
        self.torque = [0] * 4
        self.position_mrad = [0] * 4
        self.velocity_mrad_s = [0] * 4
        self.imu_ee = [0] * 6
        self.imu_base = [0] * 6
        self._encoder_zero = list(hal.read_encoders())
        self._position_at_telemetry = [0] * 4
        # status bits that are events since the last telemetry
        self._events = 0
        self.fault_flags = 0
        # watchdog and host command bookkeeping
        self._last_feed_us = hal.now_us()
        self.watchdog_expired = False
        self.last_command_seq = 0
        self._last_command_us = self._last_feed_us
        self._telemetry_sent_us = [0] * 256
        self._telemetry_pending = [False] * 256
        self.round_trip_us = 0
        self.last_telemetry_seq: int | None = None
        #: True from sending a TELEMETRY frame until a command names it (lockstep waits on it)
        self.reply_pending = False
        # tick bookkeeping
        self.tick_count = 0
        self._telemetry_index = 0
        self.missed_ticks = 0
        self._max_tick_us = 0
        self.last_tick_duration_us = 0
        #: the tick timer's grid: the slot of the last tick run (None before the first tick)
        self._slot_us: int | None = None
        # fault detection state
        self._adc_last = [-1] * 4
        self._adc_same = [0] * 4
        self._adc_rail = [0] * 4
        self._imu_last: list[list[int]] = [[], []]
        self._imu_same = [0, 0]
        self._enc_last = list(self._encoder_zero)
        self._enc_still = [0] * 4
        # the lockout (R3): tick counts of the last fault episodes (the tick count follows the
        # board clock, skipped ticks included; a C port's uint32 of it wraps after 49 days)
        self._episode_ticks: list[int] = []
        self._lockout_window_ticks = div_trunc(m.LOCKOUT_WINDOW_MS * cfg.tick_rate_hz, 1000)
        #: fault episodes since boot (FAULT_EVENTs raised while no fault flag was latched)
        self.fault_episodes = 0
        #: SET_MODE IDLE clears refused with NACK FAULT_PERSISTS since boot
        self.clears_refused = 0
        # PONG rate limit (R5): the first PING is answered at once
        self._last_pong_us = (self._last_feed_us - m.PONG_MIN_INTERVAL_US) & U32
        self.pongs_sent = 0
        #: PINGs left unanswered by the PONG rate limit since boot
        self.pongs_dropped = 0

    # ------------------------------------------------------------------------------------------
    # parameters
    # ------------------------------------------------------------------------------------------

    def _derive_parameters(self) -> None:
        rate = self.config.tick_rate_hz
        self.telemetry_divider = max(1, div_trunc(rate + self.telemetry_rate_hz - 1,
                                                  self.telemetry_rate_hz))
        # 0.1 rad/s^2 -> mrad/s per tick
        self.slew_per_tick = max(1, div_trunc(self.slew_limit * 100, rate))
        # R4: a measured torque above this raises OVER_TENSION whatever the parameters say
        self.over_tension_trip = min(self.torque_ceiling + c.OVER_TENSION_MARGIN,
                                     m.OVER_TENSION_TRIP)

    def parameters_message(self) -> m.Parameters:
        return m.Parameters(
            inner_gain=self.inner_gain, torque_ceiling=self.torque_ceiling,
            pretension_floor=self.pretension_floor, velocity_limit=self.velocity_limit,
            slew_limit=self.slew_limit, telemetry_rate_hz=self.telemetry_rate_hz,
            watchdog_timeout_ms=self.watchdog_timeout_ms)

    def board_info_message(self) -> m.BoardInfo:
        cfg = self.config
        return m.BoardInfo(
            protocol_major=m.PROTOCOL_VERSION_MAJOR, protocol_minor=m.PROTOCOL_VERSION_MINOR,
            schema_hash=m.SCHEMA_HASH, firmware_version=cfg.firmware_version,
            board_id=self.hal.board_uid() & U32,
            capabilities=cfg.capabilities | cfg.extra_capabilities,
            tick_rate_hz=cfg.tick_rate_hz, telemetry_rate_hz=self.telemetry_rate_hz,
            watchdog_timeout_ms=self.watchdog_timeout_ms, reset_cause=self.reset_cause)

    # ------------------------------------------------------------------------------------------
    # output
    # ------------------------------------------------------------------------------------------

    def _send(self, msg: Message) -> int:
        """Queues one frame; returns its sequence number. A full TX queue drops it (counted);
        the dropped frame keeps its number (BRD-SEQ-2). After an accepted RESET: nothing."""
        seq = self.encoder.seq
        if self.resetting:
            return seq
        if not self.hal.uart_write(self.encoder.encode(msg)):
            self._events |= S.TX_OVERFLOW
        return seq

    def _nack(self, msg_id: int, seq: int, error: int, detail: int = 0) -> None:
        self._send(m.Nack(command_id=msg_id, command_seq=seq, error=error, detail=detail & 0xFFFF))

    def _raise_fault(self, flag: int, code: int, detail: int, now: int) -> None:
        """Latches a fault bit; on its rising edge sends FAULT_EVENT and enters FAULT (ESTOP for
        the fault line; LOCKOUT stays LOCKOUT). A fault raised while no fault flag was latched
        is a fault episode: the third within the lockout window enters LOCKOUT."""
        if self.fault_flags & flag:
            return
        episode = self.fault_flags == 0 and code not in _NOT_EPISODES
        self.fault_flags |= flag
        before = self.mode
        if before == LOCKOUT:
            episode = False
        elif code == m.FaultCode.ESTOP_LINE:
            self.mode = ESTOP
            self.hal.set_motors_enabled(False)
        elif before != ESTOP:
            self.mode = FAULT
        self._send(m.FaultEvent(board_time_us=now, fault_code=code, mode_before=before,
                                mode_after=self.mode, detail=detail))
        if episode:
            self._count_episode(now)

    def _count_episode(self, now: int) -> None:
        """R3: counts a fault episode; LOCKOUT_FAULTS of them within the window -> LOCKOUT."""
        t = self.tick_count
        window = self._lockout_window_ticks
        recent = [x for x in self._episode_ticks if t - x <= window]
        recent.append(t)
        self.fault_episodes += 1
        if len(recent) >= m.LOCKOUT_FAULTS:
            self._enter_lockout(len(recent), now)
        self._episode_ticks = recent[-(m.LOCKOUT_FAULTS - 1):]

    def _enter_lockout(self, episodes: int, now: int) -> None:
        """Motors off for good: no command leaves LOCKOUT, only a power cycle."""
        before = self.mode
        self.mode = LOCKOUT
        self.hal.set_motors_enabled(False)
        out = self.motor_command
        out[0] = out[1] = out[2] = out[3] = 0
        self.hal.set_motor_velocity(out)
        self._send(m.FaultEvent(board_time_us=now, fault_code=m.FaultCode.LOCKOUT,
                                mode_before=before, mode_after=LOCKOUT, detail=episodes))

    def persisting_causes(self) -> int:
        """R2: the fault-flag bits whose cause is present now (a clear is refused while any
        is): a torque ADC identical for SENSOR_STUCK_TICKS or at a rail, an IMU identical for
        IMU_STUCK_SAMPLES, a measured torque above the over-tension trip, the fault line.
        A motor stall cannot be seen with the motors stopped: never persists."""
        bits = 0
        same = self._adc_same
        rail = self._adc_rail
        for i in range(4):
            if same[i] >= c.SENSOR_STUCK_TICKS or rail[i]:
                bits |= _TORQUE_SENSOR_FLAGS[i]
        for k in range(2):
            if self._imu_same[k] >= c.IMU_STUCK_SAMPLES:
                bits |= _IMU_FLAGS[k]
        if max(self.torque) > self.over_tension_trip:
            bits |= F.OVER_TENSION
        if self.hal.fault_line():
            bits |= F.ESTOP_LINE
        return bits

    # ------------------------------------------------------------------------------------------
    # input
    # ------------------------------------------------------------------------------------------

    def _note_reply(self, telemetry_seq: int, now: int) -> None:
        if self._telemetry_pending[telemetry_seq]:
            self._telemetry_pending[telemetry_seq] = False
            self.round_trip_us = (now - self._telemetry_sent_us[telemetry_seq]) & U32
            if telemetry_seq == self.last_telemetry_seq:
                self.reply_pending = False

    def _feed_watchdog(self, seq: int, now: int) -> None:
        self._last_feed_us = now
        self.last_command_seq = seq
        self._last_command_us = now


    # ------------------------------------------------------------------------------------------
    # fault detection
    # ------------------------------------------------------------------------------------------

    def _check_imus(self, now: int) -> None:
        """An IMU whose six registers repeat exactly is stuck (a live one always shows noise)."""
        imu_last = self._imu_last
        for k, sample in enumerate((self.imu_ee, self.imu_base)):
            if sample == imu_last[k]:
                self._imu_same[k] += 1
                if self._imu_same[k] >= c.IMU_STUCK_SAMPLES:
                    flag, code = ((F.IMU_EE, m.FaultCode.IMU_EE) if k == 0
                                  else (F.IMU_BASE, m.FaultCode.IMU_BASE))
                    self._raise_fault(flag, code, 0, now)
            else:
                self._imu_same[k] = 0
                imu_last[k] = sample

    def _detect_faults(self, adc: list[int], enc: list[int], now: int, ticks: int) -> None:
        """`ticks`: board ticks since the last run (1, or more after skipped ticks), so the
        detection windows are board time, as if the skipped ticks had read the same."""
        same = self._adc_same
        rail = self._adc_rail
        last = self._adc_last
        stuck_ticks = c.SENSOR_STUCK_TICKS
        for i in range(4):
            a = adc[i]
            if a == last[i]:
                same[i] += ticks
                if same[i] >= stuck_ticks:
                    self._raise_fault(_TORQUE_SENSOR_FLAGS[i], m.FaultCode.TORQUE_SENSOR, i, now)
            else:
                same[i] = 0
                last[i] = a
            if a <= 0 or a >= 4095:
                rail[i] += ticks
                if rail[i] >= c.SENSOR_RAIL_TICKS:
                    self._raise_fault(_TORQUE_SENSOR_FLAGS[i], m.FaultCode.TORQUE_SENSOR, i, now)
            elif rail[i]:
                rail[i] = 0
        torque = self.torque
        if max(torque) > self.over_tension_trip:
            i = torque.index(max(torque))
            self._raise_fault(F.OVER_TENSION, m.FaultCode.OVER_TENSION, i, now)
        enc_last = self._enc_last
        moved = enc != enc_last
        still = self._enc_still
        cmd = self.motor_command
        lo, hi = -c.STALL_MIN_COMMAND, c.STALL_MIN_COMMAND
        for i in range(4):
            v = cmd[i]
            if (v >= hi or v <= lo) and enc[i] == enc_last[i]:
                still[i] += ticks
                if still[i] >= c.STALL_TICKS:
                    self._raise_fault(F.MOTOR_STALL, m.FaultCode.MOTOR_STALL, i, now)
            elif still[i]:
                still[i] = 0
        if moved:
            self._enc_last = list(enc)
        if self.hal.fault_line():
            self._raise_fault(F.ESTOP_LINE, m.FaultCode.ESTOP_LINE, 0, now)
