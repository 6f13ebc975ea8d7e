"""Deliberately defective boards, to show that `aecom-conformance` catches what it claims to.

    aecom-board --defect no-watchdog              # the host watchdog never fires
    aecom-board --defect bad-seq --defect bad-crc # defects combine

Each defect wraps the real firmware from the outside (a subclass of `firmware_py`'s `Firmware`
and of its frame encoder, built by a subclass of `EmulatedBoard`); `firmware_py` itself has no
test hooks and stays what would be flashed.

- `no-watchdog`: the host watchdog never expires (no HOLD, no FAULT_EVENT WATCHDOG); the
  `watchdog` check fails.
- `bad-seq`: the TX frame counter skips a number every `SEQ_SKIP_EVERY` frames; `sequence`.
- `bad-crc`: every `CRC_CORRUPT_EVERY`-th frame goes out with a wrong CRC; `integrity`.
- `no-nack`: out-of-range commands are ACKed (and dropped) instead of NACK OUT_OF_RANGE;
  `out-of-range`.
- `flags-clamp-without-clamping`: TORQUE_CLAMPED set, the setpoint beyond the ceiling driven
  anyway (no over-tension fault either); `out-of-range`.
- `ignores-velocity-limit`, `ignores-slew-limit`: the motors get the host's velocity (still
  slew-limited, resp. still velocity-limited); `velocity-limit`, `slew-limit`.
- `hold-winds-out`: HOLD regulates to the floor both ways; `hold`.
- `watchdog-late`, `watchdog-early`: the watchdog fires WATCHDOG_SHIFT_US after (before) its
  timeout; `watchdog`.
- `clears-latch-while-cause-persists`: SET_MODE IDLE out of FAULT/ESTOP always clears;
  `stuck-sensor` (with a stuck sensor).
- `accepts-parameters-beyond-limits`: SET_PARAMETERS checks the wire ranges only; `limits`.
- `no-lockout`: never enters LOCKOUT; `lockout` (with a stalled motor).
- `pong-flood-starves-telemetry`: every PING answered at once; `ping-flood`.

One defect per requirement of protocol/PROTOCOL.md that a check verifies (BREAKS: defect ->
the requirement IDs it breaks; tests/aecom/test_conformance_defects.py runs each against the
checks covering them, bench/bench_conformance_matrix.py every defect against every check):
`bad-resync`, `seq-not-consumed-on-drop`, `telemetry-divider-floor`, `clock-fast`,
`slack-inverted`, `clamp-flag-per-setpoint`, `saturation-flag-missing`,
`last-command-seq-frozen`, `bad-boot`, `no-session-check`, `hello-resets-mode`,
`strict-schema`, `wrong-schema-hash`, `wrong-nack-precedence`, `wrong-nack-detail`,
`nack-feeds-watchdog`, `acks-setpoints`, `ping-feeds-watchdog`, `watchdog-flag-not-kept`,
`watchdog-in-idle`, `watchdog-detail-zero`, `reset-ignores-magic`, `reset-keeps-parameters`,
`pong-wrong-token`, `idle-refuses-hold`, `setpoint-in-any-mode`, `not-bumpless`,
`velocity-entry-keeps-command`, `init-stops`, `latch-leaks`, `estop-never-clears`,
`accepts-floor-above-ceiling` (DEFECTS says what each does).

The defects patch the firmware through its methods and its HAL, so they hold whether or not
the firmware implements the safety rules (they then undo them).
"""

from __future__ import annotations

__all__ = ["BOARD_ARGS", "BREAKS", "DEFECTS", "MUST_FAIL", "DefectiveBoard", "DefectiveFirmware",
           "defects_table", "make_board"]

from typing import Any

from firmware_py.config import FirmwareConfig
from firmware_py.firmware import Firmware
from firmware_py.hal import Hal
from firmware_py.modes import PARAMETER_MODES
from protocol import messages as m
from protocol.base import Message
from protocol.catalogue import Direction
from protocol.framing import DecoderStats, FrameEncoder, crc16
from sim_board.board import EmulatedBoard
from sim_board.defect_table import (
    BOARD_ARGS,
    BREAKS,
    CRC_CORRUPT_EVERY,
    DEFECTS,
    MUST_FAIL,
    SEQ_SKIP_EVERY,
    WATCHDOG_SHIFT_US,
    defects_table,
)
from sim_board.plant_params import PlantParams

_LOCKOUT = int(m.Mode.LOCKOUT)
_M = m.Mode
_S = m.StatusFlag
_U32 = 0xFFFF_FFFF
_RESET_MAGIC = m.RESET_MAGIC
_MOVING = frozenset(int(x) for x in (m.Mode.INIT, m.Mode.TORQUE, m.Mode.VELOCITY))

class DefectiveEncoder(FrameEncoder):
    """The firmware's TX framing with a counter that skips and/or CRCs that break."""

    def __init__(self, *, skip_every: int = 0, corrupt_every: int = 0) -> None:
        super().__init__()
        self.skip_every = skip_every
        self.corrupt_every = corrupt_every
        self.frames = 0

    def encode(self, msg: Message, *, check: bool = True) -> bytes:
        frame = super().encode(msg, check=check)
        self.frames += 1
        if self.skip_every and self.frames % self.skip_every == 0:
            self.seq = (self.seq + 1) & 0xFF  # the next frame's number is one too far
        if self.corrupt_every and self.frames % self.corrupt_every == 0:
            frame = frame[:-1] + bytes((frame[-1] ^ 0x5A,))
        return frame


class NaiveDecoder:
    """bad-resync: a decoder that, after a rejected candidate, skips the whole claimed frame
    (the resync bug of many MAVLink parsers; PROTOCOL.md section 2 forbids it)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = DecoderStats()

    def feed(self, data: bytes) -> list[tuple[int, Message]]:
        buf = self._buf
        buf += data
        self.stats.bytes_in += len(data)
        out: list[tuple[int, Message]] = []
        while True:
            start = buf.find(bytes((m.MAGIC,)))
            if start < 0:
                buf.clear()
                return out
            del buf[:start]
            if len(buf) < 4:
                return out
            length, seq, mid = buf[1], buf[2], buf[3]
            cls = m.MESSAGES_BY_ID.get(mid)
            if len(buf) < 6 + length:
                if cls is not None and length == cls.PAYLOAD_SIZE:
                    return out  # wait for the rest
                if length > m.MAX_PAYLOAD_SIZE:
                    del buf[:1]
                    continue
                return out
            frame = bytes(buf[:6 + length])
            del buf[:6 + length]  # the bug: the claimed length goes, whatever it held
            if cls is None or length != cls.PAYLOAD_SIZE or \
                    crc16(frame[:-2]) != int.from_bytes(frame[-2:], "little"):
                continue
            out.append((seq, cls.decode_payload(frame, 4)))


class MotorPatch:
    """The firmware's HAL with the motor output rewritten by the motion defects."""

    def __init__(self, hal: Hal) -> None:
        self._hal = hal
        self.firmware: DefectiveFirmware | None = None
        self._out = [0, 0, 0, 0]

    def __getattr__(self, name: str) -> Any:
        return getattr(self._hal, name)

    def set_motor_velocity(self, velocity_mrad_s: list[int]) -> None:
        fw = self.firmware
        out = list(velocity_mrad_s)
        if fw is not None:
            out = fw.patched_output(out, self._out)
        self._out = list(out)
        self._hal.set_motor_velocity(out)


class DefectiveFirmware(Firmware):
    """The reference firmware with the named defects."""

    def __init__(self, hal: Hal, config: FirmwareConfig | None, defects: frozenset[str]
                 ) -> None:
        self.defects = defects
        self._motor_patch = MotorPatch(hal)
        super().__init__(self._motor_patch if self._patches_motors() else hal, config)
        self._motor_patch.firmware = self
        self._fed = False
        self._setpoint_since_telemetry = False
        self._watchdog_shown = False
        self._boot_telemetry_sent = False
        if "bad-resync" in defects:
            self.decoder = NaiveDecoder()  # type: ignore[assignment]
        if "bad-seq" in defects or "bad-crc" in defects:
            self.encoder = DefectiveEncoder(
                skip_every=SEQ_SKIP_EVERY if "bad-seq" in defects else 0,
                corrupt_every=CRC_CORRUPT_EVERY if "bad-crc" in defects else 0)

    def _patches_motors(self) -> bool:
        return bool(self.defects & {"flags-clamp-without-clamping", "ignores-velocity-limit",
                                    "ignores-slew-limit", "hold-winds-out", "init-stops"})

    # the motion defects: the motor output recomputed from the firmware's state
    def patched_output(self, out: list[int], prev: list[int]) -> list[int]:
        d = self.defects
        mode = self.mode
        k = self.inner_gain
        if "flags-clamp-without-clamping" in d and mode == int(m.Mode.TORQUE):
            sp = self.torque_setpoint
            if any(x > self.torque_ceiling for x in sp):
                self._events |= m.StatusFlag.TORQUE_CLAMPED
                out = [_lim((k * (sp[i] - self.torque[i])) >> 12, self.velocity_limit)
                       for i in range(4)]
        if "init-stops" in d and mode == int(_M.INIT):
            out = [0, 0, 0, 0]
        if "hold-winds-out" in d and mode == int(m.Mode.HOLD):
            floor = self.pretension_floor
            out = [_lim((k * (floor - t)) >> 12, self.velocity_limit) for t in self.torque]
        if mode == int(m.Mode.VELOCITY) and d & {"ignores-velocity-limit", "ignores-slew-limit"}:
            cmd = list(self.velocity_command)
            vlim = self.velocity_limit
            slew = self.slew_per_tick
            out = []
            for i in range(4):
                v = cmd[i]
                if "ignores-velocity-limit" not in d:
                    v = _lim(v, vlim)
                if "ignores-slew-limit" not in d:
                    v = max(prev[i] - slew, min(prev[i] + slew, v))
                out.append(v)
        return out

    def _derive_parameters(self) -> None:
        super()._derive_parameters()
        if "telemetry-divider-floor" in self.defects:
            self.telemetry_divider = max(1, self.config.tick_rate_hz // self.telemetry_rate_hz)

    def board_info_message(self) -> m.BoardInfo:
        info = super().board_info_message()
        if "wrong-schema-hash" in self.defects:
            values = info.to_dict()
            values["schema_hash"] = m.SCHEMA_HASH ^ 1
            info = m.BoardInfo(**values)
        return info

    def tick(self) -> None:
        d = self.defects
        if "bad-boot" in d and self.mode == int(_M.BOOT) and not self._boot_telemetry_sent:
            self._boot_telemetry_sent = True
            self._send_telemetry(self.hal.now_us())
        if "watchdog-in-idle" in d and self.mode == int(_M.IDLE) and self.session_open:
            now = self.hal.now_us()
            elapsed = (now - self._last_feed_us) & _U32
            if elapsed >= self.watchdog_timeout_ms * 1000:
                self._send(m.FaultEvent(now, m.FaultCode.WATCHDOG, int(_M.IDLE), int(_M.HOLD),
                                        elapsed & 0x7FFF_FFFF))
                self.mode = int(_M.HOLD)
                self.watchdog_expired = True
        if "no-watchdog" in d:
            self._last_feed_us = self.hal.now_us()  # as if the host had just fed it
        real = self._last_feed_us
        shifted = False
        if d & {"watchdog-late", "watchdog-early"} and self.mode in _MOVING:
            now = self.hal.now_us()
            limit = self.watchdog_timeout_ms * 1000
            elapsed = (now - real) & 0xFFFF_FFFF
            if "watchdog-late" in d and limit - 1000 < elapsed <= limit + WATCHDOG_SHIFT_US:
                self._last_feed_us = (now - limit + 1000) & 0xFFFF_FFFF  # not yet
                shifted = True
            if "watchdog-early" in d and limit - WATCHDOG_SHIFT_US <= elapsed:
                self._last_feed_us = (now - limit - 1000) & 0xFFFF_FFFF  # already
                shifted = True
        self._fed = False
        super().tick()
        if shifted and not self._fed:
            self._last_feed_us = real
        if "no-lockout" in d:
            self._unlock()

    def _feed_watchdog(self, seq: int, now: int) -> None:
        self._fed = True
        super()._feed_watchdog(seq, now)

    def _nack(self, msg_id: int, seq: int, error: int, detail: int = 0) -> None:
        if "no-nack" in self.defects and error == m.Error.OUT_OF_RANGE:
            self._send(m.Ack(command_id=msg_id, command_seq=seq))  # "fine", and drops it
            return
        if "wrong-nack-detail" in self.defects and error == m.Error.BAD_MAGIC:
            detail = 0x5253
        super()._nack(msg_id, seq, error, detail)
        if "nack-feeds-watchdog" in self.defects and self.session_open:
            self._feed_watchdog(seq, self.hal.now_us())

    def _raise_fault(self, flag: int, code: int, detail: int, now: int) -> None:
        if "flags-clamp-without-clamping" in self.defects and code in (
                m.FaultCode.OVER_TENSION, m.FaultCode.MOTOR_STALL):
            return
        super()._raise_fault(flag, code, detail, now)
        if "no-lockout" in self.defects:
            self._unlock()

    def _telemetry_patched(self, msg: m.Telemetry) -> m.Telemetry:
        d = self.defects
        v = msg.to_dict()
        status = v["status_flags"]
        if "clock-fast" in d:
            v["board_time_us"] = (v["board_time_us"] * 21 // 20) & _U32
        if "slack-inverted" in d:
            status ^= 0xF
        if "clamp-flag-per-setpoint" in d:
            if not self._setpoint_since_telemetry:
                status &= ~int(_S.TORQUE_CLAMPED)
            self._setpoint_since_telemetry = False
        if "saturation-flag-missing" in d:
            status &= ~int(_S.VELOCITY_SATURATED)
        if "last-command-seq-frozen" in d:
            v["last_command_seq"] = 0
        if "watchdog-flag-not-kept" in d:
            if status & _S.WATCHDOG_EXPIRED:
                if self._watchdog_shown:
                    status &= ~int(_S.WATCHDOG_EXPIRED)
                self._watchdog_shown = True
            else:
                self._watchdog_shown = False
        v["status_flags"] = status
        return m.Telemetry(**v)

    def _send(self, msg: Message) -> int:
        d = self.defects
        if isinstance(msg, m.Telemetry) and d & {
                "clock-fast", "slack-inverted", "clamp-flag-per-setpoint",
                "saturation-flag-missing", "last-command-seq-frozen", "watchdog-flag-not-kept"}:
            msg = self._telemetry_patched(msg)
        if "watchdog-detail-zero" in d and isinstance(msg, m.FaultEvent) and \
                msg.fault_code == m.FaultCode.WATCHDOG:
            msg = m.FaultEvent(msg.board_time_us, msg.fault_code, msg.mode_before,
                               msg.mode_after, 0)
        if "pong-wrong-token" in d and isinstance(msg, m.Pong):
            msg = m.Pong(token=msg.token ^ 1, board_time_us=msg.board_time_us)
        if "seq-not-consumed-on-drop" in d and not self.resetting:
            seq = self.encoder.seq
            if not self.hal.uart_write(self.encoder.encode(msg)):
                self._events |= _S.TX_OVERFLOW
                self.encoder.seq = seq  # the defect: the next frame takes this number
            return seq
        if "no-lockout" in self.defects and isinstance(msg, m.FaultEvent):
            if msg.fault_code == m.FaultCode.LOCKOUT:
                return self.encoder.seq
            if msg.mode_after == _LOCKOUT:
                msg = m.FaultEvent(msg.board_time_us, msg.fault_code, msg.mode_before,
                                   int(m.Mode.FAULT), msg.detail)
        if "no-lockout" in self.defects and isinstance(msg, m.Telemetry):
            self._unlock()
        return super()._send(msg)

    def _unlock(self) -> None:
        if self.mode == _LOCKOUT:
            self.mode = int(m.Mode.FAULT)

    def _dispatch(self, seq: int, msg: Message, now: int) -> None:
        d = self.defects
        if "no-lockout" in d:
            self._unlock()
        if "pong-flood-starves-telemetry" in d and isinstance(msg, m.Ping):
            self._send(m.Pong(token=msg.token, board_time_us=now))
            return
        to_board = msg.DIRECTION is Direction.HOST_TO_BOARD
        if isinstance(msg, m.TorqueSetpoint):
            self._setpoint_since_telemetry = True
        if "wrong-nack-precedence" in d and to_board:
            if not self.session_open and not isinstance(msg, m.Hello | m.Ping):
                self._nack(msg.MSG_ID, seq, m.Error.NO_SESSION)
                return
            if isinstance(msg, m.SetParameters) and self.mode not in PARAMETER_MODES and \
                    msg.out_of_range() is None:
                for i, name in enumerate(m.SetParameters.FIELD_NAMES):
                    lo, hi = m.PARAMETER_LIMITS[name]
                    if not lo <= msg[i] <= hi:
                        self._nack(msg.MSG_ID, seq, m.Error.OUT_OF_RANGE, i)
                        return
        if "reset-ignores-magic" in d and isinstance(msg, m.Reset):
            msg = m.Reset(magic=_RESET_MAGIC)
        if "setpoint-in-any-mode" in d and isinstance(msg, m.TorqueSetpoint) and \
                self.session_open and self.mode == int(_M.VELOCITY) and msg.out_of_range() is None:
            self.torque_setpoint = list(msg.tendon_torque)
            self._feed_watchdog(seq, now)
            return
        if "no-session-check" in d and to_board and not self.session_open and \
                not isinstance(msg, m.Hello | m.Ping):
            self.session_open = True
            try:
                super()._dispatch(seq, msg, now)
            finally:
                self.session_open = False
            return
        super()._dispatch(seq, msg, now)
        if "acks-setpoints" in d and isinstance(msg, m.TorqueSetpoint) and self.session_open \
                and self.mode == int(_M.TORQUE):
            self._send(m.Ack(command_id=msg.MSG_ID, command_seq=seq))
        if "ping-feeds-watchdog" in d and isinstance(msg, m.Ping) and self.session_open:
            self._feed_watchdog(seq, now)
        if "no-lockout" in d:
            self._unlock()

    def _handle_hello(self, seq: int, msg: m.Hello, now: int) -> None:
        d = self.defects
        if "strict-schema" in d and msg.protocol_major == m.PROTOCOL_VERSION_MAJOR and \
                msg.schema_hash != m.SCHEMA_HASH:
            mine = (m.PROTOCOL_VERSION_MAJOR << 8) | m.PROTOCOL_VERSION_MINOR
            self._nack(msg.MSG_ID, seq, m.Error.SCHEMA_MISMATCH, mine)
            self._send(self.board_info_message())
            return
        was_open = self.session_open
        super()._handle_hello(seq, msg, now)
        if "hello-resets-mode" in d and was_open and self.session_open and \
                self.mode not in (int(_M.FAULT), int(_M.ESTOP), _LOCKOUT):
            self.mode = int(_M.IDLE)

    def _handle_set_mode(self, seq: int, requested: int, now: int) -> None:
        if "clears-latch-while-cause-persists" in self.defects and requested == int(
                m.Mode.IDLE) and self.mode in (int(m.Mode.FAULT), int(m.Mode.ESTOP)):
            # the clear as it was before the latch rule: whatever persists
            self.fault_flags = 0
            # ...and the detection windows start over, as the pre-latch firmware did
            self._adc_same = [0] * 4
            self._adc_rail = [0] * 4
            self._imu_same = [0, 0]
            self._enc_still = [0] * 4
            self.hal.set_motors_enabled(True)
            self.mode = int(m.Mode.IDLE)
            self.watchdog_expired = False
            self._feed_watchdog(seq, now)
            self._send(m.Ack(command_id=m.SetMode.MSG_ID, command_seq=seq))
            return
        d = self.defects
        current = self.mode
        mid = m.SetMode.MSG_ID
        if "idle-refuses-hold" in d and current == int(_M.IDLE) and requested == int(_M.HOLD):
            self._nack(mid, seq, m.Error.INVALID_TRANSITION, current)
            return
        if "estop-never-clears" in d and current == int(_M.ESTOP) and \
                requested == int(_M.IDLE) and not self.fault_flags:
            self._nack(mid, seq, m.Error.FAULT_PERSISTS, 0)
            return
        if "latch-leaks" in d and current == int(_M.ESTOP) and requested == int(_M.TORQUE):
            self.hal.set_motors_enabled(True)
            self.mode = int(_M.TORQUE)
            self._feed_watchdog(seq, now)
            self._send(m.Ack(command_id=mid, command_seq=seq))
            return
        setpoint, command = list(self.torque_setpoint), list(self.velocity_command)
        super()._handle_set_mode(seq, requested, now)
        if "not-bumpless" in d and current != int(_M.TORQUE) and self.mode == int(_M.TORQUE):
            self.torque_setpoint = setpoint
        if "velocity-entry-keeps-command" in d and current != int(_M.VELOCITY) and \
                self.mode == int(_M.VELOCITY):
            self.velocity_command = command

    def _handle_set_parameters(self, seq: int, msg: m.SetParameters, now: int) -> None:
        d = self.defects
        within = all(m.PARAMETER_LIMITS[name][0] <= msg[i] <= m.PARAMETER_LIMITS[name][1]
                     for i, name in enumerate(m.SetParameters.FIELD_NAMES))
        beyond_ok = "accepts-parameters-beyond-limits" in d and \
            msg.pretension_floor <= msg.torque_ceiling
        floor_ok = "accepts-floor-above-ceiling" in d and within
        if (beyond_ok or floor_ok) and self.mode in (int(m.Mode.IDLE), int(m.Mode.HOLD)) and \
                msg.telemetry_rate_hz <= self.config.tick_rate_hz:
            # the wire ranges only (the dispatcher checked them), not the hardware limits
            for name in m.SetParameters.FIELD_NAMES:
                setattr(self, name, getattr(msg, name))
            self._derive_parameters()
            self._feed_watchdog(seq, now)
            self._send(m.Ack(command_id=msg.MSG_ID, command_seq=seq))
            self._send(self.parameters_message())
            return
        super()._handle_set_parameters(seq, msg, now)


def _lim(v: int, lim: int) -> int:
    return lim if v > lim else (-lim if v < -lim else v)


class DefectiveBoard(EmulatedBoard):
    """An EmulatedBoard whose firmware (at every boot) has the named defects."""

    def __init__(self, defects: list[str] | frozenset[str], plant_params: PlantParams | None = None,
                 **kwargs: Any) -> None:
        unknown = set(defects) - set(DEFECTS)
        if unknown:
            raise ValueError(f"unknown defect(s) {', '.join(sorted(unknown))}; "
                             f"one of {', '.join(DEFECTS)}")
        if kwargs.get("firmware", "py") != "py":
            raise ValueError("--defect patches firmware_py: it needs --firmware py")
        self.defects = frozenset(defects)
        super().__init__(plant_params, **kwargs)

    def _boot(self) -> Firmware:
        old = getattr(self, "firmware", None)
        super()._boot()  # the board's own boot housekeeping (the plain firmware is discarded)
        fw = DefectiveFirmware(self.hal, self.firmware_config(), self.defects)
        if "reset-keeps-parameters" in self.defects and old is not None:
            for name in m.SetParameters.FIELD_NAMES:
                setattr(fw, name, getattr(old, name))
            fw._derive_parameters()
        return fw


def make_board(defects: list[str], plant_params: PlantParams | None = None,
               **kwargs: Any) -> EmulatedBoard:
    """The emulated board, defective if `defects` names any."""
    if defects:
        return DefectiveBoard(defects, plant_params, **kwargs)
    return EmulatedBoard(plant_params, **kwargs)


if __name__ == "__main__":
    print(defects_table(), end="")
