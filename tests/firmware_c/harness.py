"""Drives firmware_c (the host library, or the Cortex-M4 ELF under unicorn: a target of
sim_board.firmware_c) and firmware_py side by side on the same per-tick input (docs/firmware.md,
"C port": the mailbox's per-tick semantics)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace

import pytest

from firmware_py.firmware import Firmware
from sim_board.firmware_c import (
    ENTRY_BOOT,
    ENTRY_SERVICE_UART,
    ENTRY_TICK,
    MOTOR_VELOCITY,
    MOTORS_ENABLED,
    OUT_CAP,
    RX_CAP,
    TX_CAP,
    HostTarget,
    Mailbox,
    Target,
    UnicornTarget,
    warm_up,
)
from sim_board.fwc_build import (
    ARM_CFLAGS,
    FW_DIR,
    ROOT,
    STRICT_CFLAGS,
    FirmwareCUnavailable,
    build,
    run_cc,
)

__all__ = ["ARM_CFLAGS", "FW_DIR", "MOTORS_ENABLED", "OUT_CAP", "ROOT", "RX_CAP",
           "STRICT_CFLAGS", "Mailbox", "run_cc"]
REQUIRE_C = os.environ.get("AECOM_REQUIRE_C") == "1"
REQUIRE_FIRMWARE_C = os.environ.get("AECOM_REQUIRE_FIRMWARE_C") == "1"


def need(kind: str, defines: tuple[str, ...] = ()) -> Target:
    """A target (kind "host" or "unicorn"), or a one-line skip when its compiler (or unicorn)
    is missing; AECOM_REQUIRE_FIRMWARE_C=1 (and for the host build AECOM_REQUIRE_C=1) turns the
    skip into a failure."""
    try:
        if kind == "host":
            return HostTarget(build("host", defines))
        target = UnicornTarget(build("unicorn", defines))
        warm_up(target)
        return target
    except FirmwareCUnavailable as e:
        env = "AECOM_REQUIRE_C" if kind == "host" else "AECOM_REQUIRE_FIRMWARE_C"
        reason = f"{e} ({env}=1 makes this fail)"
        if REQUIRE_FIRMWARE_C or (kind == "host" and REQUIRE_C):
            pytest.fail(reason)
        pytest.skip(reason)


@dataclass
class TickInput:
    """One tick's input: what every HAL read returns during it."""

    now_us: int
    timer_us: tuple[int, int]
    adc: tuple[int, int, int, int]
    enc: tuple[int, int, int, int]
    imu_ee: tuple[int, ...]
    imu_base: tuple[int, ...]
    fault_line: bool = False
    rx: bytes = b""
    tx_room: int = TX_CAP
    #: bytes handled before the tick by the UART's idle-line interrupt (service_uart), at
    #: board time early_us (after the previous tick's start)
    rx_early: bytes = b""
    early_us: int = 0


@dataclass
class TickOutput:
    """One tick's output: the TX bytes, the motor log, whether a reboot was requested."""

    tx: bytes
    motors: tuple[int, ...]
    reset_requested: bool


class MailboxHal:
    """firmware_py's HAL with the mailbox's semantics (the C side's hal_mailbox.c)."""

    def __init__(self, board_uid: int) -> None:
        self.inp: TickInput | None = None
        self.reset_cause_value = 0
        self.board_uid_value = board_uid
        self.begin()

    def begin(self) -> None:
        """Clears the per-tick bookkeeping (as fwc_tick does)."""
        self.rx_taken = False
        self.timer_calls = 0
        self.tx = bytearray()
        self.tx_room = self.inp.tx_room if self.inp else TX_CAP
        self.motors: list[int] = []
        self.reset_requested = False

    def _i(self) -> TickInput:
        assert self.inp is not None
        return self.inp

    def now_us(self) -> int:
        return self._i().now_us

    def tick_timer_us(self) -> int:
        v = self._i().timer_us[1 if self.timer_calls else 0]
        self.timer_calls += 1
        return v

    def read_torque_adc(self) -> list[int]:
        return list(self._i().adc)

    def read_encoders(self) -> list[int]:
        return list(self._i().enc)

    def read_imu_ee(self) -> list[int]:
        return list(self._i().imu_ee)

    def read_imu_base(self) -> list[int]:
        return list(self._i().imu_base)

    def set_motor_velocity(self, velocity_mrad_s: list[int]) -> None:
        self.motors.append(MOTOR_VELOCITY)
        self.motors.extend(velocity_mrad_s)

    def set_motors_enabled(self, enabled: bool) -> None:
        self.motors.extend((MOTORS_ENABLED, 1 if enabled else 0))

    def uart_read(self) -> bytes:
        if self.rx_taken:
            return b""
        self.rx_taken = True
        return self._i().rx

    def uart_write(self, data: bytes) -> bool:
        if len(data) > self.tx_room or len(self.tx) + len(data) > TX_CAP:
            return False
        self.tx += data
        self.tx_room -= len(data)
        return True

    def fault_line(self) -> bool:
        return self._i().fault_line

    def reset_cause(self) -> int:
        return self.reset_cause_value

    def request_reset(self) -> None:
        self.reset_requested = True

    def board_uid(self) -> int:
        return self.board_uid_value


class CBoard:
    """The C firmware behind its mailbox (one per target)."""

    def __init__(self, target: Target, board_uid: int) -> None:
        self.target = target
        self.mb = target.mb
        self.mb.board_uid = board_uid

    def call(self, entry: int) -> None:
        self.target.call(entry)

    def load(self, inp: TickInput) -> None:
        """Writes one tick's input (or an idle-line service's) into the mailbox."""
        mb = self.mb
        mb.now_us = inp.now_us
        mb.timer_us[0], mb.timer_us[1] = inp.timer_us
        mb.adc[:] = inp.adc
        mb.enc[:] = inp.enc
        mb.imu_ee[:] = inp.imu_ee
        mb.imu_base[:] = inp.imu_base
        mb.fault_line = 1 if inp.fault_line else 0
        mb.tx_room = inp.tx_room
        n = len(inp.rx)
        mb.rx_len = n
        if n:
            mb.rx[:n] = inp.rx

    def output(self) -> TickOutput:
        mb = self.mb
        return TickOutput(bytes(mb.tx[:mb.tx_len]), tuple(mb.out[:mb.out_len]),
                          bool(mb.reset_requested))

    def counters(self) -> list[int]:
        """mode, fault flags, clears refused, fault episodes, pongs sent and dropped, and the
        decoder's frames_ok, garbage_bytes, bad_crc, bad_length, unknown_id, oversize (the
        mailbox's status words after the last call)."""
        s = self.mb.status
        return [*s[0:6], *s[10:16]]


@dataclass
class Pair:
    """firmware_py and firmware_c booted and ticked on the same inputs."""

    cboard: CBoard
    board_uid: int = 0x1234ABCD
    reset_cause: int = 0
    py: Firmware | None = None
    hal: MailboxHal = field(init=False)
    pending_reboot: bool = True

    def __post_init__(self) -> None:
        self.hal = MailboxHal(self.board_uid)
        self.cboard.mb.board_uid = self.board_uid

    def step(self, inp: TickInput) -> tuple[TickOutput, TickOutput]:
        """One tick on both (a boot first when one is pending: at power-on, or the tick after
        a RESET was accepted); returns (python, c) outputs."""
        hal = self.hal
        cb = self.cboard
        boot_tx = b""
        boot_c = b""
        early_reset = False
        if inp.rx_early and self.pending_reboot:  # the board boots first: the tick takes them
            inp = replace(inp, rx=inp.rx_early + inp.rx, rx_early=b"")
        if inp.rx_early and not self.pending_reboot:
            early = TickInput(inp.early_us, inp.timer_us, inp.adc, inp.enc, inp.imu_ee,
                              inp.imu_base, inp.fault_line, inp.rx_early, inp.tx_room)
            hal.inp = early
            cb.load(early)
            hal.begin()
            assert self.py is not None
            self.py.service_uart()
            cb.call(ENTRY_SERVICE_UART)
            boot_tx, boot_c = bytes(hal.tx), cb.output().tx
            early_reset = hal.reset_requested
            if early_reset != cb.output().reset_requested:
                raise AssertionError("service_uart: reset_requested differs")
        hal.inp = inp
        cb.load(inp)
        if self.pending_reboot:
            hal.reset_cause_value = self.reset_cause
            cb.mb.reset_cause = self.reset_cause
            hal.begin()
            self.py = Firmware(hal)
            boot_tx += bytes(hal.tx)
            cb.call(ENTRY_BOOT)
            boot_c += cb.output().tx
            cb.mb.tx_room = inp.tx_room
            self.pending_reboot = False
        hal.begin()
        assert self.py is not None
        self.py.tick()
        cb.call(ENTRY_TICK)
        out_py = TickOutput(boot_tx + bytes(hal.tx), tuple(hal.motors),
                            hal.reset_requested or early_reset)
        oc = cb.output()
        out_c = TickOutput(boot_c + oc.tx, oc.motors, oc.reset_requested or early_reset)
        if out_py.reset_requested:
            self.pending_reboot = True
            self.reset_cause = 1  # COMMAND
        return out_py, out_c

    def py_counters(self) -> list[int]:
        """The same counters as CBoard.counters, from firmware_py."""
        fw = self.py
        assert fw is not None
        s = fw.decoder.stats
        return [fw.mode, fw.fault_flags, fw.clears_refused, fw.fault_episodes, fw.pongs_sent,
                fw.pongs_dropped, s.frames_ok, s.garbage_bytes, s.bad_crc, s.bad_length,
                s.unknown_id, s.oversize]
