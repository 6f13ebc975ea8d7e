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

The defects patch the firmware through its methods and its HAL, so they hold whether or not
the firmware implements the safety rules (they then undo them).
"""

from __future__ import annotations

from typing import Any

from firmware_py.config import FirmwareConfig
from firmware_py.firmware import Firmware
from firmware_py.hal import Hal
from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder
from sim_board.board import EmulatedBoard
from sim_board.plant_params import PlantParams

#: bad-seq: one sequence number skipped after this many frames
SEQ_SKIP_EVERY = 97
#: bad-crc: one frame in this many has its CRC damaged
CRC_CORRUPT_EVERY = 50
#: watchdog-late / watchdog-early: how far off the watchdog fires, us
WATCHDOG_SHIFT_US = 30_000
_LOCKOUT = int(m.Mode.LOCKOUT)
_MOVING = frozenset(int(x) for x in (m.Mode.INIT, m.Mode.TORQUE, m.Mode.VELOCITY))

DEFECTS: dict[str, str] = {
    "no-watchdog": "the host watchdog never fires",
    "bad-seq": f"the frame counter skips a number every {SEQ_SKIP_EVERY} frames",
    "bad-crc": f"one frame in {CRC_CORRUPT_EVERY} goes out with a wrong CRC",
    "no-nack": "out-of-range commands are ACKed instead of NACK OUT_OF_RANGE",
    "flags-clamp-without-clamping": "TORQUE_CLAMPED set but the setpoint beyond the ceiling "
                                    "driven (and no over-tension fault)",
    "ignores-velocity-limit": "motor velocities not limited to velocity_limit",
    "ignores-slew-limit": "motor velocities not slew-limited",
    "hold-winds-out": "HOLD regulates to the floor both ways (winds out)",
    "watchdog-late": f"the watchdog fires {WATCHDOG_SHIFT_US} us after its timeout",
    "watchdog-early": f"the watchdog fires {WATCHDOG_SHIFT_US} us before its timeout",
    "clears-latch-while-cause-persists": "SET_MODE IDLE clears FAULT/ESTOP whatever persists",
    "accepts-parameters-beyond-limits": "SET_PARAMETERS beyond the hardware limits ACKed",
    "no-lockout": "never enters LOCKOUT",
    "pong-flood-starves-telemetry": "every PING answered at once (no PONG rate limit)",
}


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
        if "bad-seq" in defects or "bad-crc" in defects:
            self.encoder = DefectiveEncoder(
                skip_every=SEQ_SKIP_EVERY if "bad-seq" in defects else 0,
                corrupt_every=CRC_CORRUPT_EVERY if "bad-crc" in defects else 0)

    def _patches_motors(self) -> bool:
        return bool(self.defects & {"flags-clamp-without-clamping", "ignores-velocity-limit",
                                    "ignores-slew-limit", "hold-winds-out"})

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

    def tick(self) -> None:
        d = self.defects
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
        super()._nack(msg_id, seq, error, detail)

    def _raise_fault(self, flag: int, code: int, detail: int, now: int) -> None:
        if "flags-clamp-without-clamping" in self.defects and code in (
                m.FaultCode.OVER_TENSION, m.FaultCode.MOTOR_STALL):
            return
        super()._raise_fault(flag, code, detail, now)
        if "no-lockout" in self.defects:
            self._unlock()

    def _send(self, msg: Message) -> int:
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
        super()._dispatch(seq, msg, now)
        if "no-lockout" in d:
            self._unlock()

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
        super()._handle_set_mode(seq, requested, now)

    def _handle_set_parameters(self, seq: int, msg: m.SetParameters, now: int) -> None:
        if "accepts-parameters-beyond-limits" in self.defects and self.mode in (
                int(m.Mode.IDLE), int(m.Mode.HOLD)) and msg.pretension_floor <= \
                msg.torque_ceiling and msg.telemetry_rate_hz <= self.config.tick_rate_hz:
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
        self.defects = frozenset(defects)
        super().__init__(plant_params, **kwargs)

    def _boot(self) -> Firmware:
        super()._boot()  # the board's own boot housekeeping (the plain firmware is discarded)
        return DefectiveFirmware(self.hal, self.firmware_config(), self.defects)


def make_board(defects: list[str], plant_params: PlantParams | None = None,
               **kwargs: Any) -> EmulatedBoard:
    """The emulated board, defective if `defects` names any."""
    if defects:
        return DefectiveBoard(defects, plant_params, **kwargs)
    return EmulatedBoard(plant_params, **kwargs)
